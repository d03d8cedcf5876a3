"""Typed, frozen, validated configuration: TOML in, dataclasses out.

A config file has the sections ``[string]``, ``[friction]``, ``[gesture]``, ``[simulation]``,
``[effects.<name>]`` and, for sweeps, ``[grid.<name>]``. ``--set KEY=VALUE`` overrides are
applied to the raw TOML mapping before any dataclass is built, so every value goes through the
same validation. Every error is an :class:`~playmap.errors.InputError` naming the dotted key and
the rule.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import numbers
import sys
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, Union

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from playmap.errors import InputError

T = TypeVar("T")

#: Overrides as :func:`load_config` takes them: ``"KEY=VALUE"`` strings (``--set``, VALUE read
#: as TOML), ``(key, value)`` pairs or a ``{key: value}`` mapping of Python values, or one
#: string.
Overrides = Sequence[str | tuple[str, Any]] | Mapping[str, Any] | str

# --------------------------------------------------------------------------------------------
# String presets. Values and sources: shared/docs/physics.md §7 (tags [V]/[S]/[D] there).
# --------------------------------------------------------------------------------------------
STRING_PRESETS: dict[str, dict[str, float]] = {
    # Cello open D: the Galluzzo/Woodhouse test string. Z0 = 0.55 kg/s is the Woodhouse set used
    # by Serafin/Smith/Woodhouse (physics.md §7 [V] code, [S] attribution); L, T from the
    # Desvages-derived set in Russo's code [V].
    # Inharmonicity B' = pi^2 B/(T L^2), B = 3e-4 N m^2 [S].
    "cello_d": {"f0_hz": 146.8, "z0_kg_s": 0.55, "length_m": 0.69, "tension_n": 102.6},
    # Cello G on the mdw Vienna monochord [V]; Z0 derived [D].
    "cello_g": {"f0_hz": 98.0, "z0_kg_s": 1.09, "length_m": 0.70, "tension_n": 149.74},
    # Violin strings, Pickering / Desvages values [S], L = 0.32 m. The E string's Q at 2 kHz is
    # not the shared default 120: 2 kHz is its third partial, and with Q 500 for the first a
    # loss of the form L0 + L2 (f/f0)^2 cannot fall that fast (it needs Q >= 500 f0 / 2 kHz =
    # 165 there). 250 is chosen, not measured: the brief has no violin Q(f).
    "violin_e": {
        "f0_hz": 659.3,
        "z0_kg_s": 0.17,
        "length_m": 0.32,
        "tension_n": 73.0,
        "q_ref": 250.0,
    },
    "violin_a": {"f0_hz": 440.0, "z0_kg_s": 0.20, "length_m": 0.32, "tension_n": 57.0},
    "violin_d": {"f0_hz": 293.7, "z0_kg_s": 0.30, "length_m": 0.32, "tension_n": 57.0},
    "violin_g": {"f0_hz": 196.0, "z0_kg_s": 0.35, "length_m": 0.32, "tension_n": 44.0},
}

#: Q at ``q_ref_hz`` (2 kHz) where neither the config nor the preset sets one: the cello D
#: value that keeps the Schelleng exponents and the slip duration (docs/design/kernel.md).
DEFAULT_Q_REF = 120.0

FRICTION_LAWS = ("hyperbolic", "exponential", "tabulated", "thermal")
SPEED_PROFILES = ("auto", "step", "constant_accel", "exponential")
FORCE_PROFILES = ("constant", "exponential")
HEAT_MODELS = ("lumped", "diffusion")

# Minimum bow-bridge-bow round trip, in samples (beta fs / f0): the fractional-delay reader
# and the loss filter need this much room. Below it the sample rate is too low for that beta.
MIN_BRIDGE_DELAY_SAMPLES = 4.0
#: Shortest gesture, in periods of f0: the classifier's steady window
#: (:attr:`playmap.classify.ClassifierConfig.steady_periods`, 10 by default).
MIN_DURATION_PERIODS = 10
#: Highest model sample rate, Hz.
MAX_SAMPLE_RATE_HZ = 2e6
ABSOLUTE_ZERO_C = -273.15
#: Largest ``k dt / r`` of the massless bow hair (stiffness k, damping r, time step dt). Its
#: update lags the spring by a step, which holds while the spring relaxes slowly against a
#: step: at the defaults (0.1-0.2) the map agrees across 44.1-352.8 kHz, at 5.5 a Helmholtz
#: cell turns double slip, at 11 raucous, at 1e3 the bow stops driving the string (measured
#: December 21, docs/design/effects.md).
MAX_HAIR_RELAXATION = 10.0
#: Fewest samples of the torsional nut round trip ``(1 - beta) fs / (f0 speed_ratio)`` (the
#: fractional reader needs 2, and its loss filter's delay comes off them).
MIN_TORSION_NUT_SAMPLES = 3.0


def lightest_hair_mass_kg(
    stiffness_n_m: float, damping_kg_s: float, z0_kg_s: float, sample_rate_hz: float
) -> float:
    """Lightest bow-hair mass, kg, that the explicit mass update runs stably (with a factor 2).

    The hair velocity is advanced explicitly by ``dt (-f - k x - r v) / m``. While the string
    sticks, the friction force ``f`` follows the hair velocity through the string's impedance
    at the bow, at most ``2 Z0`` (two half-strings; torsion lowers it), so the damping the
    update sees is ``r + 2 Z0``: stable for ``(r + 2 Z0) dt / m < 2`` and ``k dt^2 / m < 4``.
    The spring-dashpot's own limit (``r dt / m < 2``) let a 0.7 kg/s, 8 mg hair chatter at
    88.2 kHz: the bow-point velocity flipped sign every sample, and the run read raucous.
    """
    dt = 1.0 / sample_rate_hz
    return max((damping_kg_s + 2.0 * z0_kg_s) * dt, 0.5 * stiffness_n_m * dt * dt)


def _require(ok: bool, key: str, rule: str) -> None:
    if not ok:
        raise InputError(key, rule)


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def plain_number(value: object) -> int | float | None:
    """``value`` as a Python int or float where it is a real number, numpy scalars
    (``np.float32(1.5)``, ``np.int64(2)``) included; None for anything else, a bool too."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    if type(value) is int or type(value) is float:
        return value
    return int(value) if isinstance(value, numbers.Integral) else float(value)


@functools.cache
def _number_fields(cls: type) -> tuple[tuple[str, str], ...]:
    """``(field, what)`` for each number field of a config section: what it must be, ``a
    number`` (a float field, or float | None) or ``an integer`` (an int field)."""
    hints, _fields = _schema_of(cls)
    out = []
    for f in dataclasses.fields(cls):
        kinds = set(typing.get_args(hints[f.name]) or (hints[f.name],)) - {type(None)}
        if kinds == {float}:
            out.append((f.name, "a number"))
        elif kinds == {int}:
            out.append((f.name, "an integer"))
    return tuple(out)


def _plain_numbers(section_obj: Any, section: str) -> None:
    """Store a config section's numbers as Python int/float (a numpy scalar given in Python
    would otherwise be refused, or written to TOML as ``np.float64(...)``); refuse a bool or
    anything else that is no number. Plain ints and floats are left as they are."""
    for name, what in _number_fields(type(section_obj)):
        value = getattr(section_obj, name)
        if value is None or type(value) is float or type(value) is int:
            continue
        plain = plain_number(value)
        _require(plain is not None, f"{section}.{name}", f"must be {what}, got {value!r}")
        object.__setattr__(section_obj, name, plain)


