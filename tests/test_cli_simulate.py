"""``playmap simulate``: writes the run, prints the classification, refuses bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr
from scipy.io import wavfile
from typer.testing import CliRunner

from playmap.cli import app

runner = CliRunner()


def _sim(*args: str):
    return runner.invoke(app, ["simulate", *args, "--set", "gesture.duration_s=0.3"])


def test_simulate_writes_zarr_and_prints_the_regime(tmp_path):
    out = tmp_path / "run.zarr"
    result = _sim("--out", str(out), "--force-n", "1.2", "--beta", "0.0899")
    assert result.exit_code == 0, result.output
    assert "regime: helmholtz" in result.output
    ds = xr.open_zarr(out)
    assert ds.bridge_force.attrs["units"] == "N"
    assert ds.attrs["classification_regime"] == 1
    assert ds.attrs["classification_regime_name"] == "helmholtz"
    assert ds.sizes["time"] > 0


def test_a_run_that_stops_early_says_so_and_can_run_whole(tmp_path):
    # the waveform written was silently 0.2847 s of the 0.3 s asked for
    out = tmp_path / "run.zarr"
    result = _sim("--out", str(out), "--force-n", "1.2", "--beta", "0.0899")
    n = xr.open_zarr(out).sizes["time"]
    assert n < 0.3 * 88200
    assert f"stopped early at {n / 88200:.4g} s of 0.3 s" in result.output
    assert "simulation.early_stop=false" in result.output
    whole = tmp_path / "whole.zarr"
    args = ("--out", str(whole), "--force-n", "1.2", "--beta", "0.0899")
    result = _sim(*args, "--set", "simulation.early_stop=false")
    assert result.exit_code == 0 and "stopped early" not in result.output
    assert xr.open_zarr(whole).sizes["time"] == round(0.3 * 88200)


def test_simulate_wav_holds_the_bridge_force_in_newtons(tmp_path):
    out = tmp_path / "run.wav"
    assert _sim("--out", str(out), "--force-n", "1.2").exit_code == 0
    rate, data = wavfile.read(out)
    assert rate == 88200
    assert 0.9 < data.max() - data.min() < 1.6  # the Helmholtz sawtooth, about 2 Z0 v_b / beta


@pytest.mark.parametrize(
    ("args", "culprit"),
    [
        (["--beta", "0.5"], "gesture.beta"),
        (["--force-n", "-1"], "gesture.force_n"),
        (["--set", "simulation.sample_rate_hz=3000"], "simulation.sample_rate_hz"),
        (["--set", 'string.preset="banjo"'], "string.preset"),
        (["--set", 'friction.law="magic"'], "friction.law"),
        (["--set", "gesture.force_n=nan"], "gesture.force_n"),
        (["--set", "gesture.bogus=1"], "gesture.bogus"),
        (["--set", "novalue"], "--set"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, args, culprit):
    out = tmp_path / "run.zarr"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    result = runner.invoke(app, ["simulate", "--out", str(out), *args])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and culprit in lines[0]
    assert "Traceback" not in result.output
    assert (out / "keep.txt").read_text() == "precious"


def test_an_existing_output_is_refused_before_any_work_and_replaced_only_when_asked(tmp_path):
    import numpy as np

    precious = tmp_path / "precious.zarr"
    precious.mkdir()
    (precious / "notes.txt").write_text("data")
    done = tmp_path / "run.wav"
    assert _sim("--out", str(done), "--force-n", "1.2").exit_code == 0
    before = done.read_bytes()
    for out, extra, rule in [
        (precious, [], "exists; pass --overwrite"),
        (done, [], "exists; pass --overwrite"),
        (precious, ["--overwrite"], "playmap simulate did not write; not replaced"),
    ]:
        result = _sim("--out", str(out), "--force-n", "0.5", *extra)
        lines = [ln for ln in result.output.splitlines() if ln.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and rule in lines[0], result.output
    assert (precious / "notes.txt").read_text() == "data" and done.read_bytes() == before
    # --overwrite replaces a file, and a .zarr that playmap simulate wrote
    assert _sim("--out", str(done), "--force-n", "0.5", "--overwrite").exit_code == 0
    assert done.read_bytes() != before
    store = tmp_path / "run.zarr"
    assert _sim("--out", str(store), "--force-n", "1.2").exit_code == 0
    first = xr.open_zarr(store).bridge_force.values
    assert _sim("--out", str(store), "--force-n", "0.5", "--overwrite").exit_code == 0
    assert not np.array_equal(xr.open_zarr(store).bridge_force.values, first)


def test_the_output_suffix_is_read_in_any_case(tmp_path):
    assert _sim("--out", str(tmp_path / "run.WAV"), "--force-n", "1.2").exit_code == 0
    assert wavfile.read(tmp_path / "run.WAV")[0] == 88200


def test_unknown_output_suffix_is_refused(tmp_path):
    result = runner.invoke(app, ["simulate", "--out", str(tmp_path / "run.mp3")])
    assert result.exit_code == 2
    assert "--out" in result.output


def test_a_slow_first_run_says_it_is_compiling(tmp_path, monkeypatch):
    import time

    import playmap.cli.simulate as command
    import playmap.simulate
    import playmap.warmup

    real = playmap.simulate.simulate

    def slow(*args, **kwargs):  # stands in for numba compiling the kernels
        time.sleep(0.5)
        return real(*args, **kwargs)

    monkeypatch.setattr(playmap.simulate, "simulate", slow)
    monkeypatch.setattr(command, "progress_enabled", lambda quiet: True)  # as on a terminal
    monkeypatch.setattr(playmap.warmup, "IDLE_NOTICE", (0.05, "compiling the kernels"))
    result = _sim("--out", str(tmp_path / "run.zarr"), "--force-n", "1.2")
    assert result.exit_code == 0, result.output
    assert result.output.count("compiling the kernels") == 1
    assert "1/1 runs" in result.output
    assert "regime: helmholtz" in result.output.splitlines()[-1]


@pytest.mark.parametrize(
    ("args", "culprit"),
    [
        (["sweep", "--workers", "abc", "x.toml", "--out", "y.zarr"], "'--workers'"),
        (["simulate", "--force-n", "abc", "--out", "a.zarr"], "'--force-n'"),
        (["sweep", "--bogus"], "--bogus"),
        (["simulate"], "'--out'"),
        (["nosuch"], "'nosuch'"),
    ],
)
def test_usage_errors_of_the_installed_command_are_one_line_exit_2(tmp_path, args, culprit):
    cmd = [sys.executable, "-m", "playmap", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("playmap: error: ") and culprit in lines[0]
    assert not list(tmp_path.iterdir())  # nothing written


def test_simulate_notes_what_a_single_run_ignores(tmp_path):
    """A sweep config's [grid] and a --set that a gesture option replaces are not used by one
    run: each gets a note on stderr, and the run uses the option's value."""
    smoke = Path(__file__).resolve().parents[1] / "configs" / "smoke.toml"
    out = tmp_path / "run.zarr"
    args = ["--force-n", "0.9", "--set", "gesture.force_n=2", "--set", "grid.force.num=3"]
    done = subprocess.run(
        [sys.executable, "-m", "playmap", "simulate", "-c", str(smoke), "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "[grid] ignored" in done.stderr
    assert "--force-n 0.9 wins over --set gesture.force_n" in done.stderr
    assert float(xr.open_zarr(out).bow_force.max()) == pytest.approx(0.9)
