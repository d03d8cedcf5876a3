"""Trying each candidate effect, scored on runs it was not fitted to, and deciding.

For every candidate effect (the fixed names of ``shared/spec/cli.md``) its few, bounded
parameters are fitted *together with* the base friction parameters (in a window around the
calibration every candidate shares) by differential evolution on the training runs of each
fold, and scored on the held-out runs (k-fold cross-validation over runs, folds spread over
force and acceleration). Extra parameters therefore cannot win by fitting noise: only what
predicts runs the fit did not see counts.

The decision compares each candidate's held-out error with the calibrated base model's error
on the same runs. The improvement must exceed the spread expected from noise and sensitive
dependence, estimated two ways: a bootstrap over runs of the per-run improvement (its standard
error), and re-simulations of the base model with tiny parameter perturbations (how much the
error moves when nothing physical changes). Otherwise the answer is ``none``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from playmap.config import SimConfig, ThermalEffect, TorsionEffect
from playmap.diagnose.calibrate import (
    Calibration,
    Evaluator,
    Param,
    ParamSpace,
    differential_evolution,
)
from playmap.diagnose.residual import COMPONENTS, run_losses

__all__ = [
    "CANDIDATES",
    "Candidate",
    "CandidateResult",
    "Decision",
    "NoiseSpread",
    "candidate_space",
    "decide",
    "estimate_noise",
    "make_folds",
    "refine_calibration",
    "try_candidate",
]


@dataclass(frozen=True)
class Candidate:
    """A candidate effect: its parameters (few, bounded), their "hardly there" values, and
    which base parameters it trades against (physics.md §9).

    ``trades_static``: the effect changes the friction level at the first slip (contact
    growth), so the calibration will have moved ``mu_s`` to mimic it and the joint fit lets
    ``mu_s`` fall to a 2.5th of the calibrated value (else within x/÷ 1.25).
    ``trades_dynamic``: the effect changes the sliding friction (thermal softening; contact
    growth, whose lower ``mu_s`` needs a larger ``mu_d/mu_s``), so ``mu_d/mu_s`` is refitted
    over its whole range and ``v0`` within x/÷ 3 (else +-0.15 and x/÷ 1.6).
    """

    name: str
    params: tuple[Param, ...]
    weak: tuple[float, ...]
    signature: str
    trades_static: bool = False
    trades_dynamic: bool = False


#: The thermal effect's own defaults (a nominal-contact temperature with memory, config.py):
#: the fitted range is set around them, so the bounds follow the model (cooling time from a
#: tenth to 10 times the default, i.e. memory from under a tenth of a period to several
#: periods; heat capacity from a tenth to 30 times the default).
_THERMAL = ThermalEffect()
#: The torsion effect's defaults: its speed ratio starts the fit (the weak end is Z_t large).
_TORSION = TorsionEffect()

#: The base model refitted like a candidate (no effect): the fair comparison for every one.
BASE_CANDIDATE = Candidate("none", (), (), "the base model alone")

#: The candidate effects of ``shared/spec/cli.md`` with bounded parameters (physics.md §9).
CANDIDATES: tuple[Candidate, ...] = (
    Candidate(
        "torsion",
        (
            Param("impedance_ratio", "effects.torsion.impedance_ratio", 1.5, 20.0, log=True),
            Param("q", "effects.torsion.q", 10.0, 200.0, log=True),
            # c_t / c is known only roughly (physics.md §3: 5.2, 5.55, 6.2 reported), and the
            # steady shape depends on it sharply: with it fixed, a damped hair spring imitated
            # torsion better than torsion at the wrong ratio (docs/design/residual-metric.md)
            Param("speed_ratio", "effects.torsion.speed_ratio", 4.0, 7.0, log=True),
        ),
        (20.0, 45.0, _TORSION.speed_ratio),
        "first slip later; quickly decaying structure after each slip",
    ),
    Candidate(
        "thermal",
        (
            Param(
                "cooling_time_s",
                "effects.thermal.cooling_time_s",
                _THERMAL.cooling_time_s / 10.0,
                _THERMAL.cooling_time_s * 10.0,
                log=True,
            ),
            Param(
                "heat_capacity_j_k_per_n",
                "effects.thermal.heat_capacity_j_k_per_n",
                _THERMAL.heat_capacity_j_k_per_n / 10.0,
                _THERMAL.heat_capacity_j_k_per_n * 30.0,
                log=True,
            ),
        ),
        (_THERMAL.cooling_time_s, _THERMAL.heat_capacity_j_k_per_n * 30.0),
        "a cold first slip, hotter and weaker slips once the contact has warmed; slip phase "
        "and Helmholtz corner change shape; nothing before the first slip",
        trades_dynamic=True,
    ),
    Candidate(
        "contact_growth",
        (
            Param("growth", "effects.contact_growth.growth", 0.0, 1.0),
            Param(
                "time_constant_s", "effects.contact_growth.time_constant_s", 1e-4, 1e-2, log=True
            ),
        ),
        (0.0, 1e-3),
        "friction level at the first slip raised, rising with the sticking time",
        trades_static=True,
        trades_dynamic=True,
    ),
    Candidate(
        "bow_hair_compliance",
        (
            Param("stiffness_n_m", "effects.bow_hair_compliance.stiffness_n_m", 5e3, 5e5, log=True),
            Param("damping_kg_s", "effects.bow_hair_compliance.damping_kg_s", 1.0, 30.0, log=True),
        ),
        (5e5, 30.0),
        "force build-up softened; slip rounded",
    ),
    Candidate(
        "bending_stiffness",
        (
            Param(
                "inharmonicity",
                "effects.bending_stiffness.inharmonicity",
                1e-6,
                5e-4,
                log=True,
                quantum=1.0 / 40.0,
            ),
        ),
        (1e-6,),
        "partials sharpened; Helmholtz corner dispersed",
    ),
)


def candidate_space(candidate: Candidate, calibration: Calibration) -> ParamSpace:
    """The joint space: the effect's parameters plus the base friction parameters, in windows
    around the shared calibration that follow what the effect trades against (see
    :class:`Candidate`): the calibration will have bent exactly those base parameters to
    mimic the missing effect, and the effect's true partner values may lie far away.
    """
    p = calibration.params
    mu_s, ratio, v0 = p["mu_s"], p["mu_d_over_mu_s"], p["v0_m_s"]
    mu_lo = mu_s / (2.5 if candidate.trades_static else 1.25)
    if candidate.trades_dynamic:
        r_lo, r_hi, v_factor = 0.1, 0.9, 3.0
    else:
        r_lo, r_hi, v_factor = max(0.1, ratio - 0.15), min(0.9, ratio + 0.15), 1.6
    base = (
        Param("mu_s", "friction.mu_s", mu_lo, mu_s * 1.25, log=True),
        Param("mu_d_over_mu_s", "friction.mu_d", r_lo, r_hi, relative_to="friction.mu_s"),
        Param(
            "v0_m_s",
            "friction.v0_m_s",
            max(0.02, v0 / v_factor),
            min(1.0, v0 * v_factor),
            log=True,
        ),
    )
    fixed: tuple[tuple[str, object], ...] = (("friction.law", "hyperbolic"),)
    if candidate.params:
        fixed += ((f"effects.{candidate.name}.enabled", True),)
    return ParamSpace(candidate.name, candidate.params + base, fixed=fixed)


def make_folds(gestures: Sequence[tuple[float, ...]], n_folds: int, seed: int) -> list[np.ndarray]:
    """Split runs into folds that each span the session: the distinct gestures, sorted, are
    dealt round-robin from a seeded random start, and every take of a gesture (runs with
    equal tuples) goes to its fold, so no take is scored by a model fitted on its twin.
    ``gestures``: ``(accel or -1, force, ...)`` per run."""
    n = len(gestures)
    distinct = sorted(set(gestures))
    if len(distinct) < 2:  # one gesture only: its takes are all there is to hold out
        gestures = [(*g, i) for i, g in enumerate(gestures)]
        distinct = sorted(gestures)
    k = max(2, min(n_folds, len(distinct)))
    offset = int(np.random.default_rng(seed).integers(k))
    fold_of_gesture = {g: (rank + offset) % k for rank, g in enumerate(distinct)}
    fold_of = np.array([fold_of_gesture[g] for g in gestures], dtype=int).reshape(n)
    return [np.flatnonzero(fold_of == f) for f in range(k)]


def initial_population(
    candidate: Candidate,
    space: ParamSpace,
    x0: np.ndarray,
    popsize: int,
    seed: int,
    extra_bases: Sequence[np.ndarray] = (),
) -> np.ndarray:
    """A population that explores the effect and stays near the calibration.

    The rugged landscape punishes a uniform fill of the joint box: almost every random base
    vector is far worse than the calibration, so a short run never leaves ``x0``. Instead:
    ``x0`` (effect hardly there, calibrated base); a grid over the effect's parameters with
    the calibrated base (6 points in 1-D, 3 x 3 in 2-D); the same grid points again, half
    with the base perturbed (``mu_s`` +-8 %, ``mu_d/mu_s`` +-0.15, ``v0`` x/÷ 1.5) and half
    with the base drawn anywhere in its window; the grid again at each of ``extra_bases``
    (base vectors from a staged fit); then more such points up to ``popsize`` x dimensions
    members.
    """
    rng = np.random.default_rng(seed + 17)
    n_eff = len(candidate.params)
    lo = np.array([b[0] for b in space.bounds()])
    hi = np.array([b[1] for b in space.bounds()])
    levels = 6 if n_eff == 1 else 3
    # cell centres of an even split of each range (1/6, 1/2, 5/6 for three levels)
    axes = [np.linspace(lo[j], hi[j], 2 * levels + 1)[1::2] for j in range(n_eff)]
    if n_eff:
        grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(n_eff, -1).T
    else:  # the base model alone: only perturbations of the calibration
        grid = np.zeros((1, 0))
    members = [x0]
    members += [np.concatenate([g, x0[n_eff:]]) for g in grid if g.size]
    for extra in extra_bases:
        members += [np.concatenate([g, extra]) for g in grid]
    size = max(popsize * len(x0), len(members) + 4)
    # base perturbation widths in optimiser coordinates: mu_s (log), ratio, v0 (log)
    width = np.array([np.log10(1.08), 0.15, np.log10(1.5)])
    k = 0
    while len(members) < size:
        g = grid[k % len(grid)] if k < len(grid) else rng.uniform(lo[:n_eff], hi[:n_eff])
        if k % 2:  # anywhere in the base window: reaches partner values far from x0
            base = rng.uniform(lo[n_eff:], hi[n_eff:])
        else:
            base = x0[n_eff:] + rng.uniform(-1.0, 1.0, width.size) * width
        members.append(np.concatenate([g, base]))
        k += 1
    return np.clip(np.array(members), lo, hi)


#: Components that see the transient up to and including the first slip.
TRANSIENT = ("first_slip_time", "first_slip_level", "first_slip_drop")


def transient_base(
    evaluator: Evaluator,
    space: ParamSpace,
    calibration: Calibration,
    x0: np.ndarray,
    n_eff: int,
    points: int = 9,
) -> np.ndarray:
    """Staged fit of the sliding friction from the first slip alone (physics.md §9: "the
    steady slip pins the dynamic friction", and the first slip pins the cold one).

    With the effect hardly there, ``mu_d/mu_s`` is scanned over its window on a
    ``points`` grid, scored on :data:`TRANSIENT` components only: before the rosin has heated,
    the first slip's fall shows the cold sliding friction, which a calibration that mimicked
    thermal softening with a low ``mu_d`` gets wrong. Returns the base part of the best
    vector. Scored on all runs (like the calibration it starts from; documented leak).
    """
    weights = np.array([1.0 if c in TRANSIENT else 0.0 for c in COMPONENTS])
    runs = tuple(range(evaluator.n_runs))
    objective, mapper = evaluator.space_objective(
        space, calibration.config, runs, component_weights=weights
    )
    j = n_eff + 1  # mu_d / mu_s
    lo, hi = space.bounds()[j]
    cands = []
    for v in np.linspace(lo, hi, points):
        u = np.array(x0, dtype=float)
        u[j] = v
        cands.append(u)
    scores = mapper(objective, cands)
    return np.asarray(cands[int(np.argmin(scores))][n_eff:])


@dataclass
class CandidateResult:
    """One candidate's fit and held-out score.

    Attributes
    ----------
    effect : candidate name.
    params : effect parameters of the chosen fit (the fold fit with the best all-run error).
    base_params : the base friction parameters fitted with it.
    error_after : cross-validated error: each run scored by the model fitted without it.
    error_fit : all-run (in-sample) error of the chosen fit.
    error_train : mean training error over the folds.
    improvement : ``error_before - error_after`` on the same runs (positive: better).
    improvement_se : bootstrap standard error of ``improvement`` over runs.
    run_losses : float (n_runs,), held-out per-run losses.
    components : float (n_runs, n_components), held-out component distances.
    config : the chosen fit as a config.
    evaluations : run simulations used.
    fold_params : every fold's fitted parameters.
    at_bounds : names of the chosen fit's parameters (effect and base friction) that sit at
        an edge of their search range (within :data:`AT_BOUND_SHARE` of it): the best fit
        may lie outside the range, so that value is a limit, not an estimate.
    at_weak_end : the effect parameters of ``at_bounds`` whose edge is the end where the
        effect vanishes (:func:`params_at_weak_end`): the fit found no use for the effect.
    """

    effect: str
    params: dict[str, float]
    base_params: dict[str, float]
    error_after: float
    error_fit: float
    error_train: float
    improvement: float
    improvement_se: float
    run_losses: np.ndarray
    components: np.ndarray
    config: SimConfig
    evaluations: int
    fold_params: list[dict[str, float]] = field(default_factory=list)
    at_bounds: list[str] = field(default_factory=list)
    at_weak_end: list[str] = field(default_factory=list)


#: A fitted coordinate within this share of its range from an edge is reported at that bound.
AT_BOUND_SHARE = 0.01


def _edge_of(p: Param, x: float) -> float | None:
    """The bound of ``p``'s range that optimiser coordinate ``x`` sits at (within
    :data:`AT_BOUND_SHARE` of the range), or None."""
    lo, hi = p.bounds()
    margin = AT_BOUND_SHARE * (hi - lo)
    if x <= lo + margin:
        return lo
    if x >= hi - margin:
        return hi
    return None


def params_at_bounds(space: ParamSpace, u: np.ndarray) -> list[str]:
    """Names of the parameters of optimiser vector ``u`` within :data:`AT_BOUND_SHARE` of
    their range's edge (in the optimiser's coordinate: log10 where the parameter is log)."""
    return [p.name for p, x in zip(space.params, u, strict=True) if _edge_of(p, x) is not None]


def params_at_weak_end(candidate: Candidate, space: ParamSpace, u: np.ndarray) -> list[str]:
    """Names of ``candidate``'s effect parameters that sit at the edge of their range where
    the effect vanishes (its ``weak`` value lies at that edge too; contact growth 0, the
    stiffest hair), in the optimiser vector ``u`` of ``space``."""
    return [
        p.name
        for p, w, x in zip(candidate.params, candidate.weak, u, strict=False)
        if (edge := _edge_of(p, x)) is not None and _edge_of(p, p.coord(w)) == edge
    ]


def _training_runs(all_runs: tuple[int, ...], test: np.ndarray) -> tuple[int, ...]:
    """The runs of ``all_runs`` not held out in ``test``."""
    held = set(test.tolist())
    return tuple(i for i in all_runs if i not in held)


def _bootstrap_se(
    d: np.ndarray, seed: int, n_boot: int = 2000, clusters: np.ndarray | None = None
) -> float:
    """Bootstrap standard error of ``mean(d)``. ``clusters``: an id per run; runs that share
    one (takes of a gesture, whose losses are not independent) are resampled together."""
    if clusters is None:
        clusters = np.arange(d.size)
    ids, member = np.unique(clusters, return_inverse=True)
    if ids.size < 2:
        return math.inf
    sums = np.bincount(member, weights=d, minlength=ids.size)
    sizes = np.bincount(member, minlength=ids.size).astype(float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, ids.size, size=(n_boot, ids.size))
    return float(np.std(sums[idx].sum(axis=1) / sizes[idx].sum(axis=1)))


def try_candidate(
    evaluator: Evaluator,
    candidate: Candidate,
    calibration: Calibration,
    folds: Sequence[np.ndarray],
    base_losses: np.ndarray,
    *,
    seed: int = 0,
    popsize: int = 4,
    maxiter: int = 6,
    on_fold: Callable[[], None] | None = None,
    base_folds: Sequence[dict[str, float]] | None = None,
) -> CandidateResult:
    """Fit one candidate per fold on the training runs and score it on the held-out runs.

    Parameters
    ----------
    evaluator : the session's evaluator.
    candidate : the effect.
    calibration : the shared base calibration (centre of the base window, and start point).
    folds : held-out run indices per fold.
    base_losses : per-run losses of the calibrated base model (the comparison).
    seed, popsize, maxiter : differential-evolution settings (per fold; an effect with three
        parameters runs ``2 maxiter`` generations).
    on_fold : called after each fold's fit (progress).
    base_folds : per fold, the base model's fitted friction (``mu_s``, ``mu_d_over_mu_s``,
        ``v0_m_s``, as in its ``fold_params``). After each fold's search the candidate with
        its effect hardly there at that friction is scored on the training runs too, and
        kept where it fits them better than the search's result.

    Why ``base_folds``: the search starts from the calibration, which was fitted on all
    runs, held-out ones included. A fold fit that stays there keeps that knowledge of its
    held-out runs, while a base model's fold fit that moved to fit its training runs better
    has lost it. With the base model's fold fit in its family, a candidate is never worse on
    its training runs than the base model, and an effect that does nothing ties it (on a
    stand-in whose effects do nothing, one "improved" the held-out error by 0.025 without).
    """
    space = candidate_space(candidate, calibration)
    n = evaluator.n_runs
    all_runs = tuple(range(n))
    start = evaluator.simulations
    x0 = np.concatenate(
        [
            [p.coord(w) for p, w in zip(candidate.params, candidate.weak, strict=True)],
            space.coords(calibration.config)[len(candidate.params) :],
        ]
    )
    extra = []
    if candidate.trades_dynamic:
        extra.append(transient_base(evaluator, space, calibration, x0, len(candidate.params)))
    init = initial_population(candidate, space, x0, popsize, seed, extra)
    # an effect with three parameters gets twice the generations: with torsion's speed ratio
    # free, 6 generations left its held-out fit far from what a longer run finds
    generations = maxiter * max(1, len(candidate.params) - 1)
    held_losses = np.full(n, np.nan)
    held_comps = np.ones((n, len(COMPONENTS)))
    fits: list[np.ndarray] = []
    train_errors: list[float] = []
    for k, test in enumerate(folds):
        train = _training_runs(all_runs, test)
        objective, mapper = evaluator.space_objective(space, calibration.config, train)
        x, f, _ = differential_evolution(
            objective,
            mapper,
            space.bounds(),
            x0=x0,
            init=init,
            seed=seed + 101 * (k + 1),
            popsize=popsize,
            maxiter=generations,
        )
        if base_folds is not None:  # the base model's fold fit, effect hardly there
            n_eff = len(candidate.params)
            friction = [p.coord(base_folds[k][p.name]) for p in space.params[n_eff:]]
            x_base = np.clip(np.concatenate([x0[:n_eff], friction]), *np.array(space.bounds()).T)
            f_base = objective(x_base)
            if f_base < f - 1e-12:
                x, f = x_base, f_base
        fits.append(x)
        train_errors.append(f)
        config = space.config(calibration.config, x)
        key = evaluator.key_for(space, calibration.config, x)
        comps = evaluator.components(key, config, tuple(test.tolist()))
        held_comps[test] = comps
        held_losses[test] = run_losses(comps, evaluator.weights)
        if on_fold is not None:
            on_fold()
    # the reported fit: the fold solution that scores best on all runs
    all_errors = []
    for x in fits:
        config = space.config(calibration.config, x)
        key = evaluator.key_for(space, calibration.config, x)
        all_errors.append(float(np.mean(evaluator.losses(key, config, all_runs))))
    best = int(np.argmin(all_errors))
    values = space.values(fits[best])
    effect_params = {p.name: values[p.name] for p in candidate.params}
    base_params = {k: v for k, v in values.items() if k not in effect_params}
    base_params["mu_d"] = base_params["mu_s"] * base_params["mu_d_over_mu_s"]
    d = base_losses - held_losses
    return CandidateResult(
        effect=candidate.name,
        params=effect_params,
        base_params=base_params,
        error_after=float(np.mean(held_losses)),
        error_fit=all_errors[best],
        error_train=float(np.mean(train_errors)),
        improvement=float(np.mean(d)),
        improvement_se=_bootstrap_se(d, seed, clusters=evaluator.take_clusters),
        run_losses=held_losses,
        components=held_comps,
        config=space.config(calibration.config, fits[best]),
        evaluations=evaluator.simulations - start,
        fold_params=[
            {p.name: v for p, v in zip(space.params, space.values(x).values(), strict=True)}
            for x in fits
        ],
        at_bounds=params_at_bounds(space, fits[best]),
        at_weak_end=params_at_weak_end(candidate, space, fits[best]),
    )


@dataclass(frozen=True)
class NoiseSpread:
    """How much the error moves when nothing physical changes.

    Attributes
    ----------
    perturbation_sd : standard deviation of the session error over re-simulations of the
        calibrated base model with tiny perturbations (``mu_s``, ``mu_d`` and each run's force
        changed by ``relative`` or less).
    relative : the perturbation size (fraction).
    errors : the session errors of the perturbed models.
    run_sd : per-run standard deviation of the loss over the perturbations.
    """

    perturbation_sd: float
    relative: float
    errors: tuple[float, ...]
    run_sd: np.ndarray
    #: a take-cluster id per run (see :func:`_bootstrap_se`); None: every run its own
    clusters: np.ndarray | None = None


def estimate_noise(
    evaluator: Evaluator,
    calibration: Calibration,
    *,
    n_perturbations: int = 4,
    relative: float = 2e-3,
    seed: int = 0,
) -> NoiseSpread:
    """Re-simulate the calibrated base with tiny random perturbations (sensitive dependence).

    The perturbation changes ``mu_s`` and ``mu_d`` by up to ``relative`` (uniform, seeded):
    far below anything a fit could resolve, yet near regime boundaries the motion can flip.
    """
    rng = np.random.default_rng(seed + 7)
    runs = tuple(range(evaluator.n_runs))
    cfg = calibration.config
    errors = []
    losses = []
    for j in range(n_perturbations):
        e_s, e_d = rng.uniform(-relative, relative, 2)
        pert = cfg.replace_path("friction.mu_s", cfg.friction.mu_s * (1 + e_s)).replace_path(
            "friction.mu_d", cfg.friction.mu_d * (1 + e_d)
        )
        evaluator.prefetch([(("perturbed", j), pert)], runs)
        run_losses = evaluator.losses(("perturbed", j), pert, runs)
        losses.append(run_losses)
        errors.append(float(np.mean(run_losses)))
    base = evaluator.losses(("calibrated",), cfg, runs)
    all_errors = [float(np.mean(base)), *errors]
    return NoiseSpread(
        perturbation_sd=float(np.std(all_errors, ddof=1)) if len(all_errors) > 1 else 0.0,
        relative=relative,
        errors=tuple(errors),
        run_sd=np.std(np.vstack([base, *losses]), axis=0, ddof=1),
        clusters=evaluator.take_clusters,
    )


@dataclass(frozen=True)
class Decision:
    """The verdict: ``best_effect`` (or ``none``), the threshold and why.

    ``indistinguishable``: other candidates that also clear the threshold and that the
    session cannot tell from the best (their per-run held-out losses are not worse by more
    than ``sigmas`` bootstrap standard errors of the paired difference): the runs support
    them about as well, so the user should know the verdict is one of a group.

    ``runs_to_resolve``: for a ``none`` verdict whose leading candidate improves the held-out
    error but not by enough, about how many runs like these a session would need for that
    improvement, if real, to clear the threshold (None when the leading candidate does not
    improve, or its improvement is below the fixed floor :data:`MIN_IMPROVEMENT`).
    """

    best_effect: str
    threshold: float
    reason: str
    ranking: tuple[str, ...]
    indistinguishable: tuple[str, ...] = ()
    runs_to_resolve: int | None = None


#: Improvements below this (on the 0..1 error scale) are never called significant.
MIN_IMPROVEMENT = 0.01


def decide(
    results: Sequence[CandidateResult],
    noise: NoiseSpread,
    *,
    sigmas: float = 1.645,
    min_improvement: float = MIN_IMPROVEMENT,
) -> Decision:
    """Pick the candidate with the largest held-out improvement if it clears the noise.

    Threshold: ``max(sigmas * bootstrap SE of the best's improvement,
    sigmas * sqrt(2) * perturbation sd, min_improvement)`` (the sqrt 2: both models' errors
    move under perturbation). ``sigmas = 1.645``: a one-sided 95 % test that the improvement
    is positive.
    """
    ranking = tuple(r.effect for r in sorted(results, key=lambda r: -r.improvement))
    if not results:
        return Decision("none", math.nan, "no candidates tried", ranking)
    best = max(results, key=lambda r: r.improvement)
    threshold = max(
        sigmas * best.improvement_se,
        sigmas * math.sqrt(2.0) * noise.perturbation_sd,
        min_improvement,
    )
    if best.improvement > threshold:
        reason = (
            f"{best.effect} improves the held-out error by {best.improvement:.4f} "
            f"(> threshold {threshold:.4f} = max({sigmas:g} x bootstrap SE "
            f"{best.improvement_se:.4f}, {sigmas:g} x sqrt2 x perturbation sd "
            f"{noise.perturbation_sd:.4f}, floor {min_improvement:g}))"
        )
        close = []
        for other in results:
            if other is best or other.improvement <= threshold:
                continue
            gap = other.run_losses - best.run_losses  # positive: the best fits that run better
            if float(np.mean(gap)) <= sigmas * _bootstrap_se(gap, 0, clusters=noise.clusters):
                close.append(other.effect)
        if close:
            reason += (
                "; not distinguishable from "
                + ", ".join(close)
                + f" (held-out per-run losses within {sigmas:g} paired bootstrap SE)"
            )
        return Decision(best.effect, threshold, reason, ranking, tuple(close))
    reason = (
        f"the largest held-out improvement ({best.effect}, {best.improvement:.4f}) does not "
        f"exceed the spread expected from noise and sensitive dependence ({threshold:.4f})"
    )
    needed = runs_to_resolve(best, threshold, min_improvement)
    if needed is not None:
        reason += (
            f"; if that improvement is real, a session of about {needed} runs like these "
            f"would resolve it (this one has {best.run_losses.size})"
        )
    return Decision("none", threshold, reason, ranking, runs_to_resolve=needed)


def runs_to_resolve(
    best: CandidateResult, threshold: float, min_improvement: float = MIN_IMPROVEMENT
) -> int | None:
    """Runs a session would need for ``best``'s held-out improvement to clear the threshold.

    Both noise terms of the threshold are standard errors of a mean over runs, so they shrink
    as 1 / sqrt(runs): n (threshold / improvement)^2 runs make the threshold equal the present
    improvement, assuming the per-run improvements keep their mean and spread. None when the
    improvement is not positive or not above ``min_improvement``, which does not shrink.
    """
    n = int(best.run_losses.size)
    if n == 0 or not best.improvement > min_improvement:
        return None
    return int(math.ceil(n * (threshold / best.improvement) ** 2))


def run_search(
    evaluator: Evaluator,
    calibration: Calibration,
    folds: Sequence[np.ndarray],
    *,
    candidates: Sequence[Candidate] = CANDIDATES,
    seed: int = 0,
    popsize: int = 4,
    maxiter: int = 6,
    log: Callable[[str], None] | None = None,
    on_fold: Callable[[], None] | None = None,
    transfer_tolerance: float = 0.0,
) -> tuple[list[CandidateResult], CandidateResult]:
    """Try every candidate; returns the results and the base model's own cross-validation.

    The base model goes through exactly the same fold fits as every candidate (it is the
    candidate with no effect parameters), so its held-out error carries the same
    optimism-free scoring: an effect wins only by predicting unseen runs better than the
    base model predicts them, not better than the base model fits runs it has seen.
    """
    runs = tuple(range(evaluator.n_runs))
    fitted = evaluator.losses(("calibrated",), calibration.config, runs)

    def fit(
        candidate: Candidate,
        reference_losses: np.ndarray,
        base_folds: Sequence[dict[str, float]] | None = None,
    ) -> CandidateResult:
        return try_candidate(
            evaluator,
            candidate,
            calibration,
            folds,
            reference_losses,
            seed=seed,
            popsize=popsize,
            maxiter=maxiter,
            on_fold=on_fold,
            base_folds=base_folds,
        )

    base = fit(BASE_CANDIDATE, fitted)
    if log is not None:
        log(
            f"base model: held-out error {base.error_after:.4f} (in-sample "
            f"{float(np.mean(fitted)):.4f})"
        )
    # a candidate's family includes the base model's fold fits (try_candidate)
    results = [fit(cand, base.run_losses, base.fold_params) for cand in candidates]
    base = transfer_base(
        evaluator,
        calibration,
        folds,
        base,
        results,
        fitted,
        seed=seed,
        tolerance=transfer_tolerance,
    )
    if log is not None:
        log(f"base model, with the candidates' friction tried: held-out {base.error_after:.4f}")
    results = [rescore(res, base.run_losses, seed, evaluator.take_clusters) for res in results]
    if log is not None:
        for res in results:
            log(
                f"{res.effect}: held-out error {res.error_after:.4f} "
                f"(improvement {res.improvement:+.4f} +- {res.improvement_se:.4f})"
            )
    return results, base


#: Friction values of any candidate's fit, as a base model (bounds wide enough never to clip).
_TRANSFER_SPACE = ParamSpace(
    "none",
    (
        Param("mu_s", "friction.mu_s", 1e-3, 10.0, log=True),
        Param("mu_d_over_mu_s", "friction.mu_d", 0.01, 0.99, relative_to="friction.mu_s"),
        Param("v0_m_s", "friction.v0_m_s", 1e-3, 10.0, log=True),
    ),
    fixed=(("friction.law", "hyperbolic"),),
)


def _as_base_model(
    evaluator: Evaluator, calibration: Calibration, values: dict[str, float]
) -> tuple[np.ndarray, SimConfig, Any]:
    """Any fit's friction ``values`` as a base model: its vector, config and cache key."""
    u = np.array([p.coord(values[p.name]) for p in _TRANSFER_SPACE.params])
    config = _TRANSFER_SPACE.config(calibration.config, u)
    return u, config, evaluator.key_for(_TRANSFER_SPACE, calibration.config, u)


