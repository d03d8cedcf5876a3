"""sweep.py + executor.py: batches, the driver, the executors, the CLI, with a toy cell function.

The toy cell functions are module level so that Dask workers can import them (pytest puts this
folder on sys.path, which spawned workers inherit). ``test_resume.py`` imports them as well.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from playmap import executor, schema
from playmap.config import load_sweep_config
from playmap.errors import InputError
from playmap.grid import Cell, SweepGrid
from playmap.sweep import Batch, BatchResult, BatchSizer, run_batch, run_sweep, sweep

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.toml"


# -- toy cell functions (no physics) ---------------------------------------------------------
def toy_values(force_n: float, beta: float) -> dict[str, float | int]:
    """A made-up 'classification' that encodes the cell's coordinates in its values."""
    return {
        "regime": schema.Regime.helmholtz if force_n * beta < 0.05 else schema.Regime.raucous,
        "pre_helmholtz_periods": 1000.0 * force_n + beta,
        "pre_helmholtz_s": beta,
        "slips_per_period": 1.0,
        "first_slip_s": 0.001,
        "periodicity": 0.5,
        "f0_estimated": 146.8,
        "slip_drop_ratio": math.nan,
        "samples_simulated": round(force_n * 1000),
    }


def toy_cell(cell: Cell) -> dict[str, float | int]:
    g = cell.config.gesture
    return toy_values(g.force_n, g.beta)


def slow_toy_cell(cell: Cell) -> dict[str, float | int]:
    time.sleep(float(os.environ.get("PLAYMAP_TEST_CELL_S", "0.02")))
    return toy_cell(cell)


def failing_toy_cell(cell: Cell) -> dict[str, float | int]:
    if cell.index == (1, 1):
        raise ValueError("the classifier gave up")
    return toy_cell(cell)


CALLS: list[int] = []


def counting_toy_cell(cell: Cell) -> dict[str, float | int]:
    CALLS.append(cell.flat)
    return toy_cell(cell)


def expected_pre_periods(ds: xr.Dataset) -> np.ndarray:
    f = ds["force"].values[:, None]
    b = ds["beta"].values[None, :]
    return (1000.0 * f + b).astype(np.float32)


# -- the driver ------------------------------------------------------------------------------
def test_serial_sweep_writes_every_cell_in_place(tmp_path: Path) -> None:
    out = tmp_path / "s.zarr"
    result = sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["sweep.chunk_cells=2"])
    assert result == out
    ds = xr.open_zarr(out)
    assert schema.validate(ds) == []
    assert ds["regime"].dims == ("force", "beta")
    assert ds["done"].values.all()
    assert (ds["failure"].values == schema.Failure.none).all()
    np.testing.assert_array_equal(ds["pre_helmholtz_periods"].values, expected_pre_periods(ds))
    assert ds["samples_simulated"].dtype == np.int32
    assert ds["regime"].encoding["chunks"] == (1, 2)
    assert ds.attrs["cells_done"] == 9 and ds.attrs["complete"]
    cfg = load_sweep_config(SMOKE)
    assert ds.attrs["config_sha256"] == cfg.sha256()
    fixed = json.loads(ds.attrs["fixed_parameters"])
    assert fixed["gesture.bow_speed_m_s"] == 0.1 and "gesture.force_n" not in fixed
    assert ds.attrs["string_z0_kg_s"] == cfg.sim.string.impedance_kg_s


def test_a_swept_config_value_carries_its_units(tmp_path: Path) -> None:
    out = tmp_path / "z.zarr"
    sweep(
        SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["grid.string.z0_kg_s.values=[0.5, 0.6]"]
    )
    ds = xr.open_zarr(out)
    assert ds["string.z0_kg_s"].attrs["units"] == "kg s-1"
    # a summary attribute that varies over the grid is left to the coordinate
    assert "string_z0_kg_s" not in ds.attrs
    assert ds.attrs["duration_s"] == load_sweep_config(SMOKE).sim.gesture.duration_s
    expected = {
        "gesture.duration_s": "s",
        "string.q_ref_hz": "Hz",
        "effects.torsion.damping_kg_s": "kg s-1",
        "effects.bow_hair_compliance.stiffness_n_m": "N m-1",
        "friction.thermal.ambient_c": "degC",
        "friction.exp_c": "1",  # a coefficient, not a temperature
        "friction.mu_s": "1",
    }
    assert {k: schema.coordinate_attrs(k)["units"] for k in expected} == expected


