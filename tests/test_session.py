"""io/session.py: reading recorded-run sessions, and refusing bad ones with clear messages."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

from playmap.errors import InputError, PlaymapNote
from playmap.io.session import read_manifest, read_session
from playmap.testing import synthetic_helmholtz, write_session

FS = 8000.0
DUR = 0.08


def runs3() -> list[dict]:
    return [
        {"run_id": "a", "force_n": 0.5, "beta": 0.09, "bow_speed_m_s": 0.1, "accel_m_s2": 1.5},
        {"run_id": "b", "force_n": 1.0, "beta": 0.12, "bow_speed_m_s": 0.2, "take": "t2"},
        {"run_id": "c", "force_n": 2.0, "beta": 0.2, "bow_speed_m_s": 0.05, "format": "npy"},
    ]


@pytest.fixture
def session(tmp_path: Path) -> Path:
    return write_session(tmp_path, runs3(), sample_rate_hz=FS, duration_s=DUR)


def edit_manifest(folder: Path, old: str, new: str) -> None:
    path = folder / "runs.csv"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def test_reads_values_metadata_and_instrument(session: Path):
    s = read_session(session)
    assert (s.f0_hz, s.z0_kg_s) == (146.8, 0.55)
    assert [r.run_id for r in s.runs] == ["a", "b", "c"]
    a, b, c = s.runs
    assert (a.force_n, a.beta, a.bow_speed_m_s, a.accel_m_s2) == (0.5, 0.09, 0.1, 1.5)
    assert math.isnan(b.accel_m_s2) and b.step_start and not a.step_start
    assert b.metadata == {"take": "t2"} and a.metadata == {"take": ""}
    assert b.signal == "bridge_force"
    assert c.sample_rate_hz == FS and a.sample_rate_hz is None
    assert (c.n_samples, c.signal_rate_hz, c.row) == (round(FS * DUR), FS, 3)
    np.testing.assert_array_equal(s.control_values()["force"], [0.5, 1.0, 2.0])
    assert s.run("b") is b


@pytest.mark.parametrize("fmt", ["wav16", "wav24", "wav32", "wav8", "wavf32", "npy", "csv"])
def test_load_signal_gives_newtons_in_every_format(tmp_path: Path, fmt: str):
    folder = write_session(
        tmp_path,
        [{"run_id": "r", "beta": 0.1}],
        signal_format=fmt,
        sample_rate_hz=FS,
        duration_s=DUR,
    )
    (run,) = read_session(folder).runs
    samples_n, rate = run.load_signal()
    expected = synthetic_helmholtz(146.8, FS, DUR, beta=0.1, bow_speed_m_s=0.1, z0_kg_s=0.55)
    assert rate == FS
    # the drop 2 Z0 v_b / beta = 1.1 N; 8-bit PCM keeps about 1% of full scale
    tol = 0.02 if fmt == "wav8" else 1e-4
    assert np.max(np.abs(samples_n - expected)) < tol


def test_column_order_is_free_and_bom_is_accepted(tmp_path: Path):
    cols = ["sample_rate_hz", "bow_speed_m_s", "note", "beta", "file", "force_n", "run_id"]
    folder = write_session(
        tmp_path,
        [{"run_id": "x", "format": "csv", "note": "hello"}],
        columns=cols,
        sample_rate_hz=FS,
        duration_s=DUR,
    )
    path = folder / "runs.csv"
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    (run,) = read_session(folder).runs
    assert run.run_id == "x" and run.metadata == {"note": "hello"}


def test_empty_column_names_are_kept_as_unnamed_metadata(tmp_path: Path):
    # pandas to_csv() writes its index under an empty name; Excel leaves trailing ",,"
    folder = write_session(tmp_path, runs3()[:2], sample_rate_hz=FS, duration_s=DUR)
    path = folder / "runs.csv"
    header, *rows = path.read_text().splitlines()
    lines = [f",{header},unnamed_10,"] + [f"{k},{row},x," for k, row in enumerate(rows)]
    path.write_text("\n".join(lines) + "\n")
    a, b = read_session(folder).runs
    assert (a.run_id, a.force_n, b.run_id) == ("a", 0.5, "b")
    assert b.metadata == {"unnamed_0": "1", "take": "t2", "unnamed_10": "x", "unnamed_10_": ""}


def test_windows_folder_separators_in_file_are_accepted(tmp_path: Path):
    folder = write_session(tmp_path, runs3()[:1], sample_rate_hz=FS, duration_s=DUR)
    (written,) = read_session(folder).runs
    signal_n, _ = written.load_signal()
    relative = written.file.relative_to(folder)
    nested = folder / "signals" / "day 1" / relative.name
    nested.parent.mkdir(parents=True)
    written.file.rename(nested)
    text = (folder / "runs.csv").read_text()
    windows = "signals\\day 1\\" + relative.name
    (folder / "runs.csv").write_text(text.replace(relative.as_posix(), windows, 1))
    assert windows in (folder / "runs.csv").read_text()
    (run,) = read_session(folder).runs
    assert run.file == nested
    np.testing.assert_array_equal(run.load_signal()[0], signal_n)
    # a name that is neither a file as written nor with "/" is still refused, as written
    (folder / "runs.csv").write_text(text.replace(relative.as_posix(), "signals\\nope.wav", 1))
    with pytest.raises(InputError, match=r"'signals\\\\nope.wav' does not exist"):
        read_session(folder)


def test_instrument_values_from_arguments_and_unknown_keys_kept(tmp_path: Path):
    folder = write_session(
        tmp_path, runs3()[:1], instrument=None, sample_rate_hz=FS, duration_s=0.12
    )  # 0.12 s: 10 periods of the 98 Hz string given below
    with pytest.raises(InputError, match="does not exist, so f0_hz is not given") as info:
        read_session(folder)
    assert "instrument.toml" in info.value.source
    s = read_session(folder, f0_hz=98.0, z0_kg_s=1.09)
    assert (s.f0_hz, s.z0_kg_s, s.instrument) == (98.0, 1.09, {})
    (folder / "instrument.toml").write_text(
        '[string]\nf0_hz = 146.8\nname = "cello D"\n[bow]\nhair = "horse"\n'
    )
    note = r"--f0-hz 98 overrides instrument.toml's string.f0_hz = 146.8"
    with pytest.warns(PlaymapNote, match=note) as notes:
        s = read_session(folder, f0_hz=98.0, z0_kg_s=0.6)
    assert len(notes) == 1  # z0_kg_s only fills the gap
    assert s.f0_hz == 98.0  # an explicit value wins over the file's, with a note
    assert s.z0_kg_s == 0.6
    assert read_session(folder, f0_hz=146.8, z0_kg_s=0.6).f0_hz == 146.8  # same: no note
    assert s.instrument["bow"] == {"hair": "horse"}
    with pytest.raises(InputError, match=r"z0_kg_s is not given: put it under \[string\]"):
        read_session(folder)  # the file exists but lacks the key
    (folder / "instrument.toml").write_text("[string]\nf0_hz = -1\nz0_kg_s = 0.5\n")
    with pytest.raises(InputError, match="f0_hz must be a finite number > 0"):
        read_session(folder)
    (folder / "instrument.toml").write_text("[string\n")
    with pytest.raises(InputError, match="invalid TOML"):
        read_session(folder)


def test_instrument_values_given_as_numpy_scalars_are_numbers_and_bools_are_not(tmp_path: Path):
    folder = write_session(
        tmp_path, runs3()[:1], instrument=None, sample_rate_hz=FS, duration_s=0.12
    )
    s = read_session(folder, f0_hz=np.float32(146.8), z0_kg_s=0.55)
    assert s.f0_hz == float(np.float32(146.8)) and type(s.f0_hz) is float
    s = read_session(folder, f0_hz=np.float64(98.0), z0_kg_s=np.int64(1))
    assert (s.f0_hz, s.z0_kg_s) == (98.0, 1.0) and type(s.z0_kg_s) is float
    with pytest.raises(InputError, match=r"f0_hz must be a number, got True$"):
        read_session(folder, f0_hz=True, z0_kg_s=0.55)


# Each case breaks one rule in the second data row (line 3 of the file).
MANIFEST_ERRORS = [
    (
        "b,signals/b.wav,1.0,0.12",
        "b,signals/b.wav,0,0.12",
        "force_n must be > 0, got 0",
        "column force_n",
    ),
    (
        "b,signals/b.wav,1.0,0.12",
        "b,signals/b.wav,1.0,0.5",
        "beta must be 0 < beta < 0.5",
        "column beta",
    ),
    (
        "b,signals/b.wav,1.0,0.12,0.2",
        "b,signals/b.wav,1.0,0.12,-0.2",
        "bow_speed_m_s must be > 0",
        "column bow_speed_m_s",
    ),
    (
        "b,signals/b.wav,1.0",
        "b,signals/b.wav,nan",
        "force_n must be a finite number",
        "column force_n",
    ),
    (
        "b,signals/b.wav,1.0",
        "b,signals/b.wav,one",
        "force_n must be a number, got 'one'",
        "column force_n",
    ),
    (
        "b,signals/b.wav,1.0",
        "b,signals/b.wav,1_0",
        "force_n must be a number, got '1_0'",
        "column force_n",
    ),
    (
        "b,signals/b.wav,1.0,0.12,0.2,",
        "b,signals/b.wav,1.0,0.12,0.2,-1",
        "accel_m_s2 must be > 0 (leave the cell empty for a step start)",
        "column accel_m_s2",
    ),
    (
        "b,signals/b.wav,1.0,0.12,0.2,",
        "b,signals/b.wav,1.0,0.12,0.2,0",
        "accel_m_s2 must be > 0 (leave the cell empty for a step start)",
        "column accel_m_s2",
    ),
    (
        "b,signals/b.wav",
        "a,signals/b.wav",
        "duplicate run_id 'a' (first at row 1)",
        "column run_id",
    ),
    (
        "b,signals/b.wav",
        "b,signals/missing.wav",
        "file 'signals/missing.wav' does not exist",
        "column file",
    ),
    ("b,signals/b.wav", "b,signals/b.mp3", "unknown signal type '.mp3'", "column file"),
    (
        "b,signals/b.wav,1.0,0.12",
        "b,signals/b.wav,1.0,0.12,9",
        "has 10 cells but the header has 9",
        "",
    ),
    ("b,signals/b.wav", ",signals/b.wav", "run_id must not be empty", "column run_id"),
]


@pytest.mark.parametrize(("old", "new", "rule", "column"), MANIFEST_ERRORS)
def test_manifest_errors_name_file_row_and_rule(session: Path, old, new, rule, column):
    edit_manifest(session, old, new)
    with pytest.raises(InputError) as info:
        read_session(session)
    err = info.value
    assert err.source == str(session / "runs.csv")
    assert rule in err.rule
    assert err.location.startswith("row 2 (line 3)")
    assert column in err.location
    assert "runs.csv (row 2 (line 3)" in str(err)


def test_missing_column_and_signal_kind(session: Path):
    text = (session / "runs.csv").read_text()
    (session / "runs.csv").write_text(text.replace("bow_speed_m_s", "speed", 1))
    with pytest.raises(InputError, match="missing required column bow_speed_m_s"):
        read_session(session)
    (session / "runs.csv").write_text(text.replace("take", "signal", 1).replace("t2", "velocity"))
    with pytest.raises(InputError, match="unsupported signal kind 'velocity'") as info:
        read_session(session)
    assert info.value.location == "row 2 (line 3), column signal"


def test_missing_columns_say_why_when_the_separator_or_case_differs(session: Path):
    text = (session / "runs.csv").read_text()
    header, rest = text.split("\n", 1)
    for sep, said in ((";", "semicolons"), ("\t", "tabs")):
        (session / "runs.csv").write_text(header.replace(",", sep) + "\n" + rest)
        with pytest.raises(InputError, match=f"split by {said}: runs.csv must be comma separated"):
            read_session(session)
    (session / "runs.csv").write_text(text.replace("force_n", "Force_N", 1))
    with pytest.raises(InputError, match="missing required column force_n") as info:
        read_session(session)
    assert "found 'Force_N': column names are lower case" in str(info.value)
    (session / "runs.csv").write_text(text.replace("force_n", "bow_force", 1))
    with pytest.raises(InputError, match=r"missing required column force_n \(required: [^;]*$"):
        read_session(session)


def test_npy_without_sample_rate_is_refused(session: Path):
    edit_manifest(session, ",8000.0", ",")
    with pytest.raises(InputError, match=r"sample_rate_hz is required for \.npy") as info:
        read_session(session)
    assert info.value.location.startswith("row 3 (line 4)")


def test_empty_and_headless_manifests(tmp_path: Path):
    (tmp_path / "runs.csv").write_text("")
    with pytest.raises(InputError, match="is empty"):
        read_manifest(tmp_path)
    (tmp_path / "runs.csv").write_text("run_id,file,force_n,beta,bow_speed_m_s\n")
    with pytest.raises(InputError, match="no runs"):
        read_manifest(tmp_path)
    with pytest.raises(InputError, match="session folder does not exist"):
        read_session(tmp_path / "nope")
    (tmp_path / "runs.csv").write_bytes(b"run_id,file\n\xff\xfe\n")
    with pytest.raises(InputError, match="must be UTF-8"):
        read_manifest(tmp_path)


def test_signal_errors_name_the_signal_file_and_the_row(session: Path):
    wavfile.write(session / "signals" / "b.wav", int(FS), np.zeros((800, 2), np.int16))
    with pytest.raises(InputError, match="must be mono") as info:
        read_session(session)
    assert info.value.source == str(session / "signals" / "b.wav")
    assert info.value.location == "runs.csv row 2 (line 3), run 'b'"

    np.save(session / "signals" / "c.npy", np.r_[np.zeros(1000), np.nan])
    wavfile.write(session / "signals" / "b.wav", int(FS), np.zeros(800, np.int16))
    with pytest.raises(InputError, match="NaN") as info:
        read_session(session)
    assert "row 3 (line 4)" in str(info.value)


def test_truncated_signal_is_refused_before_any_work(session: Path):
    path = session / "signals" / "a.wav"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(InputError, match="truncated"):
        read_session(session)


def test_check_signals_can_be_skipped(session: Path):
    (session / "signals" / "a.wav").write_bytes(b"junk")
    runs = read_manifest(session, check_signals=False)
    assert runs[0].n_samples == 0
    with pytest.raises(InputError, match="cannot decode"):
        runs[0].load_signal()


def test_a_scale_that_overflows_the_signal_is_refused(tmp_path: Path):
    big = np.full(int(FS * DUR), 2.0)
    runs = [{"run_id": "a"}, {"run_id": "b", "format": "npy", "scale": 1e308, "samples": big}]
    folder = write_session(tmp_path, runs, sample_rate_hz=FS, duration_s=DUR)
    with pytest.raises(InputError, match=r"times scale 1e\+308 overflow") as info:
        read_session(folder)
    assert info.value.location.startswith("runs.csv row 2")


def test_instrument_toml_that_is_a_folder_is_refused(session: Path):
    (session / "instrument.toml").unlink()
    (session / "instrument.toml").mkdir()
    with pytest.raises(InputError, match=r"instrument\.toml: must be a file"):
        read_session(session)


def test_a_sample_rate_too_low_for_f0_is_refused_naming_the_run(tmp_path: Path):
    from playmap.classify import classify

    # 1 kHz: 6.8 samples per period of the cello D, below the classifier's 8
    folder = write_session(tmp_path, runs3()[:2], sample_rate_hz=1000.0, duration_s=0.1)
    with pytest.raises(InputError, match=r"gives 6.8 samples per period of f0 = 146.8 Hz") as info:
        read_session(folder)
    assert info.value.location == "runs.csv row 1, run 'a'"
    with pytest.raises(ValueError, match="a period must span at least 8 samples"):
        classify(np.zeros(500), 1000.0, 146.8)


def test_a_recording_shorter_than_the_classifiers_window_is_refused(tmp_path: Path):
    # 60 ms of the cello D is 8.8 periods; the classifier judges the last 10
    folder = write_session(tmp_path, runs3()[:2], sample_rate_hz=FS, duration_s=0.06)
    with pytest.raises(InputError, match=r"60.0 ms, 8.81 periods of f0 = 146.8 Hz.* 69 ms") as info:
        read_session(folder)
    assert info.value.location == "runs.csv row 1, run 'a'"


@pytest.mark.parametrize("duration_s", [0.045, 0.055, 0.068])
def test_a_short_recording_is_told_the_larger_minimum_and_that_length_passes(
    tmp_path: Path, duration_s: float
):
    # the format's 50 ms floor and the classifier's 10 periods (68.1 ms of the cello D):
    # every short record hears the larger one, rounded up, and a record that long passes
    folder = write_session(tmp_path, runs3()[:1], sample_rate_hz=FS, duration_s=duration_s)
    with pytest.raises(InputError, match=r"so at least 69 ms is needed$"):
        read_session(folder)
    folder = write_session(tmp_path / "long", runs3()[:1], sample_rate_hz=FS, duration_s=0.069)
    assert read_session(folder).runs[0].n_samples == round(FS * 0.069)