def _positive(section: str, **values: float | None) -> None:
    for name, value in values.items():
        if value is not None:
            _require(
                _finite(value) and value > 0, f"{section}.{name}", "must be a finite number > 0"
            )


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class StringConfig:
    """The string: fundamental, impedance, losses.

    Losses are given as a Q(f) description of the string's modes: the Q of the first partial
    (``q_first``) and the Q at ``q_ref_hz`` (``q_ref``). Per round trip the loop loses
    ``L0 + L2 (f/f0)^2`` nepers (a frequency-independent part, the bridge/body resistance, plus a
    part rising as f^2, internal and air damping), which fixes ``Q(f) = pi f / (f0 loss(f))``.
    ``bridge_loss_share`` is the share of that loss taken by the bridge reflection (the rest by
    the nut/finger). ``rigid_at_dc``: the ends reflect a static deflection whole, as ends held
    by a body whose admittance vanishes at DC do; off (the default, as every map so far was
    made), each end's loss at f0 also drains a static deflection held by the bow, a leak that
    softens the build-up before the first slip, the more so the lower ``q_first``
    (docs/design/kernel.md, "Losses"). ``dc_corner_f0``: with ``rigid_at_dc``, the corner
    (a fraction of f0) below which the ends' loss gives way to a static stiffness; the lower,
    the more the ends yield to a static force (a softer body).
    """

    SECTION: ClassVar[str] = "string"
    preset: str = "cello_d"
    f0_hz: float | None = None
    z0_kg_s: float | None = None
    length_m: float | None = None
    tension_n: float | None = None
    q_first: float = 500.0
    q_ref: float | None = None
    q_ref_hz: float = 2000.0
    bridge_loss_share: float = 0.5
    rigid_at_dc: bool = False
    dc_corner_f0: float = 0.5

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _require(
            self.preset in STRING_PRESETS,
            "string.preset",
            f"unknown preset {self.preset!r}; known: {', '.join(STRING_PRESETS)}",
        )
        _positive(
            "string",
            f0_hz=self.f0_hz,
            z0_kg_s=self.z0_kg_s,
            length_m=self.length_m,
            tension_n=self.tension_n,
            q_first=self.q_first,
            q_ref=self.q_ref,
            q_ref_hz=self.q_ref_hz,
        )
        _require(
            _finite(self.dc_corner_f0) and 0.05 <= self.dc_corner_f0 <= 4.0,
            "string.dc_corner_f0",
            "must be between 0.05 and 4 (a fraction of f0)",
        )
        _require(
            _finite(self.bridge_loss_share) and 0.0 <= self.bridge_loss_share <= 1.0,
            "string.bridge_loss_share",
            "must be between 0 and 1",
        )
        l0, l2 = self.loss_coefficients()
        _require(
            self.q_ref_hz > self.fundamental_hz,
            "string.q_ref_hz",
            "must be above the string's fundamental",
        )
        # loss(f) = L0 + L2 (f/f0)^2 with L0, L2 >= 0 bounds Q at q_ref_hz on both sides
        n_ref = self.q_ref_hz / self.fundamental_hz
        _require(
            l0 >= 0.0 and l2 >= 0.0,
            "string.q_ref",
            f"is {self.reference_q:g}; with q_first = {self.q_first:g} it must lie between "
            f"q_first f0 / q_ref_hz = {self.q_first / n_ref:.4g} (a loss all rising as f^2) "
            f"and q_first q_ref_hz / f0 = {self.q_first * n_ref:.4g} (a loss independent of "
            "frequency)",
        )

    def _preset(self, name: str) -> float:
        value = getattr(self, name)
        return float(STRING_PRESETS[self.preset][name] if value is None else value)

    @property
    def fundamental_hz(self) -> float:
        """Fundamental frequency f0, Hz (preset unless overridden)."""
        return self._preset("f0_hz")

    @property
    def impedance_kg_s(self) -> float:
        """Transverse characteristic impedance Z0 = sqrt(T m), kg/s."""
        return self._preset("z0_kg_s")

    @property
    def vibrating_length_m(self) -> float:
        """Vibrating length L, m (used for B' and reporting; the model needs f0 and Z0)."""
        return self._preset("length_m")

    @property
    def string_tension_n(self) -> float:
        """Tension T, N."""
        return self._preset("tension_n")

    @property
    def reference_q(self) -> float:
        """Q at ``q_ref_hz`` (``q_ref``; unset: the preset's, else :data:`DEFAULT_Q_REF`)."""
        if self.q_ref is not None:
            return float(self.q_ref)
        return float(STRING_PRESETS[self.preset].get("q_ref", DEFAULT_Q_REF))

    def loss_coefficients(self) -> tuple[float, float]:
        """Round-trip loss ``(L0, L2)`` in nepers, with loss(f) = L0 + L2 (f/f0)^2."""
        f0 = self.fundamental_hz
        n_ref = self.q_ref_hz / f0
        loss_1 = math.pi / self.q_first
        loss_ref = math.pi * n_ref / self.reference_q
        if n_ref <= 1.0:
            return (-1.0, -1.0)
        l2 = (loss_ref - loss_1) / (n_ref**2 - 1.0)
        return (loss_1 - l2, l2)


@dataclass(frozen=True, kw_only=True)
class ThermalParams:
    """Plastic thermal friction (Smith & Woodhouse 2000; Woodhouse 2003), physics.md §2.2.

    Friction force while slipping is ``A tau_y(T)`` with the real (junction) contact area ``A``
    proportional to the normal force (Bowden-Tabor plastic junctions, ``A = F / p``), so the
    effective coefficient depends on the contact temperature alone:
    ``mu(T) = mu_hot + (mu_cold - mu_hot) / (1 + exp((T - t_soften_c) / soften_width_k))`` (the
    rosin's shear yield stress collapsing through its glass transition, about 50 C). The same
    ``mu(T)`` is the sticking limit. The contact temperature is driven by the sliding power
    ``|f dv|`` per unit normal force:

    - ``lumped``: ``C dT/dt = P - C (T - T_amb) / cooling_time_s``, one state;
    - ``diffusion``: the surface response of a half-space to a heat flux (kernel ~ t^-1/2),
      as a sum of ``diffusion_modes`` exponentials with time constants log-spaced from
      ``diffusion_min_time_s`` to ``cooling_time_s``, with the same steady gain as ``lumped``.

    ``C = heat_capacity_j_k_per_n * force_n`` (contact volume grows with load). The steady gain
    ``cooling_time_s / heat_capacity_j_k_per_n`` is the temperature rise per unit ``mu |dv|``
    (K per m/s) in steady sliding.

    Defaults (docs/design/thermal.md has the reasoning and the measurements): ``mu_cold = 1.2``,
    ``mu_hot = 0.35`` are the static and fast-sliding limits of the Smith & Woodhouse
    steady-sliding curve (physics.md §2.1 [S]); ``t_soften_c = 49`` C is the rosin glass
    transition (§2.2 [S]) and ``soften_width_k = 18`` K the width that, with the steady gain,
    reproduces the shape of that curve; the temperature is the *flash* temperature of the
    micro-junctions (radius a ~ 3 um, rosin diffusivity D ~ 1e-7 m^2/s: ``cooling_time_s`` =
    a^2/D = 1e-4 s), with steady gain p a / K ~ 350 K per m/s (junction pressure p ~ 14 MPa,
    rosin conductivity K ~ 0.13 W/m/K), so ``heat_capacity_j_k_per_n`` = 1e-4 / 350. With these
    the thermal law gives Helmholtz motion of the cello D string at beta 0.0899, 0.1 m/s,
    0.5-1.2 N with either heat model; the junction temperature swings by about 140 K per cycle
    (near ambient while sticking, above the rosin's melting range while slipping, as the melted
    slip tracks seen by Smith & Woodhouse show). A slower, nominal-contact temperature (memory of
    milliseconds, mean ~70 C, ~30 C swing) rounds the slip to 1.5-2 beta per period in this
    model: no Helmholtz (thermal.md).
    """

    SECTION: ClassVar[str] = "thermal"
    mu_cold: float = 1.2
    mu_hot: float = 0.35
    t_soften_c: float = 49.0
    soften_width_k: float = 18.0
    ambient_c: float = 20.0
    heat_capacity_j_k_per_n: float = 1e-4 / 350.0
    cooling_time_s: float = 1e-4
    heat_model: str = "lumped"
    diffusion_modes: int = 6
    diffusion_min_time_s: float = 1e-6

    def validate(self, section: str) -> None:
        """Check the values (and store numpy scalars as Python numbers), naming ``section``."""
        _plain_numbers(self, section)
        _positive(
            section,
            mu_cold=self.mu_cold,
            mu_hot=self.mu_hot,
            soften_width_k=self.soften_width_k,
            heat_capacity_j_k_per_n=self.heat_capacity_j_k_per_n,
            cooling_time_s=self.cooling_time_s,
            diffusion_min_time_s=self.diffusion_min_time_s,
        )
        _require(self.mu_hot < self.mu_cold, f"{section}.mu_hot", "must be below mu_cold")
        _require(
            _finite(self.t_soften_c) and self.t_soften_c > ABSOLUTE_ZERO_C,
            f"{section}.t_soften_c",
            "must be finite and above absolute zero (-273.15 C)",
        )
        _require(
            _finite(self.ambient_c) and self.ambient_c > ABSOLUTE_ZERO_C,
            f"{section}.ambient_c",
            "must be finite and above absolute zero (-273.15 C)",
        )
        _require(
            self.heat_model in HEAT_MODELS,
            f"{section}.heat_model",
            f"must be one of {', '.join(HEAT_MODELS)}",
        )
        _require(
            isinstance(self.diffusion_modes, int) and 1 <= self.diffusion_modes <= 16,
            f"{section}.diffusion_modes",
            "must be an integer from 1 to 16",
        )
        _require(
            self.diffusion_min_time_s < self.cooling_time_s,
            f"{section}.diffusion_min_time_s",
            "must be below cooling_time_s",
        )