def test_three_dimensional_sweep_with_a_dotted_parameter(tmp_path: Path) -> None:
    out = tmp_path / "s3.zarr"
    extra = ["grid.friction.mu_s.values=[0.6, 0.7, 0.9, 1.0]", "sweep.chunk_cells=8"]
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=extra)
    ds = xr.open_zarr(out)
    assert ds["regime"].dims == ("force", "beta", "friction.mu_s")
    assert ds["regime"].shape == (3, 3, 4)
    assert ds["regime"].encoding["chunks"] == (1, 2, 4)
    np.testing.assert_allclose(ds["friction.mu_s"].values, [0.6, 0.7, 0.9, 1.0])
    assert ds["friction.mu_s"].attrs["config_path"] == "friction.mu_s"
    assert {"units", "long_name"} <= set(ds["friction.mu_s"].attrs)
    # the toy ignores mu_s: every mu_s slice holds the (force, beta) pattern
    pattern = expected_pre_periods(ds)
    for k in range(4):
        np.testing.assert_array_equal(ds["pre_helmholtz_periods"].values[:, :, k], pattern)
    assert ds["done"].values.all()
    assert "friction.mu_s" not in json.loads(ds.attrs["fixed_parameters"])


def test_progress_bar_is_drawn_on_request(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    sweep(SMOKE, tmp_path / "a.zarr", workers=0, cell_fn=toy_cell, progress=True)
    err = capsys.readouterr().err
    assert "9/9 cells" in err and "ETA" in err
    sweep(SMOKE, tmp_path / "b.zarr", workers=0, cell_fn=toy_cell, progress=False)
    assert capsys.readouterr().err == ""


def test_store_config_reproduces_the_sweep(tmp_path: Path) -> None:
    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["gesture.bow_speed_m_s=0.2"])
    text = xr.open_zarr(out).attrs["config_toml"]
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert load_sweep_config(again).sha256() == xr.open_zarr(out).attrs["config_sha256"]


def test_failed_cells_are_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    out = tmp_path / "s.zarr"
    summary = run_sweep(SMOKE, out, workers=0, cell_fn=failing_toy_cell)
    assert summary.cells_failed == 1
    ds = xr.open_zarr(out)
    assert ds["failure"].values[1, 1] == schema.Failure.error
    assert ds["regime"].values[1, 1] == schema.Regime.failed
    assert np.isnan(ds["pre_helmholtz_s"].values[1, 1])
    assert ds["done"].values.all()
    assert (ds["failure"].values != schema.Failure.none).sum() == 1
    assert "the classifier gave up" in ds.attrs["failures"]


def test_rerun_computes_only_missing_cells(tmp_path: Path) -> None:
    out = tmp_path / "s.zarr"
    CALLS.clear()
    run_sweep(SMOKE, out, workers=0, cell_fn=counting_toy_cell, overrides=["sweep.chunk_cells=3"])
    assert sorted(CALLS) == list(range(9))
    CALLS.clear()
    summary = run_sweep(SMOKE, out, workers=0, cell_fn=counting_toy_cell)
    assert CALLS == [] and summary.cells_computed == 0 and summary.cells_resumed == 9
    CALLS.clear()
    summary = run_sweep(SMOKE, out, workers=0, cell_fn=counting_toy_cell, overwrite=True)
    assert sorted(CALLS) == list(range(9)) and summary.cells_computed == 9


def test_different_config_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell)
    with pytest.raises(InputError, match="different configuration"):
        sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["grid.force.num=2"])
    # and says what differs, not only two hashes
    changed = ["grid.force.num=2", "friction.mu_s=0.9"]
    rule = r"it differs in friction\.mu_s 0\.8 vs 0\.9; grid\.force\.values 3 values .* vs 2 values"
    with pytest.raises(InputError, match=rule):
        sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=changed)
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["grid.force.num=2"], overwrite=True)
    assert xr.open_zarr(out)["regime"].shape == (2, 3)


def test_the_same_axes_in_another_order_do_not_resume_into_a_store(tmp_path: Path) -> None:
    text = SMOKE.read_text()
    force = text[text.index("[grid.force]") : text.index("[grid.beta]")]
    swapped = tmp_path / "swapped.toml"
    swapped.write_text(text.replace(force, "") + "\n" + force)
    assert load_sweep_config(swapped).axes[0].name == "beta"
    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell)
    # its cells would land transposed: (force, beta) against (beta, force)
    with pytest.raises(InputError, match="different configuration"):
        sweep(swapped, out, workers=0, cell_fn=toy_cell)
    assert xr.open_zarr(out)["regime"].dims == ("force", "beta")


def test_bad_sources_are_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        sweep(tmp_path / "nope.toml", tmp_path / "s.zarr", workers=0)
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(InputError, match=r"\.toml"):
        sweep(tmp_path / "a.txt", tmp_path / "s.zarr", workers=0)
    with pytest.raises(InputError, match=r"sweep\.colour"):
        sweep(SMOKE, tmp_path / "s.zarr", workers=0, overrides=["sweep.colour=1"])
    with pytest.raises(InputError, match="chunk_cells"):
        sweep(SMOKE, tmp_path / "s.zarr", workers=0, overrides=["sweep.chunk_cells=0"])
    assert not (tmp_path / "s.zarr").exists()


