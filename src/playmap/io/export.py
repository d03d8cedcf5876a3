"""Writers for ``playmap simulate --out FILE``, chosen by suffix.

``.zarr`` (directory store) and ``.nc`` (netCDF 3 through scipy) hold every waveform plus the
classification in attributes; ``.wav`` holds the bridge force alone, as 32-bit float in newtons
(a ``scale`` of 1 in a session manifest reads it back).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from playmap.errors import InputError

if TYPE_CHECKING:
    from playmap.simulate import Run


#: Attribute that marks a ``.zarr`` written by ``playmap simulate`` (the only kind of folder
#: that ``--overwrite`` replaces).
OUTPUT_ATTR = "playmap_output"


def _dataset(run: Run, classification: Mapping[str, Any]) -> Any:
    from playmap.schema import Regime

    ds = run.to_dataset()
    ds.attrs[OUTPUT_ATTR] = "simulate"
    for key, value in classification.items():
        ds.attrs[f"classification_{key}"] = value
    if "regime" in classification:  # the code, decoded, for readers without playmap
        ds.attrs["classification_regime_name"] = Regime(int(classification["regime"])).name
    return ds


def _write_zarr(run: Run, path: Path, classification: Mapping[str, Any]) -> None:
    # zarr format 2, as the sweep stores: readable by every zarr and xarray release
    _dataset(run, classification).to_zarr(path, mode="w", consolidated=True, zarr_format=2)


def _write_netcdf(run: Run, path: Path, classification: Mapping[str, Any]) -> None:
    _dataset(run, classification).to_netcdf(path, engine="scipy")


def _write_wav(run: Run, path: Path, classification: Mapping[str, Any]) -> None:
    from scipy.io import wavfile

    wavfile.write(path, int(round(run.sample_rate_hz)), run.bridge_force_n.astype(np.float32))


WRITERS: dict[str, Callable[[Run, Path, Mapping[str, Any]], None]] = {
    ".zarr": _write_zarr,
    ".nc": _write_netcdf,
    ".wav": _write_wav,
}


def _written_by_simulate(folder: Path) -> bool:
    import json

    try:
        attrs = json.loads((folder / ".zattrs").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(attrs, dict) and attrs.get(OUTPUT_ATTR) == "simulate"


def check_output_path(path: str | Path, *, overwrite: bool = False) -> Path:
    """Refuse, before any work is done, an unknown suffix, a missing parent folder, or an
    existing path: without ``overwrite`` any of them; with it, a folder that is not a
    ``.zarr`` written by ``playmap simulate`` (a sweep store or anything else is never
    replaced)."""
    p = Path(path)
    if p.suffix.lower() not in WRITERS:
        raise InputError("--out", f"unknown suffix {p.suffix!r}; use {', '.join(WRITERS)}")
    if not p.parent.is_dir():
        above = next((q for q in p.parents if q.is_file()), None)
        if above is not None:
            raise InputError("--out", f"{str(above)!r} is a file, not a folder")
        raise InputError("--out", f"folder {str(p.parent)!r} does not exist")
    if p.exists() or p.is_symlink():
        if not overwrite:
            raise InputError("--out", f"{str(p)!r} exists; pass --overwrite to replace it")
        if p.is_dir() and not _written_by_simulate(p):
            raise InputError(
                "--out", f"{str(p)!r} is a folder that playmap simulate did not write; not replaced"
            )
        if p.is_dir() != (p.suffix.lower() == ".zarr"):
            raise InputError("--out", f"{str(p)!r} exists as another kind of file; not replaced")
    return p


def write_run(
    run: Run, path: str | Path, classification: Mapping[str, Any], *, overwrite: bool = False
) -> Path:
    """Write one run to ``path`` by its suffix (see :func:`check_output_path`)."""
    p = check_output_path(path, overwrite=overwrite)
    WRITERS[p.suffix.lower()](run, p, classification)
    return p
