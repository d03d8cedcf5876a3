"""``playmap simulate``: writes the run, prints the classification, refuses bad input."""

from __future__ import annotations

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
    assert ds.sizes["time"] > 0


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
