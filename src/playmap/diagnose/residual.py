"""The residual between recorded and simulated runs: robust features, not samples.

Bowed strings show sensitive dependence (physics.md §6b): two takes of the same gesture differ
sample by sample, so the residual compares *features* that survive that, each computed the
same way on the recorded and on the simulated bridge force:

- ``steady_shape``: the phase-aligned, period-averaged steady waveform (DC removed, unit RMS,
  so the sensor's offset and gain drop out), compared at the best circular shift (a sensor's
  delay drops out) after a common zero-phase low-pass at ``bandwidth_harmonics`` f0 applied to
  both signals (so an unknown sensor roll-off above that band barely matters);
- ``first_slip_time``: nominal periods from the onset of the bridge force (its first 10 %
  rise towards the first-slip level) to the first slip; onset-aligned, so pre-roll and
  trigger delays drop out; where the session says its recordings carry mains hum, which
  moves the onset of a slow rise, a hum line is fitted on the steady part and removed first
  where one stands out (:func:`mains_hum`);
- ``first_slip_level``: the bridge-force peak before the first slip over the run's own
  steady slip drop (gain-free; physically ``mu_s F_b`` over ``2 Z0 v_b / beta``);
- ``pre_helmholtz``: periods from the first slip to the start of the final unbroken run of
  Helmholtz periods (Guettler's measure, capped at 25);
- ``regime``: agreement of a lean steady-state regime label (no slip, Helmholtz, multiple
  slip, aperiodic).

Each component of one run is a capped, scaled distance in [0, 1], so one run whose first
slip is detected differently cannot dominate. A run's loss is the weighted mean of the
components that apply to it; the session error is the mean over runs. Everything here is
numpy; nothing simulates.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from playmap.classify.slips import drop_signal, range_max

__all__ = [
    "COMPONENTS",
    "LEAN_REGIMES",
    "FeatureConfig",
    "ResidualConfig",
    "RunFeatures",
    "component_matrix",
    "component_means",
    "extract_features",
    "run_components",
    "run_losses",
    "sensor_shape_distances",
    "take_floor",
    "weight_vector",
]

#: Lean regime labels used inside the residual (not :class:`playmap.schema.Regime`).
LEAN_REGIMES = ("no_slip", "helmholtz", "multiple_slip", "aperiodic")

#: Residual components, in report order.
COMPONENTS = (
    "steady_shape",
    "first_slip_time",
    "first_slip_level",
    "first_slip_drop",
    "pre_helmholtz",
    "regime",
)


@dataclass(frozen=True, kw_only=True)
class FeatureConfig:
    """Settings of the feature extraction (identical for recorded and simulated signals).

    Attributes
    ----------
    bandwidth_harmonics : common zero-phase low-pass (Butterworth, order 4, run forwards and
        backwards) at this many times f0, Hz/Hz: 20. The 11 Schelleng ripples per period at
        beta = 0.09 stay; a sensor roll-off at 5 kHz or more (34 f0 on the cello D) barely
        changes what is left.
    steady_periods : periods at the end of the record judged as the steady state: 10.
    shape_points : phase points of the period average: 128.
    baseline_s : the first this many seconds give the DC offset (the string is at rest when
        the bow starts): 2e-4 s.
    slip_threshold : a drop is a slip when it is at least this fraction of the largest drop
        within one period either side: 0.3.
    floor_fraction : and at least this fraction of the steady drop: 0.05.
    noise_sigmas : and this many standard deviations of the filtered noise: 6.
    onset_fraction : the onset is the first time the bridge force reaches this fraction of
        the first-slip level: 0.1.
    period_search : the steady period is searched within this fraction of nominal: 0.05.
    periodic_threshold : a steady state with a period-to-period correlation below this is
        aperiodic: 0.9.
    helmholtz_tolerance : a slip interval is a Helmholtz period within this fraction of the
        steady period: 0.03 (physics.md §6).
    helmholtz_min_periods : Helmholtz is established after this many such intervals: 5.
    pre_helmholtz_cap : pre-Helmholtz durations are capped here, periods: 25.
    remove_mains_hum : subtract a 50 or 60 Hz hum line where one stands out
        (:func:`mains_hum`): False (``instrument.toml`` ``[sensor] mains_hum = true`` turns it
        on for a session; docs/design/residual-metric.md, "Features"). Simulations, which carry
        none, never fit it.
    """

    bandwidth_harmonics: float = 20.0
    steady_periods: int = 10
    shape_points: int = 128
    baseline_s: float = 2e-4
    slip_threshold: float = 0.3
    floor_fraction: float = 0.05
    noise_sigmas: float = 6.0
    onset_fraction: float = 0.1
    period_search: float = 0.05
    periodic_threshold: float = 0.9
    helmholtz_tolerance: float = 0.03
    helmholtz_min_periods: int = 5
    pre_helmholtz_cap: float = 25.0
    remove_mains_hum: bool = False


@dataclass(frozen=True)
class RunFeatures:
    """Robust features of one bridge-force record (recorded or simulated).

    Attributes
    ----------
    regime : index into :data:`LEAN_REGIMES`.
    first_slip_periods : nominal periods from onset to the first slip; NaN if no slip.
    first_slip_level : bridge-force peak before the first slip over the bow force (about
        ``(1 - beta) mu_s`` for a slow build-up); NaN if no slip.
    pre_helmholtz_periods : periods from the first slip to established Helmholtz motion,
        capped; NaN where Helmholtz is never established.
    first_slip_drop : the bridge-force fall at the first slip (step filter, one bow-bridge
        round trip) over the bow force: about ``mu_s - mu_d`` of the friction during that
        first, still cold slip; NaN if no slip.
    steady_drop : typical steady slip drop, signal units (N for simulations).
    period_s : steady period, s (nominal where aperiodic).
    periodicity : correlation (0..1) of the steady signal with itself one period earlier.
    slips_per_period : slips per nominal period in the steady window.
    shape : float (shape_points,), period-averaged steady waveform, zero mean, unit RMS,
        slip at phase 0; empty where aperiodic or silent.
    first_slip_s : first slip time from the start of the record, s (for plots).
    onset_s : onset time from the start of the record, s.
    """

    regime: int
    first_slip_periods: float
    first_slip_level: float
    pre_helmholtz_periods: float
    first_slip_drop: float
    steady_drop: float
    period_s: float
    periodicity: float
    slips_per_period: float
    shape: np.ndarray = field(repr=False)
    first_slip_s: float = math.nan
    onset_s: float = math.nan

    def as_dict(self) -> dict[str, float | str]:
        """Scalar features keyed by name (for the report)."""
        return {
            "regime": LEAN_REGIMES[self.regime],
            "first_slip_periods": _num(self.first_slip_periods),
            "first_slip_level": _num(self.first_slip_level),
            "first_slip_drop": _num(self.first_slip_drop),
            "pre_helmholtz_periods": _num(self.pre_helmholtz_periods),
            "periodicity": _num(self.periodicity),
            "slips_per_period": _num(self.slips_per_period),
        }


def _num(x: float) -> float:
    return float(x) if math.isfinite(x) else math.nan


def _noise_sigma(x: np.ndarray, max_samples: int = 4096) -> float:
    """Broadband noise standard deviation from the MAD of the second difference."""
    if x.size < 3:
        return 0.0
    step = max(1, x.size // max_samples)
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    sub = d2[::step]
    return 1.4826 * float(np.median(np.abs(sub - np.median(sub)))) / math.sqrt(6.0)


#: Mains frequencies (Hz) whose hum the features remove where it stands out of the record.
MAINS_HZ = (50.0, 60.0)
#: A mains line stands out where its amplitude is this many times the RMS of the amplitudes
#: fitted at the reference frequencies beside it (a sharp line, not broadband content).
MAINS_LINE_RATIO = 4.0
#: The reference frequencies: the mains frequency plus these offsets, Hz (outside the Hann
#: window's main lobe over a steady part of 0.15 s or more).
MAINS_REFERENCE_OFFSETS_HZ = (-25.0, -20.0, 20.0, 25.0)


def mains_hum(x: np.ndarray, sample_rate_hz: float, f0_hz: float) -> np.ndarray:
    """The mains hum in ``x`` (same length), zero where none stands out.

    Mains hum is phase-stable, so a sinusoid at 50 or 60 Hz fitted on the record's second half
    (weighted least squares, Hann window, DC free), where a string in steady motion has nothing
    below f0, holds for the whole record. That includes the build-up before the first slip,
    whose onset a hum of a few % of the first-slip level shifts by a sizeable part of a period.
    It counts only where its amplitude is :data:`MAINS_LINE_RATIO` times the RMS of the
    amplitudes fitted at :data:`MAINS_REFERENCE_OFFSETS_HZ` beside it: the broadband content
    of an aperiodic or subharmonic steady state has no line, and is left alone. Only the mains
    fundamental is fitted: its harmonics (100-180 Hz) lie among a string's partials. A mains
    frequency within 10 Hz of f0 or f0 / 2, or a second half shorter than 3 mains periods, is
    skipped (a string line at a reference frequency only makes the test stricter).
    """
    hum = np.zeros(x.size)
    i0 = x.size // 2
    t_tail = np.arange(i0, x.size) / sample_rate_hz  # the whole record's axis only for a line
    tail = x[i0:]
    w = np.hanning(tail.size)
    for mains in MAINS_HZ:
        freqs = np.array([mains, *(mains + d for d in MAINS_REFERENCE_OFFSETS_HZ)])
        near_string = min(abs(mains - f0_hz), abs(mains - 0.5 * f0_hz)) < 10.0
        if near_string or tail.size / sample_rate_hz < 3.0 / mains:
            continue
        phase = 2.0 * np.pi * freqs[:, None] * t_tail[None, :]
        basis = np.stack([np.ones_like(phase), np.sin(phase), np.cos(phase)], axis=1)
        flat = basis.reshape(-1, tail.size)
        weighted = flat * w
        k = freqs.size
        gram = (weighted @ flat.T).reshape(k, 3, k, 3)[np.arange(k), :, np.arange(k), :]
        rhs = (weighted @ tail).reshape(k, 3)
        coef = np.linalg.solve(gram, rhs[..., None])[..., 0]
        amplitude = np.hypot(coef[:, 1], coef[:, 2])
        if amplitude[0] > MAINS_LINE_RATIO * math.sqrt(float(np.mean(amplitude[1:] ** 2))):
            arg = 2.0 * np.pi * mains * (np.arange(x.size) / sample_rate_hz)
            hum += coef[0, 1] * np.sin(arg) + coef[0, 2] * np.cos(arg)
    return hum


def lowpass_resample(
    x: np.ndarray, sample_rate_hz: float, cutoff_hz: float, pad_samples: int
) -> tuple[np.ndarray, float]:
    """Zero-phase low-pass and resampling in one FFT: ``(y, new_rate_hz)``.

    The gain is a raised cosine falling from 1 at 0.7 ``cutoff_hz`` to 0 at 1.3 ``cutoff_hz``
    (1/2 at the cutoff); the output rate is about 8 ``cutoff_hz`` (never above the input
    rate). The record is extended by ``pad_samples`` of a cosine ramp to zero first, so the
    circular FFT does not wrap the end onto the start (the string starts at rest).
    """
    from scipy import fft as sfft

    n = x.size
    ramp = x[-1] * 0.5 * (1.0 + np.cos(np.pi * np.arange(1, pad_samples + 1) / pad_samples))
    n_fft = sfft.next_fast_len(n + pad_samples, real=True)
    spec = sfft.rfft(np.concatenate([x, ramp]), n_fft)
    target = min(sample_rate_hz, 8.0 * cutoff_hz)
    m = int(round(n_fft * target / sample_rate_hz))
    m += m % 2
    if m >= n_fft:
        m = n_fft
    freqs = np.arange(m // 2 + 1) * sample_rate_hz / n_fft
    gain = np.clip((1.3 * cutoff_hz - freqs) / (0.6 * cutoff_hz), 0.0, 1.0)
    gain = 0.5 - 0.5 * np.cos(np.pi * gain)
    y = sfft.irfft(spec[: m // 2 + 1] * gain * (m / n_fft), m)
    rate = sample_rate_hz * m / n_fft
    return y[: int(round(n * m / n_fft))], rate


def _steady_period(
    x: np.ndarray, period: float, n_periods: int, search: float
) -> tuple[float, float]:
    """Period (samples) and correlation of the end of ``x`` with itself one period earlier."""
    length = int(n_periods * period)
    lo = max(2, int(math.floor(period * (1.0 - search))))
    hi = int(math.ceil(period * (1.0 + search)))
    if x.size < length + hi + 2:
        length = x.size - hi - 2
    if length < 8:
        return period, math.nan
    n = x.size
    a = x[n - length :]
    a = a - a.mean()
    # every lag at once: row i of ``b`` is the window ``lags[i]`` samples earlier, centred.
    # Plain ufunc sums, not BLAS: a threaded BLAS wakes its threads for products this size,
    # which costs milliseconds on a busy machine; the row sums add up as the 1-D sums of one
    # lag at a time did, to the last bit
    lags = np.arange(lo, hi + 1)
    windows = np.lib.stride_tricks.sliding_window_view(x[n - length - hi : n - lo], length)[::-1]
    b = windows - windows.mean(axis=1, keepdims=True)
    ab = np.sum(b * a, axis=1)
    den = np.sqrt(float(np.sum(a * a)) * np.sum(b * b, axis=1))
    corr = np.divide(ab, den, out=np.zeros(lags.size), where=den > 0)
    k = int(np.argmax(corr))
    best = float(lags[k])
    if 0 < k < lags.size - 1:
        y0, y1, y2 = corr[k - 1], corr[k], corr[k + 1]
        curv = y0 - 2 * y1 + y2
        if curv < 0:
            best += 0.5 * (y0 - y2) / curv
    return best, float(max(0.0, min(1.0, corr[k])))


def _shape(x: np.ndarray, period: float, n_periods: int, n_points: int) -> np.ndarray:
    span = n_periods * period
    if x.size < span + 2:
        n_periods = int((x.size - 2) // period)
        span = n_periods * period
    if n_periods < 1:
        return np.empty(0)
    start = x.size - 1 - span
    phase = np.arange(n_periods * n_points) / n_points
    folded = np.interp(start + phase * period, np.arange(x.size), x)
    avg = folded.reshape(n_periods, n_points).mean(axis=0)
    avg = avg - avg.mean()
    rms = float(np.sqrt(np.mean(avg**2)))
    if rms <= 0:
        return np.empty(0)
    avg = avg / rms
    drop = int(np.argmin(np.roll(avg, -1) - avg))
    return np.roll(avg, -(drop + 1))


def extract_features(
    bridge_force: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    beta: float,
    force_n: float,
    config: FeatureConfig | None = None,
) -> RunFeatures:
    """Robust features of one bridge-force record.

    Parameters
    ----------
    bridge_force : float (n,), bridge force; any gain, offset and polarity (N for
        simulations).
    sample_rate_hz : sample rate, Hz.
    f0_hz : nominal fundamental, Hz.
    beta : bow position over the vibrating length (sets the slip-detector window, one
        bow-bridge round trip, which averages the Schelleng ripples out).
    force_n : bow normal force, N (the first-slip level is given per newton of bow force).
    config : settings; default :class:`FeatureConfig`.

    Returns
    -------
    RunFeatures
    """
    cfg = config or FeatureConfig()
    x = np.asarray(bridge_force, dtype=np.float64)
    n0 = max(4, int(round(cfg.baseline_s * sample_rate_hz)))
    x = x - float(np.median(x[:n0]))
    cutoff_hz = cfg.bandwidth_harmonics * f0_hz
    # white noise keeps the share 2 fc / fs of its power through the low-pass
    sigma = _noise_sigma(x) * math.sqrt(min(1.0, 2.0 * cutoff_hz / sample_rate_hz))
    xf, fs = lowpass_resample(x, sample_rate_hz, cutoff_hz, int(2 * sample_rate_hz / f0_hz))
    if cfg.remove_mains_hum:
        hum = mains_hum(xf, fs, f0_hz)
        # the baseline above took the hum's value at the start with the offset
        xf = xf - (hum - float(np.mean(hum[: max(1, int(round(cfg.baseline_s * fs)))])))
    x = xf
    period = fs / f0_hz
    w = max(2, int(round(beta * period)))
    d = drop_signal(xf, w)
    nan = math.nan
    empty = RunFeatures(0, nan, nan, nan, nan, 0.0, 1.0 / f0_hz, nan, 0.0, np.empty(0))
    if d.size < 3 * period:
        return empty
    # polarity from the data: a sawtooth has rare large drops and long small ramps
    dc = d - d.mean()
    if float(np.sum(dc * dc * dc)) > 0.0:  # large steps are rises: the signal is inverted
        x, xf, d = -x, -xf, -d
    q = -d  # positive at drops; element k belongs to sample k + w
    n_steady = int(min(cfg.steady_periods * period, q.size))
    qs = q[q.size - n_steady :]
    qs = qs - float(np.median(qs))
    block = max(1, int(round(period)))
    nb = qs.size // block
    per_block = qs[qs.size - nb * block :].reshape(nb, block).max(axis=1) if nb else qs[-1:]
    steady_drop = float(np.quantile(per_block, 0.9))
    noise_q = sigma * math.sqrt(2.0 / w)
    if not steady_drop > cfg.noise_sigmas * noise_q:
        return RunFeatures(
            0, nan, nan, nan, nan, max(steady_drop, 0.0), 1.0 / f0_hz, nan, 0.0, np.empty(0)
        )
    floor = max(cfg.floor_fraction * steady_drop, cfg.noise_sigmas * noise_q)
    inner = q[1:-1]
    peak = np.flatnonzero((inner > floor) & (inner >= q[:-2]) & (inner > q[2:])) + 1
    if peak.size:
        group = np.concatenate([[0], np.cumsum(np.diff(peak) > w)])
        order = np.lexsort((-q[peak], group))
        first = np.concatenate([[True], group[order][1:] != group[order][:-1]])
        peak = np.sort(peak[order[first]])
        span = max(1, int(round(period)))
        vals = q[peak]
        lo = np.searchsorted(peak, peak - span, side="left")
        hi = np.searchsorted(peak, peak + span, side="right")
        peak = peak[vals >= cfg.slip_threshold * range_max(vals, lo, hi)]
    slip = (peak + w).astype(np.float64)  # samples
    # steady state
    period_est, periodicity = _steady_period(xf, period, cfg.steady_periods, cfg.period_search)
    in_steady = slip >= x.size - cfg.steady_periods * period
    spp = float(in_steady.sum()) / cfg.steady_periods
    if in_steady.sum() < 2:
        regime = 0
    elif not periodicity >= cfg.periodic_threshold:
        regime = 3
    else:
        regime = 1 if spp < 1.5 else 2
    shape = (
        _shape(xf, period_est, cfg.steady_periods, cfg.shape_points)
        if regime in (1, 2)
        else np.empty(0)
    )
    # first slip, its level and the onset
    first_p = level = pre = first_s = onset_s = first_drop = nan
    if slip.size:
        i1 = int(slip[0])
        j0 = max(0, i1 - int(round(0.5 * period)))
        level_n = float(np.max(xf[j0 : i1 + 1]))
        if level_n > 0:
            level = level_n / force_n
            first_drop = float(q[int(peak[0])]) / force_n
            above = np.flatnonzero(xf[: i1 + 1] >= cfg.onset_fraction * level_n)
            onset = int(above[0]) if above.size else 0
            first_p = (slip[0] - onset) / period
            first_s = slip[0] / fs
            onset_s = onset / fs
        if regime == 1:
            intervals = np.diff(slip) / period_est
            ok = np.abs(intervals - 1.0) <= cfg.helmholtz_tolerance
            broken = np.flatnonzero(~ok)
            start = int(broken[-1]) + 1 if broken.size else 0
            if intervals.size - start >= cfg.helmholtz_min_periods:
                pre = min(cfg.pre_helmholtz_cap, (slip[start] - slip[0]) / period)
    return RunFeatures(
        regime=regime,
        first_slip_periods=first_p,
        first_slip_level=level,
        first_slip_drop=first_drop,
        pre_helmholtz_periods=pre,
        steady_drop=steady_drop,
        period_s=period_est / fs,
        periodicity=periodicity,
        slips_per_period=spp,
        shape=shape,
        first_slip_s=first_s,
        onset_s=onset_s,
    )


# --------------------------------------------------------------------------------------------
# Distances
# --------------------------------------------------------------------------------------------
#: The groupings of :attr:`ResidualConfig.shape_groups`.
SHAPE_GROUPS = ("take", "steady", "none")
#: The steady-shape distances of :attr:`ResidualConfig.shape_metric`.
SHAPE_METRICS = ("waveform", "magnitude")


@dataclass(frozen=True, kw_only=True)
class ResidualConfig:
    """Weights and scales of the residual components, with the reasons for them.

    Each component distance is ``min(1, raw / scale)`` (capped at 1: a robust per-run loss, so
    one run whose first slip is detected differently cannot dominate). The session error is
    ``sum_k w_k mean_runs(c_k) / sum_k w_k``.
    """

    weights: Mapping[str, float] = field(
        default_factory=lambda: {
            "steady_shape": 0.3,
            "first_slip_time": 0.2,
            "first_slip_level": 0.2,
            "first_slip_drop": 0.15,
            # reported, not scored: both flip under sensitive dependence (see reasons)
            "pre_helmholtz": 0.0,
            "regime": 0.0,
        }
    )
    #: raw value at which a component saturates
    shape_scale: float = 0.5
    first_slip_time_scale: float = 1.0
    first_slip_level_scale: float = 0.15
    first_slip_drop_scale: float = 0.2
    pre_helmholtz_scale: float = 12.0
    #: the sensor's roll-off: a known Butterworth low-pass of ``sensor_order`` at
    #: ``sensor_cutoff_hz`` (``instrument.toml``'s ``[sensor]``), which the diagnosis's
    #: ``Evaluator`` applies to every simulated bridge force (time domain, causal) and which
    #: :func:`component_matrix` applies to the simulated steady shapes of unfiltered
    #: simulations (frequency domain); or, with ``sensor_cutoffs_harmonics`` (multiples of
    #: f0; off by default), profiled over those cutoffs and a flat sensor
    #: (:func:`sensor_shape_distances`)
    sensor_cutoff_hz: float | None = None
    sensor_cutoffs_harmonics: tuple[float, ...] = ()
    sensor_order: int = 2
    #: runs whose steady shapes are averaged (on each side) before they are compared, every
    #: member scoring the group's distance: ``"none"`` (default) every run alone, ``"take"``
    #: the repeated takes of one gesture (same force, beta, bow speed, acceleration and
    #: length), ``"steady"`` every run with the same force, beta and bow speed whatever the
    #: acceleration (only for runs long enough that the steady window is past the transient).
    #: One run's steady shape carries a speckle of about 0.1; averaging keeps what is
    #: systematic, but on the sessions tried neither grouping improved a verdict
    #: (docs/design/residual-metric.md, "Takes of one gesture").
    shape_groups: str = "none"
    #: how two steady shapes are compared: ``"waveform"`` (default) the normalised RMS
    #: difference at the best circular shift (saturating at ``shape_scale``), ``"magnitude"``
    #: the normalised RMS difference of their harmonic magnitudes, blind to the harmonics'
    #: phases (saturating at ``magnitude_scale``)
    shape_metric: str = "waveform"
    magnitude_scale: float = 0.25

    reasons: Mapping[str, str] = field(
        default_factory=lambda: {
            "steady_shape": "steady Helmholtz motion: slip shape, corner and ripples, where "
            "thermal friction, torsion, hair compliance and bending stiffness act; gain-, "
            "offset- and delay-free; only where both runs are in Helmholtz motion (the details "
            "of other regimes are speckle); saturates at a normalised RMS difference of 0.5",
            "first_slip_time": "the build-up to the first slip: pins static friction and shows "
            "torsion and hair compliance (both delay it); saturates at 1 period",
            "first_slip_level": "static friction at the first slip (bridge-force peak over the "
            "bow force): contact-area growth raises it with the sticking time; smooth in the "
            "parameters; saturates at a log-ratio of 0.15",
            "first_slip_drop": "the fall at the first slip over the bow force: the dynamic "
            "friction of a slip that has not yet heated the rosin, so thermal friction (whose "
            "steady slips are hotter and weaker) cannot be mimicked by one friction curve; "
            "saturates at a log-ratio of 0.2",
            "pre_helmholtz": "Guettler's transient measure; reported but weighted 0: it flips "
            "under sensitive dependence (the generator's own model, its discretisation alone "
            "changed from 88.2 to 44.1 kHz, scored 0.19-0.39 on it, against 0 at 88.2 kHz); "
            "saturates at 12 periods",
            "regime": "whether the steady regime agrees: the playability map itself, reported "
            "but weighted 0: next to regime boundaries it flips with the discretisation alone "
            "(0.06-0.19 for the generator's own model at 44.1 kHz, 0 at 88.2 kHz)",
        }
    )

    def __post_init__(self) -> None:
        if self.shape_metric not in SHAPE_METRICS:
            raise ValueError(
                f"shape_metric: {self.shape_metric!r} is not one of {', '.join(SHAPE_METRICS)}"
            )
        if self.shape_groups not in SHAPE_GROUPS:
            raise ValueError(
                f"shape_groups: {self.shape_groups!r} is not one of {', '.join(SHAPE_GROUPS)}"
            )

    def as_dict(self) -> dict[str, object]:
        """Weights, scales and reasons (for the report)."""
        return {
            "weights": dict(self.weights),
            "scales": {
                "steady_shape": self.shape_scale
                if self.shape_metric == "waveform"
                else self.magnitude_scale,
                "first_slip_time": self.first_slip_time_scale,
                "first_slip_level": self.first_slip_level_scale,
                "first_slip_drop": self.first_slip_drop_scale,
                "pre_helmholtz": self.pre_helmholtz_scale,
                "regime": 1.0,
            },
            "reasons": dict(self.reasons),
            "steady_shape_groups": self.shape_groups,
            "steady_shape_metric": self.shape_metric,
            "sensor_rolloff": {
                "order": self.sensor_order,
                "cutoff_hz": self.sensor_cutoff_hz,
                "profiled_cutoffs_harmonics": list(self.sensor_cutoffs_harmonics),
                "reason": "a sensor's roll-off bends the slip corner (its phase as much as its "
                "gain) as much as the effects sought; a known sensor ([sensor] cutoff_hz in "
                "instrument.toml) is applied to the simulated steady shapes. An unknown one "
                "is not fitted by default: profiled freely, it let the base model mimic bow-"
                "hair compliance and thermal friction (docs/design/residual-metric.md)",
            },
        }


def _resampled_like(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Period average ``b`` on the phase points of ``a`` (mixed feature settings)."""
    if a.size == b.size:
        return b
    return np.interp(
        np.linspace(0, 1, a.size, endpoint=False), np.linspace(0, 1, b.size, endpoint=False), b
    )


