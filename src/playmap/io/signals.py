"""Signal files of recorded runs: decoding by suffix (``shared/spec/recorded-runs.md``).

A small registry maps a file suffix to a reader. Built-in readers:

- ``.wav`` through :func:`scipy.io.wavfile.read`: mono only; PCM integer samples (8-bit
  unsigned, 16, 24 and 32-bit signed) are returned as fractions of full scale (-1...1);
  float samples as they are. The sample rate comes from the header. The RIFF and data sizes
  that streaming writers leave as placeholders (0 or 0xFFFFFFFF) are read as "to the end of
  the file".
- ``.npy``: a 1-D real array; the sample rate must be given.
- ``.csv``: one number per line, no header; blank lines are skipped; the sample rate must be
  given.

Every reader returns float64 samples *before* the manifest's ``scale`` is applied; callers
multiply by ``scale`` to get newtons (:func:`read_signal` does). All failures are
:class:`~playmap.errors.InputError` naming the file and the rule.
"""

from __future__ import annotations

import io
import math
import struct
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from playmap.errors import InputError

#: Shortest signal accepted, s: a few periods of the lowest strings, enough to classify.
MIN_DURATION_S = 0.05

#: A reader: ``(path, sample_rate_hz or None) -> (samples float64 1-D, sample_rate_hz)``.
SignalReader = Callable[[Path, float | None], tuple[np.ndarray, float]]

#: Suffix (lower case, with the dot) -> reader. Third parties may add entries with
#: :func:`register_reader`.
READERS: dict[str, SignalReader] = {}

#: Suffixes whose files carry their own sample rate (no ``sample_rate_hz`` needed).
SELF_DESCRIBING: set[str] = set()


@dataclass(frozen=True)
class SignalInfo:
    """What validation learnt about a signal file, without keeping its samples."""

    n_samples: int
    sample_rate_hz: float

    @property
    def duration_s(self) -> float:
        """Signal length, s."""
        return self.n_samples / self.sample_rate_hz


def register_reader(suffix: str, reader: SignalReader, *, self_describing: bool = False) -> None:
    """Register ``reader`` for files ending in ``suffix`` (e.g. ``".flac"``).

    ``self_describing`` says the file format stores its own sample rate.
    """
    key = suffix.lower() if suffix.startswith(".") else f".{suffix.lower()}"
    READERS[key] = reader
    if self_describing:
        SELF_DESCRIBING.add(key)
    else:
        SELF_DESCRIBING.discard(key)


def needs_sample_rate(path: str | Path) -> bool:
    """True where the file format does not carry a sample rate (``.npy``, ``.csv``)."""
    return Path(path).suffix.lower() not in SELF_DESCRIBING


def supported_suffixes() -> tuple[str, ...]:
    """Suffixes that have a reader, sorted."""
    return tuple(sorted(READERS))


# --------------------------------------------------------------------------------------------
# Built-in readers
# --------------------------------------------------------------------------------------------
#: Size fields that streaming writers (a pipe, an unseekable output) leave in a WAV header.
WAV_PLACEHOLDER_SIZES = (0, 0xFFFFFFFF)


def _wav_with_real_sizes(path: Path) -> io.BytesIO | None:
    """The WAV file with real RIFF and ``data`` sizes where a streaming writer left
    placeholders (:data:`WAV_PLACEHOLDER_SIZES`); None where there is nothing to repair.

    A placeholder ``data`` size (or one past the end of the file under a placeholder RIFF
    size) means the samples run to the end of the file, whole frames only. A real ``data``
    size past the end under a real RIFF size is a truncated file: left to the reader to
    refuse.
    """
    file_size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:] != b"WAVE":
            return None
        riff_placeholder = struct.unpack("<I", head[4:8])[0] in WAV_PLACEHOLDER_SIZES
        frame_bytes = 0
        offset = 12
        while offset + 8 <= file_size:
            f.seek(offset)
            chunk_id, chunk_size = struct.unpack("<4sI", f.read(8))
            body = offset + 8
            if chunk_id == b"fmt " and chunk_size >= 16:
                frame_bytes = struct.unpack("<12xH2x", f.read(16))[0]  # block align
            elif chunk_id == b"data":
                present = file_size - body
                to_end = chunk_size in WAV_PLACEHOLDER_SIZES or (
                    riff_placeholder and chunk_size > present
                )
                if not (to_end or riff_placeholder) or (to_end and frame_bytes == 0):
                    return None
                f.seek(0)
                raw = bytearray(f.read())
                if to_end:
                    data_bytes = present - present % frame_bytes
                    del raw[body + data_bytes :]
                    raw[body - 4 : body] = struct.pack("<I", data_bytes)
                raw[4:8] = struct.pack("<I", len(raw) - 8)
                return io.BytesIO(bytes(raw))
            offset = body + chunk_size + (chunk_size & 1)
    return None


