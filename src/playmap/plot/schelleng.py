"""Schelleng diagram: regime map over (beta, force) with Schelleng's bow-force limits.

``F_max = 2 Z0 v_b / (beta dmu)`` and ``F_min = Z0^2 v_b / (2 R beta^2 dmu)``, physics.md §4.
``Z0``, the friction curve, ``v_b`` and the bridge resistance ``R`` come from the configuration
the store records in its attributes (``config_json``), so each figure shows its own model's
lines.

- ``dmu`` is the friction drop at the Helmholtz slip speed ``v_b / beta``. For the hyperbolic
  curve it is ``(mu_s - mu_d) v_b / (v_b + beta v0)``, which gives Schoonderwaldt, Guettler and
  Askenfelt's (2008) limits ``(2 Z0 / (mu_s - mu_d)) (v_b + beta v0) / beta`` and the same
  factor on F_min (physics.md §4). For the other laws it is ``mu_s - mu_d``, Schelleng's
  classic lines, with slopes -1 and -2 on log-log axes.
- ``R`` is the dashpot equivalent of the model's bridge loss at the string's reference
  frequency ``q_ref_hz``. The loss there is ``L0 + L2 (f_ref/f0)^2`` nepers per round trip, and
  ``bridge_loss_share`` of it is taken at the bridge, so the bridge reflects
  ``g = exp(-share loss) = (R - Z0)/(R + Z0)`` and ``R = Z0 (1 + g)/(1 - g)``. The Helmholtz
  corner is broadband, and its rounding by the high-frequency loss sets the lower force limit
  (``docs/design/kernel.md``, "Losses"). The frequency-independent part ``L0`` alone gives an R
  about 80 times larger. On the shipped cello D map the fitted lower edge needs R = 25 kg/s:
  this line lies a factor of 4 above it, the ``L0`` line a factor of 20 below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from playmap.config import recorded_config
from playmap.plot import regime_map
from playmap.plot.style import RegimePalette
from playmap.schema import Regime


@dataclass(frozen=True)
class StoreParams:
    """Model values a figure needs, read from a store's attributes (None where unknown).

    Attributes
    ----------
    z0_kg_s, mu_s, mu_d, f0_hz
        String impedance (kg/s), static and dynamic friction coefficients, fundamental (Hz).
    bow_speed_m_s, beta
        The fixed bow speed (m/s) and bow position of the config's gesture.
    bridge_resistance_kg_s
        Dashpot equivalent R of the bridge loss at ``reference_hz``, kg/s (None for a
        lossless bridge).
    reference_hz
        The frequency R is taken at (the string's ``q_ref_hz``), Hz.
    v0_m_s
        The hyperbolic curve's velocity scale, m/s; None for the other laws (classic lines).
    model
        The string preset, friction law and enabled effects in a few words (titles).
    note
        Why values are missing, for the figure.
    """

    z0_kg_s: float | None = None
    mu_s: float | None = None
    mu_d: float | None = None
    f0_hz: float | None = None
    bow_speed_m_s: float | None = None
    beta: float | None = None
    bridge_resistance_kg_s: float | None = None
    reference_hz: float | None = None
    v0_m_s: float | None = None
    model: str = ""
    note: str = ""

    @property
    def has_limits(self) -> bool:
        """True where Z0 and the friction coefficients are known."""
        return None not in (self.z0_kg_s, self.mu_s, self.mu_d)

    @property
    def fmax_label(self) -> str:
        """Legend text of the F_max line."""
        if self.v0_m_s is not None:
            return r"$F_{max} = 2Z_0(v_b + \beta v_0)/(\beta\Delta\mu)$"
        return r"$F_{max} = 2Z_0v_b/(\beta\Delta\mu)$"

    @property
    def fmin_label(self) -> str:
        """Legend text of the F_min line, with R."""
        r = self.bridge_resistance_kg_s
        where = f" at {self.reference_hz:.4g} Hz" if self.reference_hz else ""
        formula = (
            r"$F_{min} = Z_0^2(v_b + \beta v_0)/(2R\beta^2\Delta\mu)$"
            if self.v0_m_s is not None
            else r"$F_{min} = Z_0^2v_b/(2R\beta^2\Delta\mu)$"
        )
        return formula + "\n" + f"R = {r:.3g} kg/s (bridge loss of the model{where})"

    def speed_term(self, beta: Any, bow_speed_m_s: Any) -> np.ndarray:
        """``v_b + beta v0`` for the hyperbolic curve (the friction drop at the slip speed
        ``v_b / beta`` is ``dmu v_b / (v_b + beta v0)``), else ``v_b``; m/s."""
        v = np.asarray(bow_speed_m_s, dtype=float)
        if self.v0_m_s is None:
            return v
        return v + np.asarray(beta, dtype=float) * self.v0_m_s

    @property
    def summary(self) -> str:
        """One-line description of the model values, for titles."""
        parts = []
        if self.z0_kg_s is not None:
            parts.append(f"$Z_0$ = {self.z0_kg_s:.3g} kg/s")
        if self.mu_s is not None and self.mu_d is not None:
            parts.append(rf"$\mu_s/\mu_d$ = {self.mu_s:.3g}/{self.mu_d:.3g}")
        if self.f0_hz is not None:
            parts.append(f"$f_0$ = {self.f0_hz:.4g} Hz")
        return ", ".join(parts)


def bridge_resistance_kg_s(z0_kg_s: float, loss_np: float, bridge_share: float) -> float | None:
    """Dashpot resistance R, kg/s, whose reflection ``(R - Z0)/(R + Z0)`` equals the bridge's
    share of the round-trip loss ``exp(-share loss)``; None for a lossless bridge."""
    g = math.exp(-bridge_share * loss_np)
    if g >= 1.0:
        return None
    return z0_kg_s * (1.0 + g) / (1.0 - g)


def store_params(ds: xr.Dataset) -> StoreParams:
    """Read the model values for the analytic lines from a store's attributes.

    The sweep writes ``attrs["config_json"]`` (JSON of ``SimConfig.to_dict()``, a sweep's
    ``grid`` table allowed); ``config_toml`` or a ``config`` mapping are read too. Recorded-run
    stores may carry ``f0_hz``/``z0_kg_s`` attributes only.
    """
    from playmap.config import SimConfig, build
    from playmap.errors import InputError

    attrs = dict(ds.attrs)
    data = recorded_config(attrs)
    fixed_speed = _scalar_coord(ds, "bow_speed")
    fixed_beta = _scalar_coord(ds, "beta")
    if data is None:
        z0 = attrs.get("z0_kg_s", attrs.get("string_z0_kg_s"))
        f0 = attrs.get("f0_hz", attrs.get("string_f0_hz"))
        return StoreParams(
            z0_kg_s=float(z0) if z0 is not None else None,
            f0_hz=float(f0) if f0 is not None else None,
            bow_speed_m_s=fixed_speed,
            beta=fixed_beta,
            note="no model config in the store's attributes: analytic lines omitted",
        )
    body = {k: v for k, v in data.items() if k not in ("grid", "sweep")}
    try:
        sim = build(SimConfig, body)
    except (InputError, TypeError, ValueError) as exc:
        return StoreParams(note=f"model config in the store could not be read ({exc})")
    l0, l2 = sim.string.loss_coefficients()
    z0 = sim.string.impedance_kg_s
    f0, f_ref = sim.string.fundamental_hz, sim.string.q_ref_hz
    loss_ref = l0 + l2 * (f_ref / f0) ** 2
    return StoreParams(
        z0_kg_s=z0,
        mu_s=sim.friction.static_mu,
        mu_d=sim.friction.dynamic_mu,
        f0_hz=f0,
        bow_speed_m_s=fixed_speed if fixed_speed is not None else sim.gesture.bow_speed_m_s,
        beta=fixed_beta if fixed_beta is not None else sim.gesture.beta,
        bridge_resistance_kg_s=bridge_resistance_kg_s(z0, loss_ref, sim.string.bridge_loss_share),
        reference_hz=f_ref,
        v0_m_s=sim.friction.v0_m_s if sim.friction.law == "hyperbolic" else None,
        model=model_label(sim),
    )


def model_label(sim: Any) -> str:
    """The model in a few words, for titles: string preset, friction law, enabled effects
    (``cello_d, hyperbolic friction, + torsion``)."""
    effects = sim.effects.enabled_names()
    return f"{sim.string.preset}, {sim.friction.law} friction" + (
        ", + " + " + ".join(effects) if effects else ""
    )


def _scalar_coord(ds: xr.Dataset, name: str) -> float | None:
    if name in ds.coords and ds[name].ndim == 0:
        return float(ds[name].values)
    return None


def f_max_n(params: StoreParams, beta: Any, bow_speed_m_s: Any) -> np.ndarray:
    """Schelleng's maximum bow force, N: ``2 Z0 u / (beta (mu_s - mu_d))`` with
    ``u = v_b + beta v0`` for the hyperbolic curve, else ``v_b``
    (:meth:`StoreParams.speed_term`)."""
    assert params.z0_kg_s is not None and params.mu_s is not None and params.mu_d is not None
    dmu = params.mu_s - params.mu_d
    u = params.speed_term(beta, bow_speed_m_s)
    return np.asarray(2.0 * params.z0_kg_s * u / (np.asarray(beta) * dmu))


def f_min_n(params: StoreParams, beta: Any, bow_speed_m_s: Any) -> np.ndarray:
    """Schelleng's minimum bow force, N: ``Z0^2 u / (2 R beta^2 (mu_s - mu_d))``, ``u`` as in
    :func:`f_max_n`."""
    assert params.z0_kg_s is not None and params.mu_s is not None and params.mu_d is not None
    assert params.bridge_resistance_kg_s is not None
    dmu = params.mu_s - params.mu_d
    z0, r = params.z0_kg_s, params.bridge_resistance_kg_s
    u = params.speed_term(beta, bow_speed_m_s)
    return np.asarray(z0**2 * u / (2.0 * r * np.asarray(beta) ** 2 * dmu))


def draw_schelleng(
    ax: Any,
    regime: xr.DataArray,
    palette: RegimePalette,
    params: StoreParams,
    *,
    bow_speed_m_s: float | None = None,
) -> tuple[set[int], list[Any]]:
    """Regime map over (beta, force) with the F_max and F_min lines at ``bow_speed_m_s``.

    Returns the regime codes present and the line handles for the legend.
    """
    present = regime_map.draw_regime_grid(ax, regime, "beta", "force", palette)
    speed = bow_speed_m_s if bow_speed_m_s is not None else params.bow_speed_m_s
    handles: list[Any] = []
    if params.has_limits and speed is not None:
        ylim, xlim = ax.get_ylim(), ax.get_xlim()
        betas = np.geomspace(max(xlim[0], 1e-6), xlim[1], 100)
        (h,) = ax.plot(
            betas, f_max_n(params, betas, speed), color="black", lw=1.8, label=params.fmax_label
        )
        handles.append(h)
        if params.bridge_resistance_kg_s is not None:
            (h,) = ax.plot(
                betas,
                f_min_n(params, betas, speed),
                color="black",
                lw=1.8,
                ls="--",
                label=params.fmin_label,
            )
            handles.append(h)
        edge = observed_lower_edge(regime)
        if edge is not None:
            q, c, (beta_lo, beta_hi) = edge
            # one decimal: a fit over a few columns of a coarse grid is not finer than that
            label = f"lower edge of this map: $F \\propto \\beta^{{{q:.1f}}}$"
            if params.bridge_resistance_kg_s is not None and params.z0_kg_s:
                # the bridge resistance that Raman's F_min would need to pass through the edge
                # at the middle of the betas that showed it
                beta_c = float(np.sqrt(beta_lo * beta_hi))
                f_edge = float(np.exp(c + q * np.log(beta_c)))
                r_eff = float(f_min_n(params, beta_c, speed)) * params.bridge_resistance_kg_s
                r_eff /= f_edge
                label += f"\n(Raman's line through it: R = {r_eff:.0f} kg/s)"
            fitted = np.geomspace(beta_lo, beta_hi, 50)  # only where the map showed the edge
            (h,) = ax.plot(
                fitted, np.exp(c + q * np.log(fitted)), color="black", lw=2.2, ls=":", label=label
            )
            handles.append(h)
        ax.set_xlim(xlim)
        ax.set_ylim(ylim)
    elif params.note:
        ax.annotate(params.note, (0.01, 0.01), xycoords="axes fraction", fontsize=7, color="0.2")
    return present, handles


class LowerEdge(NamedTuple):
    """``ln F = c + q ln beta``, fitted over ``beta_min_max`` (the betas that showed it)."""

    q: float
    c: float
    beta_min_max: tuple[float, float]


def observed_lower_edge(regime: xr.DataArray) -> LowerEdge | None:
    """Least-squares fit ``ln F = c + q ln beta`` of the lowest Helmholtz force per beta.

    Only betas with at least two Helmholtz cells count, and only where the edge was seen: the
    cell just below the lowest Helmholtz one was computed and is not Helmholtz (a column whose
    Helmholtz motion reaches the map's lowest force, or whose cells below are missing in an
    interrupted store, only bounds the edge from above). ``None`` with fewer than three such
    betas.
    """
    codes = np.asarray(regime.transpose("beta", "force").values, dtype=float)
    forces = np.asarray(regime["force"].values, dtype=float)
    xs, ys, shown = [], [], []
    for b, row in zip(np.asarray(regime["beta"].values, dtype=float), codes, strict=True):
        idx = np.flatnonzero(row == Regime.helmholtz)
        if idx.size < 2 or idx[0] == 0:
            continue
        below = row[idx[0] - 1]
        if np.isfinite(below) and below != Regime.failed:
            xs.append(np.log(b))
            ys.append(np.log(forces[idx[0]]))
            shown.append(float(b))
    if len(xs) < 3:
        return None
    q, c = np.polyfit(xs, ys, 1)
    return LowerEdge(float(q), float(c), (min(shown), max(shown)))
