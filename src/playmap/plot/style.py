"""One regime palette and the axis rules shared by every figure.

Colours are the Okabe-Ito colour-blind-safe set (Okabe & Ito 2008). Regimes are decoded from
the store's ``flag_values`` / ``flag_meanings`` attributes, so codes added later still get a
colour. Matplotlib is only imported inside functions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from playmap.errors import InputError

#: Okabe-Ito colours by regime name.
REGIME_COLORS: dict[str, str] = {
    "helmholtz": "#009E73",  # bluish green
    "double_slip": "#0072B2",  # blue
    "raucous": "#D55E00",  # vermillion
    "no_stick_slip": "#56B4E9",  # sky blue
    "subharmonic": "#CC79A7",  # reddish purple
    "failed": "#7F7F7F",  # grey: could not be computed
}
#: Okabe-Ito colours left for regime names this module does not know.
SPARE_COLORS = ("#E69F00", "#F0E442", "#000000")
#: Colour of cells without data (NaN, not yet computed).
MISSING_COLOR = "#FFFFFF"
#: Colour marking cells where two maps disagree.
DISAGREE_COLOR = "#000000"
AGREE_COLOR = "#E8E8E8"

#: Plain-language labels for the legend.
REGIME_LABELS: dict[str, str] = {
    "helmholtz": "Helmholtz",
    "double_slip": "double slip",
    "raucous": "raucous",
    "no_stick_slip": "no stick-slip",
    "subharmonic": "subharmonic",
    "failed": "failed",
}

#: Axis labels (with units) for the coordinate names of results.md.
AXIS_LABELS: dict[str, str] = {
    "force": "bow force $F_b$ (N)",
    "beta": r"bow position $\beta$ (from the bridge, / length)",
    "accel": "bow acceleration $a$ (m/s²)",
    "bow_speed": "bow speed $v_b$ (m/s)",
}
_UNIT_TEXT = {"m s-1": "m/s", "m s-2": "m/s²", "kg s-1": "kg/s"}


@dataclass(frozen=True)
class RegimePalette:
    """Regime codes, names and colours decoded from a ``regime`` variable's attributes."""

    codes: tuple[int, ...]
    names: tuple[str, ...]
    colors: tuple[str, ...]

    def color_of(self, code: int) -> str:
        """Colour of a regime code (the missing colour for codes not in the flags)."""
        try:
            return self.colors[self.codes.index(int(code))]
        except ValueError:
            return MISSING_COLOR

    def label_of(self, code: int) -> str:
        """Legend label of a regime code."""
        name = self.names[self.codes.index(int(code))]
        return REGIME_LABELS.get(name, name.replace("_", " "))

    def index_array(self, codes: np.ndarray) -> np.ndarray:
        """Codes mapped to palette positions 0..n-1 as float, NaN where unknown or missing."""
        values = np.asarray(codes, dtype=np.float64)
        out = np.full(values.shape, np.nan)
        for i, code in enumerate(self.codes):
            out[values == code] = i
        return out

    def cmap_norm(self) -> tuple[Any, Any]:
        """A ListedColormap and BoundaryNorm for :meth:`index_array` values."""
        from matplotlib.colors import BoundaryNorm, ListedColormap

        cmap = ListedColormap(list(self.colors)).with_extremes(bad=MISSING_COLOR)
        norm = BoundaryNorm(np.arange(len(self.codes) + 1) - 0.5, len(self.codes))
        return cmap, norm

    def legend_handles(self, present: Sequence[int] | None = None) -> list[Any]:
        """Patches for the legend: the regimes in ``present`` (all when None), code order."""
        from matplotlib.patches import Patch

        show = self.codes if present is None else [c for c in self.codes if c in set(present)]
        return [
            Patch(
                facecolor=self.color_of(c), edgecolor="0.3", linewidth=0.5, label=self.label_of(c)
            )
            for c in show
        ]


def regime_palette(attrs: Mapping[str, Any], source: str = "regime") -> RegimePalette:
    """Decode ``flag_values`` and ``flag_meanings`` into a :class:`RegimePalette`.

    Raises
    ------
    InputError
        The attributes are missing or disagree in length.
    """
    values = attrs.get("flag_values")
    meanings = attrs.get("flag_meanings")
    if values is None or meanings is None:
        raise InputError(source, "the regime variable has no flag_values/flag_meanings attributes")
    codes = tuple(int(v) for v in np.atleast_1d(np.asarray(values)))
    names = tuple(str(meanings).split())
    if len(codes) != len(names):
        raise InputError(
            source, f"flag_values has {len(codes)} codes but flag_meanings {len(names)} names"
        )
    spare = iter(SPARE_COLORS * (1 + len(names)))
    colors = tuple(REGIME_COLORS.get(n) or next(spare) for n in names)
    return RegimePalette(codes=codes, names=names, colors=colors)


