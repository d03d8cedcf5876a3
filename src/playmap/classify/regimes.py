"""Regime, pre-Helmholtz duration and scores from a list of slip times.

Both paths (bridge-force drops and the simulation's stick/slip state) reduce a run to its slip
times; one function, :func:`classify_slip_times`, judges those, so the two paths give one
answer whenever they see the same slips. Thresholds live in :class:`ClassifierConfig`.
See ``docs/design/classifier.md`` for the rules and their reasons.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from playmap.classify.slips import detect_drops, slips_from_stuck
from playmap.schema import MIN_SAMPLES_PER_PERIOD, Regime

if TYPE_CHECKING:  # pragma: no cover
    from playmap.simulate import Run

__all__ = [
    "Classification",
    "ClassifierConfig",
    "SlipPattern",
    "classify",
    "classify_run",
    "classify_slip_times",
    "classify_stick_slip",
    "find_pattern",
]


@dataclass(frozen=True, kw_only=True)
class ClassifierConfig:
    """Every threshold of the classifier, in physical scale where one exists.

    Periods are nominal periods ``T = 1/f0``; drop sizes are fractions of a reference drop.

    Attributes
    ----------
    steady_periods : N, the steady state is judged on the last N nominal periods (Woodhouse
        1993 used 5 of about 100; 10 gives a majority rule that survives one glitch).
    pattern_fraction : the share of the steady window's repeats that must fit the pattern
        (the "majority"): 0.7, so two or three glitches in ten periods do not make a run
        aperiodic.
    period_tolerance : a repeat fits when its length is within this fraction of the pattern's
        median length, and a slip interval counts as a Helmholtz period when within this
        fraction of the estimated period: 0.03 (physics.md §6: |x - 1| < 3%; a semitone band is
        +-2.9%).
    f0_search_tolerance : the true fundamental is looked for within this fraction of nominal:
        0.06, about a semitone (a string tuned a few per cent off the f0 it was declared with,
        or pitch-flattened near the maximum bow force, is still found, and
        ``f0_estimated_hz`` says where it is; at 0.03 a string 3 % flat read as raucous).
    max_slips_per_pattern, max_pattern_periods : the patterns looked for, m slips per p
        periods, m <= 12 (multiple slipping near the bridge reaches about 1/(3 beta) slips per
        period), p <= 3 (ALF at 2T, 3T).
    major_fraction : a major slip is at least half as strong as the strongest nearby; when
        the weak slips come and go, periodic major slips make multiple slipping (double_slip),
        not raucous motion, however few the weak ones: 0.5 (a weak secondary slip at the
        threshold is seen in some periods only, and periodic main slips are not aperiodic).
    min_final_helmholtz_periods : K, Helmholtz is "established" only if the final unbroken run
        of Helmholtz periods is at least K long (physics.md §6: K about 3-5): 5.
    drop_window_periods, drop_window_min_s : step-filter half-width when beta is unknown:
        the larger of T/32 and 0.1 ms (twice the 10-90% rise time of a 5 kHz second-order
        sensor roll-off, so the filter still sees the full drop).
    drop_window_beta : with beta known the half-width is ``drop_window_beta * beta * T``
        (at least ``drop_window_min_s``): 1.0. A boxcar one bow-bridge round trip long averages
        the Schelleng ripples (period beta T) out exactly, while a Helmholtz drop, which never
        takes longer than beta T, is still seen at full height.
    local_threshold : a drop is a slip when at least this fraction of the largest drop within
        ``local_window_periods`` either side: 0.15. After ripple removal (window beta T) and
        ramp removal (per-period median) a Helmholtz period has nothing else above a few per
        cent, while steady double-slip secondaries give 0.15-0.5 of the main drop.
        physics.md §6 suggests 0.3-0.5 of the Helmholtz drop for a fixed threshold; a local
        one must see weak secondary slips beside a strong main slip, and the first slips of an
        accelerating bow (drops grow with v_b), so it is lower. It equals
        ``min_slip_fraction`` on purpose (see ``docs/design/classifier.md``).
    local_window_periods : 1.0 (a period either side holds the main slip of the pattern).
    scale_quantile : the typical large drop (reported, and tested against the noise floor) is
        this quantile over nominal periods of each period's largest drop: 0.9.
    min_drop_snr : a slip must exceed this many standard deviations of the broadband noise
        at the step-filter output: 6 (pure-noise peaks reach about 3.5 over a 0.5 s record).
    min_drop_scale : and at least this fraction of the typical large drop: 0.03 (mains hum at
        a tenth of the signal RMS gives about 0.01 through the step filter; the first slips of
        an accelerating bow, at a tenth of the final bow speed, still pass).
    min_drop_ratio : when bow speed, beta and Z0 are given, a record whose typical large drop
        is below this fraction of the Helmholtz drop 2 Z0 v_b / beta has no slips (the string
        barely moves): 0.02 (a x10 gain error on a double-slip drop of half the Helmholtz
        value still passes, with a factor 2.5 spare). Individual slips are judged relative to
        the record only, so the gain never moves them.
    min_slip_periods : stick/slip path: slips shorter than this are flicker: 0.005.
    min_slip_fraction : stick/slip path: slips that slide less than this fraction of the
        distance slid by the strongest slip within ``local_window_periods`` either side are
        partial slips and not counted: 0.15, the bridge path's ``local_threshold``. The
        bridge-force drop of a slip over the main drop follows its slid distance over the main
        slip's, so one fraction makes both paths count the same slips. Without the sliding
        speed the slip duration stands in for the distance.
    subharmonic_margin : a slip pattern over p > 1 periods with 2 or more slips per period
        (on average) is multiple slipping, not a subharmonic, when the signal repeats after
        one period nearly as well as after p (its correlation at one period at most this much
        lower): 0.05. A disturbance near a subharmonic of f0 (50 Hz mains hum is 0.34 f0 of a
        cello D) jitters weak slips' times with a p-period cycle, while the string's own
        motion keeps the one-period repeat; a real period doubling or tripling changes the
        waveform from period to period far more.
    min_stick_periods : stick/slip path: sticks shorter than this inside a slip do not split
        it: 0.005 (one or two samples: flicker of the friction solve). With beta given, slips
        starting within the step window (beta T) of the previous one are also one slip (a
        fragmented flyback, one corner at the bridge).
    """

    steady_periods: int = 10
    pattern_fraction: float = 0.7
    period_tolerance: float = 0.03
    f0_search_tolerance: float = 0.06
    max_slips_per_pattern: int = 12
    max_pattern_periods: int = 3
    min_final_helmholtz_periods: int = 5
    major_fraction: float = 0.5
    drop_window_periods: float = 1.0 / 32.0
    drop_window_min_s: float = 1e-4
    drop_window_beta: float = 1.0
    local_threshold: float = 0.15
    local_window_periods: float = 1.0
    scale_quantile: float = 0.9
    min_drop_snr: float = 6.0
    min_drop_scale: float = 0.03
    min_drop_ratio: float = 0.02
    min_slip_periods: float = 0.005
    min_slip_fraction: float = 0.15
    min_stick_periods: float = 0.005
    subharmonic_margin: float = 0.05

    def __post_init__(self) -> None:
        counts = {
            "steady_periods": 2,
            "min_final_helmholtz_periods": 1,
            "max_slips_per_pattern": 1,
            "max_pattern_periods": 1,
        }
        for name, least in counts.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
            object.__setattr__(self, name, int(value))  # np.int64(10) is an integer too
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in counts:
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"{f.name} must be a number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        fractions = (
            "pattern_fraction",
            "scale_quantile",
            "local_threshold",
            "period_tolerance",
            "f0_search_tolerance",
            "major_fraction",
            "min_slip_fraction",
        )
        for name in fractions:
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        positive = (
            "drop_window_periods",
            "drop_window_min_s",
            "drop_window_beta",
            "local_window_periods",
            "min_drop_snr",
            "min_slip_periods",
            "min_stick_periods",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("min_drop_scale", "min_drop_ratio", "subharmonic_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class Classification:
    """The judgement of one run (see ``docs/design/interfaces.md``).

    Attributes
    ----------
    regime : steady-state regime.
    slips_per_period : mean slips per nominal period in the steady state.
    pre_helmholtz_periods : nominal periods from the first slip to the start of the final
        unbroken run of Helmholtz periods; NaN unless the run ends in Helmholtz motion.
    pre_helmholtz_s : the same in seconds.
    first_slip_s : time of the first slip from the start of the signal, s; NaN if no slip.
    periodicity : correlation (0..1) of the steady signal with itself one pattern period
        earlier.
    f0_estimated_hz : fundamental from the slip intervals, Hz; NaN where not periodic.
    slip_drop_ratio : median steady drop over 2 Z0 v_b / beta; NaN when unknown.
    """

    regime: Regime
    slips_per_period: float
    pre_helmholtz_periods: float
    pre_helmholtz_s: float
    first_slip_s: float
    periodicity: float
    f0_estimated_hz: float
    slip_drop_ratio: float

    def as_dict(self) -> dict[str, float | int]:
        """Values keyed by ``schema.VARIABLES`` names."""
        return {
            "regime": int(self.regime),
            "pre_helmholtz_periods": float(self.pre_helmholtz_periods),
            "pre_helmholtz_s": float(self.pre_helmholtz_s),
            "slips_per_period": float(self.slips_per_period),
            "first_slip_s": float(self.first_slip_s),
            "periodicity": float(self.periodicity),
            "f0_estimated": float(self.f0_estimated_hz),
            "slip_drop_ratio": float(self.slip_drop_ratio),
        }


@dataclass(frozen=True)
class SlipPattern:
    """A periodic slip pattern: ``slips`` slips every ``periods`` periods of ``period_s``."""

    slips: int
    periods: int
    period_s: float


def find_pattern(slip_s: np.ndarray, f0_hz: float, config: ClassifierConfig) -> SlipPattern | None:
    """The simplest periodic pattern of the slip times, or None if they are aperiodic.

    For m = 1, 2, ... slips per repeat, the repeat lengths ``t[k+m] - t[k]`` must have a median
    within ``f0_search_tolerance`` of p nominal periods (p = 1..max_pattern_periods), and at
    least ``pattern_fraction`` of them must lie within ``period_tolerance`` of that median.
    """
    from playmap.classify.pattern_kernels import slip_pattern

    m, p, period_s = slip_pattern(
        np.ascontiguousarray(slip_s, dtype=np.float64),
        1.0 / f0_hz,
        config.max_slips_per_pattern,
        config.max_pattern_periods,
        config.f0_search_tolerance,
        config.period_tolerance,
        config.pattern_fraction,
    )
    return SlipPattern(m, p, period_s) if m else None


def periodicity_score(
    x: np.ndarray, sample_rate_hz: float, period_s: float, steady_periods: int
) -> float:
    """Best correlation (clipped to 0..1) of the last ``steady_periods`` periods of ``x`` with
    the same stretch one ``period_s`` earlier (lags rounded, +-1 sample searched)."""
    from playmap.classify.pattern_kernels import correlation

    lag = int(round(period_s * sample_rate_hz))
    length = int(round(steady_periods * period_s * sample_rate_hz))
    xc = np.ascontiguousarray(x, dtype=np.float64)
    best = max(correlation(xc, lag + j, length) for j in (-1, 0, 1))
    return float(min(max(best, 0.0), 1.0)) if math.isfinite(best) else math.nan


@dataclass(frozen=True)
class _SlipJudgement:
    regime: Regime
    slips_per_period: float
    pre_helmholtz_periods: float
    pre_helmholtz_s: float
    first_slip_s: float
    f0_estimated_hz: float
    pattern_period_s: float
    steady: np.ndarray  # mask of slips in the steady window


def classify_slip_times(
    slip_s: np.ndarray,
    duration_s: float,
    f0_hz: float,
    config: ClassifierConfig,
    relative: np.ndarray | None = None,
) -> _SlipJudgement:
    """Regime and pre-Helmholtz duration from slip times alone (shared by both paths).

    Parameters
    ----------
    slip_s : slip times, s, increasing.
    duration_s : length of the record, s (the steady window is its last N periods).
    f0_hz : nominal fundamental, Hz.
    relative : each slip's strength over the strongest nearby (1 for the main slips); with it,
        a steady window whose weak slips come and go is judged on its major slips
        (``relative >= major_fraction``) before being called aperiodic: periodic major slips
        with weak ones between them are multiple slipping.
    """
    t = np.asarray(slip_s, dtype=np.float64)
    nan = math.nan
    period_nom_s = 1.0 / f0_hz
    window_start_s = duration_s - config.steady_periods * period_nom_s
    steady = t >= window_start_s
    first = float(t[0]) if t.size else nan
    n_steady = int(steady.sum())
    rate = n_steady / config.steady_periods
    if n_steady < 2:
        return _SlipJudgement(
            Regime.no_stick_slip, rate, nan, nan, first, nan, period_nom_s, steady
        )
    # the steady window's slips plus the one before it, so the first repeat is complete
    k0 = max(0, int(np.argmax(steady)) - 1)
    pattern = find_pattern(t[k0:], f0_hz, config)
    multiple = False
    if pattern is None and relative is not None:
        major = np.asarray(relative)[k0:] >= config.major_fraction
        pattern = find_pattern(t[k0:][major], f0_hz, config)
        # main slips periodic at one period with weak slips coming and going: multiple
        # slipping (secondary slips near the threshold are seen in some periods only). Main
        # slips periodic over p > 1 periods make it only if the weak ones add at least half a
        # slip per period; else the motion is not periodic enough to call.
        multiple = pattern is not None and (
            pattern.periods == 1
            or pattern.slips > pattern.periods
            or rate >= pattern.slips / pattern.periods + 0.5
        )
        if not multiple:
            pattern = None
    if pattern is None:
        return _SlipJudgement(Regime.raucous, rate, nan, nan, first, nan, period_nom_s, steady)
    spp = rate if multiple else pattern.slips / pattern.periods
    f0_est = 1.0 / pattern.period_s
    pattern_period_s = pattern.periods * pattern.period_s
    if pattern.periods > 1:
        regime = Regime.subharmonic
    elif pattern.slips > 1 or multiple:
        regime = Regime.double_slip
    else:
        regime = Regime.helmholtz
    pre_periods = pre_s = nan
    if regime is Regime.helmholtz:
        intervals = np.diff(t)
        is_h = np.abs(intervals / pattern.period_s - 1.0) <= config.period_tolerance
        broken = np.flatnonzero(~is_h)
        start = int(broken[-1]) + 1 if broken.size else 0  # slip index where the run starts
        if intervals.size - start >= config.min_final_helmholtz_periods:
            pre_s = float(t[start] - t[0])
            pre_periods = pre_s * f0_hz
    return _SlipJudgement(regime, spp, pre_periods, pre_s, first, f0_est, pattern_period_s, steady)


def _judged_periodicity(
    judged: _SlipJudgement, signal: np.ndarray, sample_rate_hz: float, config: ClassifierConfig
) -> tuple[_SlipJudgement, float]:
    """The judgement and its periodicity score (``signal`` against itself one pattern period
    earlier).

    A subharmonic slip pattern of at least 2 slips per period is relabelled double slip, with
    a one-period pattern, when ``signal`` repeats after one period within
    ``config.subharmonic_margin`` of how well it repeats after the pattern's p periods. The
    count need not be whole: main slips that repeat every period, with a secondary slip that
    splits in two in some periods, fit 5 slips in 2 periods, but the motion does not repeat
    only every second period."""
    whole = periodicity_score(
        signal, sample_rate_hz, judged.pattern_period_s, config.steady_periods
    )
    if judged.regime is not Regime.subharmonic or not math.isfinite(judged.f0_estimated_hz):
        return judged, whole
    if judged.slips_per_period < 2.0:
        return judged, whole
    period_s = 1.0 / judged.f0_estimated_hz
    one = periodicity_score(signal, sample_rate_hz, period_s, config.steady_periods)
    if not (one >= whole - config.subharmonic_margin):
        return judged, whole
    return dataclasses.replace(judged, regime=Regime.double_slip, pattern_period_s=period_s), one


def drop_window_s(f0_hz: float, beta: float | None, config: ClassifierConfig) -> float:
    """Step-filter half-width, s: ``drop_window_beta * beta / f0`` with beta known, else
    ``drop_window_periods / f0``; never below ``drop_window_min_s``."""
    if beta is not None and 0.0 < beta < 0.5:
        w_s = config.drop_window_beta * beta / f0_hz
    else:
        w_s = config.drop_window_periods / f0_hz
    return max(w_s, config.drop_window_min_s)


def _check_resolution(sample_rate_hz: float, f0_hz: float) -> None:
    for name, value in (("sample_rate_hz", sample_rate_hz), ("f0_hz", f0_hz)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if sample_rate_hz / f0_hz < MIN_SAMPLES_PER_PERIOD:
        raise ValueError(
            f"sample rate {sample_rate_hz:g} Hz and f0 {f0_hz:g} Hz: a period must span at "
            f"least {MIN_SAMPLES_PER_PERIOD} samples"
        )


def _check_record(x: np.ndarray, name: str) -> None:
    if x.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {x.shape}")


def _check_length(n: int, sample_rate_hz: float, f0_hz: float, config: ClassifierConfig) -> None:
    """A record shorter than the steady window cannot be judged (it would read as no slips)."""
    periods = n / sample_rate_hz * f0_hz
    if periods < config.steady_periods:
        raise ValueError(
            f"the record lasts {n / sample_rate_hz * 1e3:.3g} ms, {periods:.3g} periods of "
            f"f0 = {f0_hz:g} Hz; the steady state is judged on the last "
            f"{config.steady_periods}, so at least {config.steady_periods / f0_hz * 1e3:.3g} ms "
            "is needed"
        )


def _check_gesture(
    beta: float | None, bow_speed_m_s: float | None = None, z0_kg_s: float | None = None
) -> None:
    if beta is not None and not (math.isfinite(beta) and 0.0 < beta < 0.5):
        raise ValueError(f"beta must be 0 < beta < 0.5, got {beta!r}")
    for name, value in (("bow_speed_m_s", bow_speed_m_s), ("z0_kg_s", z0_kg_s)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def classify(
    bridge_force: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    *,
    bow_speed_m_s: float | None = None,
    beta: float | None = None,
    z0_kg_s: float | None = None,
    config: ClassifierConfig | None = None,
) -> Classification:
    """Classify a run from its bridge force alone.

    Parameters
    ----------
    bridge_force : float (n,), bridge force in any units (gain, sign, DC unknown).
    sample_rate_hz : sample rate, Hz.
    f0_hz : nominal fundamental, Hz (the true one may differ by a few per cent).
    bow_speed_m_s, beta, z0_kg_s : steady bow speed (m/s), bow position and string impedance
        (kg/s); with all three the drop is reported relative to 2 Z0 v_b / beta (in newtons:
        the signal is then taken to be in newtons). Give ``beta`` whenever it is known: it sets
        the step filter's window, and without it the fallback (T/32) lets the Schelleng ripples
        of a Helmholtz waveform count as slips (simulated Helmholtz runs at beta 0.09-0.15 are
        then called double slip; December 21 probe).
    config : thresholds; default :class:`ClassifierConfig`.

    Raises
    ------
    ValueError
        If ``bridge_force`` is not 1-D or holds NaN or infinite samples, a rate or a gesture
        value is out of range, a period of ``f0_hz`` spans fewer samples than
        :data:`playmap.schema.MIN_SAMPLES_PER_PERIOD`, or the record is shorter than the
        steady window (``config.steady_periods`` periods of ``f0_hz``).
    """
    _check_resolution(sample_rate_hz, f0_hz)
    _check_gesture(beta, bow_speed_m_s, z0_kg_s)
    x = np.asarray(bridge_force, dtype=np.float64)
    _check_record(x, "bridge_force")
    _check_length(x.size, sample_rate_hz, f0_hz, ClassifierConfig() if config is None else config)
    bad = ~np.isfinite(x)
    if bad.any():  # a sensor dropout must not read as a regime
        raise ValueError(
            f"bridge_force has {int(bad.sum())} NaN or infinite samples (first at sample "
            f"{int(np.argmax(bad))})"
        )
    return _classify_bridge(x, sample_rate_hz, f0_hz, bow_speed_m_s, beta, z0_kg_s, config)


def _classify_bridge(
    x: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    bow_speed_m_s: float | None,
    beta: float | None,
    z0_kg_s: float | None,
    config: ClassifierConfig | None,
) -> Classification:
    """:func:`classify` of a checked float64 record."""
    cfg = ClassifierConfig() if config is None else config
    helmholtz_drop = math.nan
    if bow_speed_m_s is not None and beta is not None and z0_kg_s is not None:
        helmholtz_drop = 2.0 * z0_kg_s * bow_speed_m_s / beta
    floor = cfg.min_drop_ratio * helmholtz_drop if math.isfinite(helmholtz_drop) else None
    det = detect_drops(
        x,
        sample_rate_hz,
        f0_hz,
        window_s=drop_window_s(f0_hz, beta, cfg),
        local_threshold=cfg.local_threshold,
        local_window_periods=cfg.local_window_periods,
        scale_quantile=cfg.scale_quantile,
        min_drop_snr=cfg.min_drop_snr,
        min_drop_scale=cfg.min_drop_scale,
        absolute_floor=floor,
    )
    judged = classify_slip_times(
        det.slip_s, x.size / sample_rate_hz, f0_hz, cfg, relative=det.relative
    )
    if judged.steady.any() and math.isfinite(helmholtz_drop):
        from playmap.classify.drop_filter import median_inplace  # np.median's value

        # the detector keeps no NaN drop; the mask's copy may be reordered
        drop_ratio = float(median_inplace(det.drop[judged.steady])) / helmholtz_drop
    else:
        drop_ratio = math.nan
    judged, periodicity = _judged_periodicity(judged, det.drop_signal, sample_rate_hz, cfg)
    return _assemble(judged, periodicity, drop_ratio)


def classify_stick_slip(
    stuck: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    *,
    slip_speed_m_s: np.ndarray | None = None,
    beta: float | None = None,
    config: ClassifierConfig | None = None,
) -> Classification:
    """Classify a simulated run from its stick/slip state (the ground truth path).

    Parameters
    ----------
    stuck : bool (n,), True while the string sticks to the bow.
    sample_rate_hz, f0_hz : sample rate and nominal fundamental, Hz.
    slip_speed_m_s : float (n,), optional bow speed minus string speed at the bow, m/s;
        with it partial slips are judged by depth, else by duration (see
        :func:`~playmap.classify.slips.slips_from_stuck`).
    beta : bow position; with it, slips starting within the bridge path's step window
        (``drop_window_beta * beta`` periods) of the previous one are one fragmented flyback.
    config : thresholds; default :class:`ClassifierConfig`.

    The periodicity score is that of the stick/slip state (as 0/1); the drop ratio is NaN.
    ValueError for a record that is not 1-D or shorter than the steady window, a
    ``slip_speed_m_s`` of another length, or a rate or ``beta`` out of range.
    """
    _check_resolution(sample_rate_hz, f0_hz)
    _check_gesture(beta)
    cfg = ClassifierConfig() if config is None else config
    st = np.asarray(stuck, dtype=bool)
    _check_record(st, "stuck")
    _check_length(st.size, sample_rate_hz, f0_hz, cfg)
    if slip_speed_m_s is not None and np.shape(slip_speed_m_s) != st.shape:
        raise ValueError(
            f"slip_speed_m_s must have the shape of stuck {st.shape}, "
            f"got {np.shape(slip_speed_m_s)}"
        )
    slips = slips_from_stuck(
        st,
        sample_rate_hz,
        f0_hz,
        min_slip_periods=cfg.min_slip_periods,
        min_stick_periods=cfg.min_stick_periods,
        min_slip_fraction=cfg.min_slip_fraction,
        local_window_periods=cfg.local_window_periods,
        slip_speed_m_s=slip_speed_m_s,
        merge_periods=drop_window_s(f0_hz, beta, cfg) * f0_hz if beta is not None else 0.0,
    )
    judged = classify_slip_times(
        slips.slip_s, st.size / sample_rate_hz, f0_hz, cfg, relative=slips.relative
    )
    judged, periodicity = _judged_periodicity(judged, st.astype(np.float64), sample_rate_hz, cfg)
    return _assemble(judged, periodicity, math.nan)


def classify_run(
    run: Run, *, from_bridge_force: bool = True, config: ClassifierConfig | None = None
) -> Classification:
    """Classify a simulated :class:`~playmap.simulate.Run`.

    ``from_bridge_force=True`` judges ``run.bridge_force_n`` (as a measurement would be
    judged); False uses the stick/slip state (ground truth, faster). Raises TypeError for
    anything that is no run (an array: :func:`classify` takes one).
    """
    if not (hasattr(run, "bridge_force_n") and hasattr(run, "config")):
        raise TypeError(
            "classify_run() takes a Run from simulate(); got "
            f"{type(run).__name__} (classify(bridge_force, sample_rate_hz, f0_hz) takes an array)"
        )
    n = int(getattr(run, "n_samples", len(run.bridge_force_n)))
    if not from_bridge_force:
        if len(run.stuck) < n:
            raise ValueError(
                "the run holds no stick/slip state (simulated with record='bridge'): "
                "simulate with record='all', or classify from the bridge force"
            )
        return classify_stick_slip(
            run.stuck[:n],
            run.sample_rate_hz,
            run.f0_hz,
            slip_speed_m_s=run.bow_speed_m_s[:n] - run.bow_velocity_m_s[:n],
            beta=run.config.gesture.beta,
            config=config,
        )
    gesture: Any = run.config.gesture
    # a simulated record is finite (the kernel checks), 1-D and of a validated config
    return _classify_bridge(
        np.asarray(run.bridge_force_n[:n], dtype=np.float64),
        run.sample_rate_hz,
        run.f0_hz,
        gesture.bow_speed_m_s,
        gesture.beta,
        run.z0_kg_s,
        config,
    )


def _assemble(judged: _SlipJudgement, periodicity: float, drop_ratio: float) -> Classification:
    return Classification(
        regime=judged.regime,
        slips_per_period=float(judged.slips_per_period),
        pre_helmholtz_periods=judged.pre_helmholtz_periods,
        pre_helmholtz_s=judged.pre_helmholtz_s,
        first_slip_s=judged.first_slip_s,
        periodicity=periodicity,
        f0_estimated_hz=judged.f0_estimated_hz,
        slip_drop_ratio=drop_ratio,
    )
