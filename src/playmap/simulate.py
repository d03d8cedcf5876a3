"""One simulation: ``simulate(config) -> Run``.

Validates (the config already is), allocates the kernel's buffers and outputs, calls the
jit-compiled loop and checks its status. Waveforms stay numpy; ``Run.to_dataset()`` builds the
xarray view at this boundary only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from playmap.config import SimConfig
from playmap.errors import PlaymapError
from playmap.physics.model import KernelInputs, prepare

if TYPE_CHECKING:
    import xarray as xr


class SimulationError(PlaymapError):
    """The simulation became numerically non-finite."""


@dataclass(frozen=True)
class Run:
    """Waveforms of one simulated bowing gesture (all float64 per sample unless noted).

    ``bridge_force_n``: force of the string on the bridge, N (the Helmholtz sawtooth ramps up and
    falls by about ``2 Z0 v_b / beta`` once per period). ``bow_velocity_m_s``: velocity of the
    string surface at the bow (transverse plus torsional), m/s. ``friction_force_n``: force of
    the bow on the string, N. ``stuck``: bool, the string sticks to the bow hair.
    ``temperature_c``: contact temperature, C (thermal friction only). ``hair_deflection_m``:
    bow-hair deflection, m (hair compliance only). ``bow_speed_m_s``/``force_n``: the gesture.
    ``n_samples``: samples simulated (early stopping may end before the configured duration).
    With ``simulate(..., record="bridge")`` ``bow_velocity_m_s``, ``friction_force_n`` and
    ``stuck`` are empty (not recorded).
    """

    config: SimConfig
    sample_rate_hz: float
    f0_hz: float
    z0_kg_s: float
    bridge_force_n: np.ndarray
    bow_velocity_m_s: np.ndarray
    friction_force_n: np.ndarray
    stuck: np.ndarray
    temperature_c: np.ndarray | None
    hair_deflection_m: np.ndarray | None
    bow_speed_m_s: np.ndarray
    force_n: np.ndarray
    n_samples: int

    def time_s(self) -> np.ndarray:
        """Sample times, s (t = 0 when the bow starts)."""
        return np.arange(self.n_samples) / self.sample_rate_hz

    def to_dataset(self) -> xr.Dataset:
        """The run as an xarray Dataset with a ``time`` dimension, units in attributes."""
        import xarray as xr

        from playmap import __version__

        data: dict[str, Any] = {
            "bridge_force": (
                "time",
                self.bridge_force_n,
                {"units": "N", "long_name": "force of the string on the bridge"},
            ),
            "bow_velocity": (
                "time",
                self.bow_velocity_m_s,
                {"units": "m s-1", "long_name": "string surface velocity at the bow"},
            ),
            "friction_force": (
                "time",
                self.friction_force_n,
                {"units": "N", "long_name": "friction force of the bow on the string"},
            ),
            "stuck": (
                "time",
                self.stuck.astype(np.int8),
                {
                    "units": "1",
                    "long_name": "1 while the string sticks to the bow",
                    "flag_values": [0, 1],
                    "flag_meanings": "slipping sticking",
                },
            ),
            "bow_speed": ("time", self.bow_speed_m_s, {"units": "m s-1", "long_name": "bow speed"}),
            "bow_force": ("time", self.force_n, {"units": "N", "long_name": "bow normal force"}),
        }
        if self.temperature_c is not None:
            data["temperature"] = (
                "time",
                self.temperature_c,
                {"units": "degC", "long_name": "contact temperature"},
            )
        if self.hair_deflection_m is not None:
            data["hair_deflection"] = (
                "time",
                self.hair_deflection_m,
                {"units": "m", "long_name": "bow-hair deflection"},
            )
        # a run simulated with record="bridge" holds no bow velocity, friction or stick state
        data = {k: v for k, v in data.items() if len(v[1]) == self.n_samples}
        ds = xr.Dataset(
            data, coords={"time": ("time", self.time_s(), {"units": "s", "long_name": "time"})}
        )
        ds.attrs.update(
            {
                "sample_rate_hz": self.sample_rate_hz,
                "f0_hz": self.f0_hz,
                "z0_kg_s": self.z0_kg_s,
                "config_toml": self.config.to_toml(),
                "config_sha256": self.config.sha256(),
                "playmap_version": __version__,
            }
        )
        return ds


def _seeded_line(size: int, wave: np.ndarray | None) -> np.ndarray:
    """A ring buffer of ``size`` holding ``wave`` as its past (most recent sample last)."""
    buf = np.zeros(size)
    if wave is not None:
        w = np.asarray(wave, dtype=float)[-(size - 8) :]
        # sample t - j lives at (t - j) & mask; t = 0 is the first sample simulated
        buf[(-np.arange(1, w.size + 1)) & (size - 1)] = w[::-1]
    return buf


def kernel_arguments(
    inputs: KernelInputs,
    initial_nut_wave_m_s: np.ndarray | None = None,
    initial_torsional_nut_wave_m_s: np.ndarray | None = None,
) -> tuple[list[Any], dict[str, np.ndarray]]:
    """:func:`~playmap.kernels.msw.run_msw`'s positional arguments for ``inputs`` (fresh
    buffers, the string at rest unless seeded) and the output arrays they fill.

    ``initial_nut_wave_m_s`` optionally seeds the bow-to-nut line with a velocity wave (most
    recent sample last), e.g. a pluck-like pulse for free-decay tests.
    ``initial_torsional_nut_wave_m_s`` does the same for the torsional bow-to-nut line
    (surface velocity, m/s; it only moves with torsion on).
    """
    n = inputs.bow_speed_m_s.shape[0]
    size = inputs.buffer_size
    # in bridge-only mode nothing reads v, f or the stick state (the base loop leaves them
    # alone, the others write them), so they are not zeroed: three fills of n samples a cell
    unread = np.empty if inputs.ints[RECORD_SLOT] == RECORD_MODES["bridge"] else np.zeros
    out = {
        "bridge": np.zeros(n),
        "v": unread(n),
        "f": unread(n),
        "stuck": unread(n, dtype=np.int8),
        "temp": np.zeros(n if inputs.ints[5] else 0),
        "hair": np.zeros(n if inputs.ints[11] else 0),
    }
    args = [
        inputs.bow_speed_m_s,
        inputs.bow_force_n,
        float(inputs.z0_kg_s),
        inputs.ints,
        inputs.reals,
        inputs.h_bridge,
        inputs.h_nut,
        inputs.h_tb,
        inputs.h_tn,
        inputs.fparams,
        inputs.tparams,
        inputs.heat_decay,
        inputs.heat_gain,
        np.zeros(size),
        np.zeros(size),
        _seeded_line(size, initial_nut_wave_m_s),
        np.zeros(size),
        _seeded_line(size, initial_torsional_nut_wave_m_s),
        np.zeros(max(1, inputs.heat_decay.shape[0])),
        np.zeros(max(1, inputs.n_allpass)),
        out["bridge"],
        out["v"],
        out["f"],
        out["stuck"],
        out["temp"],
        out["hair"],
    ]
    return args, out


def run_kernel(
    inputs: KernelInputs,
    initial_nut_wave_m_s: np.ndarray | None = None,
    initial_torsional_nut_wave_m_s: np.ndarray | None = None,
) -> tuple[int, dict[str, np.ndarray]]:
    """Allocate and run the kernel; returns ``(samples simulated, output arrays)``, or a
    negative status (``STATUS_NONFINITE``) where the state became non-finite.

    The seeds are as in :func:`kernel_arguments`.
    """
    from playmap.kernels.msw import STATUS_NONFINITE, run_msw

    args, out = kernel_arguments(inputs, initial_nut_wave_m_s, initial_torsional_nut_wave_m_s)
    status = int(run_msw(*args))
    # the loops test v and f; a contact temperature or hair deflection gone non-finite (an
    # overflowing softening exponent) leaves them finite, with every stick test reading NaN
    # as "stuck", so the state the effects add is tested here, once, off the inner loop
    for name in ("temp", "hair"):
        state = out[name]
        if status > 0 and state.size and not np.isfinite(state[:status]).all():
            return STATUS_NONFINITE, out
    return status, out


#: ``simulate``'s recording modes and the kernel's ``record`` codes for them (``ints`` slot
#: ``RECORD_SLOT`` of :func:`~playmap.kernels.msw.run_msw`).
RECORD_MODES = {"all": 1, "bridge": 2}
RECORD_SLOT = 14


def with_record(inputs: KernelInputs, record: str) -> KernelInputs:
    """``inputs`` with the kernel's recording mode set to ``record`` (a :data:`RECORD_MODES`
    name); ValueError for an unknown one."""
    if record not in RECORD_MODES:
        raise ValueError(f"record must be one of {sorted(RECORD_MODES)}, not {record!r}")
    if inputs.ints[RECORD_SLOT] == RECORD_MODES[record]:
        return inputs
    ints = inputs.ints.copy()
    ints[RECORD_SLOT] = RECORD_MODES[record]
    return inputs._replace(ints=ints)


def simulate(config: SimConfig, *, record: str = "all", copy: bool = True) -> Run:
    """Simulate one bowing gesture with the MSW travelling-wave model.

    Parameters
    ----------
    config
        A validated :class:`~playmap.config.SimConfig`.
    record
        ``"all"``: every output. ``"bridge"``: what a measurement sees, the bridge force
        (and the temperature or hair deflection of the models that have them); the bow-point
        velocity, friction force and stick/slip state are left out (the base model's loop
        then skips storing them, about 15 % faster; ``Run`` holds them empty). Sweeps and
        ``diagnose`` use ``"bridge"``: they classify from the bridge force alone.
    copy
        Copy the waveforms of a run that stopped early, so that the ``Run`` does not keep
        the kernel's full-length buffers alive (a 2 s run at 88.2 kHz holds about 3 MB of
        them). Sweeps, which classify the run and drop it, pass ``False``.

    Returns
    -------
    Run
        Waveforms truncated to the samples simulated.

    Raises
    ------
    SimulationError
        If the state became non-finite (reported as a failed cell by sweeps).
    TypeError
        If ``config`` is no :class:`~playmap.config.SimConfig` (a path, a mapping, None).
    """
    if not isinstance(config, SimConfig):
        raise TypeError(
            "simulate() takes a SimConfig (playmap.load_config(path), or load_config() for "
            f"the defaults); got {type(config).__name__}"
        )
    inputs = with_record(prepare(config), record)
    status, out = run_kernel(inputs)
    if status < 0:
        raise SimulationError(
            f"simulation became non-finite (force {config.gesture.force_n:g} N, "
            f"beta {config.gesture.beta:g})"
        )
    n = status
    n_all = n if record == "all" else 0  # what only "all" records
    # A view of the first n samples keeps the whole buffer alive; copy when that wastes it.
    stopped_early = n < inputs.bow_force_n.size
    head = (lambda a, k: a[:k].copy()) if copy and stopped_early else (lambda a, k: a[:k])
    return Run(
        config=config,
        sample_rate_hz=inputs.sample_rate_hz,
        f0_hz=inputs.f0_hz,
        z0_kg_s=inputs.z0_kg_s,
        bridge_force_n=head(out["bridge"], n),
        bow_velocity_m_s=head(out["v"], n_all),
        friction_force_n=head(out["f"], n_all),
        stuck=out["stuck"][:n_all].astype(bool),
        temperature_c=head(out["temp"], n) if out["temp"].size else None,
        hair_deflection_m=head(out["hair"], n) if out["hair"].size else None,
        bow_speed_m_s=head(inputs.bow_speed_m_s, n),
        force_n=head(inputs.bow_force_n, n),
        n_samples=n,
    )


# ``playmap.simulate`` may be this module or the function (see :mod:`playmap._callable`)
from playmap._callable import make_callable  # noqa: E402

make_callable(__name__, "simulate")