@dataclass(frozen=True, kw_only=True)
class FrictionConfig:
    """Friction law at the bow, by name.

    - ``hyperbolic``: ``mu = mu_d + (mu_s - mu_d) v0 / (v0 + |dv|)`` (defaults: JOS/Serafin strad
      code, physics.md §2.1 [V]).
    - ``exponential``: Smith & Woodhouse steady-sliding fit
      ``mu = exp_a1 e^(-|dv|/exp_v1) + exp_a2 e^(-|dv|/exp_v2) + exp_c`` (physics.md §2.1 [S]).
    - ``tabulated``: ``mu(|dv|)`` from ``table_dv_m_s``/``table_mu`` or a two-column CSV
      ``table_csv`` (no header: dv in m/s, mu), monotone (PCHIP) interpolated; held constant
      beyond the last point. The thesis's "reconstructed" curve goes here. A CSV is read once,
      into ``table_dv_m_s``/``table_mu`` (``table_csv`` is then empty), so the resolved config
      and its hash hold the curve itself; in a config file its path is relative to the file.
    - ``thermal``: temperature-dependent plastic law, parameters in ``[friction.thermal]``.
    """

    SECTION: ClassVar[str] = "friction"
    law: str = "hyperbolic"
    mu_s: float = 0.8
    mu_d: float = 0.3
    v0_m_s: float = 0.2
    exp_a1: float = 0.4
    exp_v1_m_s: float = 0.01
    exp_a2: float = 0.45
    exp_v2_m_s: float = 0.1
    exp_c: float = 0.35
    table_dv_m_s: tuple[float, ...] = ()
    table_mu: tuple[float, ...] = ()
    table_csv: str = ""
    thermal: ThermalParams = field(default_factory=ThermalParams)

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _require(
            self.law in FRICTION_LAWS,
            "friction.law",
            f"unknown friction law {self.law!r}; known: {', '.join(FRICTION_LAWS)}",
        )
        _positive("friction", mu_s=self.mu_s, mu_d=self.mu_d, v0_m_s=self.v0_m_s)
        _require(self.mu_d < self.mu_s, "friction.mu_d", "must be below friction.mu_s")
        _positive("friction", exp_v1_m_s=self.exp_v1_m_s, exp_v2_m_s=self.exp_v2_m_s)
        for name in ("exp_a1", "exp_a2", "exp_c"):
            value = getattr(self, name)
            _require(_finite(value) and value >= 0, f"friction.{name}", "must be finite and >= 0")
        _require(self.exp_c > 0, "friction.exp_c", "must be > 0 (the dynamic limit)")
        if self.law == "tabulated":
            _require(
                not (self.table_csv and (self.table_dv_m_s or self.table_mu)),
                "friction.table_csv",
                "give the curve once: table_csv, or table_dv_m_s and table_mu",
            )
            dv, mu = self.table()
            _require(len(dv) >= 2, "friction.table_dv_m_s", "needs at least two points")
            _require(len(dv) == len(mu), "friction.table_mu", "must have as many values as dv")
            _require(
                all(_finite(x) for x in (*dv, *mu)), "friction.table_mu", "values must be finite"
            )
            _require(dv[0] == 0.0, "friction.table_dv_m_s", "must start at 0 (the static value)")
            _require(
                all(b > a for a, b in itertools.pairwise(dv)),
                "friction.table_dv_m_s",
                "must be strictly increasing",
            )
            _require(all(m > 0 for m in mu), "friction.table_mu", "values must be > 0")
            if self.table_csv:
                # the curve itself, not its file, is the config: the hash covers the values and
                # a store's config_toml reproduces the run without the file
                object.__setattr__(self, "table_dv_m_s", dv)
                object.__setattr__(self, "table_mu", mu)
                object.__setattr__(self, "table_csv", "")
        self.thermal.validate("friction.thermal")

    def table(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The tabulated curve ``(dv_m_s, mu)``, from the CSV file if one is named."""
        if not self.table_csv:
            return tuple(map(float, self.table_dv_m_s)), tuple(map(float, self.table_mu))
        path = Path(self.table_csv).expanduser()
        try:
            rows = [ln.split(",") for ln in path.read_text().splitlines() if ln.strip()]
            pairs = [(float(r[0]), float(r[1])) for r in rows]
        except OSError as exc:
            raise InputError(str(path), f"cannot read friction table: {exc.strerror}") from None
        except (ValueError, IndexError):
            raise InputError(
                str(path), "friction table must be two numeric columns: dv_m_s, mu"
            ) from None
        return tuple(p[0] for p in pairs), tuple(p[1] for p in pairs)

    @property
    def static_mu(self) -> float:
        """Friction coefficient at zero sliding speed (the sticking limit)."""
        if self.law == "hyperbolic":
            return self.mu_s
        if self.law == "exponential":
            return self.exp_a1 + self.exp_a2 + self.exp_c
        if self.law == "tabulated":
            return self.table()[1][0]
        return self.thermal.mu_cold

    @property
    def dynamic_mu(self) -> float:
        """Friction coefficient at large sliding speed."""
        if self.law == "hyperbolic":
            return self.mu_d
        if self.law == "exponential":
            return self.exp_c
        if self.law == "tabulated":
            return self.table()[1][-1]
        return self.thermal.mu_hot


@dataclass(frozen=True, kw_only=True)
class GestureConfig:
    """The bow gesture: normal force, position and speed profile, from rest.

    ``speed_profile``: ``step`` (full speed at once), ``constant_accel`` (``accel_m_s2`` from
    rest up to ``bow_speed_m_s``), ``exponential`` (``v = v_b (1 - exp(-t/t_v))`` with
    ``t_v = speed_time_constant_s`` or ``v_b / accel_m_s2``), ``auto`` (step if no
    acceleration is given, else constant acceleration). ``force_profile``: ``constant`` or
    ``exponential`` (``F = F0 (1 - exp(-t/force_time_constant_s))``).
    """

    SECTION: ClassVar[str] = "gesture"
    force_n: float = 0.5
    beta: float = 0.0899
    bow_speed_m_s: float = 0.1
    accel_m_s2: float | None = None
    speed_profile: str = "auto"
    speed_time_constant_s: float | None = None
    force_profile: str = "constant"
    force_time_constant_s: float = 0.01
    duration_s: float = 0.5

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _positive(
            "gesture",
            force_n=self.force_n,
            bow_speed_m_s=self.bow_speed_m_s,
            accel_m_s2=self.accel_m_s2,
            speed_time_constant_s=self.speed_time_constant_s,
            force_time_constant_s=self.force_time_constant_s,
            duration_s=self.duration_s,
        )
        _require(
            _finite(self.beta) and 0.0 < self.beta < 0.5, "gesture.beta", "must be 0 < beta < 0.5"
        )
        _require(
            self.speed_profile in SPEED_PROFILES,
            "gesture.speed_profile",
            f"must be one of {', '.join(SPEED_PROFILES)}",
        )
        _require(
            self.force_profile in FORCE_PROFILES,
            "gesture.force_profile",
            f"must be one of {', '.join(FORCE_PROFILES)}",
        )
        if self.speed_profile == "constant_accel":
            _require(self.accel_m_s2 is not None, "gesture.accel_m_s2", "needed for constant_accel")
        if self.speed_profile == "step":  # it would be ignored: a swept accel would be no axis
            _require(
                self.accel_m_s2 is None,
                "gesture.accel_m_s2",
                "a step start has no acceleration: leave accel_m_s2 out, or set speed_profile "
                '"auto" or "constant_accel"',
            )
        if self.speed_profile == "exponential":
            _require(
                self.accel_m_s2 is not None or self.speed_time_constant_s is not None,
                "gesture.speed_time_constant_s",
                "exponential speed needs speed_time_constant_s or accel_m_s2",
            )
        _require(self.duration_s <= 60.0, "gesture.duration_s", "must be at most 60 s")

    @property
    def resolved_speed_profile(self) -> str:
        """The speed profile with ``auto`` resolved."""
        if self.speed_profile != "auto":
            return self.speed_profile
        return "step" if self.accel_m_s2 is None else "constant_accel"


@dataclass(frozen=True, kw_only=True)
class SimulationConfig:
    """Numerical settings. ``early_stop`` ends a run once its classification is settled:
    Helmholtz motion held for ``early_stop_periods`` periods, or silence (docs/design/kernel.md,
    "Early stopping": 30 keeps the most labels; 15 saves the performance issue's 1.5x / 2x on
    the shipped maps and changes more boundary cells)."""

    SECTION: ClassVar[str] = "simulation"
    sample_rate_hz: float = 88200.0
    early_stop: bool = True
    early_stop_periods: int = 30

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _positive("simulation", sample_rate_hz=self.sample_rate_hz)
        _require(
            self.sample_rate_hz <= MAX_SAMPLE_RATE_HZ,
            "simulation.sample_rate_hz",
            "must be at most 2 MHz",
        )
        n = self.early_stop_periods
        _require(
            isinstance(n, int) and not isinstance(n, bool) and 10 <= n <= 10_000,
            "simulation.early_stop_periods",
            "must be an integer from 10 (the classifier's steady window) to 10000",
        )


# ---- effects (issue: physical effects beyond the base model) --------------------------------
@dataclass(frozen=True, kw_only=True)
class TorsionEffect:
    """Torsional waves driven at the string surface (physics.md §1.2, §3).

    ``speed_ratio`` c_t/c, > 1 (5.2, strad code [V]; Mores 2019 5.55, mdw 6.2 [S]/[D]);
    ``impedance_ratio`` Z_t/Z0, > 0 (3.3 [V]/[S]; "typically 2 to 4" [S]); ``q`` torsional Q,
    > 0 (45 [S]; Bavu et al. 57 on the instrument, 17 on a monochord; mdw 29). The torsional
    round trips are ``beta P / speed_ratio`` (bridge side) and ``(1 - beta) P / speed_ratio``
    samples, ``P = fs / f0``. ``rigid_at_dc``: the lines' ends hold a static twist (unit
    reflection at DC, the loss at the torsional fundamental and at three times it unchanged),
    as a string clamped at bridge and nut does; off by default, where a twist leaks away a
    few % a round trip (docs/design/effects.md says why it is not the default yet).
    """

    SECTION: ClassVar[str] = "effects.torsion"
    enabled: bool = False
    speed_ratio: float = 5.2
    impedance_ratio: float = 3.3
    q: float = 45.0
    rigid_at_dc: bool = False

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _positive(self.SECTION, q=self.q, impedance_ratio=self.impedance_ratio)
        _require(
            self.q >= 3.0,
            f"{self.SECTION}.q",
            "must be >= 3 (below it the loss per round trip cannot be realised; measured "
            "torsional Qs are 17-57)",
        )
        _require(
            _finite(self.speed_ratio) and self.speed_ratio > 1.0,
            f"{self.SECTION}.speed_ratio",
            "must be > 1 (torsional waves are faster than transverse)",
        )


@dataclass(frozen=True, kw_only=True)
class BowHairEffect:
    """Bow hair as a spring-dashpot (optionally with a lumped mass) between stick and contact.

    ``stiffness_n_m`` (N/m, > 0), ``damping_kg_s`` (kg/s, > 0), ``mass_kg`` (kg, >= 0).
    Defaults: the mdw Vienna code's lumped hair, 4.83e4 N/m, 5.77 kg/s (physics.md §3 [V]; its
    4.5 g mass is off by default): ``mass_kg = 0`` is the massless spring-dashpot.
    ``Run.hair_deflection_m`` is the contact point's displacement relative to the bow, m.
    """

    SECTION: ClassVar[str] = "effects.bow_hair_compliance"
    enabled: bool = False
    stiffness_n_m: float = 4.83e4
    damping_kg_s: float = 5.77
    mass_kg: float = 0.0

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _positive(self.SECTION, stiffness_n_m=self.stiffness_n_m, damping_kg_s=self.damping_kg_s)
        _require(
            _finite(self.mass_kg) and self.mass_kg >= 0, f"{self.SECTION}.mass_kg", "must be >= 0"
        )


@dataclass(frozen=True, kw_only=True)
class BendingStiffnessEffect:
    """String dispersion: partials at ``f_n = n f0 sqrt(1 + B' n^2)``.

    ``inharmonicity`` is B' = pi^2 B / (T L^2), dimensionless, 0 to 1e-2; 6e-5 for the cello D
    (B = 3e-4 N m^2 [S], T = 102.6 N, L = 0.69 m). Realised by an allpass chain in the nut
    loop to 0.05 % on the partials below 0.4 fs (docs/design/effects.md).
    """

    SECTION: ClassVar[str] = "effects.bending_stiffness"
    enabled: bool = False
    inharmonicity: float = 6e-5

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _require(
            _finite(self.inharmonicity) and 0 <= self.inharmonicity <= 1e-2,
            f"{self.SECTION}.inharmonicity",
            "must be between 0 and 1e-2",
        )


@dataclass(frozen=True, kw_only=True)
class ContactGrowthEffect:
    """Static friction grows with sticking time: ``mu_s (1 + growth ln(1 + t_stick/tau))``.

    ``growth`` (dimensionless, 0 to 10, per e-fold of sticking time) and ``time_constant_s``
    (tau, s, > 0): the real contact area of the junctions creeping up while stationary (the
    thesis's "contact area growth at first slip", physics.md §2.3 and §9). No published values
    were found; the defaults (0.15, 1 ms) raise the first-slip friction by 35-60 % over
    Guettler-stroke sticking times of 10-50 ms, within the measured spread of static friction
    (0.4-1.4 across the Guettler plane, Woodhouse & Galluzzo 2025 [S]). ``t_stick`` is the time
    since the string last stuck.
    """

    SECTION: ClassVar[str] = "effects.contact_growth"
    enabled: bool = False
    growth: float = 0.15
    time_constant_s: float = 1e-3

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _require(
            _finite(self.growth) and 0 <= self.growth <= 10,
            f"{self.SECTION}.growth",
            "must be between 0 and 10",
        )
        _positive(self.SECTION, time_constant_s=self.time_constant_s)


@dataclass(frozen=True, kw_only=True)
class ThermalEffect(ThermalParams):
    """Thermal softening on top of a steady-curve law: mu_curve(dv) * mu(T) / mu(T_ambient).

    Same parameters and heat models as :class:`ThermalParams`, the temperature driven by the
    curve law's own friction power, but a different temperature: a steady-sliding curve already
    contains the junctions' flash heating, so the effect adds the *nominal-contact* temperature,
    the one with memory (docs/design/thermal.md). ``cooling_time_s`` = 5 ms, the time the bow
    hair takes to pass a contact about 0.5 mm wide at 0.1 m/s (fresh rosin advected in);
    ``heat_capacity_j_k_per_n`` = 5e-6, a steady gain of 1000 K per m/s, so that at the
    nominal cello D settings the contact runs at about 50 C with a swing of about 30 K per
    Helmholtz cycle (the brief quotes about 70 C and 30 K).
    """

    SECTION: ClassVar[str] = "effects.thermal"
    enabled: bool = False
    cooling_time_s: float = 5e-3
    heat_capacity_j_k_per_n: float = 5e-6

    def __post_init__(self) -> None:
        self.validate(self.SECTION)


@dataclass(frozen=True, kw_only=True)
class CreepEffect:
    """Elastic pre-sliding: a tangential contact stiffness in series with the sticking contact.

    ``stiffness_n_m`` (N/m, > 0). Not implemented in the kernel yet, so ``enabled = true`` is
    refused: it ran the base model unchanged, as if the effect had been simulated.
    """

    SECTION: ClassVar[str] = "effects.creep"
    enabled: bool = False
    stiffness_n_m: float = 2e4

    def __post_init__(self) -> None:
        _plain_numbers(self, self.SECTION)
        _positive(self.SECTION, stiffness_n_m=self.stiffness_n_m)
        _require(
            not self.enabled,
            f"{self.SECTION}.enabled",
            "creep (elastic pre-sliding) is not implemented yet; enabling it would simulate "
            "the base model unchanged",
        )


EFFECT_NAMES = (
    "torsion",
    "thermal",
    "contact_growth",
    "bow_hair_compliance",
    "bending_stiffness",
    "creep",
)


@dataclass(frozen=True, kw_only=True)
class EffectsConfig:
    """Switchable physical effects beyond the base model; all disabled by default."""

    SECTION: ClassVar[str] = "effects"
    torsion: TorsionEffect = field(default_factory=TorsionEffect)
    thermal: ThermalEffect = field(default_factory=ThermalEffect)
    contact_growth: ContactGrowthEffect = field(default_factory=ContactGrowthEffect)
    bow_hair_compliance: BowHairEffect = field(default_factory=BowHairEffect)
    bending_stiffness: BendingStiffnessEffect = field(default_factory=BendingStiffnessEffect)
    creep: CreepEffect = field(default_factory=CreepEffect)

    def enabled_names(self) -> tuple[str, ...]:
        """Names of the enabled effects."""
        return tuple(n for n in EFFECT_NAMES if getattr(self, n).enabled)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Everything one simulation needs."""

    SECTION: ClassVar[str] = ""
    string: StringConfig = field(default_factory=StringConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    gesture: GestureConfig = field(default_factory=GestureConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    effects: EffectsConfig = field(default_factory=EffectsConfig)

    def __post_init__(self) -> None:
        f0 = self.string.fundamental_hz
        fs = self.simulation.sample_rate_hz
        round_trip = self.gesture.beta * fs / f0
        _require(
            round_trip >= MIN_BRIDGE_DELAY_SAMPLES,
            "simulation.sample_rate_hz",
            "too low for this string and beta: the bow-bridge round trip beta*fs/f0 = "
            f"{round_trip:.2f} samples must be >= {MIN_BRIDGE_DELAY_SAMPLES:g} "
            f"(need fs >= {MIN_BRIDGE_DELAY_SAMPLES * f0 / self.gesture.beta:.0f} Hz)",
        )
        _require(
            fs * self.gesture.duration_s <= 5e7,
            "gesture.duration_s",
            "duration x sample rate exceeds 5e7 samples",
        )
        self._check_effects_at_rate(f0, fs)
        periods = self.gesture.duration_s * f0
        _require(
            periods >= MIN_DURATION_PERIODS,
            "gesture.duration_s",
            f"must span at least {MIN_DURATION_PERIODS} periods of f0 (the classifier judges the "
            f"steady state on the last {MIN_DURATION_PERIODS}): {periods:.3g} periods is "
            f"{self.gesture.duration_s:g} s, at least {MIN_DURATION_PERIODS / f0:.3g} s is needed",
        )

    def _check_effects_at_rate(self, f0: float, fs: float) -> None:
        """The effects' limits that depend on the string and the sample rate."""
        eff = self.effects
        _require(
            not (eff.thermal.enabled and self.friction.law == "thermal"),
            "effects.thermal.enabled",
            "the thermal friction law has its own contact temperature: use friction.law = "
            '"thermal" or the thermal effect on a steady-curve law, not both',
        )
        hair = eff.bow_hair_compliance
        if hair.enabled and hair.mass_kg == 0:
            relax = hair.stiffness_n_m / (hair.damping_kg_s * fs)
            _require(
                relax <= MAX_HAIR_RELAXATION,
                "effects.bow_hair_compliance.damping_kg_s",
                f"too small for the massless hair at this stiffness and sample rate: k dt / r = "
                f"{relax:.3g} must be <= {MAX_HAIR_RELAXATION:g} (damping >= "
                f"{hair.stiffness_n_m / (MAX_HAIR_RELAXATION * fs):.3g} kg/s); raise the damping "
                "or the sample rate",
            )
        if hair.enabled and hair.mass_kg > 0:
            lightest = lightest_hair_mass_kg(
                hair.stiffness_n_m, hair.damping_kg_s, self.string.impedance_kg_s, fs
            )
            _require(
                hair.mass_kg >= lightest,
                "effects.bow_hair_compliance.mass_kg",
                f"too light for this damping, stiffness and sample rate: must be 0 (massless) "
                f"or >= {lightest:.3g} kg (twice the explicit update's stability limit)",
            )
        tor = eff.torsion
        if tor.enabled:
            nut = (1.0 - self.gesture.beta) * fs / (f0 * tor.speed_ratio)
            _require(
                nut >= MIN_TORSION_NUT_SAMPLES,
                "effects.torsion.speed_ratio",
                f"too large for this string and sample rate: the torsional nut round trip "
                f"(1 - beta) fs / (f0 speed_ratio) = {nut:.3g} samples must be >= "
                f"{MIN_TORSION_NUT_SAMPLES:g}",
            )

    # -- conveniences -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of every value (tuples as lists), for TOML/JSON/attributes."""
        return _to_plain(self)

    def to_toml(self) -> str:
        """The resolved config as TOML text (loads back to an equal config)."""
        return dumps_toml(self.to_dict())

    def sha256(self) -> str:
        """Stable content hash over the canonical JSON of the resolved config."""
        return sha256_of(self.to_dict())

    def replace_path(self, path: str, value: Any) -> SimConfig:
        """A copy with the value at dotted ``path`` replaced (validated again).

        Rebuilds only the sections on the path (``dataclasses.replace`` runs their validation
        and this config's), with the value coerced as the TOML reader would: a sweep makes one
        config per cell, so this is on its hot path.
        """
        return _replace_in(self, path.split("."), value, path)

    def get_path(self, path: str) -> Any:
        """The value at dotted ``path``."""
        obj: Any = self
        for part in path.split("."):
            obj = getattr(obj, part)
        return obj


# --------------------------------------------------------------------------------------------
# Sweep grids
# --------------------------------------------------------------------------------------------
#: Store coordinate name -> config path, for the four named sweep axes (shared/spec/results.md).
AXIS_PATHS = {
    "force": "gesture.force_n",
    "beta": "gesture.beta",
    "accel": "gesture.accel_m_s2",
    "bow_speed": "gesture.bow_speed_m_s",
}
#: Config path -> store coordinate name of the four named axes (their dotted path, swept as
#: ``[grid."gesture.beta"]``, makes the same coordinate as ``[grid.beta]``).
AXIS_NAMES = {path: name for name, path in AXIS_PATHS.items()}


@dataclass(frozen=True)
class Axis:
    """One swept parameter: store coordinate ``name``, config ``path``, its ``values``."""

    name: str
    path: str
    values: tuple[float, ...]


@dataclass(frozen=True, kw_only=True)
class SweepConfig:
    """A base simulation config and the axes swept over it."""

    sim: SimConfig
    axes: tuple[Axis, ...]
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        data = self.sim.to_dict()
        data["grid"] = {a.name: {"values": list(a.values)} for a in self.axes}
        return data

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())

    def sha256(self) -> str:
        """Content hash of the resolved config, every axis value and the axes' order (the
        store's dimension order: a sweep of the same axes in another order lays its cells out
        otherwise, so it must not resume into the same store)."""
        data = self.to_dict()
        # the base config's value at a swept path is a placeholder that no cell uses: a --set
        # of it must not refuse a resume of the same grid
        for a in self.axes:
            set_path(data, a.path, None)
        return sha256_of({"sweep": data, "axis_order": [a.name for a in self.axes]})

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)


MAX_GRID_CELLS = 50_000_000


def _require_one_form(key: str, table: Mapping[str, Any]) -> None:
    """A grid axis table gives ``values`` or start/stop/num, not both."""
    _require(
        not ("values" in table and {"start", "stop", "num"} & set(table)),
        key,
        "give either values or start/stop/num, not both",
    )


def _axis_from_table(name: str, table: Any, sim: SimConfig) -> Axis:
    key = f"grid.{name}"
    _require(isinstance(table, Mapping), key, "must be a table with start/stop/num or values")
    known = {"start", "stop", "num", "spacing", "values"}
    for k in table:
        _require(k in known, f"{key}.{k}", f"unknown key; known: {', '.join(sorted(known))}")
    path = AXIS_PATHS.get(name, name)
    try:
        current = sim.get_path(path)
    except AttributeError:
        raise InputError(
            key,
            "unknown swept parameter; use force, beta, accel, bow_speed or a dotted config path",
        ) from None
    _require(
        current is None or (isinstance(current, (int, float)) and not isinstance(current, bool)),
        key,
        "only numeric parameters can be swept",
    )
    _require_one_form(key, table)
    if "values" in table:
        values = table["values"]
        _require(
            isinstance(values, list) and len(values) > 0,
            f"{key}.values",
            "must be a non-empty list",
        )
        for v in values:
            _require(
                isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v),
                f"{key}.values",
                "must be finite numbers",
            )
        vals = tuple(float(v) for v in values)
        _require(len(set(vals)) == len(vals), f"{key}.values", "must not repeat a value")
    else:
        for k in ("start", "stop", "num"):
            _require(k in table, f"{key}.{k}", "is required (or give values = [...])")
        start, stop, num = table["start"], table["stop"], table["num"]
        spacing = table.get("spacing", "linear")
        for k, v in (("start", start), ("stop", stop)):
            _require(
                isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v),
                f"{key}.{k}",
                "must be a finite number",
            )
        _require(
            isinstance(num, int) and not isinstance(num, bool) and num >= 1,
            f"{key}.num",
            "must be an integer >= 1",
        )
        _require(spacing in ("log", "linear"), f"{key}.spacing", "must be 'log' or 'linear'")
        _require(stop > start or (num == 1 and stop == start), f"{key}.stop", "must be above start")
        import numpy as np  # here, not at the top: `playmap --help` must not import numpy

        # numpy's own spacing, to the last bit, so that ds.sel(force=np.geomspace(...)[k])
        # finds its cell without method="nearest"
        if spacing == "log":
            _require(start > 0, f"{key}.start", "must be > 0 for log spacing")
            vals = tuple(np.geomspace(start, stop, num).tolist())
        else:
            vals = tuple(np.linspace(start, stop, num).tolist())
    # every value must give a valid config: check the extremes now, before any work
    for v in (min(vals), max(vals)):
        try:
            sim.replace_path(path, v)
        except InputError as exc:
            raise InputError(key, f"value {v:g} is invalid: {exc}") from None
    return Axis(name=AXIS_NAMES.get(path, name), path=path, values=vals)


