"""Guettler diagram: pre-Helmholtz duration over (bow acceleration, bow force).

The acceptance limits are those of Guettler & Askenfelt 1997 (physics.md §5): listeners
accepted "prolonged-period" transients up to 50 ms and "multiple slipping" transients up to
90 ms. Where the store holds ``pre_helmholtz_periods`` the limits are converted to periods at the
model's fundamental (``n = t f0``, stated in the legend); without a known fundamental the
nominal 10 and 18 periods of the original 196 Hz experiment are used, and the legend says so.
Where only ``pre_helmholtz_s`` is stored the map is in milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from playmap.plot import style

#: Guettler & Askenfelt 1997 acceptance limits, s: prolonged periods, multiple slipping.
ACCEPT_PROLONGED_S = 0.050
ACCEPT_MULTIPLE_S = 0.090
#: The same in nominal periods of the experiment's violin open G (196 Hz).
ACCEPT_PROLONGED_PERIODS = 10.0
ACCEPT_MULTIPLE_PERIODS = 18.0
#: Galluzzo's scans cap the count at 25 periods; the colour scale reaches at least that far.
CAP_PERIODS = 25.0
NEVER_COLOR = "#BBBBBB"


@dataclass(frozen=True)
class Limits:
    """Acceptance limits in the plotted unit, with legend texts."""

    prolonged: float
    multiple: float
    unit: str
    prolonged_label: str
    multiple_label: str


def guettler_quantity(ds: xr.Dataset) -> str | None:
    """The variable a Guettler diagram shows: periods if stored, else seconds, else None."""
    for name in ("pre_helmholtz_periods", "pre_helmholtz_s"):
        if name in ds.data_vars:
            return name
    return None


def acceptance_limits(quantity: str, f0_hz: float | None) -> Limits:
    """Guettler-Askenfelt limits in the unit of ``quantity`` (periods or ms)."""
    if quantity == "pre_helmholtz_s":
        return Limits(
            50.0,
            90.0,
            "ms",
            "50 ms: prolonged periods accepted",
            "90 ms: multiple slipping accepted",
        )
    if f0_hz is None:
        return Limits(
            ACCEPT_PROLONGED_PERIODS,
            ACCEPT_MULTIPLE_PERIODS,
            "periods",
            "10 periods (50 ms at 196 Hz): prolonged periods accepted",
            "18 periods (90 ms at 196 Hz): multiple slipping accepted",
        )
    p50, p90 = ACCEPT_PROLONGED_S * f0_hz, ACCEPT_MULTIPLE_S * f0_hz
    return Limits(
        p50,
        p90,
        "periods",
        f"50 ms = {p50:.3g} periods at {f0_hz:.4g} Hz: prolonged periods accepted",
        f"90 ms = {p90:.3g} periods at {f0_hz:.4g} Hz: multiple slipping accepted",
    )


def draw_guettler(
    ax: Any,
    values: xr.DataArray,
    quantity: str,
    f0_hz: float | None,
    *,
    done: xr.DataArray | None = None,
) -> tuple[Any, list[Any], Limits]:
    """Colour map of the pre-Helmholtz duration over (accel, force) with the limit contours.

    NaN cells never reach Helmholtz motion (grey); cells with ``done`` False are not computed
    yet (blank). Returns the mesh (for a colour bar), legend handles and the limits used.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    da = values.transpose("force", "accel").sortby(["force", "accel"])
    xv = np.asarray(da["accel"].values, dtype=np.float64)
    yv = np.asarray(da["force"].values, dtype=np.float64)
    xlog = style.set_axis(ax, "x", "accel", xv, da["accel"].attrs)
    ylog = style.set_axis(ax, "y", "force", yv, da["force"].attrs)
    z = np.asarray(da.values, dtype=np.float64)
    limits = acceptance_limits(quantity, f0_hz)
    if limits.unit == "ms":
        z = z * 1e3
    vmax = max(CAP_PERIODS if limits.unit == "periods" else 125.0, 1.25 * limits.multiple)
    from matplotlib import colormaps

    cmap = colormaps["viridis"].with_extremes(bad=NEVER_COLOR, over=colormaps["viridis"](1.0))
    mesh = ax.pcolormesh(
        style.cell_edges(xv, xlog),
        style.cell_edges(yv, ylog),
        np.ma.masked_invalid(z),
        cmap=cmap,
        vmin=0.0,
        vmax=vmax,
        shading="flat",
        rasterized=True,
    )
    handles: list[Any] = []
    pending = np.zeros(z.shape, dtype=bool)
    if done is not None:
        pending = ~np.asarray(
            done.transpose("force", "accel").sortby(["force", "accel"]).values, dtype=bool
        )
        if pending.any():
            from matplotlib.colors import ListedColormap

            ax.pcolormesh(
                style.cell_edges(xv, xlog),
                style.cell_edges(yv, ylog),
                np.ma.masked_where(~pending, np.ones(z.shape)),
                cmap=ListedColormap([style.MISSING_COLOR]),
                shading="flat",
            )
            handles.append(
                Patch(
                    facecolor=style.MISSING_COLOR, edgecolor="0.3", lw=0.5, label="not computed yet"
                )
            )
    if z.shape[0] >= 2 and z.shape[1] >= 2:
        from matplotlib.collections import LineCollection

        # the accepted cells outlined as they are (an interpolated contour cuts through
        # cells, and on a coarse grid leaves accepted cells outside its line)
        x_edges, y_edges = style.cell_edges(xv, xlog), style.cell_edges(yv, ylog)
        lines = (
            (limits.prolonged, "-", limits.prolonged_label),
            (limits.multiple, "--", limits.multiple_label),
        )
        for level, ls, _label in reversed(lines):  # the stricter limit on top where they meet
            accepted = np.isfinite(z) & (z <= level)
            if accepted.any():
                segments = style.cell_outline(x_edges, y_edges, accepted)
                ax.add_collection(LineCollection(segments, colors="white", linewidths=2.4))
                ax.add_collection(
                    LineCollection(segments, colors="black", linewidths=1.3, linestyles=ls)
                )
        for _level, ls, label in lines:
            handles.append(Line2D([], [], color="black", ls=ls, lw=1.3, label=label))
    if not np.isfinite(z[~pending]).all():
        handles.append(
            Patch(facecolor=NEVER_COLOR, edgecolor="0.3", lw=0.5, label="never reaches Helmholtz")
        )
    return mesh, handles, limits


def colorbar_label(limits: Limits) -> str:
    """Colour-bar text for the duration shown."""
    if limits.unit == "ms":
        return "pre-Helmholtz duration (ms)"
    return "pre-Helmholtz duration (nominal periods)"
