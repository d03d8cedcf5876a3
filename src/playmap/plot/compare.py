"""``--compare``: two maps of the same kind side by side, plus where they disagree.

Grid stores are matched on the coordinate values they share (to a relative 1e-9), which must be
all of one store's values along each dimension (the same grid, or one nested in the other);
recorded-run
stores on ``run_id``. The third panel marks the cells whose regime differs; for Guettler
diagrams it shows the absolute difference of the pre-Helmholtz duration, with cells where only
one store reaches Helmholtz in black. A recorded-run store against a Schelleng map (a model's,
e.g. ``playmap diagnose --out-config`` swept) draws the runs on the map, each ringed where the
map's nearest cell gives another regime.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from playmap.errors import InputError
from playmap.plot import style


def _match_grid(a: xr.Dataset, b: xr.Dataset, dims: list[str]) -> tuple[xr.Dataset, xr.Dataset]:
    sel_a: dict[str, np.ndarray] = {}
    sel_b: dict[str, np.ndarray] = {}
    for dim in dims:
        if dim not in b.dims:
            raise InputError("--compare", f"the second store has no dimension {dim!r}")
        av = np.asarray(a[dim].values, dtype=np.float64)
        bv = np.asarray(b[dim].values, dtype=np.float64)
        close = np.isclose(av[:, None], bv[None, :], rtol=1e-9, atol=0.0)
        ia = np.flatnonzero(close.any(axis=1))
        if ia.size == 0:
            raise InputError("--compare", f"the two stores share no value of {dim!r}")
        if ia.size < min(av.size, bv.size):
            # two grids that meet at a few values (their ends, say) would be compared on
            # those alone, drawn as a few huge cells: refused rather than drawn misleadingly
            raise InputError(
                "--compare",
                f"the two stores share only {ia.size} of their {av.size} and {bv.size} values "
                f"of {dim!r}: compare stores swept over the same values, or one over a "
                "subset of the other's",
            )
        sel_a[dim] = ia
        sel_b[dim] = np.argmax(close[ia], axis=1)
    a2 = a.isel(sel_a)
    b2 = b.isel(sel_b).assign_coords({d: a2[d] for d in dims})
    return a2, b2


def _match_runs(a: xr.Dataset, b: xr.Dataset) -> tuple[xr.Dataset, xr.Dataset]:
    if "run_id" not in a.coords or "run_id" not in b.coords:
        raise InputError("--compare", "recorded-run stores are matched on run_id; one has none")
    ids_b = {str(r): i for i, r in enumerate(b["run_id"].values)}
    pairs = [(i, ids_b[str(r)]) for i, r in enumerate(a["run_id"].values) if str(r) in ids_b]
    if not pairs:
        raise InputError("--compare", "the two recorded-run stores share no run_id")
    ia, ib = (np.array(p) for p in zip(*pairs, strict=True))
    return a.isel(run=ia), b.isel(run=ib)


def disagreement(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """1.0 where regimes differ, 0.0 where equal, NaN where either is missing (NaN)."""
    av = np.asarray(a, dtype=np.float64)
    bv = np.asarray(b, dtype=np.float64)
    out = (av != bv).astype(np.float64)
    out[~(np.isfinite(av) & np.isfinite(bv))] = np.nan
    return out


def nearest_cells(grid: xr.Dataset, runs: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """For each run, the regime of the Schelleng map's nearest cell (nearest in log force and
    log beta) and whether the run lies inside the map's range (else its regime is -1)."""
    regime = grid["regime"].transpose("force", "beta")
    fg = np.asarray(regime["force"].values, dtype=np.float64)
    bg = np.asarray(regime["beta"].values, dtype=np.float64)
    fr = np.asarray(runs["force"].values, dtype=np.float64)
    br = np.asarray(runs["beta"].values, dtype=np.float64)
    i = np.abs(np.log(fr)[:, None] - np.log(fg)[None, :]).argmin(axis=1)
    j = np.abs(np.log(br)[:, None] - np.log(bg)[None, :]).argmin(axis=1)
    inside = (fr >= fg.min()) & (fr <= fg.max()) & (br >= bg.min()) & (br <= bg.max())
    codes = np.asarray(regime.values, dtype=np.float64)[i, j]
    inside &= np.isfinite(codes)  # a cell not computed yet
    return np.where(inside, codes, -1).astype(int), inside