# --------------------------------------------------------------------------------------------
# Building dataclasses from mappings
# --------------------------------------------------------------------------------------------
def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str) -> Any:
    if hasattr(value, "dtype") and getattr(value, "ndim", None) == 0:
        value = value.item()  # a numpy scalar (np.float32(1.5), np.int64(2)) as its Python value
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except InputError as exc:
                errors.append(exc)
        raise errors[0]
    if dataclasses.is_dataclass(tp):
        _require(isinstance(value, Mapping), key, "must be a table")
        return build(tp, value, prefix=key)  # type: ignore[arg-type]
    if tp is bool:
        _require(isinstance(value, bool), key, "must be true or false")
        return value
    if tp is float:
        _require(
            isinstance(value, (int, float)) and not isinstance(value, bool),
            key,
            "must be a number",
        )
        _require(math.isfinite(value), key, "must be finite (not NaN or inf)")
        return float(value)
    if tp is int:
        _require(isinstance(value, int) and not isinstance(value, bool), key, "must be an integer")
        return value
    if tp is str:
        _require(isinstance(value, str), key, "must be a string")
        return value
    if origin is tuple:
        _require(isinstance(value, (list, tuple)), key, "must be a list")
        (inner, _ellipsis) = typing.get_args(tp)
        return tuple(_coerce(v, inner, key) for v in value)
    if origin is Literal:  # pragma: no cover - not used yet
        return value
    raise InputError(key, f"cannot read values of type {_type_name(tp)}")  # pragma: no cover