@pytest.mark.parametrize("workers", ["0", -1, 1.5, True])
def test_workers_must_be_an_integer_from_0_or_none(tmp_path: Path, workers: object) -> None:
    # workers="0" failed with "'<' not supported between instances of 'str' and 'int'"
    from playmap.sweep import sweep_config

    rule = r"^workers \(--workers\): must be an integer >= 0 .* or None .*, got "
    with pytest.raises(InputError, match=rule + re.escape(repr(workers))):
        sweep(SMOKE, tmp_path / "s.zarr", workers=workers, cell_fn=toy_cell)
    with pytest.raises(InputError, match=rule):
        sweep_config(load_sweep_config(SMOKE), tmp_path / "s.zarr", workers=workers)
    assert not (tmp_path / "s.zarr").exists()


def test_workers_as_a_numpy_integer_is_an_integer(tmp_path: Path) -> None:
    sweep(SMOKE, tmp_path / "s.zarr", workers=np.int64(0), cell_fn=toy_cell)
    assert xr.open_zarr(tmp_path / "s.zarr")["regime"].size > 0


def test_a_loaded_sweep_config_is_a_source(tmp_path: Path) -> None:
    config = load_sweep_config(SMOKE, ["sweep.chunk_cells=2"])
    by_path, by_config = tmp_path / "path.zarr", tmp_path / "config.zarr"
    sweep(SMOKE, by_path, workers=0, cell_fn=toy_cell, overrides=["sweep.chunk_cells=2"])
    sweep(config, by_config, workers=0, cell_fn=toy_cell)
    a, b = xr.open_zarr(by_path), xr.open_zarr(by_config)
    assert a.attrs["config_sha256"] == b.attrs["config_sha256"]
    for name in schema.STORE_VARIABLES:
        np.testing.assert_array_equal(a[name].values, b[name].values)
    with pytest.raises(InputError, match="overrides"):
        sweep(config, tmp_path / "o.zarr", workers=0, overrides=["grid.force.num=2"])
    with pytest.raises(TypeError, match="SweepConfig"):
        sweep(config.sim, tmp_path / "o.zarr", workers=0)
    assert not (tmp_path / "o.zarr").exists()


UNGUARDED_SCRIPT = """
import playmap
playmap.sweep({smoke!r}, {out!r}, workers=2, cell_fn=None)
"""


@pytest.mark.integration
def test_a_script_without_the_main_guard_fails_at_once_and_says_why(tmp_path: Path) -> None:
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SCRIPT.format(smoke=str(SMOKE), out=str(tmp_path / "s.zarr")))
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 1
    assert time.monotonic() - start < 60  # not the 300 s worker start timeout
    last = proc.stderr.strip().splitlines()[-1]
    assert "WorkerStartError" in last and 'if __name__ == "__main__"' in last


def test_run_batch_marks_invalid_configs() -> None:
    grid = SweepGrid.from_sweep_config(load_sweep_config(SMOKE))
    result = run_batch(Batch(grid=grid, flats=np.array([0, 4]), cell_fn=toy_cell))
    assert result.values["done"].all()
    assert result.values["pre_helmholtz_periods"][1] == np.float32(
        1000 * grid.axes[0].values[1] + grid.axes[1].values[1]
    )
    assert result.elapsed_s >= 0
    bad = SweepGrid(
        base=grid.base.replace_path("simulation.sample_rate_hz", 8000.0), axes=grid.axes
    )
    # beta = 0.06 at 8 kHz is refused by SimConfig: recorded as invalid_config, not raised
    result = run_batch(Batch(grid=bad, flats=np.array([0]), cell_fn=toy_cell))
    assert result.values["failure"][0] == schema.Failure.invalid_config
    assert "sample_rate_hz" in result.messages[0]


def test_batch_sizer_adapts_to_measured_cost() -> None:
    sizer = BatchSizer(estimate_s_per_cell=0.01, target_s=1.0)
    assert sizer.size() == 100
    fake = BatchResult(flats=np.arange(10), values={}, messages={}, elapsed_s=1.0)
    sizer.observe(fake)  # measured: 0.1 s per cell
    assert sizer.size() == 10
    sizer.observe(BatchResult(flats=np.arange(990), values={}, messages={}, elapsed_s=1.0))
    assert sizer.s_per_cell == pytest.approx(2.0 / 1000)
    assert sizer.size() == 500
    assert BatchSizer(estimate_s_per_cell=1e-9).size() == BatchSizer(1e-9).max_cells


