"""The result-dataset contract (``shared/spec/results.md``): names, units, dtypes, regime codes.

This module is the only place where Python names with units (``force_n``) meet store names
(``force`` with ``units = "N"``). It holds data, not I/O.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

SCHEMA_VERSION = 1


class Regime(IntEnum):
    """Steady-state regime codes stored in the ``regime`` variable (int8)."""

    failed = -1  # the cell could not be computed or classified (reason recorded separately)
    no_stick_slip = 0
    helmholtz = 1
    double_slip = 2
    raucous = 3
    subharmonic = 4


REGIME_FILL = int(Regime.failed)


def regime_attrs() -> dict[str, Any]:
    """CF flag attributes that decode ``regime``."""
    return {
        "long_name": "steady-state regime of the bowed string",
        "flag_values": [int(r) for r in Regime],
        "flag_meanings": " ".join(r.name for r in Regime),
        "units": "1",
        "comment": "judged on the last 10 nominal periods: no_stick_slip, fewer than 2 slips "
        "(the string slides or sticks throughout); helmholtz, one slip per period; "
        "double_slip, a repeating pattern of 2 or more slips per period (multiple slipping: "
        "slips_per_period says how many); raucous, slips in no repeating pattern; "
        "subharmonic, a pattern that repeats only every 2 or 3 periods. failed (-1) also "
        "marks a cell not computed yet: the done variable says which, and failure why a "
        "computed cell has no result",
    }


#: Store coordinate name -> (units, long_name, config path)
COORDINATES: dict[str, tuple[str, str, str]] = {
    "force": ("N", "bow normal force", "gesture.force_n"),
    "beta": ("1", "bow position from the bridge over the vibrating length", "gesture.beta"),
    "accel": ("m s-2", "bow acceleration from rest", "gesture.accel_m_s2"),
    "bow_speed": ("m s-1", "bow speed reached and held", "gesture.bow_speed_m_s"),
}

#: Fewest samples per period of f0 that a bridge-force record may have to be classified: below
#: it the drop filter and the period correlation have nothing to work with.
MIN_SAMPLES_PER_PERIOD = 8

#: Manifest column (Python name) -> store coordinate name, for recorded-run stores.
MANIFEST_TO_STORE = {
    "force_n": "force",
    "beta": "beta",
    "bow_speed_m_s": "bow_speed",
    "accel_m_s2": "accel",
}

#: Data variable -> (dtype, units, long_name). One value per cell.
VARIABLES: dict[str, tuple[str, str, str]] = {
    "regime": ("int8", "1", "steady-state regime of the bowed string"),
    "pre_helmholtz_periods": (
        "float32",
        "1",
        "nominal periods from the first slip until Helmholtz motion is established and stays",
    ),
    "pre_helmholtz_s": (
        "float32",
        "s",
        "time from the first slip until Helmholtz motion is established and stays",
    ),
    "slips_per_period": ("float32", "1", "mean slips per nominal period in the steady state"),
    "first_slip_s": ("float32", "s", "time of the first slip from the start of the bow motion"),
    "periodicity": ("float32", "1", "period-to-period correlation of the steady bridge force"),
    "f0_estimated": ("float32", "Hz", "fundamental frequency estimated from the slip intervals"),
    "slip_drop_ratio": (
        "float32",
        "1",
        "median bridge-force drop at a slip over the Helmholtz value 2 Z0 v_b / beta",
    ),
    "samples_simulated": ("int32", "1", "samples simulated for the cell (early stop shortens)"),
}


#: Unit suffix of a config field name -> UDUNITS string (longest suffix first).
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_j_k_per_n", "J K-1 N-1"),
    ("_m_s2", "m s-2"),
    ("_kg_s", "kg s-1"),
    ("_n_m", "N m-1"),
    ("_m_s", "m s-1"),
    ("_hz", "Hz"),
    ("_kg", "kg"),
    ("_s", "s"),
    ("_n", "N"),
    ("_m", "m"),
    ("_k", "K"),
)
#: Fields whose name a suffix would misread: Celsius temperatures (a ``_c`` suffix would also
#: catch ``exp_c``, a coefficient) and the static friction coefficient ``mu_s`` (not seconds).
FIELD_UNITS = {"ambient_c": "degC", "t_soften_c": "degC", "mu_s": "1"}


def units_of(config_path: str) -> str:
    """Units of a config value from its field name's suffix (``string.z0_kg_s``: ``kg s-1``);
    ``1`` for a name without one (a ratio, a coefficient)."""
    field = config_path.rsplit(".", 1)[-1]
    if field in FIELD_UNITS:
        return FIELD_UNITS[field]
    return next((units for suffix, units in UNIT_SUFFIXES if field.endswith(suffix)), "1")


def coordinate_attrs(name: str) -> dict[str, str]:
    """``units`` and ``long_name`` of a sweep coordinate; a dotted config path gets its units
    from its field name's suffix (:func:`units_of`)."""
    if name in COORDINATES:
        units, long_name, _ = COORDINATES[name]
        return {"units": units, "long_name": long_name}
    return {"units": units_of(name), "long_name": f"model parameter {name}", "config_path": name}


