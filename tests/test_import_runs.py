"""io/importer.py and ``playmap import-runs``: sessions from control values in file names."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from playmap.cli import app
from playmap.errors import InputError
from playmap.io.importer import compile_pattern, import_runs, parse_set_values
from playmap.io.session import read_session
from playmap.testing import synthetic_helmholtz, write_wav

FS = 8000.0
MDW_PATTERN = "Fb_{force_n}_a_{accel_m_s2}.wav"
FIXED = {"beta": "0.0899", "bow_speed_m_s": "0.1"}


@pytest.fixture
def mdw(tmp_path: Path) -> Path:
    """A tiny copy of the mdw layout: waveforms/model_<X>_<n>/<date>/Fb_<N*10>_a_<a*10>.wav."""
    root = tmp_path / "waveforms"
    x = synthetic_helmholtz(98.0, FS, 0.11) / 3.0
    for model, date, force, accel in [
        ("model_A_1", "2024-03-01", 12, 15),
        ("model_A_1", "2024-03-01", 35, 3),
        ("model_B_2", "2024-03-02", 115, 315),
    ]:
        folder = root / model / date
        folder.mkdir(parents=True, exist_ok=True)
        write_wav(folder / f"Fb_{force}_a_{accel}.wav", x, FS)
    (root / "model_A_1" / "notes.txt").write_text("not a signal")
    return root


def by_id(folder: Path) -> dict:
    return {r.run_id: r for r in read_session(folder, f0_hz=98.0, z0_kg_s=1.09).runs}


def test_mdw_layout_with_values_times_ten(mdw: Path, tmp_path: Path):
    out = tmp_path / "session"
    manifest = import_runs(mdw, MDW_PATTERN, out, set_values=FIXED, scale_in_name=10)
    assert manifest == out / "runs.csv"
    runs = by_id(out)
    assert sorted(runs) == [
        "model_A_1/2024-03-01/Fb_12_a_15",
        "model_A_1/2024-03-01/Fb_35_a_3",
        "model_B_2/2024-03-02/Fb_115_a_315",
    ]
    r = runs["model_B_2/2024-03-02/Fb_115_a_315"]
    assert (r.force_n, r.accel_m_s2, r.beta, r.bow_speed_m_s) == (11.5, 31.5, 0.0899, 0.1)
    assert r.file.resolve() == (mdw / "model_B_2/2024-03-02/Fb_115_a_315.wav").resolve()
    # referenced, not copied: the manifest holds a path relative to the session folder
    assert "../waveforms/model_B_2/2024-03-02/Fb_115_a_315.wav" in manifest.read_text()
    assert not (out / "signals").exists()


def test_divisor_in_the_pattern_equals_scale_in_name(mdw: Path, tmp_path: Path):
    import_runs(mdw, "Fb_{force_n/10}_a_{accel_m_s2}.wav", tmp_path / "s1", set_values=FIXED)
    runs = by_id(tmp_path / "s1")
    r = runs["model_A_1/2024-03-01/Fb_12_a_15"]
    assert (r.force_n, r.accel_m_s2) == (1.2, 15.0)


def test_path_pattern_with_wildcards_and_copy(mdw: Path, tmp_path: Path):
    out = tmp_path / "s"
    import_runs(
        mdw,
        "model_A_*/**/Fb_{force_n}_a_{accel_m_s2}.wav",
        out,
        set_values=FIXED,
        scale_in_name=10,
        copy=True,
        f0_hz=98.0,
        z0_kg_s=1.09,
    )
    s = read_session(out)
    assert (s.f0_hz, s.z0_kg_s) == (98.0, 1.09)
    assert len(s.runs) == 2
    assert all(r.file.is_relative_to(out / "signals") for r in s.runs)
    samples, rate = s.runs[0].load_signal()
    assert rate == FS and np.isfinite(samples).all()


def test_npy_signals_take_the_rate_from_set_value(tmp_path: Path):
    src = tmp_path / "raw"
    src.mkdir()
    for force in (1, 2):
        np.save(src / f"F{force}_beta0.1.npy", np.zeros(1000))  # 125 ms: 12 periods
    out = tmp_path / "s"
    import_runs(
        src,
        "F{force_n}_beta{beta}.npy",
        out,
        set_values={"bow_speed_m_s": 0.1, "sample_rate_hz": FS},
    )
    runs = by_id(out)
    assert runs["F2_beta0.1"].beta == 0.1 and runs["F2_beta0.1"].sample_rate_hz == FS
    assert math.isnan(runs["F1_beta0.1"].accel_m_s2)


def test_captured_values_are_written_without_rounding(tmp_path: Path):
    src = tmp_path / "raw"
    src.mkdir()
    np.save(src / "F0.123456789_sr1234567.npy", np.zeros(140_000))  # 113 ms
    out = tmp_path / "s"
    import_runs(
        src, "F{force_n}_sr{sample_rate_hz}.npy", out, set_values={"bow_speed_m_s": 0.1, **FIXED}
    )
    run = by_id(out)["F0.123456789_sr1234567"]
    assert run.sample_rate_hz == 1234567.0 and run.force_n == 0.123456789


@pytest.mark.parametrize(
    ("pattern", "message"),
    [
        ("Fb_{force}_a_{accel_m_s2}.wav", "unknown field {force}"),
        ("Fb_{force_n}_a_{force_n}.wav", "appears twice"),
        ("Fb_{force_n/0}.wav", "divisor"),
        ("Fb_{force_n.wav", "unbalanced braces"),
        ("Fb_12.wav", "captures no value"),
    ],
)
def test_bad_patterns(pattern: str, message: str):
    with pytest.raises(InputError, match=message) as info:
        compile_pattern(pattern)
    assert info.value.source == "--pattern"


def test_set_value_parsing():
    assert parse_set_values(["beta=0.09", " bow_speed_m_s = 0.1 "]) == {
        "beta": "0.09",
        "bow_speed_m_s": "0.1",
    }
    for items, message in [
        (["beta"], "KEY=VALUE"),
        (["speed=1"], "unknown key 'speed'"),
        (["beta=1", "beta=2"], "given twice"),
        (["beta="], "empty value"),
    ]:
        with pytest.raises(InputError, match=message):
            parse_set_values(items)


def run_cli(*args: str):
    return CliRunner().invoke(app, ["import-runs", *map(str, args)])


def test_cli_writes_the_session(mdw: Path, tmp_path: Path):
    out = tmp_path / "session"
    result = run_cli(
        mdw,
        "--pattern",
        MDW_PATTERN,
        "--out",
        out,
        "--scale-in-name",
        "10",
        "--set-value",
        "beta=0.0899",
        "--set-value",
        "bow_speed_m_s=0.1",
    )
    assert result.exit_code == 0, result.output
    assert f"wrote 3 runs to {out / 'runs.csv'}" in result.output
    assert len(by_id(out)) == 3


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--pattern", "Fb_{speed}.wav", "--set-value", "beta=0.09"], "unknown field {speed}"),
        (
            [
                "--pattern",
                "G_{force_n}.wav",
                *[arg for k, v in FIXED.items() for arg in ("--set-value", f"{k}={v}")],
            ],
            "no file matches",
        ),
        (["--pattern", MDW_PATTERN, "--set-value", "beta=0.09"], "no value for bow_speed_m_s"),
        (
            [
                "--pattern",
                MDW_PATTERN,
                "--set-value",
                "beta=0.7",
                "--set-value",
                "bow_speed_m_s=0.1",
            ],
            "--set-value beta: beta must be 0 < beta < 0.5",
        ),
        (
            ["--pattern", MDW_PATTERN, "--set-value", "force_n=1", "--set-value", "beta=0.1"],
            "captured by the pattern and given as a fixed value",
        ),
    ],
)
def test_cli_errors_exit_2_and_write_nothing(mdw: Path, tmp_path: Path, extra, message):
    out = tmp_path / "session"
    result = run_cli(mdw, "--out", out, *extra)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert result.output.count("\n") == 1  # one line, no traceback
    assert not out.exists()


def test_existing_output_is_refused_and_left_alone(mdw: Path, tmp_path: Path):
    out = tmp_path / "session"
    out.mkdir()
    (out / "runs.csv").write_text("keep me")
    result = run_cli(
        mdw,
        "--out",
        out,
        "--pattern",
        MDW_PATTERN,
        "--set-value",
        "beta=0.1",
        "--set-value",
        "bow_speed_m_s=0.1",
    )
    assert result.exit_code == 2
    assert "output already exists" in result.output and str(out) in result.output
    assert (out / "runs.csv").read_text() == "keep me"


def test_bad_signal_found_at_import_names_the_file(mdw: Path, tmp_path: Path):
    bad = mdw / "model_A_1" / "2024-03-01" / "Fb_20_a_20.wav"
    bad.write_bytes(b"RIFF....")
    out = tmp_path / "session"
    with pytest.raises(InputError, match="cannot decode as WAV") as info:
        import_runs(mdw, MDW_PATTERN, out, set_values=FIXED, scale_in_name=10)
    assert info.value.source.endswith("Fb_20_a_20.wav")
    assert not out.exists()


def test_a_bad_value_read_from_a_name_names_that_file(mdw: Path, tmp_path: Path):
    bad = mdw / "model_A_1" / "2024-03-01" / "Fb_12_a_0.wav"
    write_wav(bad, synthetic_helmholtz(98.0, FS, 0.11) / 3.0, FS)
    out = tmp_path / "session"
    with pytest.raises(InputError, match="accel_m_s2 must be > 0") as info:
        import_runs(mdw, MDW_PATTERN, out, set_values=FIXED)
    assert info.value.source == str(bad)
    assert info.value.location == "value read from the name by --pattern"
    assert not out.exists()
