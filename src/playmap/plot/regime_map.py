"""Regime maps: a coloured grid over two swept coordinates, and recorded runs as a scatter.

Used by the Schelleng diagram (force x beta), the force-speed map (force x bow_speed) and any
other pair of swept parameters; the recorded-run scatter places each run by its control values.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr

from playmap.plot import style
from playmap.plot.style import RegimePalette

#: Marker shapes that tell apart the values of a third control in a run scatter.
MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def draw_regime_grid(
    ax: Any, regime: xr.DataArray, x: str, y: str, palette: RegimePalette
) -> set[int]:
    """Colour the cells of a 2-D ``regime`` array over coordinates ``x`` and ``y``.

    Axes become logarithmic where the coordinate spans more than a decade. Returns the regime
    codes present, for the legend.
    """
    da = regime.transpose(y, x).sortby([y, x])
    xv = np.asarray(da[x].values, dtype=np.float64)
    yv = np.asarray(da[y].values, dtype=np.float64)
    xlog = style.set_axis(ax, "x", x, xv, da[x].attrs)
    ylog = style.set_axis(ax, "y", y, yv, da[y].attrs)
    idx = palette.index_array(np.asarray(da.values))
    cmap, norm = palette.cmap_norm()
    ax.pcolormesh(
        style.cell_edges(xv, xlog),
        style.cell_edges(yv, ylog),
        np.ma.masked_invalid(idx),
        cmap=cmap,
        norm=norm,
        shading="flat",
        rasterized=True,
    )
    values = np.asarray(da.values)
    return {int(c) for c in np.unique(values[np.isfinite(values)])} & set(palette.codes)


def draw_regime_strip(ax: Any, regime: xr.DataArray, x: str, palette: RegimePalette) -> set[int]:
    """One swept coordinate: a single row of coloured cells."""
    da = regime.sortby(x)
    xv = np.asarray(da[x].values, dtype=np.float64)
    xlog = style.set_axis(ax, "x", x, xv, da[x].attrs)
    cmap, norm = palette.cmap_norm()
    idx = palette.index_array(np.asarray(da.values))[None, :]
    ax.pcolormesh(
        style.cell_edges(xv, xlog), [0.0, 1.0], np.ma.masked_invalid(idx), cmap=cmap, norm=norm
    )
    ax.set_yticks([])
    values = np.asarray(da.values)
    return {int(c) for c in np.unique(values[np.isfinite(values)])} & set(palette.codes)


def draw_force_speed_lines(ax: Any, bow_speed_m_s: np.ndarray, params: Any) -> list[Any]:
    """Schelleng's limits at fixed beta as lines in the (bow speed, force) plane."""
    from playmap.plot.schelleng import f_max_n, f_min_n

    if params is None or params.beta is None or not params.has_limits:
        return []
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    v = np.geomspace(max(xlim[0], 1e-9), xlim[1], 50)
    handles = []
    (h,) = ax.plot(
        v, f_max_n(params, params.beta, v), color="black", lw=1.6, label=params.fmax_label
    )
    handles.append(h)
    if params.bridge_resistance_kg_s is not None:
        (h,) = ax.plot(
            v,
            f_min_n(params, params.beta, v),
            color="black",
            lw=1.6,
            ls="--",
            label=params.fmin_label,
        )
        handles.append(h)
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)
    return handles


# --------------------------------------------------------------------------------------------
# Recorded-run scatter
# --------------------------------------------------------------------------------------------
RUN_CONTROLS = ("beta", "accel", "bow_speed")
#: Label of the runs with no acceleration (``accel`` NaN: the bow starts at full speed).
STEP_START = "step start"
#: Width of the step-start column right of the acceleration axis, a fraction of its span.
STEP_COLUMN_FRACTION = 0.2


def _distinct(values: np.ndarray) -> int:
    v = values[np.isfinite(values)]
    return int(np.unique(np.round(v, 12)).size)


def _groups(name: str, values: np.ndarray) -> int | None:
    """How many distinct values of control ``name`` the runs have, step starts (``accel``
    NaN) counted as one more; None where the control is not known for every run."""
    finite = np.isfinite(values)
    if name == "accel" and finite.any():
        return _distinct(values) + int(not finite.all())
    return _distinct(values) if finite.all() else None


def choose_run_axes(ds: xr.Dataset) -> tuple[str, str | None, list[str]]:
    """Pick the x control (other than force) for a run scatter, a control for marker shapes,
    and notes. Only controls known for every run qualify, except that step starts (``accel``
    NaN) are a value of their own beside accelerated runs."""
    candidates = []
    for name in RUN_CONTROLS:
        if name not in ds.coords:
            continue
        groups = _groups(name, np.asarray(ds[name].values, dtype=np.float64))
        if groups is not None and groups > 1:
            candidates.append((name, groups))
    notes: list[str] = []
    if not candidates:
        return "run", None, notes
    # the Schelleng pair first, then the Guettler pair, then force-speed
    x = candidates[0][0]
    markers = candidates[1][0] if len(candidates) > 1 else None
    if markers is not None and candidates[1][1] > len(MARKERS):
        notes.append(f"{markers} varies too much for marker shapes; not shown")
        markers = None
    return x, markers, notes