def test_batches_shrink_near_the_end_of_a_sweep() -> None:
    from playmap.sweep import MIN_TASK_S

    sizer = BatchSizer(estimate_s_per_cell=0.001, target_s=1.0)  # full tasks: 1000 cells
    assert sizer.tail_size(100_000, threads=2) == 1000  # far from the end: full size
    assert sizer.tail_size(4000, threads=2) == 500  # a quarter of an even share of the rest
    floor = round(MIN_TASK_S / 0.001)
    assert sizer.tail_size(900, threads=2) == floor  # never below MIN_TASK_S of work
    assert sizer.tail_size(50, threads=2) == 50  # the last cells


# -- executor --------------------------------------------------------------------------------
def warmup_loaded() -> bool:
    return "playmap.warmup" in sys.modules


def square(x: int) -> int:
    return x * x


def test_serial_map_unordered_and_progress_callback() -> None:
    seen: list[int] = []
    out = list(executor.map_unordered(square, range(5), None, progress=seen.append))
    assert out == [0, 1, 4, 9, 16] and seen == out


def test_map_unordered_pulls_batches_lazily() -> None:
    pulled: list[int] = []

    def source():
        for i in range(4):
            pulled.append(i)
            yield i

    results = executor.map_unordered(square, source(), None)
    assert next(results) == 0 and pulled == [0]


def test_progress_bar_renders_counts_rate_and_eta() -> None:
    buf = io.StringIO()
    bar = executor.ProgressBar(10, stream=buf)
    bar.update(10)
    bar.close()
    text = buf.getvalue()
    assert "10/10 cells" in text and "100%" in text and "ETA" in text and text.endswith("\n")
    half = executor.ProgressBar(10, stream=buf)
    half.done = 5
    assert "5/10 cells" in half.render(5.0) and "1.0 cells/s" in half.render(5.0)
    assert "ETA 00:05" in half.render(5.0)  # 5 cells left at 1 cell/s
    quiet = io.StringIO()
    bar = executor.ProgressBar(3, stream=quiet, enabled=False)
    bar.update(3)
    bar.close()
    assert quiet.getvalue() == ""


def test_progress_bar_shows_at_once_and_says_so_when_nothing_finishes() -> None:
    """A bar is drawn at 0 when the work starts, and one that stands at 0 for its idle time
    prints the notice once (a first run compiles the kernels); progress, or the end of the
    work, silences it."""
    idle = io.StringIO()
    bar = executor.ProgressBar(4, stream=idle, idle_notice=(0.05, "still compiling"))
    assert "0/4 cells" in idle.getvalue()
    deadline = time.monotonic() + 5.0
    while "still compiling" not in idle.getvalue() and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)
    bar.update(4)
    bar.close()
    assert idle.getvalue().count("still compiling\n") == 1
    assert "4/4 cells" in idle.getvalue().rsplit("still compiling", 1)[1]
    for early in ("progress", "closed"):
        buf = io.StringIO()
        bar = executor.ProgressBar(4, stream=buf, idle_notice=(0.05, "still compiling"))
        bar.update(1) if early == "progress" else bar.close()
        time.sleep(0.3)
        assert "still compiling" not in buf.getvalue(), early
    quiet = io.StringIO()
    executor.ProgressBar(4, stream=quiet, enabled=False, idle_notice=(0.01, "x"))
    time.sleep(0.1)
    assert quiet.getvalue() == ""


@pytest.mark.integration
def test_local_cluster_with_two_workers_equals_serial(tmp_path: Path) -> None:
    serial = tmp_path / "serial.zarr"
    dask = tmp_path / "dask.zarr"
    sweep(SMOKE, serial, workers=0, cell_fn=toy_cell, overrides=["sweep.chunk_cells=2"])
    local = tmp_path / "local.zarr"  # a local cluster started before the store is written
    sweep(SMOKE, local, workers=2, cell_fn=toy_cell, overrides=["sweep.chunk_cells=2"])
    for name in schema.STORE_VARIABLES:
        np.testing.assert_array_equal(
            xr.open_zarr(serial)[name].values, xr.open_zarr(local)[name].values
        )
    with executor.open_client(workers=2) as client:
        assert executor.worker_threads(client) == 2
        # each local worker imported the warm-up preload as it started
        assert list(client.run(warmup_loaded).values()) == [True, True]
        squares = sorted(executor.map_unordered(square, iter(range(20)), client))
        assert squares == [x * x for x in range(20)]
        summary = run_sweep(
            SMOKE,
            dask,
            scheduler=client.scheduler.address,
            cell_fn=slow_toy_cell,
            overrides=["sweep.chunk_cells=2"],
        )
    assert summary.cells_computed == 9 and summary.tasks >= 2
    a, b = xr.open_zarr(serial), xr.open_zarr(dask)
    for name in schema.STORE_VARIABLES:
        np.testing.assert_array_equal(a[name].values, b[name].values)


