"""io/signals.py: decoding by suffix, full-scale conversion, validation messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

from playmap.errors import InputError
from playmap.io import signals
from playmap.io.signals import check_signal, decode, read_signal, register_reader
from playmap.testing import write_wav

FS = 8000.0


def tone(n: int = 800, amplitude: float = 0.5) -> np.ndarray:
    return amplitude * np.sin(2 * np.pi * 200.0 * np.arange(n) / FS)


@pytest.mark.parametrize(
    ("fmt", "tolerance"),
    [
        ("wav8", 1 / 128),
        ("wav16", 1 / 2**15),
        ("wav24", 1 / 2**23),
        ("wav32", 1e-9),
        ("wavf32", 1e-7),
    ],
)
def test_wav_samples_are_fractions_of_full_scale(tmp_path: Path, fmt: str, tolerance: float):
    x = tone()
    path = write_wav(tmp_path / "a.wav", x, FS, fmt)
    samples, rate = decode(path)
    assert rate == FS
    assert samples.dtype == np.float64
    assert np.max(np.abs(samples - x)) <= tolerance


def test_scale_multiplies_samples(tmp_path: Path):
    path = write_wav(tmp_path / "a.wav", tone(), FS, "wav16")
    raw, _ = read_signal(path)
    scaled, _ = read_signal(path, scale=2.5)
    np.testing.assert_allclose(scaled, 2.5 * raw)


def test_npy_and_csv_need_a_rate_and_decode(tmp_path: Path):
    x = tone()
    np.save(tmp_path / "a.npy", x)
    (tmp_path / "a.csv").write_text("\n".join(repr(v) for v in x.tolist()) + "\n\n")
    for name in ("a.npy", "a.csv"):
        with pytest.raises(InputError, match="sample_rate_hz is required"):
            decode(tmp_path / name)
        samples, rate = decode(tmp_path / name, FS)
        assert rate == FS
        np.testing.assert_array_equal(samples, x)
    assert signals.needs_sample_rate("x.npy") and not signals.needs_sample_rate("x.WAV")


def _stereo(p: Path) -> None:
    wavfile.write(p, int(FS), np.zeros((800, 2), np.int16))


def _truncated(p: Path) -> None:
    write_wav(p, tone(), FS)
    p.write_bytes(p.read_bytes()[:600])


def _cut_header(p: Path) -> None:
    write_wav(p, tone(), FS)
    p.write_bytes(p.read_bytes()[:30])


@pytest.mark.parametrize(
    ("name", "make", "message"),
    [
        ("s.wav", _stereo, "must be mono; this file has 2 channels"),
        ("t.wav", _truncated, "truncated"),
        ("h.wav", _cut_header, "cannot decode as WAV"),
        ("g.wav", lambda p: p.write_bytes(b"not a wav file at all"), "cannot decode as WAV"),
        ("e.wav", lambda p: p.write_bytes(b""), "signal file is empty"),
        ("z.wav", lambda p: write_wav(p, np.zeros(0), FS), "has no samples"),
        ("short.wav", lambda p: write_wav(p, tone(200), FS), "lasts 25.0 ms; at least 50 ms"),
        ("f.wav", lambda p: write_wav(p, np.r_[tone(), np.nan], FS, "wavf32"), "NaN or infinite"),
        ("m.wav", lambda p: None, "does not exist"),
        ("a.flac", lambda p: p.write_bytes(b"x"), "unknown signal file type '.flac'"),
    ],
)
def test_bad_wav_files_are_refused_naming_the_file(tmp_path: Path, name, make, message):
    path = tmp_path / name
    make(path)
    with pytest.raises(InputError, match=message) as info:
        check_signal(path)
    assert info.value.source == str(path)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: np.save(p, np.zeros((900, 2))), r"must be a 1-D array .*shape \(900, 2\)"),
        (lambda p: np.save(p, np.zeros(900, complex)), "real numeric array"),
        (lambda p: np.save(p, np.r_[np.zeros(900), np.inf]), "1 NaN or infinite samples"),
        (lambda p: p.write_bytes(np.lib.format.MAGIC_PREFIX + b"\x01\x00junk"), "cannot decode"),
    ],
)
def test_bad_npy_files_are_refused(tmp_path: Path, make, message):
    path = tmp_path / "a.npy"
    make(path)
    with pytest.raises(InputError, match=message):
        check_signal(path, FS)


@pytest.mark.parametrize("shape", [(-1, 1), (1, -1), (1, -1, 1)])
def test_npy_column_and_row_vectors_are_read_as_one_signal(tmp_path: Path, shape):
    x = tone()
    np.save(tmp_path / "a.npy", x.reshape(shape))
    samples, rate = decode(tmp_path / "a.npy", FS)
    assert samples.shape == x.shape and rate == FS
    np.testing.assert_array_equal(samples, x)


def test_csv_names_the_bad_line(tmp_path: Path):
    path = tmp_path / "a.csv"
    path.write_text("0.1\n0.2\nabc\n0.3\n")
    with pytest.raises(InputError, match="one number per line") as info:
        decode(path, FS)
    assert info.value.location == "line 3"


UNKNOWN = 0xFFFFFFFF  # the size a streaming (pipe) writer leaves in a WAV header


@pytest.mark.parametrize(
    ("riff_size", "data_size", "fmt"),
    [
        (UNKNOWN, UNKNOWN, "wav16"),
        (UNKNOWN, None, "wav16"),
        (None, UNKNOWN, "wav24"),
        (0, 0, "wav16"),
        (None, 0, "wavf32"),
        (UNKNOWN, 10**6, "wav16"),  # a real-looking size past the end, under an unknown RIFF
    ],
)
def test_wav_placeholder_sizes_mean_to_the_end_of_the_file(
    tmp_path: Path, riff_size, data_size, fmt
):
    x = tone(1000)
    path = write_wav(tmp_path / "a.wav", x, FS, fmt)
    expected, _ = decode(path)
    raw = bytearray(path.read_bytes())
    data_at = raw.index(b"data")
    if riff_size is not None:
        raw[4:8] = riff_size.to_bytes(4, "little")
    if data_size is not None:
        raw[data_at + 4 : data_at + 8] = data_size.to_bytes(4, "little")
        raw += b"\x01"  # a part frame a streaming writer was cut in: dropped
    path.write_bytes(bytes(raw))
    samples, rate = decode(path)
    assert rate == FS
    np.testing.assert_array_equal(samples, expected)


def test_wav_with_a_real_data_size_past_the_end_is_still_truncated(tmp_path: Path):
    path = write_wav(tmp_path / "a.wav", tone(1000), FS)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) - 2 * 400])  # the RIFF and data sizes say 400 more
    with pytest.raises(InputError, match="truncated"):
        decode(path)


def test_wav_rate_must_agree_with_manifest(tmp_path: Path):
    path = write_wav(tmp_path / "a.wav", tone(), FS)
    assert decode(path, FS)[1] == FS
    with pytest.raises(InputError, match="disagrees with the WAV header"):
        decode(path, 44100.0)


def test_check_signal_reports_length_and_rate(tmp_path: Path):
    path = write_wav(tmp_path / "a.wav", tone(1200), FS)
    info = check_signal(path)
    assert (info.n_samples, info.sample_rate_hz) == (1200, FS)
    assert info.duration_s == pytest.approx(0.15)


def test_registry_accepts_a_new_suffix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(signals, "READERS", dict(signals.READERS))
    monkeypatch.setattr(signals, "SELF_DESCRIBING", set(signals.SELF_DESCRIBING))
    path = tmp_path / "a.txt"
    path.write_text("ignored")
    register_reader(".txt", lambda p, rate: (np.ones(1000), 10_000.0), self_describing=True)
    samples, rate = read_signal(path, scale=3.0)
    assert rate == 10_000.0 and samples[0] == 3.0
    assert ".txt" in signals.supported_suffixes()
