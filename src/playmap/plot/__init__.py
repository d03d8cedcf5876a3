"""Figures of result stores: the diagram is picked from the store's dimensions (``cli.md``).

- ``(force, beta)``: Schelleng diagram with the F_max / F_min lines of the store's model;
- ``(force, accel)``: Guettler diagram of the pre-Helmholtz duration with acceptance limits;
- ``(force, bow_speed)``: regime map (with Schelleng's limits at the fixed beta);
- any other pair of swept parameters: regime map; a single one: a regime strip;
- a third swept dimension: a row of panels, one per value (at most :data:`MAX_PANELS`);
- a recorded-run store (dim ``run``): the runs placed by their control values.

Plotting reads Datasets only; matplotlib is imported inside the functions and drawn on an Agg
canvas without pyplot, so no global backend is changed. The format follows the suffix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from playmap.errors import InputError

if TYPE_CHECKING:
    import xarray as xr

#: Figure formats by suffix.
FORMATS = (".png", ".pdf", ".svg")
#: Most panels drawn for a third swept dimension (values are subsampled evenly beyond it).
MAX_PANELS = 6
DPI = 150


def save_figure(fig: Any, path: Path, *, dpi: float = DPI) -> None:
    """Write ``fig`` for a paper: TrueType (Type 42) fonts in PDF, which journals accept where
    they reject matplotlib's default Type 3, and text kept as text in SVG, so it can be
    edited. ``dpi`` sets raster formats (PNG)."""
    from matplotlib import rc_context

    from playmap.io.atomic import replacing

    with (
        rc_context({"pdf.fonttype": 42, "ps.fonttype": 42, "svg.fonttype": "none"}),
        replacing(path) as partial,
    ):
        fig.savefig(partial, dpi=dpi)


__all__ = ["FORMATS", "Diagram", "choose_diagram", "open_store", "plot_path", "plot_store"]


@dataclass(frozen=True)
class Diagram:
    """Which figure a store gets: ``kind`` (``schelleng``, ``guettler``, ``force_speed``,
    ``regime``, ``strip``, ``runs``), the x and y coordinates and the panel dimension."""

    kind: str
    x: str
    y: str | None = None
    panel: str | None = None


def check_format(out: str | Path) -> Path:
    """The figure path, refused unless its suffix is one of :data:`FORMATS`, it is not a
    folder, and no folder above it is a file or a zarr store (a figure written into a store
    would sit among its chunks). Missing folders above it are made when it is written."""
    p = Path(out)
    if p.suffix.lower() not in FORMATS:
        raise InputError(
            str(p), f"unknown figure format {p.suffix or '(no suffix)'!r}; use .png, .pdf or .svg"
        )
    if p.is_dir():
        raise InputError(str(p), "is a folder; give a figure file name")
    for parent in p.parents:
        if parent.is_file():
            raise InputError(str(p), f"{parent} is a file, not a folder")
        if parent.is_dir() and (
            parent.suffix.lower() == ".zarr"
            or any((parent / marker).exists() for marker in (".zgroup", "zarr.json"))
        ):
            raise InputError(str(p), f"lies inside the zarr store {parent}; write it elsewhere")
    return p


def _check_store(ds: xr.Dataset, source: str) -> None:
    if "regime" not in ds.data_vars:
        raise InputError(source, "not a playmap result store: it has no 'regime' variable")
    attrs = ds["regime"].attrs
    if "flag_values" not in attrs or "flag_meanings" not in attrs:
        raise InputError(
            source, "not a playmap result store: 'regime' has no flag_values/flag_meanings"
        )


def choose_diagram(ds: xr.Dataset, source: str = "store") -> Diagram:
    """Pick the diagram for a store from the dimensions of its ``regime`` variable.

    Raises
    ------
    InputError
        Not a playmap store, or more than three swept dimensions.
    """
    _check_store(ds, source)
    dims = [str(d) for d in ds["regime"].dims]
    if "run" in dims:
        if "force" not in ds.coords:
            raise InputError(source, "recorded-run store has no 'force' coordinate along 'run'")
        return Diagram("runs", "run")
    if not dims:
        raise InputError(source, "the regime variable has no swept dimension to plot")
    if len(dims) > 3:
        raise InputError(
            source,
            f"has {len(dims)} swept dimensions ({', '.join(dims)}); plot draws at most 3: "
            "select a slice first (ds.isel(...)) and plot that",
        )
    if len(dims) == 1:
        return Diagram("strip", dims[0])
    pairs = (
        ("schelleng", "beta", "force"),
        ("guettler", "accel", "force"),
        ("force_speed", "bow_speed", "force"),
    )
    for kind, x, y in pairs:
        if x in dims and y in dims:
            rest = [d for d in dims if d not in (x, y)]
            if kind == "guettler" and _guettler_var(ds) is None:
                kind = "regime"
            return Diagram(kind, x, y, rest[0] if rest else None)
    y = "force" if "force" in dims else dims[0]
    x = next(d for d in dims if d != y)
    rest = [d for d in dims if d not in (x, y)]
    return Diagram("regime", x, y, rest[0] if rest else None)


def mask_undone(ds: xr.Dataset) -> xr.Dataset:
    """Cells not yet computed (``done`` False, an interrupted sweep) become missing (NaN),
    so they are drawn blank rather than as failed."""
    if "done" not in ds.data_vars:
        return ds
    done = ds["done"].astype(bool)
    out = ds.copy()
    for name in ("regime", "pre_helmholtz_periods", "pre_helmholtz_s"):
        if name in ds.data_vars and ds[name].dims == done.dims:
            out[name] = ds[name].where(done)
            out[name].attrs = dict(ds[name].attrs)
    out.attrs = dict(ds.attrs)
    return out


def _partial_note(ds: xr.Dataset) -> str:
    """A title line for a store not yet complete (an interrupted or running sweep)."""
    if "done" not in ds.data_vars:
        return ""
    done = np.asarray(ds["done"].values, dtype=bool)
    if done.all():
        return ""
    return f"\npartial store: {int(done.sum())} of {done.size} cells computed (blank: not yet)"


def _guettler_var(ds: xr.Dataset) -> str | None:
    from playmap.plot.guettler import guettler_quantity

    return guettler_quantity(ds)


def _panel_values(ds: xr.Dataset, dim: str | None) -> tuple[list[int | None], str]:
    if dim is None:
        return [None], ""
    n = ds.sizes[dim]
    if n <= MAX_PANELS:
        return list(range(n)), ""
    picks = sorted({round(float(i)) for i in np.linspace(0, n - 1, MAX_PANELS)})
    return [int(i) for i in picks], f" (showing {len(picks)} of {n} values of {dim})"


#: Swept config paths that change the analytic lines -> StoreParams field.
_PARAM_PATHS = {
    "friction.mu_s": "mu_s",
    "friction.mu_d": "mu_d",
    "friction.v0_m_s": "v0_m_s",
    "string.z0_kg_s": "z0_kg_s",
    "string.f0_hz": "f0_hz",
    "gesture.bow_speed_m_s": "bow_speed_m_s",
    "gesture.beta": "beta",
}


def params_for_panel(params: Any, dim: str | None, value: float | None) -> Any:
    """Model values for one panel: a swept friction/string parameter replaces the base value
    (R scales with Z0 at a fixed bridge reflection)."""
    from dataclasses import replace

    if params is None or dim is None or value is None:
        return params
    name = {"bow_speed": "bow_speed_m_s", "beta": "beta"}.get(dim, _PARAM_PATHS.get(dim))
    if name is None or (name == "v0_m_s" and params.v0_m_s is None):  # v0 of another law
        return params
    changes: dict[str, Any] = {name: float(value)}
    if name == "z0_kg_s" and params.z0_kg_s and params.bridge_resistance_kg_s:
        changes["bridge_resistance_kg_s"] = params.bridge_resistance_kg_s * value / params.z0_kg_s
    return replace(params, **changes)


def _title(diagram: Diagram, params: Any, dims: tuple[str, ...] = ()) -> str:
    names = {
        "schelleng": "Schelleng diagram",
        "guettler": "Guettler diagram",
        "force_speed": "Force-speed regime map",
        "regime": "Regime map",
        "strip": "Regime along one swept parameter",
        "runs": "Recorded runs",
    }
    text = names[diagram.kind]
    fixed = []
    if params is not None:
        if (
            diagram.kind in ("schelleng", "guettler")
            and params.bow_speed_m_s is not None
            and (diagram.panel != "bow_speed")
        ):
            fixed.append(f"$v_b$ = {params.bow_speed_m_s:.3g} m/s")
        if (
            diagram.kind in ("guettler", "force_speed")
            and params.beta is not None
            and (diagram.panel != "beta")
        ):
            fixed.append(rf"$\beta$ = {params.beta:.3g}")
        if any(d.startswith(("friction.", "string.")) for d in dims):
            from dataclasses import replace

            swept = {_PARAM_PATHS.get(d) for d in dims}
            params = replace(
                params,
                **{k: None for k in ("z0_kg_s", "f0_hz") if k in swept},
                **(
                    {"mu_s": None, "mu_d": None}
                    if any(d.startswith("friction.") for d in dims)
                    else {}
                ),
            )
        if params.summary:
            fixed.append(params.summary)
    model = f"\n{params.model}" if params is not None and params.model else ""
    return text + (": " + ", ".join(fixed) if fixed else "") + model


def draw_panel(
    ax: Any, ds: xr.Dataset, diagram: Diagram, palette: Any, params: Any
) -> tuple[set[int], list[Any], Any]:
    """Draw one panel of ``diagram`` from a (sliced) dataset.

    Returns the regime codes present, legend handles, and a mappable for a colour bar (Guettler).
    """
    from playmap.plot import guettler, regime_map, schelleng

    if diagram.kind == "schelleng":
        speed = (
            float(ds["bow_speed"].values)
            if "bow_speed" in ds.coords and ds["bow_speed"].ndim == 0
            else None
        )
        present, handles = schelleng.draw_schelleng(
            ax, ds["regime"], palette, params, bow_speed_m_s=speed
        )
        return present, handles, None
    if diagram.kind == "guettler":
        quantity = guettler.guettler_quantity(ds)
        assert quantity is not None
        done = ds["done"] if "done" in ds.data_vars else None
        mesh, handles, limits = guettler.draw_guettler(
            ax, ds[quantity], quantity, params.f0_hz if params else None, done=done
        )
        return set(), handles, (mesh, guettler.colorbar_label(limits))
    if diagram.kind == "strip":
        return regime_map.draw_regime_strip(ax, ds["regime"], diagram.x, palette), [], None
    if diagram.kind == "runs":
        present, handles = regime_map.draw_runs(ax, ds, palette)
        return present, handles, None
    assert diagram.y is not None
    present = regime_map.draw_regime_grid(ax, ds["regime"], diagram.x, diagram.y, palette)
    handles: list[Any] = []
    if diagram.kind == "force_speed":
        p = params
        if p is not None and "beta" in ds.coords and ds["beta"].ndim == 0:
            from dataclasses import replace

            p = replace(p, beta=float(ds["beta"].values))
        handles = regime_map.draw_force_speed_lines(
            ax, np.asarray(ds[diagram.x].values, dtype=np.float64), p
        )
    return present, handles, None


def render(ds: xr.Dataset, source: str = "store") -> Any:
    """Build the figure for one store (a matplotlib Figure on an Agg canvas)."""
    from playmap.plot import regime_map, schelleng, style

    diagram = choose_diagram(ds, source)
    palette = style.regime_palette(ds["regime"].attrs, source)
    partial = _partial_note(ds)
    ds = mask_undone(ds)
    params = schelleng.store_params(ds)
    panels, note = _panel_values(ds, diagram.panel)
    note += partial
    fig = style.new_figure(len(panels), height_in=2.2 if diagram.kind == "strip" else 4.2)
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    present: set[int] = set()
    handles: list[Any] = []
    mappable = None
    for ax, index in zip(axes, panels, strict=True):
        sub = ds if index is None else ds.isel({diagram.panel: index})
        value = None if diagram.panel is None else float(sub[diagram.panel].values)
        got, extra, mappable = draw_panel(
            ax, sub, diagram, palette, params_for_panel(params, diagram.panel, value)
        )
        present |= got
        if not handles:
            handles = extra
        if index is not None and diagram.panel is not None:
            ax.set_title(
                style.format_value(diagram.panel, float(sub[diagram.panel].values)), fontsize=10
            )
        if ax is not axes[0]:
            ax.set_ylabel("")
    dims = tuple(str(d) for d in ds["regime"].dims)
    fig.suptitle(_title(diagram, params, dims) + note, fontsize=10)
    if mappable is not None:
        mesh, label = mappable
        fig.colorbar(mesh, ax=list(axes), label=label, extend="max", shrink=0.9)
    regime_map.legend(fig, palette, sorted(present), handles, below=mappable is not None)
    return fig


def plot_row(stores: dict[str, xr.Dataset], out: str | Path) -> Path:
    """Draw several stores of the same kind of map side by side, one titled panel each (e.g.
    one Schelleng diagram per friction law), with one legend; save to ``out``."""
    from playmap.plot import regime_map, schelleng, style

    path = check_format(out)
    items = list(stores.items())
    if not items:
        raise InputError("stores", "plot_row needs at least one store")
    first = items[0][1]
    diagram = choose_diagram(first, items[0][0])
    palette = style.regime_palette(first["regime"].attrs, items[0][0])
    fig = style.new_figure(len(items), height_in=4.2)
    axes = fig.subplots(1, len(items), squeeze=False, sharey=True)[0]
    present: set[int] = set()
    handles: list[Any] = []
    mappable = None
    for ax, (name, ds) in zip(axes, items, strict=True):
        if choose_diagram(ds, name).kind != diagram.kind:
            raise InputError(name, f"is not a {diagram.kind} map like {items[0][0]}")
        ds = mask_undone(ds)
        got, extra, mappable = draw_panel(ax, ds, diagram, palette, schelleng.store_params(ds))
        present |= got
        handles = handles or extra
        ax.set_title(name, fontsize=10)
        if ax is not axes[0]:
            ax.set_ylabel("")
    if mappable is not None:
        mesh, label = mappable
        fig.colorbar(mesh, ax=list(axes), label=label, extend="max", shrink=0.9)
    regime_map.legend(fig, palette, sorted(present), handles, below=mappable is not None)
    save_figure(fig, path)
    return path


def plot_store(
    ds: xr.Dataset | str | Path,
    out: str | Path,
    *,
    compare: xr.Dataset | str | Path | None = None,
    labels: tuple[str, str] = ("store", "compared store"),
    dpi: float = DPI,
) -> Path:
    """Draw the diagram that fits ``ds`` (or ``ds`` against ``compare``) and save it.

    Parameters
    ----------
    ds
        A result dataset (``shared/spec/results.md``), or the path of its store (opened with
        :func:`open_store`).
    out
        Figure path; format from the suffix (``.png``, ``.pdf``, ``.svg``).
    compare
        A second result dataset (or store path) of the same kind: both maps side by side and a
        map of the cells (or runs) where they disagree.
    labels
        Panel titles of the two stores in a comparison.
    dpi
        Resolution of raster formats (PNG), dots per inch.

    Returns
    -------
    pathlib.Path
        The figure written.

    Raises
    ------
    InputError
        Unknown format, not a playmap store, more than three swept dimensions, stores that
        cannot be compared.
    """
    path = check_format(out)
    if isinstance(ds, (str, Path)):
        ds = open_store(ds)
    if isinstance(compare, (str, Path)):
        compare = open_store(compare)
    if compare is None:
        fig = render(ds)
    else:
        from playmap.plot.compare import render_compare

        fig = render_compare(ds, compare, labels=labels)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=dpi)
    return path


def open_store(path: str | Path) -> xr.Dataset:
    """Open a result store with :func:`xarray.open_zarr`; errors name the path and the rule."""
    import xarray as xr

    p = Path(path)
    if not p.exists():
        raise InputError(str(p), "store does not exist")
    try:
        ds = xr.open_zarr(p)
    except Exception as exc:  # zarr raises several types for "not a zarr store"
        raise InputError(str(p), f"not a zarr store ({type(exc).__name__}: {exc})") from None
    _check_store(ds, str(p))
    return ds


def plot_path(
    store: str | Path, out: str | Path, *, compare: str | Path | None = None, dpi: float = DPI
) -> Path:
    """Open ``store`` (and ``compare``) and draw them with :func:`plot_store`.

    The figure path and ``dpi`` are checked before any store is opened.
    """
    check_format(out)
    if not (math.isfinite(dpi) and 10 <= dpi <= 2400):
        raise InputError("--dpi", f"must be between 10 and 2400, got {dpi:g}")
    ds = open_store(store)
    other = open_store(compare) if compare is not None else None
    try:
        return plot_store(
            ds, out, compare=other, labels=(Path(store).name, Path(compare or "").name), dpi=dpi
        )
    except InputError as exc:
        if exc.source in ("store", "regime"):
            raise InputError(str(store), exc.rule, exc.location) from None
        raise