def render_runs_on_map(
    grid: xr.Dataset, runs: xr.Dataset, *, labels: tuple[str, str] = ("map", "runs")
) -> Any:
    """The runs of a recorded-run store drawn on a Schelleng map, coloured by their measured
    regime and ringed where the map's nearest cell gives another one (a Figure)."""
    from matplotlib.lines import Line2D

    from playmap.plot import choose_diagram, draw_panel, mask_undone, regime_map, schelleng

    diagram = choose_diagram(grid, labels[0])
    if diagram.kind != "schelleng" or diagram.panel is not None:
        raise InputError("--compare", "draws recorded runs on a 2-D (force, beta) map only")
    if "beta" not in runs.coords:
        raise InputError("--compare", "the recorded-run store has no 'beta' coordinate")
    grid, runs = mask_undone(grid), mask_undone(runs)
    palette = style.regime_palette(grid["regime"].attrs, labels[0])
    fig = style.new_figure(1, height_in=4.2)
    ax = fig.subplots(1, 1)
    present, handles, _ = draw_panel(ax, grid, diagram, palette, schelleng.store_params(grid))
    measured = np.asarray(runs["regime"].values, dtype=np.float64)
    model, inside = nearest_cells(grid, runs)
    done = np.isfinite(measured)
    differ = inside & done & (model != np.where(done, measured, -2))
    beta = np.asarray(runs["beta"].values, dtype=np.float64)
    force = np.asarray(runs["force"].values, dtype=np.float64)
    colors = [palette.color_of(int(c)) if np.isfinite(c) else "white" for c in measured]
    ax.scatter(beta, force, c=colors, s=54, edgecolors="0.15", linewidths=0.8, zorder=4)
    ax.scatter(
        beta[differ], force[differ], s=170, facecolors="none", edgecolors="black",
        linewidths=1.6, zorder=5,
    )  # fmt: skip
    present |= {int(c) for c in measured[done]} & set(palette.codes)
    handles = [
        *handles,
        Line2D([], [], ls="", marker="o", color="0.6", mec="0.15", label="recorded run"),
        Line2D([], [], ls="", marker="o", mfc="none", mec="black", ms=11, mew=1.6,
               label="the map's regime differs"),
    ]  # fmt: skip
    n = int((inside & done).sum())
    k = int(differ.sum())
    outside = int((~inside & done).sum())
    note = f"; {outside} outside the map" if outside else ""
    ax.set_title(f"{labels[1]} on {labels[0]}: {k} of {n} runs disagree{note}", fontsize=10)
    regime_map.legend(fig, palette, sorted(present), handles)
    return fig


def config_differences(a: xr.Dataset, b: xr.Dataset, *, limit: int = 4) -> str:
    """The model values that differ between two stores' recorded configs, as
    ``"friction.mu_s 0.8 vs 1"`` (the grids left out; at most ``limit``, then a count); empty
    where either store records no config."""
    from playmap import config
    from playmap.config import recorded_config

    fa, fb = recorded_config(dict(a.attrs)), recorded_config(dict(b.attrs))
    if fa is None or fb is None:
        return ""
    return config.config_differences(fa, fb, skip=("grid", "sweep"), limit=limit)


def _suptitle(fig: Any, what: str, labels: tuple[str, str], a: xr.Dataset, b: xr.Dataset) -> None:
    differs = config_differences(a, b)
    line = f"{what} compared: {labels[0]} vs {labels[1]}"
    fig.suptitle(line + (f"\nmodels differ in: {differs}" if differs else ""), fontsize=10)


