"""Resume: an interrupted sweep, re-run, equals a sweep written in one go (every data variable
bit for bit; attributes except ``created``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

from playmap import schema
from playmap.grid import Cell
from playmap.sweep import run_sweep, sweep

TESTS = Path(__file__).resolve().parent
SMOKE = TESTS.parent / "configs" / "smoke.toml"
sys.path.insert(0, str(TESTS))
from test_sweep import toy_cell  # noqa: E402


class Interrupted(BaseException):
    """Stands in for Ctrl-C: not an Exception, so it is not recorded as a cell failure."""


BUDGET = {"calls": 0, "limit": 0}


def interrupting_toy_cell(cell: Cell) -> dict[str, float | int]:
    BUDGET["calls"] += 1
    if BUDGET["calls"] > BUDGET["limit"]:
        raise Interrupted
    return toy_cell(cell)


def store_files(path: Path) -> dict[str, bytes]:
    """Every file of the store except the root attributes (which hold ``created``)."""
    skip = {".zattrs", ".zmetadata"}
    return {
        str(p.relative_to(path)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file() and str(p.relative_to(path)) not in skip
    }


def assert_same_store(a: Path, b: Path) -> None:
    files_a, files_b = store_files(a), store_files(b)
    assert sorted(files_a) == sorted(files_b)
    differing = [k for k in files_a if files_a[k] != files_b[k]]
    assert differing == []
    attrs_a = dict(zarr.open_group(str(a), mode="r").attrs)
    attrs_b = dict(zarr.open_group(str(b), mode="r").attrs)
    attrs_a.pop("created")
    attrs_b.pop("created")
    assert attrs_a == attrs_b
    ds_a, ds_b = xr.open_zarr(a), xr.open_zarr(b)
    for name in schema.STORE_VARIABLES:
        np.testing.assert_array_equal(ds_a[name].values, ds_b[name].values)


def done_cells(path: Path) -> int:
    try:
        return int(np.asarray(zarr.open_group(str(path), mode="r")["done"][...]).sum())
    except Exception:  # not created yet
        return 0


GRID = ["grid.force.num=6", "sweep.chunk_cells=3"]  # 18 cells in 6 chunks


def test_interrupted_sweep_resumes_to_the_same_store(tmp_path: Path) -> None:
    whole = tmp_path / "whole.zarr"
    sweep(SMOKE, whole, overrides=GRID, workers=0, cell_fn=toy_cell)

    part = tmp_path / "part.zarr"
    # the first batch is half the cells (9, three chunks); the second is cut short
    BUDGET.update(calls=0, limit=10)
    with pytest.raises(Interrupted):
        sweep(SMOKE, part, overrides=GRID, workers=0, cell_fn=interrupting_toy_cell)
    assert done_cells(part) == 9
    assert not xr.open_zarr(part)["done"].values.ravel()[9:].any()
    # a notebook opening the interrupted store reads what is on disk
    attrs = xr.open_zarr(part).attrs
    assert (attrs["cells_done"], attrs["cells_total"], attrs["complete"]) == (9, 18, False)
    # what a writer killed between zarr's temporary write and its rename leaves behind
    stray = part / "regime" / "0.4f1c2d9e8b7a6f5e4d3c2b1a0f9e8d7c.partial"
    stray.write_bytes(b"half a chunk")

    summary = run_sweep(SMOKE, part, overrides=GRID, workers=0, cell_fn=toy_cell)
    assert summary.cells_resumed == 9 and summary.cells_computed == 9
    assert not stray.exists()
    assert_same_store(part, whole)


def test_failures_survive_an_interruption(tmp_path: Path) -> None:
    from test_sweep import failing_toy_cell

    whole = tmp_path / "whole.zarr"
    sweep(SMOKE, whole, overrides=GRID, workers=0, cell_fn=failing_toy_cell)
    part = tmp_path / "part.zarr"
    sweep(SMOKE, part, overrides=GRID, workers=0, cell_fn=failing_toy_cell)
    # forget the later chunks as a kill would, then resume
    g = zarr.open_group(str(part), mode="r+")
    done = np.asarray(g["done"][...])
    done[3:] = False
    g["done"][...] = done
    run_sweep(SMOKE, part, overrides=GRID, workers=0, cell_fn=failing_toy_cell)
    assert_same_store(part, whole)
    assert json.loads(xr.open_zarr(part).attrs["failures"])  # the message is kept


KILL_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_sweep import slow_toy_cell
from playmap.sweep import sweep
sweep({smoke!r}, {out!r}, overrides={grid!r}, workers=0, cell_fn=slow_toy_cell)
"""


