"""A bridge-force sensor model: what a real measurement chain does to a clean signal.

Each effect is a pure numpy/scipy function of the signal, so tests can change one item at a
time; :class:`SensorModel` with :func:`apply_sensor` chains them in the order a recording
chain applies them (resampling by the converter, silence before the bow moves, the sensor's
own low-pass roll-off, mains hum, broadband noise, gain and polarity, DC offset). Randomness
comes only from the :class:`numpy.random.Generator` passed in.

Levels: ``snr_db`` is the ratio of the clean signal's AC power (its variance, before any
pre-roll is added) to the noise power; ``hum_rms_ratio`` is the hum RMS over that same signal
RMS. Forces are in newtons before ``gain`` is applied.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy import signal as sps

__all__ = [
    "SensorModel",
    "add_dc_offset",
    "add_hum",
    "add_noise",
    "apply_gain",
    "apply_sensor",
    "lowpass",
    "pre_roll",
    "resample",
    "signal_rms",
]


def signal_rms(x: np.ndarray) -> float:
    """RMS of ``x`` about its mean (the AC level that SNRs refer to), same units as ``x``."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.std(x)) if x.size else 0.0


def add_dc_offset(x: np.ndarray, offset: float) -> np.ndarray:
    """``x + offset`` (offset in the units of ``x``, N for a bridge force)."""
    return np.asarray(x, dtype=np.float64) + float(offset)


def add_noise(
    x: np.ndarray,
    snr_db: float,
    rng: np.random.Generator,
    *,
    reference_rms: float | None = None,
) -> np.ndarray:
    """Add white Gaussian noise at ``snr_db`` below the signal.

    Parameters
    ----------
    x : signal.
    snr_db : signal-to-noise power ratio, dB; noise RMS = reference RMS x 10^(-snr_db/20).
    rng : seeded generator.
    reference_rms : the signal RMS the SNR refers to; default :func:`signal_rms` of ``x``.
    """
    x = np.asarray(x, dtype=np.float64)
    ref = signal_rms(x) if reference_rms is None else float(reference_rms)
    sigma = ref * 10.0 ** (-float(snr_db) / 20.0)
    return x + sigma * rng.standard_normal(x.size)


def lowpass(
    x: np.ndarray, sample_rate_hz: float, cutoff_hz: float, *, order: int = 2
) -> np.ndarray:
    """Causal Butterworth low-pass (the sensor's roll-off), -3 dB at ``cutoff_hz``.

    A cutoff at or above Nyquist returns the signal unchanged.
    """
    x = np.asarray(x, dtype=np.float64)
    nyquist_hz = 0.5 * sample_rate_hz
    if cutoff_hz >= 0.999 * nyquist_hz:
        return x.copy()
    sos = _butterworth_sos(int(order), float(cutoff_hz), float(sample_rate_hz))
    return sps.sosfilt(sos.copy(), x)  # a copy: the cached design stays as designed


@functools.lru_cache(maxsize=64)
def _butterworth_sos(order: int, cutoff_hz: float, sample_rate_hz: float) -> np.ndarray:
    # designing the filter takes about 1 ms, several times the filtering of a 0.3 s run;
    # a diagnosis filters thousands of simulated runs through one declared sensor
    return sps.butter(order, cutoff_hz, btype="low", fs=sample_rate_hz, output="sos")


def add_hum(
    x: np.ndarray,
    sample_rate_hz: float,
    *,
    hum_hz: float = 50.0,
    amplitude: float,
    harmonics: tuple[float, ...] = (1.0,),
    phase_rad: float = 0.0,
) -> np.ndarray:
    """Add mains hum: ``amplitude * sum_k h_k sin(2 pi k hum_hz t + k phase)``.

    ``harmonics[k-1]`` is the relative amplitude of the k-th harmonic of ``hum_hz`` (50 or 60
    Hz); ``amplitude`` is the peak of the fundamental, in the units of ``x``.
    """
    x = np.asarray(x, dtype=np.float64)
    t_s = np.arange(x.size) / sample_rate_hz
    hum = np.zeros(x.size)
    for k, rel in enumerate(harmonics, start=1):
        hum += rel * np.sin(2.0 * np.pi * k * hum_hz * t_s + k * phase_rad)
    return x + amplitude * hum