def _shape_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised RMS difference of two unit-RMS period averages at their best circular
    shift: ``sqrt(2 - 2 max_k corr_k)`` (0 equal, 1.41 uncorrelated), taken as the RMS of
    the difference at that shift (the square root of ``2 - 2 corr`` would turn the FFT's
    rounding into a distance of 1e-8 between equal shapes)."""
    b = _resampled_like(b, a)
    cc = np.fft.irfft(np.fft.rfft(a) * np.conj(np.fft.rfft(b)), a.size) / a.size
    shifted = np.roll(b, int(np.argmax(cc)))
    return math.sqrt(float(np.mean((a - shifted) ** 2)))


def _magnitude_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised RMS difference of the harmonic magnitudes of two unit-RMS period averages
    (phase-blind: 0 equal, about 1 for unrelated spectra)."""
    b = _resampled_like(b, a)
    ma = np.abs(np.fft.rfft(a))[1:]
    mb = np.abs(np.fft.rfft(b))[1:]
    return math.sqrt(float(np.sum((ma - mb) ** 2)) / max(float(np.sum(ma**2)), 1e-300))


def _steady_distance(a: np.ndarray, b: np.ndarray, cfg: ResidualConfig) -> float:
    """The capped ``steady_shape`` distance of ``cfg.shape_metric``."""
    if cfg.shape_metric == "magnitude":
        return min(1.0, _magnitude_distance(a, b) / cfg.magnitude_scale)
    return min(1.0, _shape_distance(a, b) / cfg.shape_scale)


