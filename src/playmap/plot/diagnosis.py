"""Before/after figures of ``playmap diagnose``, drawn from the returned report data.

Three figures, each a PNG next to the report:

- waveform overlays for a few representative runs (measured, base model before, model with
  the chosen effect after): the start (up to the first slips) and the last periods;
- measured vs simulated regime maps over the runs' control values (force against
  acceleration, step starts drawn at the left), before and after, with a disagreement panel;
- residual components per candidate (held-out means), next to the base model's.

Only the report's data is read (:class:`playmap.diagnose.report.Report`): nothing simulates
here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from playmap.plot import save_figure, style

__all__ = ["draw_diagnosis", "plot_regimes", "plot_residuals", "plot_waveforms"]

_REGIME_ORDER = ("no_stick_slip", "helmholtz", "double_slip", "raucous", "subharmonic", "failed")


def _dc(x: np.ndarray, fs: float) -> np.ndarray:
    n0 = max(4, int(round(2e-4 * fs)))
    return np.asarray(x, dtype=np.float64) - float(np.median(x[:n0]))


def plot_waveforms(report: Any, out: str | Path | None = None) -> Any:
    """Overlay measured and simulated bridge force (N, DC removed) for the report's traces."""
    traces = list(report.traces)
    fig = style.new_figure(1, width_in=9.0, height_in=2.3 * max(1, len(traces)))
    axes = fig.subplots(max(1, len(traces)), 2, squeeze=False)
    colors = {
        "measured": "0.2",
        "before": style.REGIME_COLORS["raucous"],
        "after": style.REGIME_COLORS["helmholtz"],
    }
    for row, tr in zip(axes, traces, strict=False):
        period_s = 1.0 / tr.f0_hz
        series = (
            ("measured", tr.measured, tr.measured_rate_hz),
            ("before", tr.before, tr.before_rate_hz),
            ("after", tr.after, tr.after_rate_hz),
        )
        for label, x, fs in series:
            if x.size < 2:
                continue
            y = _dc(x, fs)
            t_ms = np.arange(y.size) / fs * 1e3
            start = t_ms <= 12 * period_s * 1e3
            row[0].plot(t_ms[start], y[start], lw=0.8, color=colors[label], label=label)
            end = t_ms >= t_ms[-1] - 3 * period_s * 1e3
            row[1].plot(t_ms[end] - t_ms[end][0], y[end], lw=0.8, color=colors[label])
        row[0].set_title(f"{tr.run_id} ({tr.why}): start", fontsize=9)
        row[1].set_title("last 3 periods (each trace from its own end)", fontsize=9)
        row[0].set_ylabel("bridge force (N)")
    axes[-1][0].set_xlabel("time (ms)")
    axes[-1][1].set_xlabel("time (ms)")
    axes[0][0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{report.session}: best effect {report.best_effect}", fontsize=10)
    if out is not None:
        save_figure(fig, Path(out), dpi=110)
    return fig


def _control_xy(report: Any) -> tuple[np.ndarray, np.ndarray, str]:
    accel = np.array([r.accel_m_s2 for r in report.runs], dtype=np.float64)
    force = np.array([r.force_n for r in report.runs], dtype=np.float64)
    if np.all(np.isnan(accel)):
        return np.array([r.beta for r in report.runs]), force, "beta"
    finite = accel[np.isfinite(accel)]
    step_x = finite.min() / 2.0 if finite.size else 1.0
    return np.where(np.isnan(accel), step_x, accel), force, "accel"


def plot_regimes(report: Any, out: str | Path | None = None) -> Any:
    """Regimes per run: measured, simulated before and after, and where they disagree."""
    x, y, xname = _control_xy(report)
    panels = (
        ("measured", [r.regime_measured for r in report.runs]),
        ("base model (before)", [r.regime_before for r in report.runs]),
        (f"with {report.best_effect} (after)", [r.regime_after for r in report.runs]),
    )
    fig = style.new_figure(4, width_in=3.4, height_in=3.4)
    axes = fig.subplots(1, 4, sharex=True, sharey=True)
    present: set[str] = set()
    for ax, (title, names) in zip(axes, panels, strict=False):
        present.update(names)
        colors = [style.REGIME_COLORS.get(n, "#7F7F7F") for n in names]
        ax.scatter(x, y, c=colors, s=60, edgecolors="0.3", linewidths=0.5)
        ax.set_title(title, fontsize=9)
    measured = np.array(panels[0][1])
    before = np.array(panels[1][1]) != measured
    after = np.array(panels[2][1]) != measured
    ax = axes[3]
    ax.scatter(x, y, c=style.AGREE_COLOR, s=60, edgecolors="0.6", linewidths=0.5)
    ax.scatter(
        x[before],
        y[before],
        marker="o",
        s=110,
        facecolors="none",
        edgecolors=style.REGIME_COLORS["raucous"],
        linewidths=1.2,
        label="before",
    )
    ax.scatter(x[after], y[after], marker="x", s=50, c=style.DISAGREE_COLOR, label="after")
    ax.set_title(f"disagree: before {int(before.sum())}, after {int(after.sum())}", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    for a in axes:
        style.set_axis(a, "x", xname, x, {})
        style.set_axis(a, "y", "force", y, {})
    from matplotlib.patches import Patch

    handles = [
        Patch(
            facecolor=style.REGIME_COLORS.get(n, "#7F7F7F"),
            edgecolor="0.3",
            label=style.REGIME_LABELS.get(n, n),
        )
        for n in _REGIME_ORDER
        if n in present
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8)
    if xname == "accel" and any(math.isnan(r.accel_m_s2) for r in report.runs):
        fig.suptitle("step starts drawn at the left edge", fontsize=8)
    if out is not None:
        save_figure(fig, Path(out), dpi=110)
    return fig


def plot_residuals(report: Any, out: str | Path | None = None) -> Any:
    """Residual components (0..1) of the base model and of every candidate (held out)."""
    rows = [("base (before)", report.components_before, report.error_before)]
    rows += [(c["effect"], c["components"], c["error_after"]) for c in report.candidates]
    names = list(report.components_before)
    fig = style.new_figure(1, width_in=8.0, height_in=3.6)
    ax = fig.subplots(1, 1)
    width = 0.8 / len(rows)
    palette = ["0.35", "#E69F00", "#56B4E9", "#009E73", "#0072B2", "#D55E00", "#CC79A7"]
    for k, (label, comps, err) in enumerate(rows):
        vals = [comps.get(n) if comps.get(n) is not None else np.nan for n in names]
        marker = " *" if label == report.best_effect else ""
        ax.bar(
            np.arange(len(names)) + (k - (len(rows) - 1) / 2) * width,
            vals,
            width,
            color=palette[k % len(palette)],
            label=f"{label}{marker} (error {err:.3f})",
        )
    ax.set_xticks(np.arange(len(names)), [n.replace("_", " ") for n in names], fontsize=8)
    ax.set_ylabel("mean distance (0 agree .. 1 saturated)")
    ax.set_title("residual components: base model and candidates (held-out); * chosen", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    if out is not None:
        save_figure(fig, Path(out), dpi=110)
    return fig


def draw_diagnosis(report: Any) -> dict[str, Path]:
    """Draw the three figures where the report says (``report.paths["figure_*"]``, set when
    the report was written: next to it, named after it)."""
    paths = {k: Path(v) for k, v in report.paths.items() if k.startswith("figure_")}
    draw = {
        "figure_waveforms": plot_waveforms,
        "figure_regimes": plot_regimes,
        "figure_residuals": plot_residuals,
    }
    for key, fn in draw.items():
        if key in paths:
            fn(report, paths[key])
    return paths