def transfer_base(
    evaluator: Evaluator,
    calibration: Calibration,
    folds: Sequence[np.ndarray],
    base: CandidateResult,
    results: Sequence[CandidateResult],
    reference_losses: np.ndarray,
    *,
    seed: int = 0,
    tolerance: float = 0.0,
) -> CandidateResult:
    """The base model's fold fits, each replaced by the best *training* fit among its own and
    every candidate's friction parameters with the effect switched off, where that fits the
    training runs better than its own by more than ``tolerance``.

    Every candidate searches the friction parameters too, with a larger population than the
    base model's own fit (its effect's parameters add dimensions), so a candidate could win
    by finding better friction rather than by its effect: on the project's control session a
    stiff, nearly absent hair spring "improved" the held-out error by 0.05 this way. Offering
    the base model those friction values, chosen on the training runs alone, gives it the same
    search effort; what an effect keeps over that is its own. ``reference_losses``: the
    calibrated base's in-sample per-run losses (what the base's ``improvement`` is against);
    ``seed``: of its bootstrap, as in :func:`try_candidate`.

    ``tolerance``: the diagnosis passes the session error's spread under tiny friction
    perturbations (:class:`NoiseSpread`). A training gain smaller than that is sensitive
    dependence, not better friction, and taking the least of one such draw per candidate is
    a selection that only the base model would get: on a modal simulator's control session it
    swapped two fold fits for frictions 0.1-0.6 % away that fitted the training runs better by
    0.0017 and the held-out runs worse by 0.021, and every candidate that had kept the base
    model's friction then "beat" it.
    """
    n = evaluator.n_runs
    all_runs = tuple(range(n))
    start = evaluator.simulations
    held_losses = np.full(n, np.nan)
    held_comps = np.ones((n, len(COMPONENTS)))
    train_errors: list[float] = []
    fold_params: list[dict[str, float]] = []
    for k, test in enumerate(folds):
        train = _training_runs(all_runs, test)
        options = [base.fold_params[k]] + [
            r.fold_params[k] for r in results if len(r.fold_params) > k
        ]
        scored = []
        for values in options:
            u, config, key = _as_base_model(evaluator, calibration, values)
            scored.append((float(np.mean(evaluator.losses(key, config, train))), u, config, key))
        own = best = scored[0]
        for option in scored[1:]:
            if option[0] < best[0] - 1e-12 and option[0] < own[0] - tolerance:
                best = option
        err, u, config, key = best
        comps = evaluator.components(key, config, tuple(test.tolist()))
        held_comps[test] = comps
        held_losses[test] = run_losses(comps, evaluator.weights)
        train_errors.append(err)
        fold_params.append(_TRANSFER_SPACE.values(u))
    moved = dataclasses.replace(
        base,
        error_after=float(np.mean(held_losses)),
        error_train=float(np.mean(train_errors)),
        run_losses=held_losses,
        components=held_comps,
        evaluations=base.evaluations + evaluator.simulations - start,
        fold_params=fold_params,
    )
    return rescore(moved, reference_losses, seed, evaluator.take_clusters)


