"""playmap.plot and ``playmap plot``: diagram choice, analytic lines, palette, formats, errors."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from playmap.cli import app
from playmap.errors import InputError
from playmap.plot import choose_diagram, plot_store, render
from playmap.plot.guettler import acceptance_limits
from playmap.plot.schelleng import bridge_resistance_kg_s, f_max_n, store_params
from playmap.plot.style import REGIME_COLORS, axis_label, regime_palette, use_log
from playmap.schema import Regime, regime_attrs
from playmap.testing import synthetic_result_dataset, synthetic_run_dataset

F = np.geomspace(0.01, 10, 12)
B = np.geomspace(0.02, 0.2, 9)
A = np.linspace(0.15, 3.15, 8)
V = np.geomspace(0.02, 0.4, 6)


def schelleng_ds(**config) -> xr.Dataset:
    return synthetic_result_dataset({"force": F, "beta": B}, config=config or None)


def write_store(ds: xr.Dataset, path: Path) -> Path:
    ds.to_zarr(path, mode="w", zarr_format=2)
    return path


def lines_by_label(fig, start: str):
    return [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_label().startswith(start)]


def loglog_slope(line) -> float:
    x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


# ------------------------------------------------------------------ diagram choice
@pytest.mark.parametrize(
    ("coords", "kind", "x", "panel"),
    [
        ({"force": F, "beta": B}, "schelleng", "beta", None),
        ({"beta": B, "force": F}, "schelleng", "beta", None),
        ({"force": F, "accel": A}, "guettler", "accel", None),
        ({"force": F, "bow_speed": V}, "force_speed", "bow_speed", None),
        ({"force": F, "beta": B, "bow_speed": V[:3]}, "schelleng", "beta", "bow_speed"),
        ({"force": F, "friction.mu_s": [0.6, 0.8]}, "regime", "friction.mu_s", None),
        ({"beta": B}, "strip", "beta", None),
    ],
)
def test_diagram_follows_the_dims(coords, kind, x, panel):
    d = choose_diagram(synthetic_result_dataset(coords))
    assert (d.kind, d.x, d.panel) == (kind, x, panel)
    if kind != "strip":
        assert d.y == "force"


def test_run_store_and_bad_stores():
    runs = synthetic_run_dataset([0.5, 1.0], [0.1, 0.1], [0.1, 0.2])
    assert choose_diagram(runs).kind == "runs"
    four = synthetic_result_dataset(
        {"force": F[:2], "beta": B[:2], "bow_speed": V[:2], "accel": A[:2]}
    )
    with pytest.raises(InputError, match="4 swept dimensions"):
        choose_diagram(four)
    with pytest.raises(InputError, match="no 'regime' variable"):
        choose_diagram(xr.Dataset({"x": ("force", F)}))
    bare = schelleng_ds()
    bare["regime"].attrs = {}
    with pytest.raises(InputError, match="flag_values"):
        choose_diagram(bare)


# ------------------------------------------------------------------ Schelleng lines
def test_schelleng_lines_for_the_hyperbolic_curve_take_the_drop_at_the_slip_speed():
    # Schoonderwaldt, Guettler & Askenfelt 2008 (physics.md §4): the friction drop at the
    # Helmholtz slip speed v_b / beta is dmu v_b / (v_b + beta v0)
    ds = schelleng_ds(**{"friction.mu_s": 1.0, "friction.mu_d": 0.4, "friction.v0_m_s": 0.3})
    fig = render(ds)
    (fmax,) = lines_by_label(fig, "$F_{max}")
    (fmin,) = lines_by_label(fig, "$F_{min}")
    params = store_params(ds)
    r = params.bridge_resistance_kg_s
    assert f"R = {r:.3g} kg/s (bridge loss of the model at 2000 Hz)" in fmin.get_label()
    for line, expected in (
        (fmax, lambda b: 2 * 0.55 * (0.1 + b * 0.3) / (b * 0.6)),
        (fmin, lambda b: 0.55**2 * (0.1 + b * 0.3) / (2 * r * b**2 * 0.6)),
    ):
        beta, force = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        np.testing.assert_allclose(force, expected(beta), rtol=1e-12)
    # the drop at the slip speed is smaller than mu_s - mu_d: the lines lie above Schelleng's
    assert loglog_slope(fmax) > -1.0 and loglog_slope(fmin) > -2.0


def test_schelleng_lines_of_other_laws_have_slopes_minus_one_and_minus_two():
    ds = schelleng_ds(**{"friction.law": "exponential"})
    fig = render(ds)
    (fmax,) = lines_by_label(fig, "$F_{max}")
    (fmin,) = lines_by_label(fig, "$F_{min}")
    assert loglog_slope(fmax) == pytest.approx(-1.0)
    assert loglog_slope(fmin) == pytest.approx(-2.0)
    params = store_params(ds)
    dmu = params.mu_s - params.mu_d
    beta, force = fmax.get_xdata()[0], fmax.get_ydata()[0]
    assert force == pytest.approx(2 * 0.55 * 0.1 / (beta * dmu))  # 2 Z0 v_b / (beta dmu)


def test_the_bridge_resistance_is_taken_at_the_reference_frequency():
    from playmap.config import load_config

    string = load_config().string
    l0, l2 = string.loss_coefficients()
    loss_ref = l0 + l2 * (string.q_ref_hz / string.fundamental_hz) ** 2
    params = store_params(schelleng_ds())
    z0 = string.impedance_kg_s
    assert params.bridge_resistance_kg_s == pytest.approx(
        bridge_resistance_kg_s(z0, loss_ref, string.bridge_loss_share)
    )
    # the loss at f_ref is pi n_ref / Q_ref per round trip (Q 120 at 2 kHz: R about 6 kg/s)
    n_ref = string.q_ref_hz / string.fundamental_hz
    assert loss_ref == pytest.approx(math.pi * n_ref / string.reference_q)
    assert 3.0 < params.bridge_resistance_kg_s < 12.0


def test_lines_follow_the_store_not_a_default():
    low = store_params(schelleng_ds(**{"string.preset": "violin_g"}))
    assert low.z0_kg_s == 0.35 and low.f0_hz == 196.0
    fig = render(schelleng_ds(**{"gesture.bow_speed_m_s": 0.2}))
    (fmax,) = lines_by_label(fig, "$F_{max}")
    beta, force = fmax.get_xdata()[0], fmax.get_ydata()[0]
    assert force == pytest.approx(2 * 0.55 * (0.2 + beta * 0.2) / (beta * 0.5))


def test_bridge_resistance_reproduces_the_bridge_reflection():
    z0, l0, share = 0.55, 0.006, 0.5
    r = bridge_resistance_kg_s(z0, l0, share)
    assert (r - z0) / (r + z0) == pytest.approx(math.exp(-share * l0))
    assert bridge_resistance_kg_s(z0, 0.0, 0.5) is None


def test_store_without_config_draws_no_lines_but_says_so():
    ds = schelleng_ds()
    ds.attrs = {}
    fig = render(ds)
    assert not lines_by_label(fig, "$F_")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("analytic lines omitted" in t for t in texts)


def test_sweep_style_config_with_grid_table_is_read():
    import json

    ds = schelleng_ds()
    cfg = json.loads(ds.attrs["config_json"])
    cfg["grid"] = {"force": {"values": list(F)}}
    ds.attrs["config_json"] = json.dumps(cfg)
    assert store_params(ds).z0_kg_s == 0.55


def test_three_d_sweep_gives_one_panel_per_value_with_its_own_speed():
    ds = synthetic_result_dataset({"force": F, "beta": B, "bow_speed": [0.05, 0.1, 0.2]})
    fig = render(ds)
    fmax = lines_by_label(fig, "$F_{max}")
    assert len(fmax) == 3
    b0 = [ln.get_xdata()[0] for ln in fmax]
    f0 = [ln.get_ydata()[0] * b for ln, b in zip(fmax, b0, strict=True)]
    # F_max beta ∝ v_b + beta v0 (hyperbolic curve, v0 = 0.2 m/s)
    u = np.array([0.05, 0.1, 0.2]) + np.array(b0) * 0.2
    np.testing.assert_allclose(np.array(f0) / f0[0], u / u[0])
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["$v_b$ = 0.05 m/s", "$v_b$ = 0.1 m/s", "$v_b$ = 0.2 m/s"]


# ------------------------------------------------------------------ Guettler
def test_guettler_limits_in_periods_at_the_model_f0():
    lim = acceptance_limits("pre_helmholtz_periods", 146.8)
    assert lim.prolonged == pytest.approx(0.05 * 146.8)
    assert lim.multiple == pytest.approx(0.09 * 146.8)
    assert "146.8 Hz" in lim.prolonged_label
    assert "196 Hz" in acceptance_limits("pre_helmholtz_periods", None).prolonged_label
    assert acceptance_limits("pre_helmholtz_s", None).unit == "ms"


def test_guettler_figure_has_colour_bar_and_limit_legend():
    ds = synthetic_result_dataset({"force": np.linspace(0.15, 3.5, 10), "accel": A})
    fig = render(ds)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert any(lab.startswith("50 ms = 7.34 periods at 146.8 Hz") for lab in labels)
    assert any(lab.startswith("90 ms = 13.2 periods") for lab in labels)
    assert any("nominal periods" in ax.get_ylabel() for ax in fig.axes)  # the colour bar


# ------------------------------------------------------------------ palette and axes
def test_one_palette_from_the_flags():
    pal = regime_palette(regime_attrs())
    assert pal.color_of(int(Regime.helmholtz)) == REGIME_COLORS["helmholtz"]
    assert len(set(pal.colors)) == len(pal.colors)
    odd = regime_palette({"flag_values": [5, 1], "flag_meanings": "wolf helmholtz"})
    assert odd.color_of(1) == REGIME_COLORS["helmholtz"]
    assert odd.color_of(5) not in REGIME_COLORS.values()
    with pytest.raises(InputError, match="2 codes but flag_meanings 1"):
        regime_palette({"flag_values": [0, 1], "flag_meanings": "helmholtz"})


def test_legend_lists_only_regimes_present():
    ds = synthetic_result_dataset({"force": F, "beta": B})
    ds["regime"][:] = int(Regime.helmholtz)
    fig = render(ds)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert "Helmholtz" in labels and "raucous" not in labels


def test_log_axis_rule():
    assert use_log(np.geomspace(0.01, 10, 5))
    assert use_log(np.geomspace(0.02, 0.2, 9))  # a decade
    assert use_log(np.geomspace(0.05, 0.2, 5))  # log-spaced
    assert not use_log(np.linspace(0.05, 0.2, 5))
    assert not use_log(np.array([-1.0, 10.0, 100.0]))
    assert use_log(np.array([0.01, 0.05, 0.3, 4.0]))  # uneven, over decades
    # a grid swept linearly keeps a linear axis, even over decades (Guettler's scans: 20x)
    assert not use_log(np.linspace(0.15, 3.0, 20))
    guettler = render(synthetic_result_dataset({"force": np.linspace(0.15, 3.0, 10), "accel": A}))
    assert (guettler.axes[0].get_xscale(), guettler.axes[0].get_yscale()) == ("linear", "linear")
    fig = render(synthetic_result_dataset({"force": np.linspace(0.5, 2, 6), "beta": B}))
    ax = fig.axes[0]
    assert (ax.get_xscale(), ax.get_yscale()) == ("log", "linear")
    assert ax.get_xlabel().endswith("(from the bridge, / length)")
    assert ax.get_ylabel() == "bow force $F_b$ (N)"


def test_run_scatter_places_runs_by_controls_and_marks_speeds():
    ds = synthetic_run_dataset([0.5, 1.0, 2.0, 3.0], [0.05, 0.1, 0.15, 0.1], [0.1, 0.2, 0.1, 0.2])
    fig = render(ds)
    ax = fig.axes[0]
    offsets = np.concatenate([c.get_offsets() for c in ax.collections])
    assert sorted(map(tuple, offsets)) == sorted([(0.05, 0.5), (0.1, 1.0), (0.15, 2.0), (0.1, 3.0)])
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert "$v_b$ = 0.1 m/s" in labels and "$v_b$ = 0.2 m/s" in labels


def test_run_scatter_puts_step_starts_in_a_column_right_of_the_accelerations():
    """A session of step starts (accel NaN) and accelerated runs was drawn in manifest order;
    now against the acceleration, the step starts in a column right of it, under their own
    tick (no acceleration tick in it), so runs that differ only in acceleration stand apart."""
    nan = math.nan
    force = [0.4, 0.8, 0.6, 1.0, 1.4, 2.0]
    ds = synthetic_run_dataset(force, [0.1] * 6, [0.1] * 6, [nan, nan, 1.0, 2.0, 1.5, 3.0])
    ax = render(ds).axes[0]
    assert ax.get_xlabel() == axis_label("accel")
    points = np.concatenate([c.get_offsets() for c in ax.collections])
    assert sorted(points[:, 1]) == sorted(force)  # every run drawn once
    accelerated = {(f, a) for a, f in points if a <= 3.0}
    assert accelerated == {(0.6, 1.0), (1.0, 2.0), (1.4, 1.5), (2.0, 3.0)}
    step_x = {a for a, f in points if f in (0.4, 0.8)}
    assert len(step_x) == 1 and step_x.pop() > 3.0
    ticks = dict(zip(ax.get_xticks(), (t.get_text() for t in ax.get_xticklabels()), strict=True))
    column = max(ticks)
    assert ticks[column] == "step\nstart" and column == points[points[:, 1] == 0.4, 0][0]
    assert all(t <= 3.0 for t in ticks if t != column)


def test_step_starts_beside_a_varied_beta_get_a_marker_of_their_own():
    nan = math.nan
    beta = [0.05, 0.1, 0.05, 0.1, 0.15, 0.15]
    ds = synthetic_run_dataset([0.4] * 6, beta, [0.1] * 6, [nan, nan, 1.0, 2.0, nan, 2.0])
    fig = render(ds)
    ax = fig.axes[0]
    assert ax.get_xlabel() == axis_label("beta")
    by_marker = [c.get_offsets() for c in ax.collections]
    assert sum(len(o) for o in by_marker) == 6  # none hidden
    assert sorted(by_marker[-1][:, 0]) == [0.05, 0.1, 0.15]  # the step starts, by beta
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert labels[-3:] == ["$a$ = 1 m/s²", "$a$ = 2 m/s²", "step start"]


def test_undone_cells_are_blank_not_failed():
    ds = schelleng_ds()
    ds["done"] = xr.ones_like(ds["regime"], dtype=bool)
    ds["done"][0, :] = False
    ds["regime"][0, :] = int(Regime.failed)
    fig = render(ds)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert "failed" not in labels
    mesh = fig.axes[0].collections[0]
    assert np.ma.getmaskarray(mesh.get_array()).reshape(len(F), len(B))[0].all()


# ------------------------------------------------------------------ compare
def test_compare_counts_disagreeing_cells():
    a = schelleng_ds()
    b = schelleng_ds()
    b["regime"][:2, :] = int(Regime.raucous)
    expected = int((a["regime"][:2, :] != int(Regime.raucous)).sum())
    from playmap.plot.compare import render_compare

    fig = render_compare(a, b)
    titles = [ax.get_title() for ax in fig.axes]
    assert f"disagree: {expected} of {F.size * B.size} cells" in " ".join(titles)


def test_compare_says_what_differs_between_the_models_and_which_settles_sooner():
    from playmap.plot.compare import render_compare

    fig = render_compare(schelleng_ds(), schelleng_ds(**{"friction.mu_s": 1.0}))
    assert "models differ in: friction.mu_s 0.8 vs 1" in fig._suptitle.get_text()
    assert "differ" not in render_compare(schelleng_ds(), schelleng_ds())._suptitle.get_text()
    g = synthetic_result_dataset({"force": F, "accel": A})
    slower = g.copy(deep=True)
    slower["pre_helmholtz_periods"] = g["pre_helmholtz_periods"] + 2.0
    fig = render_compare(g, slower, labels=("a", "b"))
    bar = next(ax for ax in fig.axes if ax.get_ylabel() == "a − b (periods)")
    low, high = bar.get_ylim()
    assert low < 0 < high  # signed: a settles sooner where it is negative


def test_compare_refuses_different_kinds():
    from playmap.plot.compare import render_compare

    g = synthetic_result_dataset({"force": F, "accel": A})
    with pytest.raises(
        InputError,
        match=r"cannot compare a Schelleng diagram \(force x beta\) with a Guettler diagram "
        r"\(force x accel\): compare two maps of the same kind",
    ):
        render_compare(schelleng_ds(), g)
    # "with a runs map over run/None"
    runs = synthetic_run_dataset([0.5, 1.0], [0.1, 0.1], [0.1, 0.1], [1.0, 2.0])
    with pytest.raises(InputError, match="a Guettler diagram") as err:
        render_compare(g, runs)
    assert "with a recorded-run store:" in err.value.rule and "None" not in err.value.rule
    other = synthetic_result_dataset({"force": F * 100, "beta": B})
    with pytest.raises(InputError, match="share no value of 'force'"):
        render_compare(schelleng_ds(), other)
    # grids that meet at their ends only were drawn as those few cells, stretched over
    # decades, and "disagree: 0 of 4 cells"
    ends = synthetic_result_dataset({"force": [F[0], *(F[1:-1] * 1.01), F[-1]], "beta": B})
    with pytest.raises(InputError, match=r"share only 2 of their \d+ and \d+ values of 'force'"):
        render_compare(schelleng_ds(), ends)


def test_compare_draws_a_grid_nested_in_the_other():
    from playmap.plot.compare import render_compare

    coarse = synthetic_result_dataset({"force": F[::2], "beta": B})
    fig = render_compare(schelleng_ds(), coarse)
    n = len(F[::2]) * len(B)
    assert f"of {n} cells" in fig.axes[2].get_title()


def test_compare_runs_matches_run_ids():
    from playmap.plot.compare import render_compare

    a = synthetic_run_dataset([0.5, 1.0, 5.0], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1])
    b = a.copy(deep=True)
    b["regime"][0] = int(Regime.raucous)
    b = b.isel(run=[2, 1, 0])  # order must not matter
    fig = render_compare(a, b)
    assert any("disagree: 1 of 3 runs" in ax.get_title() for ax in fig.axes)


# ------------------------------------------------------------------ files and CLI
@pytest.mark.parametrize(
    ("suffix", "magic"), [(".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")]
)
def test_format_from_suffix(tmp_path: Path, suffix: str, magic: bytes):
    out = plot_store(
        synthetic_result_dataset({"force": F[:4], "beta": B[:3]}), tmp_path / f"f{suffix}"
    )
    assert out.read_bytes().startswith(magic)


def test_plot_store_takes_store_paths_as_a_notebook_passes_them(tmp_path: Path):
    # plot_store("x.zarr", ...) failed with "'str' object has no attribute 'data_vars'"
    store = write_store(
        synthetic_result_dataset({"force": F[:4], "beta": B[:3]}), tmp_path / "s.zarr"
    )
    assert plot_store(str(store), tmp_path / "a.png").read_bytes().startswith(b"\x89PNG")
    assert plot_store(store, tmp_path / "b.png", compare=str(store)).exists()
    with pytest.raises(InputError, match="store does not exist"):
        plot_store(tmp_path / "nope.zarr", tmp_path / "c.png")


def test_figures_for_papers_embed_truetype_keep_svg_text_and_take_a_dpi(tmp_path: Path):
    ds = synthetic_result_dataset({"force": F[:4], "beta": B[:3]})
    pdf = plot_store(ds, tmp_path / "f.pdf").read_bytes()
    assert b"/Type3" not in pdf and b"/CIDFontType2" in pdf  # TrueType; journals refuse Type 3
    svg = plot_store(ds, tmp_path / "f.svg").read_text()
    assert "<text" in svg and "bow force" in svg  # text, not paths: editable
    small = plot_store(ds, tmp_path / "a.png").stat().st_size
    large = plot_store(ds, tmp_path / "b.png", dpi=300).stat().st_size
    assert large > 2 * small
    result = run_plot(write_store(ds, tmp_path / "s.zarr"), "--out", tmp_path / "c.png", "--dpi", 0)
    assert result.exit_code == 2 and "--dpi" in result.output
    assert not (tmp_path / "c.png").exists()


def run_plot(*args):
    return CliRunner().invoke(app, ["plot", *map(str, args)])


def test_cli_plots_every_store_kind(tmp_path: Path):
    stores = {
        "s": synthetic_result_dataset({"force": F, "beta": B}),
        "g": synthetic_result_dataset({"force": F, "accel": A}),
        "v": synthetic_result_dataset({"force": F, "bow_speed": V}),
        "r": synthetic_run_dataset([0.5, 1.0], [0.1, 0.12], [0.1, 0.1]),
    }
    for name, ds in stores.items():
        store = write_store(ds, tmp_path / f"{name}.zarr")
        result = run_plot(store, "--out", tmp_path / f"{name}.png")
        assert result.exit_code == 0, result.output
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    result = run_plot(
        tmp_path / "s.zarr", "--out", tmp_path / "c.png", "--compare", tmp_path / "s.zarr"
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "c.png").exists()


def test_cli_bad_input_exits_2_with_one_line(tmp_path: Path):
    good = write_store(schelleng_ds(), tmp_path / "s.zarr")
    not_playmap = write_store(xr.Dataset({"x": ("i", np.arange(3.0))}), tmp_path / "x.zarr")
    (tmp_path / "plain").mkdir()
    cases = [
        ((tmp_path / "missing.zarr", "--out", tmp_path / "a.png"), "store does not exist"),
        ((good, "--out", tmp_path / "a.jpg"), "unknown figure format '.jpg'"),
        ((not_playmap, "--out", tmp_path / "a.png"), "not a playmap result store"),
        ((tmp_path / "plain", "--out", tmp_path / "a.png"), "not a zarr store"),
        ((good, "--out", tmp_path / "a.png", "--compare", tmp_path / "nope.zarr"), "nope.zarr"),
        ((good, "--out", tmp_path / "plain.png"), "is a folder"),
        ((good, "--out", good / "fig.png"), "inside the zarr store"),
        ((good, "--out", tmp_path / "note.txt" / "fig.png"), "is a file, not a folder"),
    ]
    (tmp_path / "plain.png").mkdir()
    (tmp_path / "note.txt").write_text("x")
    for args, message in cases:
        result = run_plot(*args)
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output
        assert result.output.count("\n") == 1
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "a.jpg").exists()
    assert not (good / "fig.png").exists() and not any((tmp_path / "plain.png").iterdir())


def test_waveform_plot(tmp_path: Path):
    from playmap.plot.waveform import plot_waveform
    from playmap.testing import synthetic_helmholtz

    x = synthetic_helmholtz(146.8, 8000.0, 0.06)
    fig = plot_waveform(
        x,
        8000.0,
        stuck=np.mod(np.arange(x.size), 54) > 5,
        out=tmp_path / "w.png",
        window_s=(0.0, 0.03),
    )
    assert (tmp_path / "w.png").exists()
    assert fig.axes[-1].get_xlabel() == "time (ms)"
    assert fig.axes[0].get_lines()[0].get_xdata().max() <= 30.0


# ------------------------------------------------------------------ layering
def test_plot_modules_read_datasets_only():
    # playmap.io.atomic only writes a figure whole (no store, no session)
    allowed = (
        "playmap.errors",
        "playmap.schema",
        "playmap.config",
        "playmap.plot",
        "playmap.io.atomic",
    )
    for path in Path(__file__).parents[1].glob("src/playmap/plot/*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("playmap"):
                names = (
                    [node.module]
                    if node.module != "playmap"
                    else [f"playmap.{a.name}" for a in node.names]
                )
                for name in names:
                    assert name.startswith(allowed) or name == "playmap", (path.name, name)


def test_importing_plot_loads_no_matplotlib():
    code = "import sys, playmap.plot, playmap.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_panels_over_a_friction_parameter_use_its_value_for_the_lines():
    ds = synthetic_result_dataset({"force": F, "beta": B, "friction.mu_s": [0.8, 1.3]})
    fig = render(ds)
    fmax = lines_by_label(fig, "$F_{max}")
    beta = [ln.get_xdata()[0] for ln in fmax]
    force_beta = [ln.get_ydata()[0] * b for ln, b in zip(fmax, beta, strict=True)]
    assert force_beta[0] / force_beta[1] == pytest.approx((1.3 - 0.3) / (0.8 - 0.3))
    assert r"\mu_s" not in fig.get_suptitle()


def _wedge_map(forces: np.ndarray, f_max_c: float):
    """A Schelleng map over 10 betas (0.03-0.2) whose Helmholtz wedge lies between
    F = 0.003 beta^-2 and F = f_max_c / beta, double slip elsewhere."""
    from playmap.schema import Regime
    from playmap.testing import synthetic_result_dataset

    def regimes(c):
        inside = (c["force"] > 0.003 * c["beta"] ** -2.0) & (c["force"] < f_max_c / c["beta"])
        return np.where(inside, Regime.helmholtz, Regime.double_slip)

    coords = {"force": forces, "beta": np.geomspace(0.03, 0.2, 10)}
    return synthetic_result_dataset(coords, regime=regimes)


def test_observed_lower_edge_recovers_a_beta_power_law():
    """The dotted lower-edge line of the Schelleng plot is a fit: on a map whose Helmholtz
    region starts at F = 0.003 beta^-2 it finds that exponent."""
    from playmap.plot.schelleng import observed_lower_edge

    ds = _wedge_map(np.geomspace(0.01, 10, 60), f_max_c=0.3)
    q, c, (beta_lo, beta_hi) = observed_lower_edge(ds.regime)
    assert abs(q + 2.0) < 0.1
    assert abs(np.exp(c) / 0.003 - 1.0) < 0.3
    assert ds.beta.values.min() <= beta_lo < beta_hi <= ds.beta.values.max()


def test_the_lower_edge_leaves_out_columns_where_the_map_does_not_show_it():
    """Where Helmholtz motion reaches the map's lowest force, or the cells below it are not
    computed yet, the edge lies lower than the map shows: such betas bound it, and are left
    out of the fit."""
    from playmap.plot import mask_undone
    from playmap.plot.schelleng import observed_lower_edge

    # F_min = 0.003 beta^-2 is below the map's 0.3 N above beta 0.1
    ds = _wedge_map(np.geomspace(0.3, 10, 60), f_max_c=3.0)
    q, *_ = observed_lower_edge(ds.regime)
    assert abs(q + 2.0) < 0.1
    # an interrupted store: the lower cells of the first three columns not computed yet
    done = np.ones(ds.regime.shape, dtype=bool)
    done[:45, :3] = False  # up to 4.4 N, over the edge of those columns (1.4-3.3 N)
    ds["done"] = (ds.regime.dims, done)
    assert ds.regime.dims == ("force", "beta")
    q, *_ = observed_lower_edge(mask_undone(ds).regime)
    assert abs(q + 2.0) < 0.1
    assert observed_lower_edge(mask_undone(ds).regime.isel(beta=[0, 1, 2, 3])) is None


def test_a_partial_store_says_so_in_the_title(tmp_path):
    from playmap.plot import render
    from playmap.testing import synthetic_result_dataset

    ds = synthetic_result_dataset({"force": np.geomspace(0.01, 10, 6), "beta": [0.05, 0.1, 0.2]})
    done = np.ones(ds.regime.shape, dtype=bool)
    done[:2] = False
    ds["done"] = (ds.regime.dims, done)
    assert "partial store: 12 of 18 cells computed" in render(ds).get_suptitle()
    ds["done"] = (ds.regime.dims, np.ones(ds.regime.shape, dtype=bool))
    assert "partial" not in render(ds).get_suptitle()


def test_recorded_runs_drawn_on_a_model_map_count_the_cells_that_disagree(tmp_path):
    """``plot MAP --compare SESSION_STORE``: each run against the map's nearest cell (log force,
    log beta); runs outside the map are counted apart, not compared."""
    from playmap.plot import plot_store
    from playmap.plot.compare import nearest_cells, render_runs_on_map
    from playmap.schema import Regime
    from playmap.testing import synthetic_run_dataset

    grid = _wedge_map(np.geomspace(0.01, 10, 30), f_max_c=0.3)
    h, d = int(Regime.helmholtz), int(Regime.double_slip)
    # inside the wedge, below it, inside again (but called double slip), and off the map
    runs = synthetic_run_dataset(
        [1.0, 0.05, 1.0, 50.0], [0.1, 0.1, 0.1, 0.1], [0.1] * 4, regime=[h, d, d, h]
    )
    model, inside = nearest_cells(grid, runs)
    assert model[:3].tolist() == [h, d, h] and inside.tolist() == [True, True, True, False]
    fig = render_runs_on_map(grid, runs, labels=("model.zarr", "session.zarr"))
    assert fig.axes[0].get_title() == (
        "session.zarr on model.zarr: 1 of 3 runs disagree; 1 outside the map"
    )
    # either order through plot_store's compare
    assert plot_store(runs, tmp_path / "c.png", compare=grid).stat().st_size > 10_000


def test_guettler_limits_outline_the_accepted_cells_themselves():
    from matplotlib.collections import LineCollection

    from playmap.plot.style import cell_outline

    x_edges, y_edges = np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 1.0, 2.0])
    one = np.array([[False, True, False], [False, False, False]])
    assert sorted(map(tuple, map(tuple, cell_outline(x_edges, y_edges, one)))) == [
        ((1.0, 0.0), (1.0, 1.0)),
        ((1.0, 0.0), (2.0, 0.0)),
        ((1.0, 1.0), (2.0, 1.0)),
        ((2.0, 0.0), (2.0, 1.0)),
    ]
    pair = np.array([[True, True, False], [False, False, False]])
    assert len(cell_outline(x_edges, y_edges, pair)) == 6  # the shared edge is not drawn

    from playmap.plot.style import cell_edges

    forces = np.linspace(0.15, 3.0, 10)
    ds = synthetic_result_dataset({"force": forces, "accel": A})
    fig = render(ds)
    drawn = [
        len(coll.get_segments())
        for ax in fig.axes
        for coll in ax.collections
        if isinstance(coll, LineCollection) and len(coll.get_segments())  # not the colour bar's
    ]
    z = ds["pre_helmholtz_periods"].transpose("force", "accel").values
    expected = []
    for limit_s in (0.09, 0.05):  # drawn multiple first, prolonged on top; white under black
        accepted = np.isfinite(z) & (z <= limit_s * 146.8)
        assert accepted.any()
        n = len(cell_outline(cell_edges(A, False), cell_edges(forces, False), accepted))
        expected += [n, n]
    assert drawn == expected


def test_a_panel_per_swept_v0_draws_its_own_hyperbolic_lines():
    from playmap.plot import params_for_panel

    params = store_params(schelleng_ds())
    fast = params_for_panel(params, "friction.v0_m_s", 0.5)
    assert fast.v0_m_s == 0.5
    beta = 0.1
    assert f_max_n(fast, beta, 0.1) == pytest.approx(2 * 0.55 * (0.1 + beta * 0.5) / (beta * 0.5))
    other = store_params(schelleng_ds(**{"friction.law": "exponential"}))
    assert params_for_panel(other, "friction.v0_m_s", 0.5).v0_m_s is None  # not its curve


def test_the_title_names_the_string_preset_the_friction_law_and_the_effects():
    """A figure in a paper must say which model made it, not only its Z0 and mu values."""
    plain = render(synthetic_result_dataset({"force": F, "beta": B})).get_suptitle()
    assert "cello_d, hyperbolic friction" in plain and "+" not in plain
    ds = synthetic_result_dataset(
        {"force": F, "beta": B},
        config={
            "string.preset": "violin_e",
            "friction.law": "exponential",
            "effects.torsion.enabled": True,
        },
    )
    title = render(ds).get_suptitle()
    assert "violin_e, exponential friction, + torsion" in title