def _replace_in(obj: Any, parts: list[str], value: Any, path: str) -> Any:
    hints, fields = _schema_of(type(obj))
    name = parts[0]
    if name not in fields:
        raise InputError(path, f"unknown key; known here: {', '.join(sorted(fields))}")
    if len(parts) == 1:
        new = _coerce(value, hints[name], path)
    else:
        child = getattr(obj, name)
        if not dataclasses.is_dataclass(child):
            raise InputError(path, f"{name!r} is a value, not a table")
        new = _replace_in(child, parts[1:], value, path)
    return dataclasses.replace(obj, **{name: new})


@functools.cache
def _schema_of(cls: type) -> tuple[dict[str, Any], frozenset[str]]:
    """Resolved type hints and init field names of a config dataclass (cached: resolving
    string annotations costs far more than building a config, and sweeps build one per cell)."""
    fields = frozenset(f.name for f in dataclasses.fields(cls) if f.init)
    return typing.get_type_hints(cls), fields


def build(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, refusing unknown keys; errors name dotted keys."""
    hints, fields = _schema_of(cls)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            raise InputError(
                dotted, f"unknown key; known here: {', '.join(sorted(fields)) or '(none)'}"
            )
        kwargs[key] = _coerce(value, hints[key], dotted)
    try:
        return cls(**kwargs)
    except InputError as exc:
        # nested sections validate with their own names; keep them
        raise exc from None


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [_to_plain(v) for v in obj]
    return obj


def sha256_of(data: Any) -> str:
    """SHA-256 of the canonical JSON of ``data`` (sorted keys, no whitespace)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# Dotted paths and --set
# --------------------------------------------------------------------------------------------
def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``path = "a.b.c"``, creating tables on the way.

    Under ``grid`` the axis name may itself be dotted (``grid.friction.mu_s.num``): the last
    part is the axis field and everything between is the axis name.
    """
    parts = path.split(".")
    _require(all(parts), path, "is not a valid dotted key")
    if parts[0] == "grid" and len(parts) >= 3:
        parts = ["grid", ".".join(parts[1:-1]), parts[-1]]
    node = data
    for part in parts[:-1]:
        nxt = node.setdefault(part, {})
        _require(isinstance(nxt, dict), path, f"{part!r} is a value, not a table")
        node = nxt
    node[parts[-1]] = value


def dotted_items(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every value of nested tables by dotted path (``{"string": {"f0_hz": 98}}`` gives
    ``{"string.f0_hz": 98}``); the inverse of :func:`set_path` outside ``grid``."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(dotted_items(value, path))
        else:
            out[path] = value
    return out


def config_differences(
    a: Mapping[str, Any], b: Mapping[str, Any], *, skip: Sequence[str] = (), limit: int = 4
) -> str:
    """The values that differ between two configs (nested mappings, as a store records them)
    by dotted key, as ``"friction.mu_s 0.8 vs 1"``; a list of values as its length and range
    (``"grid.force.values 40 values 0.01-10 vs 20 values 0.01-10"``). Top-level tables named
    in ``skip`` are left out; at most ``limit`` are listed, then a count; empty if none."""
    fa = dotted_items({k: v for k, v in a.items() if k not in skip})
    fb = dotted_items({k: v for k, v in b.items() if k not in skip})
    keys = sorted(k for k in fa.keys() | fb.keys() if fa.get(k) != fb.get(k))

    def text(v: Any) -> str:
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) for x in v):
            return f"{len(v)} values {v[0]:.4g}-{v[-1]:.4g}"
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    parts = [f"{k} {text(fa.get(k))} vs {text(fb.get(k))}" for k in keys[:limit]]
    if len(keys) > limit:
        parts.append(f"and {len(keys) - limit} more")
    return "; ".join(parts)


def recorded_config(attrs: dict[str, Any]) -> dict[str, Any] | None:
    """The config a store's attributes record, as a nested mapping: ``config_json`` (what a
    sweep writes, its ``grid`` table included), a ``config`` mapping or JSON text, or
    ``config_toml``; None where none of them reads as one."""
    for key in ("config_json", "config"):
        value = attrs.get(key)
        if isinstance(value, dict):
            return value
        if isinstance(value, str) and value.strip():
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                continue
            if isinstance(parsed, dict):
                return parsed
    value = attrs.get("config_toml")
    if isinstance(value, str):
        try:
            return tomllib.loads(value)
        except tomllib.TOMLDecodeError:
            return None
    return None


def parse_set(item: str) -> tuple[str, Any]:
    """Parse one ``KEY=VALUE`` override; VALUE is read as a TOML value, else as a string."""
    if "=" not in item:
        raise InputError("--set", f"{item!r} must look like KEY=VALUE")
    key, text = item.split("=", 1)
    key = key.strip()
    _require(bool(key), "--set", f"{item!r} has an empty KEY")
    text = text.strip()
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return key, value


#: The keys of a grid axis given as a range; ``values`` is the other form.
RANGE_KEYS = ("start", "stop", "num", "spacing")


def _grid_axis_key(path: str) -> tuple[str, str] | None:
    """``(axis, key)`` of a ``grid.<axis>.<key>`` path, as :func:`set_path` splits it."""
    parts = path.split(".")
    if parts[0] != "grid" or len(parts) < 3:
        return None
    return ".".join(parts[1:-1]), parts[-1]


def _switch_axis_forms(data: dict[str, Any], set_keys: Mapping[str, set[str]]) -> None:
    """A ``--set`` of an axis's ``values`` replaces the file's range (start/stop/num/spacing)
    of that axis, and a ``--set`` of start/stop/num drops the file's ``values``: the override
    switches the axis's form. Both forms among the ``--set`` strings stay an error (both in
    the file: :func:`load_sweep_config` refuses them before the overrides)."""
    for axis, keys in set_keys.items():
        by_range = keys & {"start", "stop", "num"}
        if "values" in keys and by_range:
            raise InputError(
                "--set",
                f"grid.{axis}: give either values or start/stop/num, not both "
                f"(got values and {', '.join(sorted(by_range))})",
            )
        table = data["grid"][axis]
        drop = RANGE_KEYS if "values" in keys else ("values",) if by_range else ()
        for key in drop:
            if key not in keys:
                table.pop(key, None)


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``--set KEY=VALUE`` strings to a raw TOML mapping (in place; also returned).

    A ``--set`` of a grid axis's ``values`` (or of its start/stop/num) replaces the other
    form given in the mapping (see :func:`_switch_axis_forms`)."""
    set_keys: dict[str, set[str]] = {}
    for item in overrides:
        key, value = parse_set(item)
        set_path(data, key, value)
        axis_key = _grid_axis_key(key)
        if axis_key is not None:
            set_keys.setdefault(axis_key[0], set()).add(axis_key[1])
    _switch_axis_forms(data, set_keys)
    return data


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; errors name the file (and line) and the rule."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(p), "config file does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(p), f"cannot read config file: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(p), f"invalid TOML: {exc}") from None