def _pair(a: float, b: float, raw: float, scale: float) -> float:
    fa, fb = math.isfinite(a), math.isfinite(b)
    if not fa and not fb:
        return 0.0
    if fa != fb:
        return 1.0
    return min(1.0, raw / scale)


def run_components(
    measured: RunFeatures, simulated: RunFeatures, config: ResidualConfig | None = None
) -> dict[str, float]:
    """Distances (each in [0, 1]) between one recorded run and its simulation."""
    cfg = config or ResidualConfig()
    m, s = measured, simulated
    # the steady shape is compared where both runs are in Helmholtz motion: the details of
    # multiple-slip and aperiodic motion are speckle (sensitive dependence), and a regime
    # mismatch is the regime component's business
    if m.regime == 1 and s.regime == 1 and m.shape.size and s.shape.size:
        shape = _steady_distance(m.shape, s.shape, cfg)
    else:
        shape = math.nan
    ft = _pair(
        m.first_slip_periods,
        s.first_slip_periods,
        abs(m.first_slip_periods - s.first_slip_periods),
        cfg.first_slip_time_scale,
    )
    ratio = (
        abs(math.log(m.first_slip_level / s.first_slip_level))
        if m.first_slip_level > 0 and s.first_slip_level > 0
        else math.inf
    )
    fl = _pair(m.first_slip_level, s.first_slip_level, ratio, cfg.first_slip_level_scale)
    drop = (
        abs(math.log(m.first_slip_drop / s.first_slip_drop))
        if m.first_slip_drop > 0 and s.first_slip_drop > 0
        else math.inf
    )
    fd = _pair(m.first_slip_drop, s.first_slip_drop, drop, cfg.first_slip_drop_scale)
    ph = _pair(
        m.pre_helmholtz_periods,
        s.pre_helmholtz_periods,
        abs(m.pre_helmholtz_periods - s.pre_helmholtz_periods),
        cfg.pre_helmholtz_scale,
    )
    return {
        "steady_shape": shape,
        "first_slip_time": ft,
        "first_slip_level": fl,
        "first_slip_drop": fd,
        "pre_helmholtz": ph,
        "regime": 0.0 if m.regime == s.regime else 1.0,
    }