def _terminal_sigint() -> None:
    """SIGINT as at a terminal (Ctrl-C), in the child: a shell's background job, such as a CI
    runner's, starts with SIGINT ignored, and Python then installs no KeyboardInterrupt
    handler, so the child would never see the signal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_slow_sweep(out: Path, cell_s: float) -> subprocess.Popen:
    """The smoke grid swept into ``out`` by a child process, ``cell_s`` seconds a cell."""
    script = KILL_SCRIPT.format(tests=str(TESTS), smoke=str(SMOKE), out=str(out), grid=GRID)
    env = {**os.environ, "PLAYMAP_TEST_CELL_S": str(cell_s)}
    return subprocess.Popen([sys.executable, "-c", script], env=env, preexec_fn=_terminal_sigint)


def wait_until_partly_done(out: Path, total: int, timeout_s: float = 120) -> None:
    """Return once some but not all ``total`` cells of ``out`` are done (or on timeout)."""
    deadline = time.monotonic() + timeout_s
    while not (0 < done_cells(out) < total) and time.monotonic() < deadline:
        time.sleep(0.01)


def kill_when_partly_done(
    proc: subprocess.Popen, out: Path, total: int, timeout_s: float, sig: int = signal.SIGKILL
) -> int:
    """SIGKILL ``proc`` once some but not all cells of ``out`` are done; the cells done when it
    has died (it may write a chunk or two between the look and the kill)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if 0 < done_cells(out) < total:
            proc.send_signal(sig)
            proc.wait(timeout=30)
            n = done_cells(out)
            assert n < total, "the sweep finished before the kill landed"
            return n
        if proc.poll() is not None:
            break
        time.sleep(0.01)
    proc.kill()
    proc.wait(timeout=30)
    pytest.fail(f"never saw a partly written store (done: {done_cells(out)}/{total})")


@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_sigkilled_sweep_resumes_to_the_same_store(tmp_path: Path, sig: int) -> None:
    whole = tmp_path / "whole.zarr"
    sweep(SMOKE, whole, overrides=GRID, workers=0, cell_fn=toy_cell)
    part = tmp_path / "part.zarr"
    proc = start_slow_sweep(part, cell_s=0.05)
    n = kill_when_partly_done(proc, part, 18, timeout_s=120, sig=sig)
    assert n % 3 == 0  # whole chunks only
    summary = run_sweep(SMOKE, part, overrides=GRID, workers=0, cell_fn=toy_cell)
    assert summary.cells_resumed == n and summary.cells_computed == 18 - n
    assert_same_store(part, whole)