def _override_text(key: Any, value: Any) -> str:
    """The ``KEY=VALUE`` string that sets the Python ``value`` (a number, bool, string, or a
    list of them; numpy scalars and arrays too) at ``key``."""
    _require(
        isinstance(key, str) and bool(key.strip()) and "=" not in key,
        "overrides",
        f"a key must be a dotted name such as 'gesture.force_n', got {key!r}",
    )
    if hasattr(value, "tolist"):  # a numpy scalar or array as Python values
        value = value.tolist()
    try:
        return f"{key.strip()}={_toml_value(value)}"
    except TypeError:
        raise InputError(
            f"overrides {key}",
            f"must be a number, bool, string or a list of them, got {type(value).__name__}",
        ) from None


def _override_list(overrides: Overrides) -> tuple[str, ...]:
    """The overrides as ``--set`` strings: one string is one override (a notebook's
    ``overrides="gesture.force_n=1"`` was read letter by letter); a ``{key: value}`` mapping
    or ``(key, value)`` pairs set those Python values, as the string of each would."""
    if isinstance(overrides, str):
        return (overrides,)
    if isinstance(overrides, Mapping):
        return tuple(_override_text(k, v) for k, v in overrides.items())
    items = []
    for item in overrides:
        if isinstance(item, str):
            items.append(item)
        elif isinstance(item, (tuple, list)) and len(item) == 2:
            items.append(_override_text(*item))
        else:
            raise InputError(
                "overrides",
                f"each must be a 'KEY=VALUE' string or a (key, value) pair, got {item!r}",
            )
    return tuple(items)