def _step_column(accel_m_s2: np.ndarray, log: bool) -> tuple[float, float]:
    """Where the step starts go: a column right of the largest acceleration (the same share
    of the axis on log and linear scales). Returns the column's x and its left edge."""
    t = np.log(accel_m_s2) if log else accel_m_s2
    lo, hi = float(t.min()), float(t.max())
    gap = STEP_COLUMN_FRACTION * (hi - lo) if hi > lo else 0.5 * (abs(hi) or 1.0)
    back = np.exp if log else (lambda u: u)
    return float(back(hi + gap)), float(back(hi + 0.5 * gap))


def _mark_step_column(ax: Any, accel_m_s2: np.ndarray, column_x: float, edge_x: float) -> None:
    """Shade the step-start column and keep the acceleration ticks out of it: it has one
    tick of its own, labelled :data:`STEP_START`. Call after everything is drawn."""
    left = ax.get_xlim()[0]
    # as far right of the column as its left edge is left of it
    right = column_x**2 / edge_x if ax.get_xscale() == "log" else 2 * column_x - edge_x
    values = np.unique(accel_m_s2)
    if values.size == 1:  # two columns, one acceleration and the step starts, as wide
        left = 2 * values[0] - edge_x
    ax.set_xlim(left, right)
    for minor in (False, True):
        axis_format = (ax.xaxis.get_minor_formatter if minor else ax.xaxis.get_major_formatter)()
        ticks = [float(t) for t in ax.get_xticks(minor=minor) if left <= t < edge_x]
        labels = [str(t) for t in axis_format.format_ticks(ticks)] if ticks else []
        if values.size == 1:
            ticks, labels = ([], []) if minor else ([float(values[0])], [f"{values[0]:g}"])
        if not minor:
            ticks, labels = [*ticks, column_x], [*labels, STEP_START.replace(" ", "\n")]
        ax.set_xticks(ticks, labels, minor=minor)
    ax.axvspan(edge_x, right, color="0.94", lw=0, zorder=0)
    ax.axvline(edge_x, color="0.5", lw=0.8, ls="--", zorder=1)


def draw_runs(
    ax: Any, ds: xr.Dataset, palette: RegimePalette, *, regime: np.ndarray | None = None
) -> tuple[set[int], list[Any]]:
    """Scatter the runs of a recorded-run store by control values, coloured by regime.

    Step starts among accelerated runs (``accel`` NaN) go in a column of their own right of
    the acceleration axis, or get a marker shape of their own. Returns the regime codes
    present and extra legend handles (marker shapes).
    """
    from matplotlib.lines import Line2D

    codes = np.asarray(ds["regime"].values if regime is None else regime)
    force = np.asarray(ds["force"].values, dtype=np.float64)
    x, marker_dim, notes = choose_run_axes(ds)
    xv = (
        np.arange(force.size, dtype=np.float64)
        if x == "run"
        else np.asarray(ds[x].values, dtype=np.float64)
    )
    step = ~np.isfinite(xv)
    column = None
    if x == "run":
        ax.set_xlabel("run (manifest order)")
    else:
        log = style.set_axis(ax, "x", x, xv[~step], ds[x].attrs)
        if step.any():
            column = _step_column(xv[~step], log)
            xv = np.where(step, column[0], xv)
    style.set_axis(ax, "y", "force", force, ds["force"].attrs)
    colors = [palette.color_of(c) for c in codes]
    handles: list[Any] = []
    if marker_dim is None:
        ax.scatter(xv, force, c=colors, s=46, edgecolors="0.2", linewidths=0.5, zorder=3)
    else:
        mv = np.asarray(ds[marker_dim].values, dtype=np.float64)
        finite = np.isfinite(mv)
        groups = [
            (mv == value, style.format_value(marker_dim, float(value)))
            for value in np.unique(mv[finite])
        ]
        if not finite.all():
            groups.append((~finite, STEP_START))
        for i, (sel, label) in enumerate(groups):
            ax.scatter(
                xv[sel],
                force[sel],
                c=[c for c, s in zip(colors, sel, strict=True) if s],
                marker=MARKERS[i],
                s=46,
                edgecolors="0.2",
                linewidths=0.5,
                zorder=3,
            )
            handles.append(Line2D([], [], ls="", marker=MARKERS[i], color="0.4", label=label))
    if column is not None:
        _mark_step_column(ax, xv[~step], *column)
    for note in notes:
        ax.annotate(note, (0.01, 0.01), xycoords="axes fraction", fontsize=7, color="0.3")
    ax.grid(True, which="both", lw=0.3, color="0.85", zorder=0)
    present = {int(c) for c in np.unique(codes)} & set(palette.codes)
    return present, handles


def legend(
    fig: Any,
    palette: RegimePalette,
    present: Sequence[int],
    extra: Sequence[Any] = (),
    *,
    below: bool = False,
) -> None:
    """One legend for the figure: regimes present, then the extra handles; at the right, or
    ``below`` the panels (where a colour bar takes the right)."""
    handles = palette.legend_handles(sorted(present)) + list(extra)
    if not handles:
        return
    if below:
        fig.legend(
            handles=handles,
            loc="outside lower center",
            fontsize=8,
            frameon=False,
            ncols=1 if max(len(h.get_label()) for h in handles) > 30 else 3,
        )
    else:
        fig.legend(handles=handles, loc="outside right center", fontsize=8, frameon=False)
