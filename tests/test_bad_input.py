"""The bad-input corpus: every input a user can get wrong gives one line on stderr naming the
culprit, exit code 2, no traceback, and leaves an existing store's files unchanged."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from playmap.testing import write_session, write_wav

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.toml"

RUNS = [
    {"run_id": "a", "force_n": 0.8, "beta": 0.0899, "bow_speed_m_s": 0.1},
    {"run_id": "b", "force_n": 1.2, "beta": 0.0899, "bow_speed_m_s": 0.1, "accel_m_s2": 1.0},
]


def _playmap(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "playmap", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """A finished smoke store that no bad command may change."""
    out = tmp_path_factory.mktemp("store") / "smoke.zarr"
    done = _playmap("--quiet", "sweep", str(SMOKE), "--out", str(out), "--workers", "0")
    assert done.returncode == 0, done.stderr
    return out


def _config(tmp: Path, text: str) -> Path:
    p = tmp / "bad.toml"
    p.write_text(text)
    return p


def _smoke_with(tmp: Path, old: str, new: str) -> Path:
    text = SMOKE.read_text()
    assert old in text
    return _config(tmp, text.replace(old, new))


# ---- config files: (builder, culprit named in the message) -----------------------------------
CONFIG_CASES: dict[str, tuple[Callable[[Path], Path], str]] = {
    "toml syntax": (lambda t: _config(t, "[string\npreset = 1"), "bad.toml"),
    "unknown section key": (
        lambda t: _smoke_with(t, "[gesture]", "[gesture]\nbogus = 1"),
        "gesture.bogus",
    ),
    "unknown section": (lambda t: _config(t, SMOKE.read_text() + "\n[bogus]\nx = 1\n"), "bogus"),
    "wrong type": (
        lambda t: _smoke_with(t, "bow_speed_m_s = 0.1", 'bow_speed_m_s = "fast"'),
        "gesture.bow_speed_m_s",
    ),
    "beta out of range": (
        lambda t: _smoke_with(t, "values = [0.06, 0.0899, 0.13]", "values = [0.06, 0.5]"),
        "grid.beta",
    ),
    "nan value": (
        lambda t: _smoke_with(t, "bow_speed_m_s = 0.1", "bow_speed_m_s = nan"),
        "gesture.bow_speed_m_s",
    ),
    "inf value": (
        lambda t: _smoke_with(t, "duration_s = 0.15", "duration_s = inf"),
        "gesture.duration_s",
    ),
    "negative duration": (
        lambda t: _smoke_with(t, "duration_s = 0.15", "duration_s = -1.0"),
        "gesture.duration_s",
    ),
    "reversed grid": (
        lambda t: _smoke_with(t, "start = 0.1\nstop = 1.0", "start = 1.0\nstop = 0.1"),
        "grid.force",
    ),
    "empty grid": (
        lambda t: _smoke_with(t, "values = [0.06, 0.0899, 0.13]", "values = []"),
        "grid.beta",
    ),
    "zero-point grid": (lambda t: _smoke_with(t, "num = 3", "num = 0"), "grid.force.num"),
    "log grid from zero": (lambda t: _smoke_with(t, "start = 0.1", "start = 0.0"), "grid.force"),
    "absurd grid size": (lambda t: _smoke_with(t, "num = 3", "num = 100000000"), "grid"),
    "unknown preset": (
        lambda t: _smoke_with(t, 'preset = "cello_d"', 'preset = "banjo"'),
        "string.preset",
    ),
    "unknown friction law": (
        lambda t: _config(t, SMOKE.read_text() + '\n[friction]\nlaw = "glue"\n'),
        "friction.law",
    ),
    "sample rate too low": (
        lambda t: _smoke_with(t, "sample_rate_hz = 44100.0", "sample_rate_hz = 2000.0"),
        "simulation.sample_rate_hz",
    ),
    "unknown swept parameter": (
        lambda t: _config(t, SMOKE.read_text() + '\n[grid."friction.bogus"]\nvalues = [1.0]\n'),
        "grid.friction.bogus",
    ),
    "no grid": (lambda t: _config(t, '[string]\npreset = "cello_d"\n'), "grid"),
    "missing file": (lambda t: t / "nope.toml", "nope.toml"),
}


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_bad_config(case, store, tmp_path):
    build, culprit = CONFIG_CASES[case]
    _assert_refused(["sweep", str(build(tmp_path)), "--out", str(store)], culprit, store)


# ---- --set strings ------------------------------------------------------------------------
SET_CASES = {
    "no equals": ("gesture.force_n", "--set"),
    "empty key": ("=3", "--set"),
    "unknown key": ("gesture.forse_n=1", "gesture.forse_n"),
    "wrong type": ("gesture.beta=true", "gesture.beta"),
    "out of range": ("gesture.beta=0.7", "gesture.beta"),
    "value into a value": ("gesture.beta.x=1", "gesture.beta"),
    "grid num not int": ("grid.force.num=2.5", "grid.force.num"),
}


@pytest.mark.parametrize("case", sorted(SET_CASES))
def test_bad_set(case, store):
    item, culprit = SET_CASES[case]
    _assert_refused(["sweep", str(SMOKE), "--out", str(store), "--set", item], culprit, store)


# ---- sessions -----------------------------------------------------------------------------
def _session(tmp: Path, **kw) -> Path:
    return write_session(tmp, RUNS, duration_s=0.1, **kw)


def _edit_csv(tmp: Path, fn: Callable[[list[str]], list[str]]) -> Path:
    s = _session(tmp)
    lines = (s / "runs.csv").read_text().splitlines()
    (s / "runs.csv").write_text("\n".join(fn(lines)) + "\n")
    return s


def _drop_column(lines: list[str], name: str) -> list[str]:
    header = lines[0].split(",")
    i = header.index(name)
    return [",".join(c for j, c in enumerate(ln.split(",")) if j != i) for ln in lines]


def _set_cell(lines: list[str], row: int, name: str, value: str) -> list[str]:
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(name)] = value
    return [*lines[:row], ",".join(cells), *lines[row + 1 :]]


def _replace_signal(tmp: Path, writer: Callable[[Path], None]) -> Path:
    s = _session(tmp)
    target = s / "signals" / "b.wav"
    target.unlink()
    writer(target)
    return s


def _stereo(p: Path) -> None:
    from scipy.io import wavfile

    wavfile.write(p, 44100, np.zeros((4410, 2), dtype=np.int16))


def _truncated(p: Path) -> None:
    write_wav(p, np.zeros(4410), 44100.0)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


SESSION_CASES: dict[str, tuple[Callable[[Path], Path], str]] = {
    "no manifest": (lambda t: (t / "empty").mkdir() or (t / "empty"), "runs.csv"),
    "missing column": (lambda t: _edit_csv(t, lambda ls: _drop_column(ls, "beta")), "beta"),
    "duplicate run id": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 2, "run_id", "a")),
        "run_id",
    ),
    "missing signal file": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 1, "file", "signals/zz.wav")),
        "zz.wav",
    ),
    "force not positive": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 1, "force_n", "-1")),
        "force_n",
    ),
    "beta out of range": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 2, "beta", "0.6")),
        "beta",
    ),
    "nan speed": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 1, "bow_speed_m_s", "nan")),
        "bow_speed_m_s",
    ),
    "non-numeric cell": (
        lambda t: _edit_csv(t, lambda ls: _set_cell(ls, 1, "force_n", "heavy")),
        "force_n",
    ),
    "empty signal file": (lambda t: _replace_signal(t, lambda p: p.write_bytes(b"")), "b.wav"),
    "undecodable signal": (
        lambda t: _replace_signal(t, lambda p: p.write_bytes(b"RIFFjunk" * 9)),
        "b.wav",
    ),
    "truncated wav": (lambda t: _replace_signal(t, _truncated), "b.wav"),
    "stereo wav": (lambda t: _replace_signal(t, _stereo), "b.wav"),
    "too short signal": (
        lambda t: _replace_signal(t, lambda p: write_wav(p, np.zeros(100), 44100.0)),
        "b.wav",
    ),
    "npy without sample rate": (
        lambda t: write_session(
            t,
            RUNS,
            signal_format="npy",
            duration_s=0.1,
            columns=["run_id", "file", "force_n", "beta", "bow_speed_m_s", "accel_m_s2"],
        ),
        "sample_rate_hz",
    ),
    "nan samples": (lambda t: _nan_npy_session(t), "b.npy"),
}


def _nan_npy_session(tmp: Path) -> Path:
    s = write_session(tmp, RUNS, signal_format="npy", duration_s=0.1)
    x = np.load(s / "signals" / "b.npy")
    x[10] = np.nan
    np.save(s / "signals" / "b.npy", x)
    return s


@pytest.mark.parametrize("case", sorted(SESSION_CASES))
def test_bad_session(case, store, tmp_path):
    build, culprit = SESSION_CASES[case]
    _assert_refused(["sweep", str(build(tmp_path)), "--out", str(store)], culprit, store)


# ---- import-runs patterns ----------------------------------------------------------------
def _signal_dir(tmp: Path) -> Path:
    d = tmp / "waves"
    d.mkdir()
    for f in (1.5, 2.0):
        write_wav(d / f"Fb_{f}_a_1.0.wav", np.zeros(4410), 44100.0)
    return d


IMPORT_CASES = {
    "unknown field": (["--pattern", "Fb_{force}_a_{accel_m_s2}.wav"], "force"),
    "no file matches": (["--pattern", "Xx_{force_n}.wav"], "pattern"),
    "missing fixed beta": (
        ["--pattern", "Fb_{force_n}_a_{accel_m_s2}.wav", "--set-value", "bow_speed_m_s=0.1"],
        "beta",
    ),
    "bad fixed value": (
        [
            "--pattern",
            "Fb_{force_n}_a_{accel_m_s2}.wav",
            "--set-value",
            "beta=wide",
            "--set-value",
            "bow_speed_m_s=0.1",
        ],
        "beta",
    ),
}


@pytest.mark.parametrize("case", sorted(IMPORT_CASES))
def test_bad_import_runs(case, tmp_path):
    args, culprit = IMPORT_CASES[case]
    d = _signal_dir(tmp_path)
    out = tmp_path / "session"
    result = _playmap("import-runs", str(d), "--out", str(out), *args)
    _assert_one_line(result, culprit)
    assert not out.exists()


def test_import_runs_never_overwrites_a_session(tmp_path):
    d = _signal_dir(tmp_path)
    out = _session(tmp_path)
    before = _digest(out)
    result = _playmap(
        "import-runs",
        str(d),
        "--out",
        str(out),
        "--pattern",
        "Fb_{force_n}_a_{accel_m_s2}.wav",
        "--set-value",
        "beta=0.09",
        "--set-value",
        "bow_speed_m_s=0.1",
    )
    _assert_one_line(result, str(out.name))
    assert _digest(out) == before


# ---- stores that are not playmap stores ---------------------------------------------------
def test_sweep_refuses_a_foreign_folder(tmp_path):
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "cat.jpg").write_bytes(b"\xff\xd8")
    before = _digest(foreign)
    _assert_one_line(_playmap("sweep", str(SMOKE), "--out", str(foreign)), "photos")
    assert _digest(foreign) == before


@pytest.mark.parametrize(
    "command",
    [
        ["sweep", str(SMOKE), "--workers", "0", "--out"],
        ["simulate", "--out"],
    ],
)
def test_an_out_path_below_a_file_is_bad_input(tmp_path, command):
    """A typo that puts --out below an existing file: exit 2 and the file named, not exit 1
    with mkdir's bare "File exists"; the file is left as it was."""
    notes = tmp_path / "notes"
    notes.write_text("mine\n")
    suffix = "x.zarr" if command[0] == "sweep" else "x.wav"
    _assert_one_line(_playmap(*command, str(notes / suffix)), "is a file, not a folder")
    assert notes.read_text() == "mine\n"