def variable_attrs(name: str) -> dict[str, Any]:
    """Attributes of a data variable."""
    if name == "regime":
        return regime_attrs()
    _dtype, units, long_name = VARIABLES[name]
    attrs = {"units": units, "long_name": long_name}
    if name in COMMENTS:
        attrs["comment"] = COMMENTS[name]
    return attrs


_PRE_HELMHOLTZ_COMMENT = (
    "established (the classifier's defaults): at least 5 slip intervals in a row within 3% of "
    "the period, to the end of the record; NaN where it never is, including a run whose "
    "steady regime is helmholtz by the majority of its last 10 periods but breaks within its "
    "last 5"
)
#: Notes on how to read a variable, as its ``comment`` attribute (CF).
COMMENTS = {
    "pre_helmholtz_periods": _PRE_HELMHOLTZ_COMMENT,
    "pre_helmholtz_s": _PRE_HELMHOLTZ_COMMENT,
}


# --------------------------------------------------------------------------------------------
# Bookkeeping variables, the template and the validator (used by io/store.py and sweep.py)
# --------------------------------------------------------------------------------------------
class Failure(IntEnum):
    """Why a cell has no result, stored in the ``failure`` variable (int8)."""

    none = 0
    invalid_config = 1  # the cell's config was refused (InputError)
    error = 2  # the simulation or the classification raised


#: Name of the per-cell completion mask (bool): True once the cell's results are written.
DONE = "done"
#: Name of the per-cell failure code (int8, :class:`Failure`).
FAILURE = "failure"

#: Attribute naming the kind of playmap store ("grid" or "session"); its presence marks a store.
STORE_KIND_ATTR = "playmap_store"

#: Attributes every playmap store carries.
REQUIRED_ATTRS = (
    STORE_KIND_ATTR,
    "config_sha256",
    "schema_version",
    "playmap_version",
    "created",
)


def failure_attrs() -> dict[str, Any]:
    """CF flag attributes that decode ``failure``."""
    return {
        "long_name": "why the cell has no result",
        "flag_values": [int(f) for f in Failure],
        "flag_meanings": " ".join(f.name for f in Failure),
        "units": "1",
    }


def done_attrs() -> dict[str, Any]:
    """Attributes of the ``done`` mask."""
    return {"long_name": "cell computed and written (resume skips these)", "units": "1"}


def fill_value(name: str) -> Any:
    """Value of a cell not yet computed (and of a failed cell): NaN, ``failed`` or 0."""
    if name == "regime":
        return REGIME_FILL
    if name == DONE:
        return False
    if name == FAILURE:
        return int(Failure.none)
    dtype = VARIABLES[name][0]
    return float("nan") if dtype.startswith("float") else 0