STARTED = __import__("threading").Event()


def mark_started(x: int) -> int:
    """A task that says it ran (in-process clients only) and then takes a while."""
    STARTED.set()
    time.sleep(0.2)
    return x


def test_map_unordered_submits_before_it_is_iterated_and_close_cancels() -> None:
    """The first tasks are out when map_unordered returns (the sweep writes its store while
    they run); close() drops the rest."""
    from distributed import Client

    pulled: list[int] = []

    def source():
        for i in range(50):
            pulled.append(i)
            yield i

    STARTED.clear()
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0") as c:
        results = executor.map_unordered(mark_started, source(), c)
        assert STARTED.wait(timeout=60), "no task ran before the results were asked for"
        assert pulled == [0, 1]  # two in flight per worker thread, the rest still unread
        results.close()  # type: ignore[attr-defined]
        deadline = time.monotonic() + 30
        while c.futures and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not c.futures
    assert pulled == [0, 1]


def test_a_refused_store_stops_the_work_handed_out_first(tmp_path: Path) -> None:
    """With workers, a new store's cells go out before it is written; when writing it is
    refused (a folder that is not a playmap store), the error stands and the folder is as it
    was."""
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "a.txt").write_text("keep")
    with pytest.raises(InputError, match="not a playmap store"):
        sweep(SMOKE, folder, workers=2, overwrite=True, cell_fn=slow_toy_cell)
    assert [p.name for p in folder.iterdir()] == ["a.txt"]
    assert (folder / "a.txt").read_text() == "keep"


def _square(x: int) -> int:
    return x * x


def test_a_swallowed_ctrl_c_stops_map_unordered_at_the_next_task() -> None:
    import signal

    # as at a terminal (a CI runner's background job starts with SIGINT ignored)
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with executor.interrupt_guard():
            handler = signal.getsignal(signal.SIGINT)
            results = executor.map_unordered(_square, range(5), None)
            assert next(results) == 0
            with contextlib.suppress(KeyboardInterrupt):  # as a callback whose errors are ignored
                handler(signal.SIGINT, None)
            with pytest.raises(KeyboardInterrupt):
                next(results)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert list(executor.map_unordered(_square, range(3), None)) == [0, 1, 4]  # cleared
    finally:
        signal.signal(signal.SIGINT, outer)


def test_map_unordered_raises_a_task_error() -> None:
    with pytest.raises(ZeroDivisionError):
        list(executor.map_unordered(lambda x: 1 / x, [1, 0, 2], None))


# -- the command line ------------------------------------------------------------------------
def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "playmap", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def tree(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


@pytest.mark.integration
@pytest.mark.parametrize(
    "args",
    [
        ("--set", "gesture.beta=0.9"),
        ("--set", "novalue"),
        ("--set", "grid.force.num=-1"),
        ("--set", "string.preset='banjo'"),
    ],
)
def test_cli_bad_input_exits_2_and_leaves_the_store(tmp_path: Path, args: tuple[str, ...]) -> None:
    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell)
    before = tree(out)
    proc = cli("sweep", str(SMOKE), "--out", str(out), "--workers", "0", *args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("playmap: error:")
    assert "Traceback" not in proc.stderr
    assert tree(out) == before


@pytest.mark.integration
def test_cli_refuses_a_foreign_folder_and_another_config(tmp_path: Path) -> None:
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "a.txt").write_text("keep")
    proc = cli("sweep", str(SMOKE), "--out", str(folder), "--workers", "0", "--overwrite")
    assert proc.returncode == 2 and "not a playmap store" in proc.stderr
    assert (folder / "a.txt").read_text() == "keep" and len(list(folder.iterdir())) == 1

    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell)
    before = tree(out)
    proc = cli(
        "sweep", str(SMOKE), "--out", str(out), "--workers", "0", "--set", "grid.force.num=2"
    )
    assert proc.returncode == 2 and "--overwrite" in proc.stderr
    assert tree(out) == before
    proc = cli("sweep", str(tmp_path / "missing.toml"), "--out", str(out))
    assert proc.returncode == 2 and "missing.toml" in proc.stderr


def test_cli_help_lists_the_options() -> None:
    from typer.testing import CliRunner

    from playmap.cli import app

    result = CliRunner().invoke(app, ["sweep", "--help"])
    assert result.exit_code == 0
    for option in ("--out", "--set", "--workers", "--scheduler", "--overwrite", "--quiet"):
        assert option in result.output


