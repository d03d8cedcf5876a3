"""``playmap classify SESSION``: each recorded run's label as a table and a CSV file, the
same as a session store's, and the refusals that keep a user's files safe."""

from __future__ import annotations

import csv
import hashlib
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from playmap.sweep import classify_session, sweep_session

ELSEWHERE = Path(__file__).resolve().parent / "data" / "elsewhere"


def playmap(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "playmap", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def _manifest() -> dict[str, dict[str, str]]:
    with open(ELSEWHERE / "runs.csv", newline="", encoding="utf-8") as f:
        return {row["run_id"]: row for row in csv.DictReader(f)}


def test_rows_are_the_session_stores_values(tmp_path: Path) -> None:
    rows = classify_session(ELSEWHERE)
    store = tmp_path / "s.zarr"
    sweep_session(ELSEWHERE, store, workers=0)
    ds = xr.open_zarr(store).set_xindex("run_id")
    attrs = ds.regime.attrs
    names = dict(zip(attrs["flag_values"], attrs["flag_meanings"].split(), strict=True))
    assert [r["run_id"] for r in rows] == list(ds.run_id.values)
    for row in rows:
        cell = ds.sel(run_id=row["run_id"])
        assert row["error"] == ""
        assert row["regime"] == names[int(cell.regime)]
        for name in ("slips_per_period", "pre_helmholtz_periods", "first_slip_s"):
            stored = float(cell[name])  # float32 in the store
            assert (math.isnan(row[name]) and math.isnan(stored)) or np.isclose(
                row[name], stored, rtol=1e-6
            )


def test_the_command_prints_each_runs_label_and_writes_the_csv(tmp_path: Path) -> None:
    out = tmp_path / "labels.csv"
    done = playmap("classify", ELSEWHERE, "--out", out)
    assert done.returncode == 0, done.stderr
    manifest = _manifest()
    lines = done.stdout.splitlines()
    assert lines[0].split()[:2] == ["run_id", "regime"]
    printed = {line.split()[0]: line.split()[1] for line in lines[1:]}
    assert set(printed) == set(manifest)
    for run_id, regime in printed.items():  # the generators' own labels
        assert regime in {manifest[run_id]["truth"], manifest[run_id]["truth_also"]}
    with open(out, newline="", encoding="utf-8") as f:
        written = {row["run_id"]: row for row in csv.DictReader(f)}
    assert {k: v["regime"] for k, v in written.items()} == printed
    assert float(written["c_none_r14"]["force_n"]) == float(manifest["c_none_r14"]["force_n"])


def test_an_existing_csv_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "labels.csv"
    out.write_text("mine\n")
    done = playmap("classify", ELSEWHERE, "--out", out)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "--out" in done.stderr and "exists" in done.stderr
    assert out.read_text() == "mine\n"
    assert playmap("classify", ELSEWHERE, "--out", out, "--overwrite").returncode == 0
    assert out.read_text().startswith("run_id,")


@pytest.mark.parametrize("target", ["runs.csv", "signals/r093.wav"])
def test_a_session_file_is_never_written_over(tmp_path: Path, target: str) -> None:
    session = tmp_path / "session"
    shutil.copytree(ELSEWHERE, session)
    victim = session / target
    before = hashlib.sha256(victim.read_bytes()).hexdigest()
    done = playmap("classify", session, "--out", victim, "--overwrite")
    assert done.returncode == 2 and "session's files" in done.stderr
    assert "Traceback" not in done.stderr
    assert hashlib.sha256(victim.read_bytes()).hexdigest() == before


def test_a_bad_session_is_one_line_and_exit_2(tmp_path: Path) -> None:
    session = tmp_path / "session"
    shutil.copytree(ELSEWHERE, session)
    text = (session / "runs.csv").read_text().replace("0.0899", "0.7", 1)
    (session / "runs.csv").write_text(text)
    done = playmap("classify", session)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "beta" in done.stderr and "row 1" in done.stderr