#: Names of the diagrams, for messages.
_DIAGRAM_NAMES = {
    "schelleng": "a Schelleng diagram",
    "guettler": "a Guettler diagram",
    "force_speed": "a force-speed map",
    "regime": "a regime map",
}


def describe(diagram: Any) -> str:
    """A :class:`~playmap.plot.Diagram` in words: ``a Guettler diagram (force x accel)``,
    ``a recorded-run store``."""
    if diagram.kind == "runs":
        return "a recorded-run store"
    if diagram.kind == "strip" or diagram.y is None:
        return f"a regime strip over {diagram.x}"
    return f"{_DIAGRAM_NAMES.get(diagram.kind, 'a map')} ({diagram.y} x {diagram.x})"


def render_compare(
    a: xr.Dataset, b: xr.Dataset, *, labels: tuple[str, str] = ("store", "compared store")
) -> Any:
    """Figure with ``a``, ``b`` and their disagreement (a matplotlib Figure, Agg canvas); a
    recorded-run store and a Schelleng map: :func:`render_runs_on_map`."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from playmap.plot import choose_diagram, draw_panel, mask_undone, regime_map, schelleng

    da = choose_diagram(a, labels[0])
    db = choose_diagram(b, labels[1])
    kinds = (da.kind, db.kind)
    if kinds == ("schelleng", "runs"):
        return render_runs_on_map(a, b, labels=labels)
    if kinds == ("runs", "schelleng"):
        return render_runs_on_map(b, a, labels=(labels[1], labels[0]))
    if (da.kind, da.x, da.y) != (db.kind, db.x, db.y):
        raise InputError(
            "--compare",
            f"cannot compare {describe(da)} with {describe(db)}: compare two maps of the same "
            "kind over the same swept parameters, two recorded-run stores, or a recorded-run "
            "store with a Schelleng diagram (force x beta)",
        )
    if da.panel is not None or db.panel is not None:
        raise InputError(
            "--compare",
            "compares 2-D maps and recorded-run stores; select a slice of the 3-D sweep",
        )
    a, b = mask_undone(a), mask_undone(b)
    dims = [str(d) for d in a["regime"].dims]
    a2, b2 = _match_runs(a, b) if da.kind == "runs" else _match_grid(a, b, dims)
    palette = style.regime_palette(a["regime"].attrs, labels[0])
    fig = style.new_figure(3, width_in=4.4)
    axes = fig.subplots(1, 3, sharey=True)
    present: set[int] = set()
    handles: list[Any] = []
    meshes = []
    for ax, ds, label in zip(axes[:2], (a2, b2), labels, strict=True):
        params = schelleng.store_params(ds)
        got, extra, mappable = draw_panel(ax, ds, da, palette, params)
        if params.f0_hz is not None:
            label = f"{label} ($f_0$ = {params.f0_hz:.4g} Hz)"
        present |= got
        seen = {h.get_label() for h in handles}
        handles += [h for h in extra if h.get_label() not in seen]
        if mappable is not None:
            meshes.append(mappable)
        ax.set_title(label, fontsize=10)
    axes[1].set_ylabel("")
    axes[2].set_ylabel("")

    ax = axes[2]
    if da.kind == "guettler":
        from playmap.plot.guettler import guettler_quantity

        q = guettler_quantity(a2)
        if q is None or q not in b2:
            raise InputError("--compare", "both Guettler stores need the same duration variable")
        va = a2[q].transpose("force", "accel").sortby(["force", "accel"])
        vb = b2[q].transpose("force", "accel").sortby(["force", "accel"])
        za, zb = np.asarray(va.values, np.float64), np.asarray(vb.values, np.float64)
        scale, unit = (1e3, "ms") if q == "pre_helmholtz_s" else (1.0, "periods")
        diff = (za - zb) * scale  # signed: which store settles sooner
        one_sided = np.isfinite(za) != np.isfinite(zb)
        xv = np.asarray(va["accel"].values, np.float64)
        yv = np.asarray(va["force"].values, np.float64)
        xlog = style.set_axis(ax, "x", "accel", xv, va["accel"].attrs)
        ylog = style.set_axis(ax, "y", "force", yv, va["force"].attrs)
        xe, ye = style.cell_edges(xv, xlog), style.cell_edges(yv, ylog)
        from matplotlib import colormaps

        from playmap.plot.guettler import CAP_PERIODS

        cap = CAP_PERIODS if unit == "periods" else 125.0  # the maps' own colour caps
        top = float(np.nanmax(np.abs(diff))) if np.isfinite(diff).any() else 0.0
        vmax = min(max(top, 1.0), cap)
        mesh = ax.pcolormesh(
            xe,
            ye,
            np.ma.masked_invalid(diff),
            cmap=colormaps["RdBu_r"],
            vmin=-vmax,
            vmax=vmax,
            shading="flat",
        )
        black = ListedColormap([style.DISAGREE_COLOR])
        ax.pcolormesh(
            xe, ye, np.ma.masked_where(~one_sided, np.ones_like(diff)), cmap=black, shading="flat"
        )
        extend = "both" if top > vmax else "neither"
        fig.colorbar(
            mesh, ax=ax, label=f"{labels[0]} − {labels[1]} ({unit})", shrink=0.9, extend=extend
        )
        n_bad = int(one_sided.sum())
        ax.set_title(f"difference; black: Helmholtz in one only ({n_bad} cells)", fontsize=9)
        handles.append(
            Patch(facecolor=style.DISAGREE_COLOR, label="reaches Helmholtz in one store only")
        )
        if (~np.isfinite(za) & ~np.isfinite(zb)).any():
            handles.append(
                Patch(
                    facecolor="white", edgecolor="0.3", lw=0.5, label="reaches Helmholtz in neither"
                )
            )
        ax.set_ylabel("")
        if meshes:
            mesh_a, label = meshes[0]
            fig.colorbar(mesh_a, ax=list(axes[:2]), label=label, extend="max", shrink=0.9)
        regime_map.legend(fig, palette, [], handles, below=True)
        _suptitle(fig, "Guettler diagrams", labels, a, b)
        return fig

    mismatch = disagreement(a2["regime"].values, b2["regime"].values)
    if da.kind == "runs":
        codes = np.where(np.isnan(mismatch), -999, mismatch).astype(int)
        regime_map.draw_runs(ax, a2.assign(regime=("run", codes)), _agree_palette())
    elif da.kind == "strip":
        idx = xr.DataArray(mismatch, dims=a2["regime"].dims, coords=a2["regime"].coords)
        regime_map.draw_regime_strip(ax, idx, da.x, _agree_palette())
    else:
        assert da.y is not None
        grid = xr.DataArray(mismatch, dims=a2["regime"].dims, coords=a2["regime"].coords)
        regime_map.draw_regime_grid(ax, grid, da.x, da.y, _agree_palette())
    n = int(np.isfinite(mismatch).sum())
    k = int(np.nansum(mismatch))
    unit = "runs" if da.kind == "runs" else "cells"
    pct = 100.0 * k / n if n else 0.0
    ax.set_title(f"disagree: {k} of {n} {unit} ({pct:.0f}%)", fontsize=10)
    ax.set_ylabel("")
    handles = [
        *handles,
        Patch(facecolor=style.AGREE_COLOR, edgecolor="0.3", lw=0.5, label="same regime"),
        Patch(facecolor=style.DISAGREE_COLOR, edgecolor="0.3", lw=0.5, label="regimes differ"),
    ]
    regime_map.legend(fig, palette, sorted(present), handles)
    _suptitle(fig, "Regime maps", labels, a, b)
    return fig


def _agree_palette() -> style.RegimePalette:
    return style.RegimePalette(
        codes=(0, 1), names=("agree", "disagree"), colors=(style.AGREE_COLOR, style.DISAGREE_COLOR)
    )