@pytest.mark.integration
def test_cli_smoke_sweep_with_the_physics(tmp_path: Path) -> None:
    out = tmp_path / "smoke.zarr"
    proc = cli("sweep", str(SMOKE), "--out", str(out), "--workers", "0")
    assert proc.returncode == 0, proc.stderr
    assert "9 cells" in proc.stdout and "9 computed" in proc.stdout
    assert proc.stderr == ""  # no progress bar when stderr is not a terminal
    ds = xr.open_zarr(out)
    assert schema.validate(ds) == []
    assert ds["done"].values.all()
    assert set(np.unique(ds["regime"].values)) <= {int(r) for r in schema.Regime}
    assert (ds["samples_simulated"].values > 0).all()


# -- recorded-run sessions -------------------------------------------------------------------
def make_session(tmp_path: Path) -> Path:
    from playmap.testing import write_session

    runs = [
        {"run_id": "a", "force_n": 0.4, "beta": 0.0899, "bow_speed_m_s": 0.1},
        {"run_id": "b", "force_n": 0.8, "beta": 0.1, "bow_speed_m_s": 0.05, "accel_m_s2": 2.0},
        {"run_id": "c", "force_n": 1.2, "beta": 0.07, "bow_speed_m_s": 0.1, "format": "npy"},
    ]
    return write_session(tmp_path, runs, duration_s=0.2)


def test_session_sweep_layout_and_resume(tmp_path: Path) -> None:
    session = make_session(tmp_path)
    out = tmp_path / "runs.zarr"
    summary = run_sweep(session, out, workers=0)
    assert summary.cells_total == 3 and summary.cells_computed == 3
    ds = xr.open_zarr(out)
    assert schema.validate(ds) == []
    assert ds["regime"].dims == ("run",)
    assert list(ds["run_id"].values) == ["a", "b", "c"]
    np.testing.assert_array_equal(ds["force"].values, [0.4, 0.8, 1.2])
    np.testing.assert_array_equal(ds["bow_speed"].values, [0.1, 0.05, 0.1])
    assert np.isnan(ds["accel"].values[0]) and ds["accel"].values[1] == 2.0
    assert ds["force"].attrs["units"] == "N" and ds["accel"].attrs["units"] == "m s-2"
    assert ds.attrs["playmap_store"] == "session" and ds.attrs["string_f0_hz"] == 146.8
    assert ds["done"].values.all()
    assert (ds["failure"].values == schema.Failure.none).all(), ds.attrs["failures"]
    # a synthetic Helmholtz sawtooth is classified as Helmholtz motion
    assert (ds["regime"].values == schema.Regime.helmholtz).all()
    assert (ds["samples_simulated"].values == round(0.2 * 44100)).all()
    again = run_sweep(session, out, workers=0)
    assert again.cells_computed == 0 and again.cells_resumed == 3
    # a changed recording is another configuration
    signal_file = session / "signals" / "c.npy"
    np.save(signal_file, np.load(signal_file) * 1.01)
    with pytest.raises(InputError, match="different configuration"):
        run_sweep(session, out, workers=0)


def test_a_session_store_keeps_unknown_columns_and_instrument_keys_as_metadata(
    tmp_path: Path,
) -> None:
    import json

    from playmap.testing import write_session

    runs = [{"run_id": "a", "take": "t1", "bow": "pernambuco"}, {"run_id": "b", "take": "t2"}]
    instrument = {"string": {"f0_hz": 146.8, "z0_kg_s": 0.55, "maker": "Jacobs"}}
    session = write_session(tmp_path, runs, duration_s=0.2, instrument=instrument)
    (session / "instrument.toml").write_text(
        (session / "instrument.toml").read_text() + "\n[room]\nrecorded = 2026-12-01\nrh = nan\n"
    )
    out = tmp_path / "runs.zarr"
    run_sweep(session, out, workers=0)
    meta = json.loads(xr.open_zarr(out).attrs["session_json"])
    assert meta["runs"][0]["metadata"] == {"take": "t1", "bow": "pernambuco"}
    assert meta["runs"][1]["metadata"] == {"take": "t2", "bow": ""}
    assert meta["instrument"]["string"]["maker"] == "Jacobs"
    assert meta["instrument"]["room"] == {"recorded": "2026-12-01", "rh": None}
    # the store's metadata must not go stale: an edited note is another session
    text = (session / "runs.csv").read_text()
    (session / "runs.csv").write_text(text.replace("pernambuco", "carbon"))
    with pytest.raises(InputError, match="different configuration"):
        run_sweep(session, out, workers=0)