def _read_wav(path: Path, sample_rate_hz: float | None) -> tuple[np.ndarray, float]:
    from scipy.io import wavfile

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            repaired = _wav_with_real_sizes(path)
            rate, data = wavfile.read(path if repaired is None else repaired)
        except (ValueError, EOFError, OSError) as exc:
            raise InputError(str(path), f"cannot decode as WAV: {exc}") from None
        except Exception as exc:  # struct.error and friends on a cut header
            raise InputError(
                str(path), f"cannot decode as WAV (truncated header?): {exc}"
            ) from None
    for w in caught:
        if "EOF" in str(w.message):
            raise InputError(str(path), f"WAV file is truncated: {w.message}")
    if data.ndim != 1:
        channels = data.shape[1] if data.ndim == 2 else data.shape
        raise InputError(str(path), f"WAV must be mono; this file has {channels} channels")
    rate_hz = float(rate)
    if sample_rate_hz is not None and not math.isclose(sample_rate_hz, rate_hz, rel_tol=1e-9):
        raise InputError(
            str(path),
            f"sample_rate_hz {sample_rate_hz:g} disagrees with the WAV header ({rate_hz:g} Hz)",
        )
    kind = data.dtype.kind
    if kind == "u" and data.dtype.itemsize == 1:
        samples = (data.astype(np.float64) - 128.0) / 128.0
    elif kind == "i":
        # 24-bit PCM comes back left-justified in int32, so one divisor serves 24 and 32 bit
        samples = data.astype(np.float64) / float(2 ** (8 * data.dtype.itemsize - 1))
    elif kind == "f":
        samples = data.astype(np.float64)
    else:
        raise InputError(str(path), f"unsupported WAV sample type {data.dtype}")
    return samples, rate_hz


def _require_rate(path: Path, sample_rate_hz: float | None) -> float:
    if sample_rate_hz is None:
        raise InputError(str(path), f"sample_rate_hz is required for {path.suffix} signals")
    return float(sample_rate_hz)


def _read_npy(path: Path, sample_rate_hz: float | None) -> tuple[np.ndarray, float]:
    rate_hz = _require_rate(path, sample_rate_hz)
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:
        raise InputError(str(path), f"cannot decode as .npy: {exc}") from None
    if not isinstance(data, np.ndarray):
        raise InputError(str(path), "must hold a single array, not an archive")
    if data.ndim > 1 and sum(n > 1 for n in data.shape) <= 1:
        data = data.reshape(-1)  # a column or row vector, as MATLAB and pandas exports write
    if data.ndim != 1:
        raise InputError(
            str(path), f"must be a 1-D array (or one column or row); it has shape {data.shape}"
        )
    if data.dtype.kind not in "fiu":
        raise InputError(str(path), f"must be a real numeric array; its dtype is {data.dtype}")
    return data.astype(np.float64), rate_hz