def test_sweep_refuses_another_config_without_overwrite(store):
    _assert_refused(
        ["sweep", str(SMOKE), "--out", str(store), "--set", "grid.force.num=4"],
        str(store.name),
        store,
    )


def test_plot_refuses_a_missing_store(tmp_path):
    _assert_one_line(
        _playmap("plot", str(tmp_path / "none.zarr"), "--out", str(tmp_path / "f.png")), "none.zarr"
    )


def test_plot_refuses_a_zarr_that_is_not_playmap(tmp_path):
    import xarray as xr

    other = tmp_path / "other.zarr"
    xr.Dataset({"t": ("x", np.arange(3.0))}).to_zarr(other, zarr_format=2)
    _assert_one_line(_playmap("plot", str(other), "--out", str(tmp_path / "f.png")), "other.zarr")


def test_plot_refuses_an_unknown_figure_suffix(store, tmp_path):
    _assert_one_line(_playmap("plot", str(store), "--out", str(tmp_path / "f.bmpx")), "f.bmpx")


# ---- helpers ------------------------------------------------------------------------------
def _assert_one_line(result: subprocess.CompletedProcess[str], culprit: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert culprit in lines[0], lines[0]
    assert "Traceback" not in result.stderr


def _assert_refused(args: list[str], culprit: str, store: Path) -> None:
    before = _digest(store)
    _assert_one_line(_playmap("--quiet", *args), culprit)
    assert _digest(store) == before


def test_corpus_has_at_least_40_cases():
    count = len(CONFIG_CASES) + len(SET_CASES) + len(SESSION_CASES) + len(IMPORT_CASES) + 6
    assert count >= 40


def test_traceback_flag_shows_the_traceback(tmp_path):
    result = _playmap(
        "--traceback", "sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "s.zarr")
    )
    assert result.returncode == 2  # bad input's code, with the flag as without it
    assert "Traceback" in result.stderr
    assert result.stderr.rstrip().splitlines()[-1].startswith("playmap: error: ")
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_input_error_survives_pickling():
    """A worker's InputError reaches the driver whole, so the CLI can still print its one line."""
    import pickle

    from playmap.errors import InputError

    for error in (
        InputError("runs.csv", "must be > 0", "row 3"),
        InputError("gesture.beta", "bad"),
    ):
        copy = pickle.loads(pickle.dumps(error))
        assert type(copy) is InputError
        assert (copy.source, copy.rule, copy.location) == (error.source, error.rule, error.location)
        assert str(copy) == str(error)