@pytest.mark.integration
def test_sigkilled_cli_sweep_resumes_to_the_same_store(tmp_path: Path) -> None:
    """The real thing: ``python -m playmap sweep`` with the physics, killed and re-run."""
    args = ["--set", "grid.force.num=8", "--set", "sweep.chunk_cells=1", "--workers", "0"]
    whole = tmp_path / "whole.zarr"
    cmd = [sys.executable, "-m", "playmap", "sweep", str(SMOKE), "--quiet", *args]
    done = subprocess.run([*cmd, "--out", str(whole)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr

    part = tmp_path / "part.zarr"
    proc = subprocess.Popen([*cmd, "--out", str(part)], stderr=subprocess.DEVNULL)
    n = kill_when_partly_done(proc, part, 24, timeout_s=120)
    resumed = subprocess.run(
        [*cmd, "--out", str(part)], capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"{24 - n} computed" in resumed.stdout and f"{n} already done" in resumed.stdout
    assert_same_store(part, whole)


@pytest.mark.integration
def test_a_sigterm_to_the_cli_leaves_the_store_saying_what_is_on_disk(tmp_path: Path) -> None:
    """A batch system's time limit sends SIGTERM: the sweep stops as at Ctrl-C, so the store's
    counts match its done mask (they said 0 cells done of 100 written), and the exit code is
    the shell's for a kill by SIGTERM. The child starts with SIGINT ignored, as a batch job
    (or a CI runner's background job) does: SIGTERM must be caught all the same."""
    args = ["--set", "grid.force.num=8", "--set", "sweep.chunk_cells=1", "--workers", "0"]
    part = tmp_path / "part.zarr"
    cmd = [sys.executable, "-m", "playmap", "sweep", str(SMOKE), "--quiet", *args]
    proc = subprocess.Popen(
        [*cmd, "--out", str(part)],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    kill_when_partly_done(proc, part, 24, timeout_s=120, sig=signal.SIGTERM)
    assert proc.returncode == 143
    assert "playmap: terminated (SIGTERM)" in proc.stderr.read()
    ds = xr.open_zarr(part)
    assert 0 < int(ds.done.values.sum()) < 24
    assert ds.attrs["cells_done"] == int(ds.done.values.sum())


@pytest.mark.integration
def test_a_reader_mid_sweep_sees_finished_cells_and_their_count(tmp_path: Path) -> None:
    """Opened with plain xarray while a sweep runs, the store shows the finished cells, fill
    elsewhere, and a ``cells_done`` attribute that matches the done mask."""
    part = tmp_path / "part.zarr"
    proc = start_slow_sweep(part, cell_s=0.3)
    try:
        wait_until_partly_done(part, 18)
        proc.send_signal(signal.SIGSTOP)  # freeze the writer mid-sweep, maybe mid-chunk
        ds = xr.open_zarr(part)
        done = ds.done.values
        regime = ds.regime.values
        assert 0 < done.sum() < 18
        assert ds.attrs["cells_done"] <= int(done.sum())  # attrs lag the data, never lead it
        assert np.all(regime[done] != schema.REGIME_FILL)  # `done` is written last
        # elsewhere fill, but for at most the one chunk (3 cells) being written when frozen
        assert np.count_nonzero(regime[~done] != schema.REGIME_FILL) <= 3
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
        proc.wait(timeout=30)


@pytest.mark.integration
def test_a_second_sweep_into_a_busy_store_is_refused(tmp_path: Path) -> None:
    part = tmp_path / "part.zarr"
    proc = start_slow_sweep(part, cell_s=0.3)
    try:
        wait_until_partly_done(part, 18)
        sets = [x for item in GRID for x in ("--set", item)]
        second = subprocess.run(
            [
                sys.executable,
                "-m",
                "playmap",
                "--quiet",
                "sweep",
                str(SMOKE),
                "--out",
                str(part),
                "--workers",
                "0",
                *sets,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert second.returncode == 2
        assert "another sweep" in second.stderr and str(proc.pid) in second.stderr
    finally:
        proc.kill()
        proc.wait(timeout=30)


@pytest.mark.integration
def test_ctrl_c_at_a_terminal_stops_a_local_cluster_sweep_in_one_line(tmp_path: Path) -> None:
    """Ctrl-C at a terminal signals the whole process group, the local workers too: the sweep
    stops with the driver's one line (exit 130), and no worker prints a traceback or logs its
    cancelled task."""
    args = ["--set", "grid.force.num=40", "--set", "sweep.chunk_cells=1", "--workers", "1"]
    part = tmp_path / "part.zarr"
    cmd = [sys.executable, "-m", "playmap", "sweep", str(SMOKE), *args, "--out", str(part)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own group, as a terminal's foreground job
        preexec_fn=_terminal_sigint,
    )
    deadline = time.monotonic() + 240
    while done_cells(part) == 0 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before the interrupt"
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "playmap: interrupted" in stderr
    assert "Traceback" not in stderr and "CancelledError" not in stderr, stderr