def _butterworth(x: np.ndarray, order: int) -> np.ndarray:
    """Analog Butterworth low-pass response at ``x = f / f_c`` (complex, unit gain at DC)."""
    k = np.arange(1, order + 1)
    poles = np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
    s = 1j * np.asarray(x, dtype=np.float64)[..., None]
    return np.prod(-poles / (s - poles), axis=-1)


def sensor_shape_distances(
    measured: Sequence[RunFeatures],
    simulated: Sequence[RunFeatures | None],
    f0_hz: float,
    config: ResidualConfig | None = None,
) -> tuple[float, np.ndarray]:
    """``steady_shape`` distances with the simulated shapes seen through the sensor.

    A recording's steady waveform has passed through its sensor, whose low-pass (its phase
    as much as its gain) changes the slip corner about as much as the effects sought. The
    simulated period averages are passed through an analog Butterworth low-pass of
    ``config.sensor_order`` (in the frequency domain: harmonic k of a shape sits at
    ``k / period_s``): at ``config.sensor_cutoff_hz`` when the sensor is known; else, when
    ``config.sensor_cutoffs_harmonics`` is given, at each of those cutoffs (x f0) and through
    a flat sensor, keeping the one cutoff for the session with the least mean distance over
    the runs where the component applies (a nuisance parameter profiled out of every model's
    score alike); else flat.

    Returns ``(cutoff_hz, distances)``: ``inf`` for a flat sensor; distances capped and
    scaled like :func:`run_components`' ``steady_shape``, NaN where it does not apply.
    """
    cfg = config or ResidualConfig()
    if cfg.sensor_cutoff_hz is not None:
        cutoffs_hz = np.array([float(cfg.sensor_cutoff_hz)])
    else:
        cutoffs_hz = np.array([math.inf, *(c * f0_hz for c in cfg.sensor_cutoffs_harmonics)])
    dist = np.full(len(measured), np.nan)
    pairs = [
        (i, m, s)
        for i, (m, s) in enumerate(zip(measured, simulated, strict=True))
        if s is not None and m.regime == 1 and s.regime == 1 and m.shape.size and s.shape.size
    ]
    if not pairs:
        return float(cutoffs_hz[0]) if cutoffs_hz.size == 1 else math.inf, dist
    rows = [i for i, _, _ in pairs]
    n_points = pairs[0][1].shape.size
    if any(m.shape.size != n_points or s.shape.size != n_points for _, m, s in pairs):
        for i, m, s in pairs:  # mixed feature settings: compared as simulated
            dist[i] = _steady_distance(m.shape, s.shape, cfg)
        return math.inf, dist
    a = np.fft.rfft(np.array([m.shape for _, m, _ in pairs]), axis=1)
    b = np.fft.rfft(np.array([s.shape for _, _, s in pairs]), axis=1)
    period = np.array([s.period_s for _, _, s in pairs])
    x = np.arange(a.shape[1])[None, None, :] / (period[None, :, None] * cutoffs_hz[:, None, None])
    bf = b[None] * _butterworth(x, cfg.sensor_order)  # (cutoffs, runs, harmonics)
    rms = np.sqrt(np.mean(np.fft.irfft(bf, n_points, axis=2) ** 2, axis=2))
    if cfg.shape_metric == "magnitude":
        ma = np.abs(a[None, :, 1:])
        mb = np.abs(bf[:, :, 1:]) / np.where(rms > 0, rms, np.inf)[..., None]
        raw = np.sqrt(np.sum((ma - mb) ** 2, axis=2) / np.sum(ma**2, axis=2))
        d = np.minimum(1.0, raw / cfg.magnitude_scale)
    else:
        cc = np.fft.irfft(a[None] * np.conj(bf), n_points, axis=2) / n_points
        best = np.max(cc, axis=2) / np.where(rms > 0, rms, np.inf)
        d = np.minimum(1.0, np.sqrt(np.maximum(0.0, 2.0 - 2.0 * best)) / cfg.shape_scale)
    j = int(np.argmin(d.mean(axis=1)))  # the first (flat) on ties
    dist[rows] = d[j]
    return float(cutoffs_hz[j]), dist


