"""Evaluating and calibrating models against a recorded session.

A *model* is a :class:`~playmap.config.SimConfig` with some parameters set from a vector
(:class:`ParamSpace`). :class:`Evaluator` simulates the session's gestures with it (in
parallel through :mod:`playmap.executor` when a client is given), extracts the residual
features (:mod:`playmap.diagnose.residual`) and caches them per vector and run, so the same
simulations serve several folds and stages.

:func:`calibrate_base` fits the base model's uncertain parameters before any effect is
blamed (physics.md §9: "a base model with wrong friction parameters looks like a missing
effect"). The residual landscape is rugged, so the fit is staged and global:

1. the first-slip features pin static friction: a coarse log grid over ``mu_s`` scored on the
   first-slip components alone;
2. differential evolution over (``mu_s`` near stage 1, ``mu_d / mu_s``, ``v0``) on the full,
   capped residual, started from the stage-1 point.

Z0 is not fitted: every feature is a ratio of bridge forces (gain-free), and the dynamics
depend on friction forces only through ``mu F_b / Z0``, so a Z0 error is absorbed exactly by
the friction coefficients (reported as effective values at the nominal Z0). The sensor's
offset, gain, delay and roll-off are handled by the features, not by parameters.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from playmap.config import GestureConfig, SimConfig, build
from playmap.diagnose.residual import (
    COMPONENTS,
    FeatureConfig,
    ResidualConfig,
    RunFeatures,
    component_matrix,
    extract_features,
    run_losses,
    weight_vector,
)

__all__ = [
    "BASE_SPACE",
    "RIGID_END_SPACE",
    "Calibration",
    "Evaluator",
    "GestureSpec",
    "Param",
    "ParamSpace",
    "base_space",
    "calibrate_base",
    "simulate_features",
    "string_fits",
    "through_sensor",
]


def _sig6(value: float) -> float:
    return float(f"{value:.6g}")


@dataclass(frozen=True)
class GestureSpec:
    """One recorded gesture to re-simulate (values from the manifest; SI units)."""

    force_n: float
    beta: float
    bow_speed_m_s: float
    accel_m_s2: float | None
    duration_s: float

    def take_key(self) -> tuple[float, float, float, float, float]:
        """The gesture, as runs that are takes of it share it: force, beta, bow speed and
        acceleration (-1 for a step start) to 6 significant digits, length to 10 ms (takes a
        trigger's jitter longer or shorter are still takes of one gesture)."""
        accel = -1.0 if self.accel_m_s2 is None else _sig6(self.accel_m_s2)
        return (
            _sig6(self.force_n),
            _sig6(self.beta),
            _sig6(self.bow_speed_m_s),
            accel,
            round(self.duration_s, 2),
        )

    def fold_key(self) -> tuple[float, float, float, float, float]:
        """:meth:`take_key` led by the acceleration (-1 for a step start), then the force:
        the order in which :func:`~playmap.diagnose.search.make_folds` deals the distinct
        gestures, so that every fold spans both the accelerations and the forces."""
        force, beta, speed, accel, duration = self.take_key()
        return (accel, force, beta, speed, duration)

    def group_key(self, grouping: str) -> tuple[float, ...] | None:
        """Key of the runs whose steady shapes are compared together
        (:attr:`~playmap.diagnose.residual.ResidualConfig.shape_groups`): ``"take"`` the
        :meth:`take_key`, ``"steady"`` what the steady state depends on (force, beta, bow
        speed), ``"none"`` None."""
        if grouping == "none":
            return None
        key = self.take_key()
        return key[:3] if grouping == "steady" else key

    def gesture(self) -> GestureConfig:
        """The gesture as a config section."""
        return GestureConfig(
            force_n=self.force_n,
            beta=self.beta,
            bow_speed_m_s=self.bow_speed_m_s,
            accel_m_s2=self.accel_m_s2,
            duration_s=self.duration_s,
        )


@dataclass(frozen=True)
class Param:
    """One fitted parameter: report ``name``, config ``path``, bounds, log scaling.

    ``relative_to``: the value is ``x * config[relative_to]`` (used for ``mu_d`` as a fraction
    of ``mu_s``, which keeps ``mu_d < mu_s`` for every vector). ``quantum``: optimiser
    coordinates are rounded to this step (0: continuous).
    """

    name: str
    path: str
    lo: float
    hi: float
    log: bool = False
    relative_to: str | None = None
    quantum: float = 0.0

    def bounds(self) -> tuple[float, float]:
        """Optimiser bounds (log10 of the value where ``log``)."""
        if self.log:
            return (math.log10(self.lo), math.log10(self.hi))
        return (self.lo, self.hi)

    def value(self, u: float) -> float:
        """Parameter value of optimiser coordinate ``u`` (rounded to ``quantum`` in that
        coordinate where set, so expensive model set-ups repeat and are cached)."""
        if self.quantum > 0:
            u = round(u / self.quantum) * self.quantum
        return float(10.0**u) if self.log else float(u)

    def coord(self, value: float) -> float:
        """Optimiser coordinate of a parameter value (clipped to the bounds)."""
        v = min(max(value, self.lo), self.hi)
        return math.log10(v) if self.log else v


@dataclass(frozen=True)
class ParamSpace:
    """A named set of parameters applied on top of a base config (``fixed`` paths too)."""

    name: str
    params: tuple[Param, ...]
    fixed: tuple[tuple[str, Any], ...] = ()

    def bounds(self) -> list[tuple[float, float]]:
        """Optimiser bounds."""
        return [p.bounds() for p in self.params]

    def values(self, u: Sequence[float]) -> dict[str, float]:
        """Parameter values by name for optimiser vector ``u``."""
        return {p.name: p.value(x) for p, x in zip(self.params, u, strict=True)}

    def config(self, base: SimConfig, u: Sequence[float]) -> SimConfig:
        """``base`` with the fixed settings and the parameters of ``u`` applied (validated)."""
        data = base.to_dict()
        for path, value in self.fixed:
            _set(data, path, value)
        for p, x in zip(self.params, u, strict=True):
            value = p.value(x)
            if p.relative_to is not None:
                value *= float(_get(data, p.relative_to))
            _set(data, p.path, value)
        return build(SimConfig, data)

    def coords(self, config: SimConfig) -> np.ndarray:
        """Optimiser vector that reproduces ``config``'s values (clipped to the bounds)."""
        out = []
        for p in self.params:
            value = float(config.get_path(p.path))
            if p.relative_to is not None:
                value /= float(config.get_path(p.relative_to))
            out.append(p.coord(value))
        return np.array(out)


def _set(data: dict[str, Any], path: str, value: Any) -> None:
    *parents, last = path.split(".")
    node = data
    for part in parents:
        node = node[part]
    node[last] = value


def _get(data: dict[str, Any], path: str) -> Any:
    node: Any = data
    for part in path.split("."):
        node = node[part]
    return node


#: The base model's uncertain parameters (hyperbolic friction law).
BASE_SPACE = ParamSpace(
    "base",
    (
        Param("mu_s", "friction.mu_s", 0.3, 2.5, log=True),
        Param("mu_d_over_mu_s", "friction.mu_d", 0.1, 0.9, relative_to="friction.mu_s"),
        Param("v0_m_s", "friction.v0_m_s", 0.02, 1.0, log=True),
    ),
    fixed=(("friction.law", "hyperbolic"),),
)

#: With ends rigid at DC (``string.rigid_at_dc``), how far they yield to a static force is
#: as uncertain as the friction (a body's stiffness is not in a session), so it is fitted too:
#: the corner below which their loss gives way to a static stiffness, a fraction of f0.
END_CORNER = Param("end_corner_f0", "string.dc_corner_f0", 0.1, 2.0, log=True)
#: and so is how the declared loss splits between bridge and nut: the force before the first
#: slip builds over many bow-bridge round trips, so the bridge's share sets when the first
#: slip comes (an independent simulator's string, bridge share about 0.77: first slips 6 %
#: early at the default 0.5, within 1-2 % at its own; docs/design/residual-metric.md).
BRIDGE_SHARE = Param("bridge_loss_share", "string.bridge_loss_share", 0.2, 0.9)
RIGID_END_SPACE = ParamSpace(
    "base",
    (*BASE_SPACE.params, END_CORNER, BRIDGE_SHARE),
    fixed=(("friction.law", "hyperbolic"),),
)


def base_space(config: SimConfig) -> ParamSpace:
    """The base model's uncertain parameters for ``config``: the friction's, and with ends
    rigid at DC their yield and the bridge's share of the loss."""
    return RIGID_END_SPACE if config.string.rigid_at_dc else BASE_SPACE


def string_fits(space: ParamSpace, config: SimConfig) -> dict[str, float]:
    """``config``'s values of the string parameters that ``space`` fits, by name (a refined
    calibration carries them in its config, not among its friction values)."""
    return {
        p.name: float(config.get_path(p.path)) for p in space.params if p.path.startswith("string.")
    }


# --------------------------------------------------------------------------------------------
# Simulating gestures: the task shipped to workers
# --------------------------------------------------------------------------------------------
#: A sensor's roll-off: ``(cutoff_hz, order)`` of a Butterworth low-pass.
SensorRolloff = tuple[float, int]


def through_sensor(
    force_n: np.ndarray, sample_rate_hz: float, sensor: SensorRolloff | None
) -> np.ndarray:
    """A simulated bridge force (N) as the declared ``sensor`` records it: the causal
    Butterworth low-pass of :func:`playmap.sensor.lowpass`; unchanged for None."""
    if sensor is None:
        return force_n
    from playmap.sensor import lowpass

    return lowpass(force_n, sample_rate_hz, sensor[0], order=sensor[1])


def simulate_features(
    task: tuple[
        Any,
        SimConfig,
        tuple[tuple[int, GestureSpec], ...],
        float,
        FeatureConfig,
        SensorRolloff | None,
    ],
) -> tuple[Any, list[tuple[int, RunFeatures | None]]]:
    """Simulate gestures with one config and extract their features (a worker task).

    Parameters
    ----------
    task : ``(key, config, ((run_index, gesture), ...), f0_hz, feature_config, sensor)``;
        ``sensor``: a :data:`SensorRolloff` or None. With one, each simulated bridge force
        passes through that causal low-pass (:func:`through_sensor`) before its features
        are taken, as the recording passed through the sensor.

    Returns
    -------
    ``(key, [(run_index, features or None), ...])``; None where the simulation failed
    (non-finite state or an invalid gesture for this model).
    """
    from playmap.errors import PlaymapError
    from playmap.simulate import simulate

    _memoize_dispersion()
    key, config, items, f0_hz, fcfg, sensor = task
    fcfg = dataclasses.replace(fcfg, remove_mains_hum=False)  # a simulation has no mains hum
    out: list[tuple[int, RunFeatures | None]] = []
    for index, spec in items:
        try:
            run = simulate(
                dataclasses.replace(config, gesture=spec.gesture()), record="bridge", copy=False
            )
            force = through_sensor(run.bridge_force_n, run.sample_rate_hz, sensor)
            feats: RunFeatures | None = extract_features(
                force, run.sample_rate_hz, f0_hz, spec.beta, spec.force_n, fcfg
            )
        except PlaymapError:
            feats = None
        out.append((index, feats))
    return key, out


def _memoize_dispersion() -> None:
    """Cache the stiff-string allpass design across the runs of one model.

    ``physics.string.design_dispersion`` is a pure function of four floats but takes about
    0.1-0.2 s (a least-squares fit); ``prepare`` calls it for every run, so without a cache a
    bending-stiffness model costs that per run. The cache returns the same immutable
    ``Dispersion``; it is a no-op once the owner caches the function itself.
    """
    import functools

    from playmap.physics import model

    fn = model.design_dispersion
    if not hasattr(fn, "cache_info"):
        model.design_dispersion = functools.lru_cache(maxsize=128)(fn)  # type: ignore[assignment]


def simulate_waveform(config: SimConfig, spec: GestureSpec) -> tuple[np.ndarray, float]:
    """Bridge force (N) and sample rate (Hz) of one gesture, for figures."""
    from playmap.simulate import simulate

    run = simulate(dataclasses.replace(config, gesture=spec.gesture()))
    return run.bridge_force_n, run.sample_rate_hz


class Evaluator:
    """Simulate, featurise and score models on a session's gestures, with a cache.

    Parameters
    ----------
    base : the base config (string and simulation settings of the session).
    gestures : the recorded gestures, in run order.
    measured : the recorded runs' features, in run order.
    f0_hz : nominal fundamental, Hz.
    features, residual : feature and residual settings. A known sensor
        (``residual.sensor_cutoff_hz``, ``sensor_order``) is applied to every simulated
        bridge force in the time domain, so every feature (the first slip's level and drop
        as much as the steady shape) sees it as the recording did; the steady shapes are
        then compared as they are. A profiled sensor (``sensor_cutoffs_harmonics``) stays a
        frequency-domain choice per model
        (:func:`~playmap.diagnose.residual.sensor_shape_distances`).
    client : a ``distributed.Client`` or None (serial, in this process).
    """

    def __init__(
        self,
        base: SimConfig,
        gestures: Sequence[GestureSpec],
        measured: Sequence[RunFeatures],
        f0_hz: float,
        *,
        features: FeatureConfig | None = None,
        residual: ResidualConfig | None = None,
        client: Any | None = None,
    ) -> None:
        self.base = base
        self.gestures = tuple(gestures)
        self.measured = tuple(measured)
        self.f0_hz = float(f0_hz)
        self.features = features or FeatureConfig()
        self.residual = residual or ResidualConfig()
        self.sensor: SensorRolloff | None = None
        #: the residual settings the components are computed with (a known sensor is in the
        #: simulated signals already)
        self._compare = self.residual
        if self.residual.sensor_cutoff_hz is not None:
            self.sensor = (float(self.residual.sensor_cutoff_hz), int(self.residual.sensor_order))
            self._compare = dataclasses.replace(self.residual, sensor_cutoff_hz=None)
        self.client = client
        self.weights = weight_vector(self.residual)
        self._cache: dict[tuple[Any, int], RunFeatures | None] = {}
        self.simulations = 0
        self.seconds = 0.0
        #: called with the number of run simulations each time some finish (progress bars)
        self.on_simulated: Callable[[int], None] | None = None

    @property
    def n_runs(self) -> int:
        """Number of runs in the session."""
        return len(self.gestures)

    # -- evaluation ----------------------------------------------------------------------
    def prefetch(self, models: Iterable[tuple[Any, SimConfig]], runs: Sequence[int]) -> None:
        """Simulate every ``(key, config)`` on ``runs`` that is not cached yet."""
        from playmap.executor import map_unordered

        tasks = []
        for key, config in models:
            todo = tuple((i, self.gestures[i]) for i in runs if (key, i) not in self._cache)
            if todo:
                tasks.append((key, config, todo, self.f0_hz, self.features, self.sensor))
        if not tasks:
            return
        t0 = time.perf_counter()
        if self.client is not None and len(tasks) > 1:
            # split so every worker gets work even for a single model
            results: Iterable[Any] = map_unordered(simulate_features, tasks, self.client)
        else:
            results = map(simulate_features, tasks)
        for key, items in results:
            for index, feats in items:
                self._cache[(key, index)] = feats
                self.simulations += 1
            if self.on_simulated is not None:
                self.on_simulated(len(items))
        self.seconds += time.perf_counter() - t0

    def components(self, key: Any, config: SimConfig, runs: Sequence[int]) -> np.ndarray:
        """Component distances, float (len(runs), len(COMPONENTS)), of one model."""
        self.prefetch([(key, config)], runs)
        sims = [self._cache[(key, i)] for i in runs]
        return component_matrix(
            [self.measured[i] for i in runs],
            sims,
            self._compare,
            self.f0_hz,
            self._group_keys(runs),
        )

    @property
    def take_clusters(self) -> np.ndarray:
        """An id per run, shared by the takes of one gesture (:meth:`GestureSpec.take_key`): their
        losses are not independent, so the bootstrap resamples them together."""
        keys = [g.take_key() for g in self.gestures]
        index = {k: i for i, k in enumerate(dict.fromkeys(keys))}
        return np.array([index[k] for k in keys], dtype=np.int64)

    def _group_keys(self, runs: Sequence[int]) -> list[Any] | None:
        grouping = self.residual.shape_groups
        if grouping == "none":
            return None
        return [self.gestures[i].group_key(grouping) for i in runs]

    def features_of(self, key: Any, config: SimConfig) -> list[RunFeatures | None]:
        """Simulated features of every run for one model."""
        runs = range(self.n_runs)
        self.prefetch([(key, config)], runs)
        return [self._cache[(key, i)] for i in runs]

    def losses(self, key: Any, config: SimConfig, runs: Sequence[int]) -> np.ndarray:
        """Per-run combined loss of one model on ``runs``."""
        return run_losses(self.components(key, config, runs), self.weights)

    @staticmethod
    def key_for(
        space: ParamSpace, base: SimConfig, u: Sequence[float], tag: str | None = None
    ) -> Any:
        """Cache key of the model ``space.config(base, u)``."""
        tag = base.sha256()[:16] if tag is None else tag
        return (space.name, tag, tuple(np.round(np.asarray(u, dtype=float), 10)))

    def space_objective(
        self,
        space: ParamSpace,
        base: SimConfig,
        runs: Sequence[int],
        component_weights: np.ndarray | None = None,
    ) -> tuple[Callable[[np.ndarray], float], Callable[[Any, Any], list[float]]]:
        """Objective ``f(u) -> mean loss on runs`` and a parallel map for scipy's optimisers.

        ``component_weights`` replaces the residual weights (staged fits score a subset).
        """
        w = (
            self.weights
            if component_weights is None
            else component_weights / np.sum(component_weights)
        )
        runs = tuple(runs)
        tag = base.sha256()[:16]

        def key_of(u: np.ndarray) -> Any:
            return self.key_for(space, base, u, tag)

        def config_of(u: np.ndarray) -> SimConfig | None:
            try:
                return space.config(base, u)
            except Exception:  # an invalid combination (validation) scores worst
                return None

        def objective(u: np.ndarray) -> float:
            config = config_of(u)
            if config is None:
                return 1.0
            comps = self.components(key_of(u), config, runs)
            return float(np.mean(run_losses(comps, w)))

        def mapper(func: Any, population: Any) -> list[float]:
            pop = [np.asarray(u, dtype=float) for u in population]
            models = [(key_of(u), c) for u in pop if (c := config_of(u)) is not None]
            self.prefetch(models, runs)
            return [float(func(u)) for u in pop]

        return objective, mapper


# --------------------------------------------------------------------------------------------
# Calibration
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_base`.

    Attributes
    ----------
    config : the calibrated base model.
    params : fitted values by name.
    error_nominal : session error of the nominal (uncalibrated) model.
    error : session error of the calibrated model (all runs, in-sample).
    evaluations : model evaluations used.
    stages : a line per stage (what was fitted, how, the error after it).
    """

    config: SimConfig
    params: dict[str, float]
    error_nominal: float
    error: float
    evaluations: int
    stages: list[str] = field(default_factory=list)


def differential_evolution(
    objective: Callable[[np.ndarray], float],
    mapper: Callable[[Any, Any], list[float]],
    bounds: Sequence[tuple[float, float]],
    *,
    x0: np.ndarray | None,
    seed: int,
    popsize: int,
    maxiter: int,
    init: np.ndarray | None = None,
) -> tuple[np.ndarray, float, int]:
    """scipy's differential evolution with a parallel population map; ``(x, f, nfev)``.

    ``init``: an explicit initial population (rows clipped to the bounds; ``x0`` is then
    ignored), else a Sobol or Latin-hypercube fill of the bounds with ``x0`` in it.
    """
    from scipy.optimize import differential_evolution as de

    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    if init is not None:
        init_arg: Any = np.clip(init, lo, hi)
        x0 = None
    else:
        init_arg = "sobol" if popsize * len(bounds) >= 8 else "latinhypercube"
        if x0 is not None:
            x0 = np.clip(x0, lo, hi)
    res = de(
        objective,
        bounds,
        x0=x0,
        seed=seed,
        popsize=popsize,
        maxiter=maxiter,
        tol=1e-3,
        mutation=(0.5, 1.0),
        recombination=0.7,
        init=init_arg,
        polish=False,
        updating="deferred",
        workers=mapper,
    )
    return np.asarray(res.x), float(res.fun), int(res.nfev)


def calibrate_base(
    evaluator: Evaluator,
    *,
    seed: int = 0,
    runs: Sequence[int] | None = None,
    space: ParamSpace = BASE_SPACE,
    grid_points: int = 9,
    popsize: int = 6,
    maxiter: int = 10,
) -> Calibration:
    """Fit the base model's friction parameters (staged, global; see the module docstring).

    Parameters
    ----------
    evaluator : the session's evaluator (its ``base`` is the nominal model).
    seed : seed of the differential evolution.
    runs : runs to fit on (default all).
    space : the parameters (default :data:`BASE_SPACE`: ``mu_s``, ``mu_d / mu_s``, ``v0``).
    grid_points, popsize, maxiter : budgets of stage 1 and stage 2.
    """
    runs = tuple(range(evaluator.n_runs)) if runs is None else tuple(runs)
    base = evaluator.base
    start = evaluator.simulations
    nominal = float(np.mean(evaluator.losses(("nominal",), base, runs)))
    u_nom = space.coords(base)
    stages = [f"nominal model: error {nominal:.4f}"]

    # stage 1: mu_s from the first-slip features (time and level) alone
    first = np.array(
        [1.0 if c in ("first_slip_time", "first_slip_level") else 0.0 for c in COMPONENTS]
    )
    obj1, map1 = evaluator.space_objective(space, base, runs, component_weights=first)
    p0 = space.params[0]
    grid = np.linspace(*p0.bounds(), grid_points)
    cand = [np.concatenate([[g], u_nom[1:]]) for g in grid]
    scores = map1(obj1, cand)
    u1 = cand[int(np.argmin(scores))]
    stages.append(
        f"stage 1: {p0.name} = {p0.value(u1[0]):.3g} from a {grid_points}-point grid "
        f"on the first-slip features (score {min(scores):.4f})"
    )

    # stage 2: all base parameters, full residual, global
    lo, hi = p0.bounds()
    step = (hi - lo) / (grid_points - 1)
    bounds = space.bounds()
    bounds[0] = (max(lo, u1[0] - 1.5 * step), min(hi, u1[0] + 1.5 * step))
    obj2, map2 = evaluator.space_objective(space, base, runs)
    x, f, _ = differential_evolution(
        obj2, map2, bounds, x0=u1, seed=seed, popsize=popsize, maxiter=maxiter
    )
    stages.append(
        "stage 2: differential evolution over "
        + ", ".join(p.name for p in space.params)
        + f": error {f:.4f}"
    )
    config = space.config(base, x)
    if f > nominal:  # a short search can end worse than it began: never calibrate away
        x, f, config = u_nom, nominal, base
        stages.append("the nominal model fits better than the search's best: kept")
    params = space.values(x)
    params["mu_d"] = params["mu_s"] * params["mu_d_over_mu_s"]
    return Calibration(
        config=config,
        params=params,
        error_nominal=nominal,
        error=f,
        evaluations=evaluator.simulations - start,
        stages=stages,
    )