def parse_number(text: str) -> float:
    """A number cell of a CSV file: what ``float`` reads, less Python's digit-group
    underscores (``1_0`` is no number in a CSV, so no other tool reads it as 10)."""
    if "_" in text:
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def _read_csv(path: Path, sample_rate_hz: float | None) -> tuple[np.ndarray, float]:
    rate_hz = _require_rate(path, sample_rate_hz)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(str(path), "is not UTF-8 text") from None
    values: list[float] = []
    for number, line in enumerate(text.splitlines(), start=1):
        cell = line.strip()
        if not cell:
            continue
        try:
            values.append(parse_number(cell))
        except ValueError:
            raise InputError(
                str(path), f"must hold one number per line, got {cell[:40]!r}", f"line {number}"
            ) from None
    return np.asarray(values, dtype=np.float64), rate_hz


register_reader(".wav", _read_wav, self_describing=True)
register_reader(".npy", _read_npy)
register_reader(".csv", _read_csv)


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------
def needed_ms(duration_s: float) -> int:
    """A shortest duration in whole milliseconds, rounded up: a record that long passes."""
    return math.ceil(round(duration_s * 1e3, 6))


def decode(
    path: str | Path, sample_rate_hz: float | None = None, *, min_duration_s: float = MIN_DURATION_S
) -> tuple[np.ndarray, float]:
    """Decode a signal file and check it, without applying ``scale``.

    Parameters
    ----------
    path
        Signal file; its suffix picks the reader.
    sample_rate_hz
        Sampling rate, Hz; required for formats without a header (``.npy``, ``.csv``), checked
        against the header for ``.wav``.
    min_duration_s
        Shortest signal accepted, s (0: any length).

    Returns
    -------
    samples, sample_rate_hz
        float64 1-D samples (fractions of full scale for PCM WAV) and the rate, Hz.

    Raises
    ------
    InputError
        Missing or undecodable file, not 1-D, empty, non-finite samples, shorter than
        ``min_duration_s``.
    """
    p = Path(path)
    reader = READERS.get(p.suffix.lower())
    if reader is None:
        raise InputError(
            str(p),
            f"unknown signal file type {p.suffix or '(no suffix)'!r}; "
            f"known: {', '.join(supported_suffixes())}",
        )
    if not p.is_file():
        raise InputError(str(p), "signal file does not exist")
    if p.stat().st_size == 0:
        raise InputError(str(p), "signal file is empty")
    samples, rate_hz = reader(p, sample_rate_hz)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(str(p), f"sample rate must be a finite number > 0, got {rate_hz!r}")
    if samples.size == 0:
        raise InputError(str(p), "signal has no samples")
    bad = ~np.isfinite(samples)
    if bad.any():
        first = int(np.argmax(bad))
        raise InputError(
            str(p), f"signal has {int(bad.sum())} NaN or infinite samples (first at sample {first})"
        )
    duration_s = samples.size / rate_hz
    if duration_s < min_duration_s:
        raise InputError(
            str(p),
            f"signal lasts {duration_s * 1e3:.1f} ms; at least {needed_ms(min_duration_s)} ms "
            "is needed",
        )
    return samples, rate_hz


def check_signal(
    path: str | Path,
    sample_rate_hz: float | None = None,
    *,
    scale: float = 1.0,
    min_duration_s: float = MIN_DURATION_S,
) -> SignalInfo:
    """Validate a signal file as :func:`decode` does, and that its samples times ``scale``
    stay finite, and return its length and rate only."""
    samples, rate_hz = decode(path, sample_rate_hz, min_duration_s=min_duration_s)
    peak = float(np.max(np.abs(samples)))
    if not math.isfinite(peak * abs(scale)):  # Python floats overflow to inf, silently
        raise InputError(
            str(path),
            f"samples times scale {scale:g} overflow (largest sample {peak:g}); "
            "scale must keep the signal finite",
        )
    return SignalInfo(n_samples=int(samples.size), sample_rate_hz=rate_hz)


def read_signal(
    path: str | Path, sample_rate_hz: float | None = None, *, scale: float = 1.0
) -> tuple[np.ndarray, float]:
    """Decode a signal file and apply ``scale``.

    Returns
    -------
    samples_n, sample_rate_hz
        float64 samples times ``scale`` (newtons for a bridge-force signal) and the rate, Hz.
    """
    samples, rate_hz = decode(path, sample_rate_hz)
    if scale != 1.0:
        samples *= scale
    return samples, rate_hz