def apply_gain(x: np.ndarray, gain: float, *, invert: bool = False) -> np.ndarray:
    """Scale by ``gain`` (a wrong calibration), and flip the sign if ``invert``."""
    sign = -1.0 if invert else 1.0
    return sign * float(gain) * np.asarray(x, dtype=np.float64)


def pre_roll(x: np.ndarray, sample_rate_hz: float, seconds: float) -> np.ndarray:
    """Prepend ``seconds`` of silence (the recorder runs before the bow moves).

    The silence holds the signal's first value, so a DC level already present continues.
    """
    x = np.asarray(x, dtype=np.float64)
    n = int(round(seconds * sample_rate_hz))
    if n <= 0 or x.size == 0:
        return x.copy()
    return np.concatenate([np.full(n, x[0]), x])


def resample(x: np.ndarray, sample_rate_hz: float, new_rate_hz: float) -> np.ndarray:
    """Band-limited resampling (polyphase, Kaiser window) from one sample rate to another.

    The rate ratio is approximated by a fraction with denominator <= 1000 (exact for the usual
    audio rates: 22.05, 44.1, 48, 96, 192 kHz).
    """
    x = np.asarray(x, dtype=np.float64)
    if new_rate_hz == sample_rate_hz:
        return x.copy()
    ratio = Fraction(new_rate_hz / sample_rate_hz).limit_denominator(1000)
    return sps.resample_poly(x, ratio.numerator, ratio.denominator)


@dataclass(frozen=True, kw_only=True)
class SensorModel:
    """One measurement chain; every default leaves the signal unchanged.

    Attributes
    ----------
    sample_rate_hz : recording rate; None keeps the input rate.
    pre_roll_s : silence recorded before the bow moves, s.
    cutoff_hz : sensor low-pass -3 dB frequency, Hz (Butterworth of ``lowpass_order``); None
        for a flat sensor.
    hum_hz, hum_rms_ratio, hum_harmonics : mains hum frequency (50 or 60 Hz), its RMS over the
        clean signal RMS, and relative harmonic amplitudes.
    snr_db : broadband noise, dB below the clean signal; None for none.
    gain : calibration error (multiplies the signal); ``invert`` flips the polarity.
    dc_offset : added after the gain, in output units.
    """

    sample_rate_hz: float | None = None
    pre_roll_s: float = 0.0
    cutoff_hz: float | None = None
    lowpass_order: int = 2
    hum_hz: float = 50.0
    hum_rms_ratio: float = 0.0
    hum_harmonics: tuple[float, ...] = (1.0,)
    snr_db: float | None = None
    gain: float = 1.0
    invert: bool = False
    dc_offset: float = 0.0


def apply_sensor(
    x: np.ndarray, sample_rate_hz: float, sensor: SensorModel, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """Pass a clean signal through ``sensor``; returns ``(recorded, recorded_rate_hz)``."""
    y = np.asarray(x, dtype=np.float64)
    ref_rms = signal_rms(y)
    rate_hz = float(sample_rate_hz)
    if sensor.sample_rate_hz is not None and sensor.sample_rate_hz != rate_hz:
        y = resample(y, rate_hz, sensor.sample_rate_hz)
        rate_hz = float(sensor.sample_rate_hz)
    if sensor.pre_roll_s > 0:
        y = pre_roll(y, rate_hz, sensor.pre_roll_s)
    if sensor.cutoff_hz is not None:
        y = lowpass(y, rate_hz, sensor.cutoff_hz, order=sensor.lowpass_order)
    if sensor.hum_rms_ratio > 0:
        h = np.asarray(sensor.hum_harmonics, dtype=np.float64)
        peak = sensor.hum_rms_ratio * ref_rms * math.sqrt(2.0) / float(np.sqrt(np.sum(h**2)))
        phase = float(rng.uniform(0.0, 2.0 * np.pi))
        y = add_hum(
            y,
            rate_hz,
            hum_hz=sensor.hum_hz,
            amplitude=peak,
            harmonics=sensor.hum_harmonics,
            phase_rad=phase,
        )
    if sensor.snr_db is not None:
        y = add_noise(y, sensor.snr_db, rng, reference_rms=ref_rms)
    y = apply_gain(y, sensor.gain, invert=sensor.invert)
    if sensor.dc_offset:
        y = add_dc_offset(y, sensor.dc_offset)
    return y, rate_hz