def dtype_of(name: str) -> str:
    """Stored dtype of a data variable or bookkeeping variable."""
    if name == DONE:
        return "bool"
    if name == FAILURE:
        return "int8"
    return VARIABLES[name][0]


#: Every per-cell variable a store holds, in write order (``done`` last: a cell counts as done
#: only after its data is on disk).
STORE_VARIABLES = (*VARIABLES, FAILURE, DONE)


def attrs_of(name: str) -> dict[str, Any]:
    """Attributes of any per-cell variable."""
    if name == DONE:
        return done_attrs()
    if name == FAILURE:
        return failure_attrs()
    return variable_attrs(name)


def empty_results(n: int) -> dict[str, Any]:
    """Per-variable numpy arrays of length ``n`` holding the fill values (a batch's buffer)."""
    import numpy as np

    return {name: np.full(n, fill_value(name), dtype=dtype_of(name)) for name in STORE_VARIABLES}


def template(
    dims: tuple[str, ...],
    coords: dict[str, Any],
    attrs: dict[str, Any],
    *,
    coord_attrs: dict[str, dict[str, Any]] | None = None,
) -> Any:
    """The result dataset of a sweep before any cell is computed (an ``xarray.Dataset``).

    Parameters
    ----------
    dims
        Dimension names in order; each must have a 1-D array in ``coords``.
    coords
        Dimension coordinates, plus any extra 1-D coordinates given as ``(dim, values)``
        tuples (recorded-run stores: ``run_id``, ``force``... along ``run``).
    attrs
        Dataset attributes.
    coord_attrs
        Attributes per coordinate; defaults to :func:`coordinate_attrs`.

    Data variables are zero-copy broadcasts of their fill values, so a template of any size
    costs no memory until it is written.
    """
    import numpy as np
    import xarray as xr

    coord_attrs = coord_attrs or {}
    shape = tuple(len(coords[d]) for d in dims)
    data_vars = {
        name: xr.Variable(
            dims,
            np.broadcast_to(np.array(fill_value(name), dtype=dtype_of(name)), shape),
            attrs=attrs_of(name),
        )
        for name in STORE_VARIABLES
    }
    xcoords: dict[str, Any] = {}
    for name, value in coords.items():
        if isinstance(value, tuple):
            dim, values = value
        else:
            dim, values = name, value
        xcoords[name] = xr.Variable(
            (dim,), np.asarray(values), attrs=coord_attrs.get(name, coordinate_attrs(name))
        )
    return xr.Dataset(data_vars, coords=xcoords, attrs=attrs)


def validate(ds: Any) -> list[str]:
    """Problems that keep ``ds`` from being a playmap result dataset (empty list: valid).

    Checks the required attributes, the variables and their dtypes, the regime flags, and
    that every dimension has a coordinate with ``units`` and ``long_name``.
    """
    problems = [f"missing attribute {a!r}" for a in REQUIRED_ATTRS if a not in ds.attrs]
    for name in STORE_VARIABLES:
        if name not in ds.data_vars:
            problems.append(f"missing variable {name!r}")
        elif str(ds[name].dtype) != dtype_of(name):
            problems.append(f"{name} has dtype {ds[name].dtype}, expected {dtype_of(name)}")
    if "regime" in ds.data_vars:
        flags = ds["regime"].attrs
        for key in ("flag_values", "flag_meanings"):
            if key not in flags:
                problems.append(f"regime lacks attribute {key!r}")
    for dim in ds.dims:
        coord_name = "run_id" if dim == "run" else dim
        if coord_name not in ds.coords:
            problems.append(f"dimension {dim!r} has no coordinate")
            continue
        for key in ("units", "long_name"):
            if coord_name != "run_id" and key not in ds[coord_name].attrs:
                problems.append(f"coordinate {coord_name!r} lacks attribute {key!r}")
    return problems