def _through_sensor(cfg: ResidualConfig, f0_hz: float | None) -> bool:
    """Whether simulated steady shapes are seen through a known or profiled sensor."""
    return f0_hz is not None and (
        cfg.sensor_cutoff_hz is not None or bool(cfg.sensor_cutoffs_harmonics)
    )


def _mean_shape(features: Sequence[RunFeatures]) -> RunFeatures:
    """One run's features with the period average and the period of ``features`` averaged
    (each shape is aligned at its largest drop; the mean is zero-mean, unit-RMS again)."""
    shape = np.mean([f.shape for f in features], axis=0)
    shape = shape - shape.mean()
    rms = float(np.sqrt(np.mean(shape**2)))
    return dataclasses.replace(
        features[0],
        shape=shape / rms if rms > 0 else np.empty(0),
        period_s=float(np.mean([f.period_s for f in features])),
    )


def _shape_column(
    measured: Sequence[RunFeatures],
    simulated: Sequence[RunFeatures | None],
    cfg: ResidualConfig,
    f0_hz: float | None,
) -> np.ndarray:
    """``steady_shape`` distances of runs (NaN where it does not apply)."""
    if _through_sensor(cfg, f0_hz):
        return sensor_shape_distances(measured, simulated, f0_hz, cfg)[1]
    return np.array(
        [
            math.nan if s is None else run_components(m, s, cfg)["steady_shape"]
            for m, s in zip(measured, simulated, strict=True)
        ]
    )