def _set_behind(key: str, overrides: Sequence[str]) -> tuple[str, str] | None:
    """``(item, its KEY)`` of the last ``--set`` whose KEY is ``key``, lies under it or holds
    it (``grid.force.values`` for ``grid.force``); None where no ``--set`` touched ``key``."""
    for item in reversed(overrides):
        set_key = item.split("=", 1)[0].strip()
        if "=" in item and (
            set_key == key or set_key.startswith(f"{key}.") or key.startswith(f"{set_key}.")
        ):
            return item.strip(), set_key
    return None


def _with_file(path: str | Path | None, fn: Any, *args: Any, overrides: Sequence[str] = ()) -> Any:
    """``fn(*args)``; an InputError names the ``--set`` that gave the bad key, else the file."""
    try:
        return fn(*args)
    except InputError as exc:
        behind = _set_behind(exc.source, overrides)
        if behind is not None:
            item, set_key = behind
            rule = exc.rule if set_key == exc.source else f"{exc.source}: {exc.rule}"
            raise InputError(f"--set {item}", rule, exc.location) from None
        if path is None or exc.source == str(path):
            raise
        raise InputError(f"{path}: {exc.source}", exc.rule, exc.location) from None


def sim_from_mapping(data: Mapping[str, Any]) -> SimConfig:
    """Build a :class:`SimConfig` from a mapping (``grid`` and ``sweep`` keys are ignored)."""
    body = {k: v for k, v in data.items() if k not in ("grid", "sweep")}
    return build(SimConfig, body)