def rescore(
    result: CandidateResult,
    base_losses: np.ndarray,
    seed: int,
    clusters: np.ndarray | None = None,
) -> CandidateResult:
    """``result``'s improvement and its bootstrap SE against the base model's held-out
    per-run losses ``base_losses`` (``clusters``: see :func:`_bootstrap_se`)."""
    d = base_losses - result.run_losses
    return dataclasses.replace(
        result,
        improvement=float(np.mean(d)),
        improvement_se=_bootstrap_se(d, seed, clusters=clusters),
    )


def refine_calibration(
    evaluator: Evaluator, calibration: Calibration, base: CandidateResult
) -> Calibration:
    """The calibration, or the base friction of one of ``base``'s fold fits (as
    :func:`transfer_base` chose them) where that fits all runs better.

    The calibration's global search has a small budget, and where an effect delays the first
    slip (contact growth) its first stage can end on the ``mu_s`` bound, far from the friction
    that the candidates' fits then find (on the stand-in's contact-growth session: in-sample
    0.63 against 0.31). The report's "before" model (its figures and regimes, and the
    improved config of a ``none`` verdict) should be the best base model the diagnosis knows.
    The fold fits were simulated on every run already (training and held-out), so this costs
    no simulation; the noise estimate and the decision, made before, are not touched.
    """
    runs = tuple(range(evaluator.n_runs))
    best: tuple[float, int, np.ndarray, SimConfig] | None = None
    for k, values in enumerate(base.fold_params):
        u, config, key = _as_base_model(evaluator, calibration, values)
        err = float(np.mean(evaluator.losses(key, config, runs)))
        if err < calibration.error - 1e-12 and (best is None or err < best[0]):
            best = (err, k, u, config)
    if best is None:
        return calibration
    err, k, u, config = best
    params = _TRANSFER_SPACE.values(u)
    params["mu_d"] = params["mu_s"] * params["mu_d_over_mu_s"]
    stage = (
        f"after the search: the base friction of fold {k + 1}'s fit fits all runs better "
        f"(mu_s {params['mu_s']:.3g}, mu_d {params['mu_d']:.3g}, v0 {params['v0_m_s']:.3g} m/s): "
        f"error {err:.4f}"
    )
    return dataclasses.replace(
        calibration,
        config=config,
        params=params,
        error=err,
        stages=[*calibration.stages, stage],
    )
