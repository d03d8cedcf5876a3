"""io/store.py and the schema template: layout, chunk-aligned writes, refusal rules."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from playmap import schema
from playmap.config import sweep_from_mapping
from playmap.errors import InputError, PlaymapError
from playmap.grid import SweepGrid
from playmap.io.store import ResultStore, choose_chunks, chunk_regions
from playmap.sweep import grid_template


def tree_digest(path: Path) -> str:
    """Hash of every file name and content under ``path`` (to prove it was not touched)."""
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        h.update(str(p.relative_to(path)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture
def grid() -> SweepGrid:
    data = {
        "gesture": {"duration_s": 0.1},
        "grid": {
            "force": {"values": [0.1, 0.2, 0.4, 0.8, 1.6]},
            "beta": {"values": [0.05, 0.1, 0.2]},
        },
    }
    return SweepGrid.from_sweep_config(sweep_from_mapping(data))


@pytest.mark.parametrize(
    ("shape", "target", "expected"),
    [
        ((20, 20), 1000, (20, 20)),
        ((20, 20), 40, (2, 20)),
        ((20, 20), 7, (1, 7)),
        ((4, 5, 6), 30, (1, 5, 6)),
        ((4, 5, 6), 12, (1, 2, 6)),
        ((3,), 1, (1,)),
    ],
)
def test_choose_chunks(shape: tuple, target: int, expected: tuple) -> None:
    chunks = choose_chunks(shape, target)
    assert chunks == expected
    assert np.prod(chunks) <= max(target, 1)


def test_chunk_regions_tile_the_array_once() -> None:
    shape, chunks = (5, 7), (2, 3)
    seen = np.zeros(shape, dtype=int)
    for region in chunk_regions(shape, chunks):
        seen[region] += 1
    assert (seen == 1).all()


def test_template_store_layout_opens_with_plain_xarray(tmp_path: Path, grid: SweepGrid) -> None:
    store, created = ResultStore.open_or_create(
        tmp_path / "s.zarr", grid_template(grid), chunks=(1, 3)
    )
    assert created
    ds = xr.open_zarr(tmp_path / "s.zarr")
    assert schema.validate(ds) == []
    assert ds["regime"].dims == ("force", "beta")
    np.testing.assert_array_equal(ds["force"].values, grid.coords()["force"])
    assert ds["force"].attrs["units"] == "N"
    assert ds["beta"].attrs["units"] == "1"
    for name in schema.STORE_VARIABLES:
        assert str(ds[name].dtype) == schema.dtype_of(name)
        assert ds[name].encoding["chunks"] == (1, 3)
    assert ds["regime"].attrs["flag_meanings"].split()[:1] == ["failed"]
    assert {"helmholtz", "double_slip", "raucous", "no_stick_slip"} <= set(
        ds["regime"].attrs["flag_meanings"].split()
    )
    assert len(ds["regime"].attrs["flag_values"]) == len(
        ds["regime"].attrs["flag_meanings"].split()
    )
    comment = ds["regime"].attrs["comment"]  # a notebook reader learns what each name means
    for name in ds["regime"].attrs["flag_meanings"].split():
        assert f"{name}," in comment or f"{name} (" in comment, name
    assert not ds["done"].values.any()
    assert (ds["regime"].values == schema.REGIME_FILL).all()
    assert np.isnan(ds["pre_helmholtz_s"].values).all()
    assert ds.attrs["config_sha256"] == grid.sha256()
    assert ds.attrs["schema_version"] == schema.SCHEMA_VERSION
    assert store.pending_regions() == list(range(5))


def test_region_bookkeeping_is_consistent(tmp_path: Path, grid: SweepGrid) -> None:
    store, _ = ResultStore.open_or_create(tmp_path / "s.zarr", grid_template(grid), chunks=(2, 2))
    seen = set()
    for r in range(len(store.regions)):
        cells = store.region_cells(r)
        assert len(cells) == np.prod(store.region_shape(r))
        regions, local = store.regions_of(cells)
        assert (regions == r).all()
        index = np.unravel_index(cells, store.shape)
        for s, i, j in zip(store.regions[r], local, index, strict=True):
            assert np.array_equal(s.start + i, j)
            assert ((i >= 0) & (i < s.stop - s.start)).all()
        seen.update(cells.tolist())
    assert seen == set(range(grid.size))
    # cells of several chunks, in any order, in one call
    flats = np.random.default_rng(0).permutation(grid.size)
    regions, _ = store.regions_of(flats)
    for flat, region in zip(flats.tolist(), regions.tolist(), strict=True):
        assert flat in store.region_cells(region)


def test_write_region_and_finalize(tmp_path: Path, grid: SweepGrid) -> None:
    store, _ = ResultStore.open_or_create(tmp_path / "s.zarr", grid_template(grid), chunks=(1, 3))
    block = {
        name: np.full((1, 3), schema.fill_value(name), schema.dtype_of(name))
        for name in schema.STORE_VARIABLES
    }
    block["regime"][:] = schema.Regime.helmholtz
    block["pre_helmholtz_s"][:] = 0.025
    block["failure"][0, 1] = schema.Failure.error
    block["done"][:] = True
    store.write_region(2, block, {store.region_cells(2)[1].item(): "boom"})
    assert store.pending_regions() == [0, 1, 3, 4]
    attrs = store.finalize()
    assert attrs["cells_done"] == 3 and attrs["cells_failed"] == 1 and not attrs["complete"]
    ds = xr.open_zarr(tmp_path / "s.zarr")
    assert ds.attrs["cells_done"] == 3  # consolidated metadata is up to date
    assert "boom" in ds.attrs["failures"]
    assert (ds["regime"].values[2] == schema.Regime.helmholtz).all()
    assert (ds["regime"].values[[0, 1, 3, 4]] == schema.REGIME_FILL).all()
    np.testing.assert_allclose(ds["pre_helmholtz_s"].values[2], 0.025)
    with pytest.raises(PlaymapError, match="shape"):
        store.write_region(0, {k: v[:, :2] for k, v in block.items()})


def test_resume_reopens_and_mismatch_is_refused(tmp_path: Path, grid: SweepGrid) -> None:
    out = tmp_path / "s.zarr"
    ResultStore.open_or_create(out, grid_template(grid), chunks=(1, 3))
    store, created = ResultStore.open_or_create(out, grid_template(grid), chunks=(5, 3))
    assert not created
    assert store.chunks == (1, 3)  # an existing store keeps its own chunks
    before = tree_digest(out)
    other = grid.prune(2)
    with pytest.raises(InputError, match="different configuration"):
        ResultStore.open_or_create(out, grid_template(other), chunks=(1, 2))
    assert tree_digest(out) == before
    store, created = ResultStore.open_or_create(
        out, grid_template(other), chunks=(1, 2), overwrite=True
    )
    assert created and store.shape == (2, 2)
    assert xr.open_zarr(out).attrs["config_sha256"] == other.sha256()
    assert not list(tmp_path.glob(".s.zarr.*"))  # no temporary folders left behind


def test_not_a_playmap_store_is_refused_even_with_overwrite(
    tmp_path: Path, grid: SweepGrid
) -> None:
    folder = tmp_path / "precious"
    folder.mkdir()
    (folder / "thesis.tex").write_text("do not delete")
    afile = tmp_path / "file.zarr"
    afile.write_text("x")
    other_zarr = tmp_path / "other.zarr"
    xr.Dataset({"a": ("x", np.arange(3))}).to_zarr(other_zarr, zarr_format=2)
    for path in (folder, afile, other_zarr):
        before = tree_digest(path) if path.is_dir() else path.read_bytes()
        for overwrite in (False, True):
            with pytest.raises(InputError, match="not a"):
                ResultStore.open_or_create(
                    path, grid_template(grid), chunks=(1, 3), overwrite=overwrite
                )
        after = tree_digest(path) if path.is_dir() else path.read_bytes()
        assert after == before


def test_empty_folder_is_used(tmp_path: Path, grid: SweepGrid) -> None:
    out = tmp_path / "empty.zarr"
    out.mkdir()
    _, created = ResultStore.open_or_create(out, grid_template(grid), chunks=(1, 3))
    assert created
    assert schema.validate(xr.open_zarr(out)) == []


def test_validate_reports_problems() -> None:
    ds = xr.Dataset(
        {"regime": (("force",), np.zeros(2, dtype="int16"))}, coords={"force": [1.0, 2.0]}
    )
    problems = schema.validate(ds)
    assert any("config_sha256" in p for p in problems)
    assert any("regime has dtype int16" in p for p in problems)
    assert any("'force' lacks attribute 'units'" in p for p in problems)


def test_writer_lock_refuses_a_live_writer_and_takes_over_a_dead_one(tmp_path: Path) -> None:
    import os
    import socket
    import subprocess
    import sys

    from playmap.io.store import writer_lock

    out = tmp_path / "s.zarr"
    with writer_lock(out) as lock:
        assert lock.read_text() == f"{socket.gethostname()} {os.getpid()}"
        with pytest.raises(InputError, match="being written by another sweep"), writer_lock(out):
            pass
        assert lock.exists()  # the refused attempt left the holder's lock alone
    assert not lock.exists()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    lock.write_text(f"{socket.gethostname()} {int(dead.stdout)}")
    with writer_lock(out):
        assert lock.read_text().endswith(str(os.getpid()))
    assert not lock.exists()