def _paths_relative_to(data: dict[str, Any], path: str | Path) -> None:
    """Make the file paths a config file names (``friction.table_csv``) relative to the file's
    folder, not to the working directory (``--set`` values applied later stay as given)."""
    friction = data.get("friction")
    table = friction.get("table_csv") if isinstance(friction, dict) else None
    if isinstance(table, str) and table and not Path(table).expanduser().is_absolute():
        friction["table_csv"] = str(Path(path).parent / table)  # type: ignore[index]


def load_config(path: str | Path | None = None, overrides: Overrides = ()) -> SimConfig:
    """Load a single-run config (TOML file, or defaults when ``path`` is None) with overrides.

    ``overrides``: ``"KEY=VALUE"`` strings as ``--set`` takes them (VALUE read as TOML:
    ``"gesture.force_n=1.2"``, ``'friction.law="thermal"'``), ``(key, value)`` pairs or a
    mapping ``{"gesture.force_n": 1.2}`` of Python values (numbers, bools, strings, lists;
    ``"1.2"`` there is a string, not a number), or one string. Each sets the dotted key before
    any validation, as the file's value would.
    """
    overrides = _override_list(overrides)
    data = read_toml(path) if path is not None else {}
    if path is not None:
        _paths_relative_to(data, path)
    _with_file(None, apply_overrides, data, overrides, overrides=overrides)
    return _with_file(path, sim_from_mapping, data, overrides=overrides)  # type: ignore[no-any-return]


#: Top-level tables of a sweep config beside a simulation config's.
SWEEP_TABLES = ("grid", "sweep")


def sweep_from_mapping(data: Mapping[str, Any]) -> SweepConfig:
    """Build a :class:`SweepConfig` from a raw mapping with a ``grid`` table."""
    known = sorted({*_schema_of(SimConfig)[1], *SWEEP_TABLES})
    for key in data:
        _require(key in known, key, f"unknown key; known here: {', '.join(known)}")
    sim = sim_from_mapping(data)
    grid = data.get("grid", {})
    _require(isinstance(grid, Mapping) and len(grid) > 0, "grid", "a sweep needs [grid.<name>]")
    grid = {name: _plain_axis_table(table) for name, table in grid.items()}
    # from the declared sizes, before any axis is built: a typo of num = 1e8 took 30 s and
    # gigabytes to refuse
    cells = math.prod(_declared_size(table) for table in grid.values())
    _require(
        cells <= MAX_GRID_CELLS,
        "grid",
        f"{cells} cells exceeds the limit of {MAX_GRID_CELLS}",
    )
    axes = tuple(_axis_from_table(name, table, sim) for name, table in grid.items())
    written = list(grid)  # an axis's name as the config gives it, for messages
    for i, a in enumerate(axes):
        for j, b in enumerate(axes[:i]):
            if b.path == a.path:
                raise InputError(
                    f"grid.{written[i]}",
                    f"sweeps {a.path}, as grid.{written[j]} does: one axis per parameter",
                )
    return SweepConfig(sim=sim, axes=axes, raw=dict(data))


def _plain_axis_table(table: Any) -> Any:
    """A grid axis table as TOML would give it, from what Python may give: numpy scalars as
    Python numbers and a tuple or 1-D array of ``values`` as a list. Anything else is left for
    :func:`_axis_from_table` to refuse with its own rule."""
    if not isinstance(table, Mapping):
        return table
    out = dict(table)
    for k in ("start", "stop", "num"):
        if k in out and plain_number(out[k]) is not None:
            out[k] = plain_number(out[k])
    values = out.get("values")
    if getattr(values, "ndim", None) == 1 and hasattr(values, "tolist"):  # a numpy array
        values = values.tolist()
    if isinstance(values, (list, tuple)):
        out["values"] = [v if plain_number(v) is None else plain_number(v) for v in values]
    return out


def _declared_size(table: Any) -> int:
    """How many values a grid axis table declares (``num``, or the length of ``values``); 1
    where it declares neither well (:func:`_axis_from_table` then says what is wrong)."""
    if isinstance(table, Mapping):
        num, values = table.get("num"), table.get("values")
        if isinstance(values, list):
            return max(1, len(values))
        if isinstance(num, int) and not isinstance(num, bool) and num >= 1:
            return num
    return 1


def load_sweep_config(path: str | Path, overrides: Overrides = ()) -> SweepConfig:
    """Load a sweep config file with ``--set`` overrides applied first (``overrides`` as
    :func:`load_config` takes them)."""
    overrides = _override_list(overrides)
    data = read_toml(path)
    _paths_relative_to(data, path)
    grid = data.get("grid")
    for name, table in grid.items() if isinstance(grid, dict) else ():
        if isinstance(table, dict):  # before a --set switches the axis's form
            _with_file(path, _require_one_form, f"grid.{name}", table)
    _with_file(None, apply_overrides, data, overrides, overrides=overrides)
    return _with_file(path, sweep_from_mapping, data, overrides=overrides)  # type: ignore[no-any-return]


# --------------------------------------------------------------------------------------------
# Minimal TOML writer (the configs are nested tables of scalars and lists)
# --------------------------------------------------------------------------------------------
def _toml_key(key: str) -> str:
    ok = key and all(c.isalnum() or c in "_-" for c in key)
    return key if ok else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _walk_tables(
    data: Mapping[str, Any], prefix: tuple[str, ...]
) -> Iterator[tuple[tuple[str, ...], list[tuple[str, Any]]]]:
    scalars = [(k, v) for k, v in data.items() if not isinstance(v, Mapping) and v is not None]
    yield prefix, scalars
    for k, v in data.items():
        if isinstance(v, Mapping):
            yield from _walk_tables(v, (*prefix, k))


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write nested mappings of scalars/lists as TOML (``None`` values are omitted)."""
    out: list[str] = []
    for prefix, scalars in _walk_tables(data, ()):
        if prefix and scalars:
            out.append(f"\n[{'.'.join(_toml_key(p) for p in prefix)}]")
        out.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars)
    return "\n".join(out).lstrip("\n") + "\n"
