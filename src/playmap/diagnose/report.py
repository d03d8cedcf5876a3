"""The diagnosis report: JSON (the fields of ``shared/spec/cli.md`` and more) and a short
Markdown summary. Returns and writes data; draws nothing (figures: :mod:`playmap.plot.diagnosis`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from playmap.errors import InputError
from playmap.io import atomic

__all__ = ["METRIC", "Report", "RunRecord", "Trace", "figure_paths", "write_report"]

METRIC = (
    "weighted mean over runs of capped (0..1) feature distances between each recorded run and "
    "its simulation: steady_shape (normalised RMS difference of the phase-aligned, "
    "period-averaged steady bridge force, DC removed, unit RMS, common low-pass), "
    "first_slip_time (periods from onset to the first slip), first_slip_level (bridge-force "
    "peak at the first slip over the bow force, log ratio), first_slip_drop (the fall at the "
    "first slip over the bow force, log ratio), pre_helmholtz (periods to "
    "established Helmholtz motion) and regime (steady-state regime agreement); 0 = every "
    "feature agrees, 1 = every feature saturated. error_before: the calibrated base model and "
    "error_after: the chosen effect, both cross-validated over runs by the same procedure "
    "(each run scored by a model fitted without it); error_before_fit: the base model's "
    "in-sample error after calibration on all runs"
)


@dataclass(frozen=True)
class RunRecord:
    """One run in the report: controls, measured and simulated regimes, per-run losses."""

    run_id: str
    force_n: float
    beta: float
    bow_speed_m_s: float
    accel_m_s2: float
    regime_measured: str
    regime_before: str
    regime_after: str
    loss_before: float
    loss_after: float
    features_measured: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {k: _clean(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Trace:
    """Waveforms of one representative run for the overlay figure (not in the JSON).

    ``measured``/``before``/``after``: bridge force, N, each with its own sample rate (Hz);
    ``why``: why this run was picked.
    """

    run_id: str
    why: str
    measured: np.ndarray
    measured_rate_hz: float
    before: np.ndarray
    before_rate_hz: float
    after: np.ndarray
    after_rate_hz: float
    f0_hz: float


@dataclass
class Report:
    """Everything :func:`playmap.diagnose.diagnose` found (see :meth:`as_dict` for the JSON).

    ``traces`` and ``candidate_components`` carry the figure data; ``paths`` the files written.
    """

    session: str
    metric: str
    error_nominal: float
    error_before: float
    error_before_fit: float
    error_after: float
    best_effect: str
    effect_params: dict[str, float]
    base_params: dict[str, float]
    calibrated_params: dict[str, float]
    candidates: list[dict[str, Any]]
    components_before: dict[str, float]
    components_after: dict[str, float]
    removed: list[dict[str, Any]]
    worsened: list[dict[str, Any]]
    noise: dict[str, Any]
    decision: str
    weights: dict[str, Any]
    calibration_stages: list[str]
    runs: list[RunRecord]
    folds: list[list[str]]
    timings_s: dict[str, float]
    settings: dict[str, Any]
    traces: list[Trace] = field(default_factory=list, repr=False)
    improved_config_toml: str = field(default="", repr=False)
    paths: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The JSON report (numbers as floats; NaN written as null)."""
        return _clean(
            {
                "metric": self.metric,
                "error_before": self.error_before,
                "best_effect": self.best_effect,
                "effect_params": self.effect_params,
                "error_after": self.error_after,
                "candidates": self.candidates,
                "components": {"before": self.components_before, "after": self.components_after},
                "removed_components": self.removed,
                "worsened_components": self.worsened,
                "error_nominal": self.error_nominal,
                "error_before_fit": self.error_before_fit,
                "calibration": {
                    "params": self.calibrated_params,
                    "stages": self.calibration_stages,
                },
                "base_params_after": self.base_params,
                "noise": self.noise,
                "decision": self.decision,
                "weights": self.weights,
                "runs": [r.as_dict() for r in self.runs],
                "folds": self.folds,
                "timings_s": self.timings_s,
                "settings": self.settings,
                "session": self.session,
                "files": self.paths,
                "caveats": self.caveats,
            }
        )

    @property
    def caveats(self) -> list[str]:
        """Warnings about what the verdict rests on (:func:`loss_caveats`,
        :func:`sensor_caveats`, :func:`design_caveats`)."""
        return [
            *loss_caveats(self.best_effect, self.settings.get("nominal_losses") or {}),
            *sensor_caveats(self.best_effect, self.settings.get("sensor_modelled")),
            *design_caveats(self.runs, self.noise.get("takes_floor")),
        ]

    def summary_markdown(self) -> str:
        """A short human-readable summary (Markdown)."""
        lines = [
            f"# Diagnosis of `{self.session}`",
            "",
            f"**Best effect: `{self.best_effect}`**"
            + (
                " (" + ", ".join(f"{k} = {_fmt(v)}" for k, v in self.effect_params.items()) + ")"
                if self.effect_params
                else ""
            ),
            "",
            f"- error of the nominal model: {self.error_nominal:.4f}",
            f"- error before (calibrated base model, held out): {self.error_before:.4f} "
            f"(in-sample fit on all runs: {self.error_before_fit:.4f})",
            f"- error after: {self.error_after:.4f}",
            _floor_line(self.noise.get("takes_floor")),
            f"- decision: {self.decision}",
            *(f"- **caveat:** {c}" for c in self.caveats),
            "",
            "Calibrated base: "
            + ", ".join(f"{k} = {_fmt(v)}" for k, v in self.calibrated_params.items()),
            "",
            "## Candidates (held-out error, cross-validated over runs)",
            "",
            "| effect | error after | improvement | ± SE | parameters |",
            "| --- | --- | --- | --- | --- |",
        ]
        at_bound = at_weak = False
        for c in self.candidates:
            weak = set(c.get("at_weak_end", ()))
            edge = set(c.get("at_bounds", ())) - weak
            at_bound = at_bound or bool(edge & set(c["params"]))
            at_weak = at_weak or bool(weak & set(c["params"]))
            params = ", ".join(
                f"{k} = {_fmt(v)}" + ("*" if k in edge else "†" if k in weak else "")
                for k, v in c["params"].items()
            )
            lines.append(
                f"| {c['effect']} | {c['error_after']:.4f} | {c['improvement']:+.4f} | "
                f"{c['improvement_se']:.4f} | {params} |"
            )
        if at_bound:
            lines += [
                "",
                "\\* at an edge of its search range: the best value may lie beyond it, so it "
                "is a limit, not an estimate.",
            ]
        if at_weak:
            lines += [
                "",
                "† at the end of its search range where the effect vanishes: the fit found no "
                "use for the effect.",
            ]
        lines += [
            "",
            "## Residual components (mean over runs, 0..1)",
            "",
            "| component | weight | before | after |",
            "| --- | --- | --- | --- |",
        ]
        weights = self.weights.get("weights", {})
        for name, before in self.components_before.items():
            after = self.components_after.get(name, math.nan)
            lines.append(f"| {name} | {weights.get(name, 0):g} | {before:.3f} | {after:.3f} |")
        if self.removed:
            lines += [
                "",
                "Removed by the chosen effect: "
                + ", ".join(
                    f"{r['component']} ({r['before']:.3f} → {r['after']:.3f})" for r in self.removed
                ),
            ]
        if self.worsened:
            lines += [
                "",
                "Made worse by the chosen effect: "
                + ", ".join(
                    f"{r['component']} ({r['before']:.3f} → {r['after']:.3f}"
                    + (
                        ", weight 0: not in the combined error)"
                        if not weights.get(r["component"], 0)
                        else ")"
                    )
                    for r in self.worsened
                )
                + ". An effect that lowers the combined error while it makes these worse may "
                "stand in for a difference the model lacks rather than be it.",
            ]
        rolloff = self.settings.get("sensor_rolloff_hz", {})
        if any(v is not None for v in rolloff.values()):
            order = self.weights.get("sensor_rolloff", {}).get("order", "?")
            lines += [
                "",
                f"Sensor roll-off applied to the simulated steady shapes (Butterworth, order "
                f"{order}): "
                + ", ".join(f"{k} {_fmt(v)} Hz" if v else f"{k} flat" for k, v in rolloff.items()),
            ]
        losses = self.settings.get("nominal_losses")
        if losses:
            declared = losses.get("from_instrument_toml") or []
            lines += [
                "",
                f"String losses of the base model (not fitted): Q {_fmt(losses['q_first'])} "
                f"at the first partial, {_fmt(losses['q_ref'])} at {_fmt(losses['q_ref_hz'])} "
                "Hz; "
                + (
                    "from instrument.toml (" + ", ".join(declared) + ")"
                    if declared
                    else "the model's defaults (instrument.toml may give q_first, q_ref and "
                    "q_ref_hz under [string])"
                )
                + ".",
                (
                    "The string's ends hold a static deflection (rigid_at_dc); how far they "
                    "yield to it (end_corner_f0) and the bridge's share of the loss "
                    "(bridge_loss_share) are fitted with the friction."
                    if losses.get("rigid_at_dc")
                    else "The string's ends leak a static deflection, as the model's default "
                    "does (rigid_at_dc = true under [string] makes them hold it)."
                ),
            ]
        lines += [
            "",
            f"Noise spread: {self.noise.get('method', '')}",
            "",
            "## Metric",
            "",
            self.metric,
            "",
        ]
        figs = [p for k, p in self.paths.items() if k.startswith("figure")]
        if figs:
            lines += ["## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in figs]
            lines.append("")
        return "\n".join(lines)


#: Effects that, like a lossier string, add a loss or compliance at the bow and so delay the
#: first slip: with the string's Q not declared they can stand in for it
#: (docs/design/residual-metric.md, "A third independent simulator").
LOSS_LIKE_EFFECTS = ("torsion", "bow_hair_compliance")


#: Fewer pairs of takes than this make the recordings' floor a rough figure.
MIN_FLOOR_PAIRS = 3


def design_caveats(runs: list[RunRecord], floor: dict[str, Any] | None) -> list[str]:
    """What the session's design leaves weak: every run a take of one gesture (the held-out
    scores then say how a model repeats that gesture, not how it predicts another), and a
    recordings' floor from fewer than :data:`MIN_FLOOR_PAIRS` pairs of takes."""
    out = []
    gestures = {(r.force_n, r.beta, r.bow_speed_m_s, r.accel_m_s2) for r in runs}
    if len(runs) > 1 and len(gestures) == 1:
        out.append(
            "every run is a take of one gesture, so each candidate is scored on takes of the "
            "gesture it was fitted to: the held-out errors say how well a model repeats it, "
            "not how it predicts another. Record several forces or accelerations."
        )
    pairs = int(floor.get("pairs", 0)) if floor else 0
    if 0 < pairs < MIN_FLOOR_PAIRS:
        out.append(
            f"the recordings' own floor comes from {count_of(pairs, 'pair')} of "
            "takes only, a rough figure: the error left above it is no firmer than that."
        )
    return out


def loss_caveats(best_effect: str, nominal_losses: dict[str, Any]) -> list[str]:
    """What a verdict rests on that the session did not say: a loss-like effect named where
    the string's Q at f0 (``q_first``) came from the model's default, not ``instrument.toml``.
    """
    declared = nominal_losses.get("from_instrument_toml") or []
    q = nominal_losses.get("q_first")
    if best_effect not in LOSS_LIKE_EFFECTS or q is None or "q_first" in declared:
        return []
    return [
        f"the string's losses were not declared, so the base model's Q at f0 is the default "
        f"{_fmt(q)}. A lossier string delays the first slip as {best_effect} does, and the "
        "losses are not fitted; on an independent simulator's string of Q 90 the control "
        "session was named an effect like this one. Declare q_first (and q_ref, q_ref_hz) "
        "under [string] in instrument.toml, from a measured decay, to tell the two apart."
    ]


#: Effects that a sensor's low-pass imitates: it rounds the slip as hair compliance does and
#: bends the Helmholtz corner as thermal friction does (docs/design/residual-metric.md).
SENSOR_LIKE_EFFECTS = ("bow_hair_compliance", "thermal")


def sensor_caveats(best_effect: str, sensor_modelled: bool | None) -> list[str]:
    """What a verdict rests on that the session did not say: a sensor-like effect named where
    the simulations were compared without a sensor roll-off, none declared or profiled
    (``sensor_modelled`` False; None, a report that does not say, warns of nothing)."""
    if best_effect not in SENSOR_LIKE_EFFECTS or sensor_modelled is not False:
        return []
    return [
        f"no sensor roll-off was declared, so the simulations are compared unfiltered. A "
        f"sensor's low-pass rounds the slip and bends the Helmholtz corner as {best_effect} "
        "can; on a control session of 32 runs with an undeclared 6 kHz sensor (the test "
        "machine's, nothing else hidden) bow_hair_compliance was named from the steady shape "
        "alone. Declare cutoff_hz and order under [sensor] in instrument.toml to tell the "
        "two apart."
    ]


def _floor_line(floor: dict[str, Any] | None) -> str:
    """The summary's line on the recordings' own floor (``noise.takes_floor``)."""
    if floor is None:
        return (
            "- the recordings' own floor: not measured (no gesture was recorded twice; two "
            "takes of a few gestures measure it)"
        )
    se = floor.get("error_se")
    spread = f" ± {se:.4f}" if se is not None and math.isfinite(se) else ""
    ratio = floor.get("excess_ratio")
    left = (
        f"; the base model is {floor['excess_before']:.4f} above it, the model after "
        f"{floor['excess_after']:.4f} ({ratio:.0%} of that)"
        if ratio is not None and math.isfinite(ratio)
        else ""
    )
    return (
        f"- the recordings' own floor: {floor['error']:.4f}{spread} (takes of one gesture "
        f"against each other, {count_of(floor['pairs'], 'pair')} of "
        f"{count_of(floor['gestures'], 'gesture')}): an "
        f"error near it is about as good as these recordings can show{left}"
    )


def count_of(n: int, noun: str) -> str:
    """``"1 pair"``, ``"3 pairs"``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_clean(v) for v in obj.tolist()]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def figure_paths(report_path: str | Path) -> dict[str, Path]:
    """Where the figures go: next to the report, named after it."""
    p = Path(report_path)
    stem = p.with_suffix("")
    return {
        "figure_waveforms": Path(f"{stem}-waveforms.png"),
        "figure_regimes": Path(f"{stem}-regimes.png"),
        "figure_residuals": Path(f"{stem}-residuals.png"),
    }


def _output_paths(
    report_path: str | Path, out_config: str | Path | None
) -> dict[str, tuple[str, Path]]:
    """Every file a diagnosis writes: what it is -> (the option that names it, its path)."""
    report = Path(report_path)
    named: dict[str, tuple[str, Path]] = {
        "report": ("report (--report)", report),
        "summary": ("report (--report)", report.with_suffix(".md")),
        **{k: ("report (--report)", v) for k, v in figure_paths(report).items()},
    }
    if out_config is not None:
        named["config"] = ("out_config (--out-config)", Path(out_config))
    return named


def refuse_existing_outputs(report_path: str | Path, out_config: str | Path | None) -> None:
    """Refuse, before any work, to replace a file that the report, its summary, its figures
    or ``out_config`` would be written over (``--overwrite`` replaces them)."""
    for what, (source, path) in _output_paths(report_path, out_config).items():
        if path.is_file():  # an existing folder is refused by check_output_paths
            raise InputError(source, f"{what} {str(path)!r} exists; pass --overwrite to replace it")


def check_output_paths(
    report_path: str | Path, out_config: str | Path | None, inputs: Iterable[Path]
) -> None:
    """Refuse, before any work, outputs that would clash: the report, its Markdown summary,
    its figures and ``out_config`` must be distinct files, none of them an existing folder,
    below a file, or one of the session's ``inputs`` (manifest, instrument file, signals).
    """
    named = _output_paths(report_path, out_config)
    protected = {q.resolve() for q in inputs}
    seen: dict[Path, str] = {}
    for what, (source, path) in named.items():
        resolved = path.resolve()
        if resolved.is_dir():
            raise InputError(source, f"{what} path {str(path)!r} is an existing folder")
        parent = next((a for a in resolved.parents if a.exists()), None)
        if parent is not None and not parent.is_dir():
            raise InputError(source, f"{what} path {str(path)!r} lies below a file, {parent}")
        if resolved in protected:
            raise InputError(source, f"{what} path {str(path)!r} would overwrite a session file")
        if resolved in seen:
            raise InputError(
                source,
                f"{what} and {seen[resolved]} would both be written to {str(path)!r} "
                "(the summary and figures are named after the report: give it a .json name)",
            )
        seen[resolved] = what


def write_report(report: Report, report_path: str | Path) -> dict[str, Path]:
    """Write the JSON report and the Markdown summary (``REPORT.md`` next to it)."""
    p = Path(report_path)
    p.parent.mkdir(parents=True, exist_ok=True)
    md = p.with_suffix(".md")
    report.paths.setdefault("report", str(p))
    report.paths.setdefault("summary", str(md))
    for name, fig in figure_paths(p).items():
        report.paths.setdefault(name, str(fig))
    atomic.write_text(p, json.dumps(report.as_dict(), indent=2, allow_nan=False) + "\n")
    atomic.write_text(md, report.summary_markdown())
    return {"report": p, "summary": md}