def test_session_sweep_refuses_set(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--set"):
        run_sweep(make_session(tmp_path), tmp_path / "x.zarr", overrides=["a=1"], workers=0)
    with pytest.raises(InputError, match="--f0-hz"):
        run_sweep(SMOKE, tmp_path / "x.zarr", f0_hz=146.8, workers=0)


def test_cli_f0_on_the_command_line_wins_over_instrument_toml_with_a_note(
    tmp_path: Path,
) -> None:
    from typer.testing import CliRunner

    from playmap.cli import app
    from playmap.testing import write_session

    session = write_session(tmp_path, [{"run_id": "a"}, {"run_id": "b"}], duration_s=0.2)
    out = tmp_path / "runs.zarr"
    args = ["sweep", str(session), "--out", str(out), "--workers", "0", "--f0-hz", "150"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "playmap: --f0-hz 150 overrides instrument.toml's string.f0_hz = 146.8" in (
        result.stderr.splitlines()
    )
    assert xr.open_zarr(out).attrs["string_f0_hz"] == 150.0


@pytest.mark.integration
def test_cli_session_without_instrument_takes_f0_and_z0(tmp_path: Path) -> None:
    from playmap.testing import write_session

    session = write_session(tmp_path, [{"run_id": "a"}, {"run_id": "b"}], instrument=None)
    out = tmp_path / "runs.zarr"
    proc = cli("sweep", str(session), "--out", str(out), "--workers", "0")
    assert proc.returncode == 2 and "f0_hz" in proc.stderr
    assert not out.exists()
    args = ["--f0-hz", "146.8", "--z0-kg-s", "0.55", "--workers", "0"]
    proc = cli("sweep", str(session), "--out", str(out), *args)
    assert proc.returncode == 0, proc.stderr
    ds = xr.open_zarr(out)
    assert list(ds["run_id"].values) == ["a", "b"] and ds.attrs["string_z0_kg_s"] == 0.55


# -- the cluster example pipeline ------------------------------------------------------------
@pytest.mark.integration
def test_jobqueue_example_runs_on_a_local_cluster(tmp_path: Path) -> None:
    """Through ``playmap sweep --scheduler``; the library path is tested above."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "jobqueue_example", ROOT / "pipelines" / "jobqueue_example.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.main(SMOKE, tmp_path / "example.zarr", via="cli")
    ds = xr.open_zarr(out)
    assert schema.validate(ds) == []
    assert ds["regime"].shape == (2, 2) and ds["done"].values.all()
    assert ds.attrs["cells_failed"] == 0, ds.attrs["failures"]


@pytest.mark.parametrize("args", [("--help",), ("c.toml", "s.zarr", "cloud")])
def test_jobqueue_example_answers_help_and_bad_choices_without_a_cluster(args) -> None:
    script = ROOT / "pipelines" / "jobqueue_example.py"
    proc = subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == (0 if args == ("--help",) else 2)
    assert "usage: jobqueue_example.py" in proc.stdout + proc.stderr
    assert "distributed" not in proc.stdout + proc.stderr  # no cluster started, no log


def worker_killing_toy_cell(cell: Cell) -> dict[str, float | int]:
    """Kills the worker process running it, once (a marker file remembers), mid-task."""
    marker = Path(os.environ["PLAYMAP_TEST_KILL_MARKER"])
    if cell.flat == 4 and not marker.exists():
        marker.write_text("killed")
        os._exit(1)
    return toy_cell(cell)


@pytest.mark.integration
def test_a_killed_worker_is_replaced_and_the_store_is_identical(tmp_path: Path, monkeypatch):
    """A worker dying mid-task: Dask reruns the task elsewhere, the sweep completes, and the
    store equals a serial one."""
    monkeypatch.setenv("PLAYMAP_TEST_KILL_MARKER", str(tmp_path / "killed"))
    serial = tmp_path / "serial.zarr"
    dask = tmp_path / "dask.zarr"
    sweep(SMOKE, serial, workers=0, cell_fn=toy_cell, overrides=["sweep.chunk_cells=2"])
    with executor.open_client(workers=2) as client:
        summary = run_sweep(
            SMOKE,
            dask,
            scheduler=client.scheduler.address,
            cell_fn=worker_killing_toy_cell,
            overrides=["sweep.chunk_cells=2"],
        )
    assert (tmp_path / "killed").exists()  # a worker really died
    assert summary.cells_computed == 9 and summary.cells_failed == 0
    a, b = xr.open_zarr(serial), xr.open_zarr(dask)
    for name in schema.STORE_VARIABLES:
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_the_cluster_starts_before_the_store_only_when_work_is_left(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A sweep with local workers starts its cluster before writing the store (so the workers
    start while the template is written), without waiting for them; not for the serial path,
    an existing cluster, a complete store, or a store of another configuration."""
    import contextlib

    from playmap import sweep as sweep_module

    calls: list[dict[str, object]] = []
    cluster = object()

    @contextlib.contextmanager
    def fake_open_client(workers=None, scheduler=None, *, wait=True):  # type: ignore[no-untyped-def]
        calls.append({"workers": workers, "scheduler": scheduler, "wait": wait})
        yield cluster

    monkeypatch.setattr(executor, "open_client", fake_open_client)
    grid = SweepGrid.from_sweep_config(load_sweep_config(SMOKE))
    sha = grid.sha256()
    out = tmp_path / "s.zarr"

    def early(path: Path = out, **kw: object) -> object:
        args = {"workers": 2, "scheduler": None, "overwrite": False, **kw}
        with sweep_module._early_client(path, sha, **args) as client:  # type: ignore[arg-type]
            return client

    assert early() is cluster  # nothing there yet: started first
    assert calls == [{"workers": 2, "scheduler": None, "wait": False}]
    assert early(workers=0) is None and early(scheduler="tcp://example:8786") is None
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell)  # complete
    assert early() is None  # nothing left to do
    assert early(overwrite=True) is cluster
    with sweep_module._early_client(out, "another sha", 2, None, False) as client:
        assert client is None  # open_or_create will refuse it
    assert len(calls) == 2


def test_the_worker_warm_up_loads_the_kernels_in_a_thread() -> None:
    """The preload starts a daemon thread that simulates and classifies a short run."""
    import threading

    from playmap import warmup

    thread = warmup.dask_setup(worker=None)
    # (found by name it could be gone already: warm, in a loaded process, it takes ms)
    assert isinstance(thread, threading.Thread) and thread.daemon
    assert thread.name == "playmap-warmup"
    thread.join(timeout=600)
    assert not thread.is_alive()
    warmup.warm()  # what the thread ran (errors there are suppressed) runs without error


def test_a_local_worker_logs_no_heartbeat_lost_to_a_stopping_driver() -> None:
    """Ctrl-C closes the driver's scheduler first; a worker's heartbeat then in flight logged an
    ERROR with a traceback (seen once in CI). The preload drops that record, and only it."""
    import logging

    from playmap import warmup

    def record(msg: str) -> logging.LogRecord:
        return logging.LogRecord("distributed.worker", logging.ERROR, "", 0, msg, None, None)

    warmup.dask_setup(worker=None).join(timeout=600)
    logger = logging.getLogger("distributed.worker")
    assert not logger.filter(record("Failed to communicate with scheduler during heartbeat."))
    assert logger.filter(record("Unexpected exception during heartbeat. Closing worker."))
    assert logger.filter(record("Compute Failed"))


def test_a_cluster_that_cannot_be_reached_leaves_no_store(tmp_path: Path, monkeypatch) -> None:
    """``--scheduler`` at an address where nothing listens: refused (exit 2 in the CLI), and
    neither a grid's store nor a session's is left behind, empty (a session's was)."""
    from playmap.sweep import sweep_session
    from playmap.testing import write_session

    def unreachable(workers=None, scheduler=None, *, wait=True):  # type: ignore[no-untyped-def]
        raise InputError("scheduler (--scheduler)", f"cannot connect to {scheduler!r}")

    monkeypatch.setattr(executor, "open_client", unreachable)
    session = write_session(tmp_path, [{"force_n": 1.0, "beta": 0.0899, "bow_speed_m_s": 0.1}])
    for label, run in (
        ("grid", lambda out: sweep(SMOKE, out, scheduler="tcp://127.0.0.1:1")),
        ("session", lambda out: sweep_session(session, out, scheduler="tcp://127.0.0.1:1")),
    ):
        out = tmp_path / f"{label}.zarr"
        with pytest.raises(InputError, match="cannot connect"):
            run(out)
        assert not out.exists(), label


def test_a_small_sweep_is_cut_into_enough_chunks_to_survive_an_interrupt(tmp_path: Path) -> None:
    """A chunk is written once all its cells are done; 600 cheap cells made one chunk by the
    cost estimate alone, so a Ctrl-C kept nothing. At least 16 chunks (of 64 cells or more)."""
    import zarr

    from playmap.sweep import MIN_CHUNK_CELLS, MIN_CHUNKS

    out = tmp_path / "s.zarr"
    sweep(SMOKE, out, workers=0, cell_fn=toy_cell, overrides=["grid.force.num=200"])
    chunks = zarr.open_group(str(out), mode="r")["regime"].chunks
    cells = chunks[0] * chunks[1]
    assert MIN_CHUNK_CELLS * 0.9 <= cells <= MIN_CHUNK_CELLS and chunks[1] == 3
    assert math.ceil(200 / chunks[0]) >= 600 // MIN_CHUNK_CELLS  # 10 chunks, not 1
    # a grid large enough keeps its estimate-sized chunks, at most 1/16 of it each
    big = tmp_path / "big.zarr"
    sweep(SMOKE, big, workers=0, cell_fn=toy_cell, overrides=["grid.force.num=2000"])
    rows = zarr.open_group(str(big), mode="r")["regime"].chunks[0]
    assert math.ceil(2000 / rows) >= MIN_CHUNKS