def use_log(values: np.ndarray) -> bool:
    """Log axis where every value is > 0 and they span a decade or more, or where they are
    log-spaced (constant ratio) over more than a factor of 3; never for three or more evenly
    spaced values (a grid swept linearly, as Guettler's scans are, keeps linear axes: on a log
    axis its first cell would span a factor of three and its last a few per cent)."""
    v = np.unique(np.asarray(values, dtype=np.float64))
    v = v[np.isfinite(v)]
    if v.size < 2 or v.min() <= 0:
        return False
    if v.size >= 3:
        steps = np.diff(v)
        if np.allclose(steps, steps[0], rtol=1e-6):
            return False
    span = v.max() / v.min()
    if span >= 10.0 * (1 - 1e-9):
        return True
    if v.size >= 3 and span > 3.0:
        ratios = v[1:] / v[:-1]
        return bool(np.allclose(ratios, ratios[0], rtol=1e-6))
    return False


def cell_edges(values: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around sorted centres: geometric midpoints on log axes, else arithmetic."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 1:
        return v * np.array([0.9, 1.1]) if log or v[0] != 0 else np.array([-0.5, 0.5])
    x = np.log(v) if log else v
    mid = 0.5 * (x[1:] + x[:-1])
    edges = np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])
    return np.exp(edges) if log else edges


def cell_outline(x_edges: np.ndarray, y_edges: np.ndarray, inside: np.ndarray) -> list[Any]:
    """Line segments ``[(x0, y0), (x1, y1)]`` along the cell edges that separate the cells
    where ``inside`` (shape ``(len(y_edges) - 1, len(x_edges) - 1)``) is True from the rest and
    from the outside of the grid: the region's outline, following the cells as they are."""
    m = np.pad(np.asarray(inside, dtype=bool), 1)
    segments: list[Any] = []
    rows, cols = np.nonzero(m[1:-1, 1:] != m[1:-1, :-1])  # across x: a vertical edge
    segments += [
        [(x_edges[j], y_edges[i]), (x_edges[j], y_edges[i + 1])]
        for i, j in zip(rows, cols, strict=True)
    ]
    rows, cols = np.nonzero(m[1:, 1:-1] != m[:-1, 1:-1])  # across y: a horizontal edge
    segments += [
        [(x_edges[j], y_edges[i]), (x_edges[j + 1], y_edges[i])]
        for i, j in zip(rows, cols, strict=True)
    ]
    return segments


def axis_label(name: str, attrs: Mapping[str, Any] | None = None) -> str:
    """Axis label with units for a coordinate (known names, else ``long_name (units)``)."""
    if name in AXIS_LABELS:
        return AXIS_LABELS[name]
    attrs = attrs or {}
    long_name = str(attrs.get("long_name", name))
    units = str(attrs.get("units", ""))
    units = _UNIT_TEXT.get(units, units)
    return long_name if units in ("", "1") else f"{long_name} ({units})"


def set_axis(ax: Any, which: str, name: str, values: np.ndarray, attrs: Mapping[str, Any]) -> bool:
    """Label an axis and make it logarithmic where :func:`use_log` says; returns ``log``."""
    log = use_log(values)
    axis = ax.xaxis if which == "x" else ax.yaxis
    axis.set_label_text(axis_label(name, attrs))
    if log:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        _plain_log_ticks(axis, np.asarray(values, dtype=np.float64))
    return log


def _plain_log_ticks(axis: Any, values: np.ndarray) -> None:
    """Plain numbers (0.05, 2) on log axes; minor labels at 2 and 5 only over short spans."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    v = values[np.isfinite(values) & (values > 0)]
    decades = math.log10(v.max() / v.min()) if v.size else 0.0
    axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    if decades <= 1.6:
        axis.set_minor_locator(LogLocator(base=10, subs=(2.0, 5.0)))
        axis.set_minor_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    else:
        axis.set_minor_formatter(NullFormatter())


def new_figure(n_panels: int = 1, *, width_in: float = 5.2, height_in: float = 4.2) -> Any:
    """A matplotlib Figure on the Agg canvas (no pyplot, no global backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if n_panels > 1:
        width_in = min(width_in, 4.0)
    fig = Figure(figsize=(width_in * n_panels + 1.6, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def format_value(name: str, value: float) -> str:
    """``beta = 0.0899`` style text for panel titles, with units."""
    units = {"force": " N", "accel": " m/s²", "bow_speed": " m/s"}.get(name, "")
    symbol = {"force": "$F_b$", "beta": r"$\beta$", "accel": "$a$", "bow_speed": "$v_b$"}.get(
        name, name
    )
    return f"{symbol} = {value:.3g}{units}"