def component_matrix(
    measured: Sequence[RunFeatures],
    simulated: Sequence[RunFeatures | None],
    config: ResidualConfig | None = None,
    f0_hz: float | None = None,
    gestures: Sequence[Any] | None = None,
) -> np.ndarray:
    """Component distances, float (n_runs, len(COMPONENTS)); NaN where a component does not
    apply to a run; a failed simulation (None) scores 1 on every component.

    With ``f0_hz`` the simulated steady shapes are seen through the sensor of ``config``
    (:func:`sensor_shape_distances`); without it they are compared as simulated.
    ``gestures``: each run's group key (hashable; runs with equal keys have their steady
    shapes averaged, see ``ResidualConfig.shape_groups``); None compares every run alone."""
    out = np.ones((len(measured), len(COMPONENTS)))
    for i, (m, s) in enumerate(zip(measured, simulated, strict=True)):
        if s is not None:
            comp = run_components(m, s, config)
            out[i] = [comp[c] for c in COMPONENTS]
    cfg = config or ResidualConfig()
    j = COMPONENTS.index("steady_shape")
    failed = np.array([s is None for s in simulated], dtype=bool)
    if _through_sensor(cfg, f0_hz):
        shape = sensor_shape_distances(measured, simulated, f0_hz, cfg)[1]
    else:
        shape = np.where(failed, math.nan, out[:, j])
    if gestures is not None and cfg.shape_groups != "none":
        members: dict[Any, list[int]] = {}
        for i, key in enumerate(gestures):
            if math.isfinite(shape[i]):  # both in Helmholtz motion, shapes comparable
                members.setdefault(key, []).append(i)
        groups = [idx for idx in members.values() if len(idx) > 1]
        if groups:
            grouped = _shape_column(
                [_mean_shape([measured[i] for i in idx]) for idx in groups],
                [_mean_shape([simulated[i] for i in idx]) for idx in groups],  # type: ignore[misc]
                cfg,
                f0_hz,
            )
            for idx, d in zip(groups, grouped, strict=True):
                shape[idx] = d
    out[:, j] = np.where(failed, 1.0, shape)
    return out


def weight_vector(config: ResidualConfig | None = None) -> np.ndarray:
    """Component weights in :data:`COMPONENTS` order, normalised to sum 1."""
    cfg = config or ResidualConfig()
    w = np.array([float(cfg.weights.get(c, 0.0)) for c in COMPONENTS])
    return w / w.sum()


def run_losses(components: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-run combined loss: the weighted mean of the components that apply to the run
    (weights renormalised over them), float (n_runs,)."""
    c = np.asarray(components, dtype=np.float64)
    ok = np.isfinite(c)
    w = np.where(ok, weights[None, :], 0.0)
    total = w.sum(axis=1)
    num = np.where(ok, c, 0.0) @ weights
    return np.where(total > 0, num / np.where(total > 0, total, 1.0), 0.0)


def component_means(components: np.ndarray) -> dict[str, float]:
    """Mean of each component over the runs where it applies (NaN where it applies to none)."""
    c = np.asarray(components, dtype=np.float64)
    out = {}
    for j, name in enumerate(COMPONENTS):
        col = c[:, j][np.isfinite(c[:, j])]
        out[name] = float(col.mean()) if col.size else math.nan
    return out


@dataclass(frozen=True)
class TakeFloor:
    """What the recordings score against themselves: for every pair of takes of one gesture,
    one take scored against the other as a run is scored against its simulation (0..1, the
    diagnosis's metric).

    ``error``: the mean combined loss over the pairs; ``error_se`` its standard error, the
    pairs taken as independent (NaN for one pair); ``components``: each component's mean.
    Two takes differ by the recording chain's noise and hum, by the machine's force control
    and by the string's sensitive dependence, none of which a model can follow, so a model's
    error near ``error`` is about as good as these recordings can show."""

    error: float
    error_se: float
    pairs: int
    gestures: int
    components: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dataclasses.asdict(self)

    def excess(self, error_before: float, error_after: float) -> dict[str, float]:
        """The errors above the floor: ``excess_before``, ``excess_after`` and
        ``excess_ratio`` (after over before; NaN where the base model is not above the floor):
        the share of what a model could still explain that the chosen effect left."""
        before, after = error_before - self.error, error_after - self.error
        return {
            "excess_before": before,
            "excess_after": after,
            "excess_ratio": after / before if before > 0 else math.nan,
        }


def take_floor(
    measured: Sequence[RunFeatures],
    keys: Sequence[Any],
    config: ResidualConfig | None = None,
) -> TakeFloor | None:
    """The recordings' own floor (:class:`TakeFloor`) from the runs whose ``keys`` (the
    gestures' take keys, hashable) are equal; None where no gesture was recorded twice.

    Both sides are recordings, so neither is passed through the declared sensor and steady
    shapes are compared take by take (not averaged over the gesture's takes)."""
    members: dict[Any, list[int]] = {}
    for i, key in enumerate(keys):
        members.setdefault(key, []).append(i)
    groups = [idx for idx in members.values() if len(idx) > 1]
    pairs = [pair for idx in groups for pair in itertools.combinations(idx, 2)]
    if not pairs:
        return None
    comps = component_matrix(
        [measured[a] for a, _ in pairs], [measured[b] for _, b in pairs], config
    )
    losses = run_losses(comps, weight_vector(config))
    se = float(losses.std(ddof=1) / math.sqrt(losses.size)) if losses.size > 1 else math.nan
    return TakeFloor(
        error=float(losses.mean()),
        error_se=se,
        pairs=len(pairs),
        gestures=len(groups),
        components=component_means(comps),
    )
