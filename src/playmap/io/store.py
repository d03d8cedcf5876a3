"""Zarr persistence of sweep results: template first, then chunk-aligned region writes.

The layout is the contract of ``shared/spec/results.md`` (names and dtypes from
:mod:`playmap.schema`); the design is written down in ``docs/design/store-layout.md``:

- :meth:`ResultStore.open_or_create` writes the whole store from the schema template before
  any cell is computed (into a hidden sibling folder, renamed into place, so a store either
  exists with its full metadata or not at all). An existing store is reused only when its
  ``config_sha256`` matches; otherwise it is refused unless ``overwrite`` is given. A path that
  is not a playmap store is never touched.
- Every data variable has the same chunks. :meth:`ResultStore.write_region` writes exactly one
  chunk of every variable, checks the alignment, and writes the ``done`` mask last, so a cell
  counts as done only once its data is on disk (zarr's local store writes each chunk to a
  temporary file and renames it, so a killed writer leaves no torn chunk).
- One process (the sweep driver) writes; workers never touch the store.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import itertools
import json
import math
import os
import shutil
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from playmap import schema
from playmap.config import config_differences, recorded_config
from playmap.errors import InputError, PlaymapError

#: Zarr format written. Format 2 is read by both zarr-python 2 and 3 (pyproject allows either).
ZARR_FORMAT = 2

#: At most this many failure messages are kept in the ``failures`` attribute.
MAX_FAILURE_MESSAGES = 50


def utc_now() -> str:
    """Current UTC time as ISO 8601 text (seconds), for the ``created`` attribute."""
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def choose_chunks(shape: tuple[int, ...], target_cells: int) -> tuple[int, ...]:
    """Chunk shape of about ``target_cells`` cells: whole trailing axes, then a block of the
    next axis, and 1 along the leading axes.

    Each chunk is then a contiguous run of cells in C order (the order cells are handed out),
    so chunks finish one after another and an interrupted sweep loses at most the chunks in
    flight.
    """
    target = max(1, int(target_cells))
    chunks = [1] * len(shape)
    cells = 1
    for k in range(len(shape) - 1, -1, -1):
        if cells * shape[k] <= target:
            chunks[k] = shape[k]
            cells *= shape[k]
        else:
            chunks[k] = max(1, target // cells)
            break
    return tuple(chunks)


def chunk_regions(shape: tuple[int, ...], chunks: tuple[int, ...]) -> list[tuple[slice, ...]]:
    """Every chunk of an array as a tuple of slices, in C order over the chunk grid."""
    ranges = [
        [slice(start, min(start + c, n)) for start in range(0, n, c)]
        for n, c in zip(shape, chunks, strict=True)
    ]
    return [tuple(r) for r in itertools.product(*ranges)]


class ChunkLayout:
    """The chunk grid of a store: which cells each chunk holds, and where a cell sits.

    Pure arithmetic on ``shape`` and ``chunks``, so the sweep can hand out the cells of a
    store it has not written yet (:class:`ResultStore` is a layout with the data on disk).
    """

    def __init__(self, shape: tuple[int, ...], chunks: tuple[int, ...]) -> None:
        self.shape: tuple[int, ...] = tuple(int(n) for n in shape)
        self.chunks: tuple[int, ...] = tuple(int(c) for c in chunks)
        self.regions = chunk_regions(self.shape, self.chunks)

    def pending_regions(self) -> list[int]:
        """Numbers of the chunks (into :attr:`regions`) that still hold cells to compute: all
        of them, for a store not yet written."""
        return list(range(len(self.regions)))

    def region_cells(self, region: int) -> np.ndarray:
        """C-order flat numbers of the cells of chunk ``region``, in C order (int64)."""
        grids = np.meshgrid(
            *(np.arange(s.start, s.stop) for s in self.regions[region]), indexing="ij"
        )
        return np.ravel_multi_index(tuple(g.ravel() for g in grids), self.shape).astype(np.int64)

    def regions_of(self, flats: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The chunk holding each cell of ``flats`` (C-order numbers) and each cell's index
        inside its chunk: ``(regions, local)``, int64 arrays, ``local`` one per axis."""
        index = np.unravel_index(np.asarray(flats, dtype=np.int64), self.shape)
        chunk_index = tuple(i // c for i, c in zip(index, self.chunks, strict=True))
        n_chunks = tuple(math.ceil(n / c) for n, c in zip(self.shape, self.chunks, strict=True))
        regions = np.ravel_multi_index(chunk_index, n_chunks).astype(np.int64)
        local = tuple(
            (i - ci * c).astype(np.int64)
            for i, ci, c in zip(index, chunk_index, self.chunks, strict=True)
        )
        return regions, local

    def region_shape(self, region: int) -> tuple[int, ...]:
        """Shape of chunk ``region`` (edge chunks may be smaller)."""
        return tuple(s.stop - s.start for s in self.regions[region])


class ResultStore(ChunkLayout):
    """A playmap zarr store opened for writing by the sweep driver.

    Use :meth:`open_or_create`; then :meth:`pending_regions`, :meth:`write_region` per chunk
    and :meth:`finalize` once.
    """

    def __init__(self, path: Path) -> None:
        import zarr

        self.path = Path(path)
        # not the consolidated copy: a killed run may have updated attributes after it
        kwargs = {"use_consolidated": False} if _zarr_major() >= 3 else {}
        self._group = zarr.open_group(str(self.path), mode="r+", **kwargs)
        self.attrs: dict[str, Any] = dict(self._group.attrs)
        missing = [n for n in schema.STORE_VARIABLES if n not in self._group]
        if missing:
            raise InputError(
                str(self.path),
                f"lacks the variable {missing[0]!r} this playmap writes; "
                "use --overwrite to start it again",
            )
        self._messages = {
            int(k): v for k, v in json.loads(self.attrs.get("failures", "{}")).items()
        }
        done = self._group[schema.DONE]
        super().__init__(tuple(done.shape), tuple(done.chunks))
        self.dims: tuple[str, ...] = tuple(done.attrs.get("_ARRAY_DIMENSIONS", ()))
        for name in schema.STORE_VARIABLES:
            arr = self._group[name]
            if tuple(arr.shape) != self.shape or tuple(arr.chunks) != self.chunks:
                raise PlaymapError(f"{self.path}: variable {name!r} is not chunked like 'done'")

    # -- opening ------------------------------------------------------------------------------
    @classmethod
    def open_or_create(
        cls,
        path: str | Path,
        template: Any,
        *,
        chunks: tuple[int, ...],
        overwrite: bool = False,
    ) -> tuple[ResultStore, bool]:
        """Open the store at ``path`` for resuming, or create it from ``template``.

        Parameters
        ----------
        path
            The zarr store (a directory).
        template
            The ``xarray.Dataset`` from :func:`playmap.schema.template`; its ``config_sha256``
            and ``schema_version`` attributes decide whether an existing store may be resumed.
        chunks
            Chunk shape of every data variable for a new store (an existing store keeps its own).
        overwrite
            Replace an existing playmap store that holds a different configuration (or the
            same one: start again). A path that is not a playmap store is refused regardless.

        Returns
        -------
        (store, created)
            ``created`` is False when an existing store is resumed.

        Raises
        ------
        InputError
            The path is not a playmap store, or it holds a different configuration and
            ``overwrite`` is False. Nothing on disk is changed in that case.
        """
        path = Path(path)
        existing = read_store_attrs(path)
        if existing is not None:
            sha = template.attrs["config_sha256"]
            same = (
                existing.get("config_sha256") == sha
                and existing.get("schema_version") == template.attrs["schema_version"]
                and existing.get(schema.STORE_KIND_ATTR) == template.attrs[schema.STORE_KIND_ATTR]
            )
            if same and not overwrite:
                _drop_unfinished_writes(path)
                return cls(path), False
            if not overwrite:
                old = str(existing.get("config_sha256", "?"))[:12]
                old_config, new_config = recorded_config(existing), recorded_config(template.attrs)
                differs = (
                    config_differences(old_config, new_config)
                    if old_config is not None and new_config is not None
                    else ""
                )
                what = f"; it differs in {differs}" if differs else ""
                raise InputError(
                    str(path),
                    f"holds a sweep of a different configuration (config_sha256 {old}... vs "
                    f"{sha[:12]}..., schema_version {existing.get('schema_version')}{what}); "
                    "use --overwrite to replace it or choose another --out",
                )
        _create(path, template, chunks=chunks, replace=existing is not None)
        return cls(path), True

    # -- reading ------------------------------------------------------------------------------
    def done_mask(self) -> np.ndarray:
        """Boolean array (grid shape): True where the cell's results are written."""
        return np.asarray(self._group[schema.DONE][...], dtype=bool)

    def pending_regions(self) -> list[int]:
        """Numbers of the chunks (into :attr:`regions`) that still hold cells to compute."""
        done = self.done_mask()
        return [i for i, region in enumerate(self.regions) if not bool(done[region].all())]

    # -- writing ------------------------------------------------------------------------------
    def write_region(
        self, region: int, values: dict[str, np.ndarray], messages: dict[int, str] | None = None
    ) -> None:
        """Write every variable of one chunk; ``done`` goes last.

        ``values`` maps each name of :data:`playmap.schema.STORE_VARIABLES` to an array of the
        chunk's shape; ``messages`` maps failed cells (flat numbers) to their error text, kept
        in the ``failures`` attribute (the :data:`MAX_FAILURE_MESSAGES` lowest cell numbers,
        so the attribute does not depend on the order chunks finish). Raises
        :class:`PlaymapError` if the region is not one chunk.
        """
        sl = self.regions[region]
        for s, c, n in zip(sl, self.chunks, self.shape, strict=True):
            if s.start % c or (s.stop % c and s.stop != n):
                raise PlaymapError(f"region {sl} is not aligned with the chunks {self.chunks}")
        shape = self.region_shape(region)
        blocks = []
        for name in schema.STORE_VARIABLES:
            block = np.asarray(values[name], dtype=schema.dtype_of(name))
            if block.shape != shape:
                raise PlaymapError(f"{name}: block of shape {block.shape}, chunk is {shape}")
            blocks.append((name, block))
        for name, block in blocks:
            if name == schema.DONE and messages:
                self._record_messages(messages)
            self._group[name][sl] = block

    def _record_messages(self, messages: dict[int, str]) -> None:
        merged = {**self._messages, **{int(k): str(v) for k, v in messages.items()}}
        kept = dict(itertools.islice(sorted(merged.items()), MAX_FAILURE_MESSAGES))
        if kept != self._messages:
            self._messages = kept
            text = json.dumps({str(k): v for k, v in kept.items()})
            self._group.attrs["failures"] = text
            self.attrs["failures"] = text

    def finalize(self) -> dict[str, Any]:
        """Record the cell counts in the attributes and consolidate the metadata.

        Returns the store's attributes as written.
        """
        import zarr

        done = self.done_mask()
        failure = np.asarray(self._group[schema.FAILURE][...])
        failed = int(((failure != schema.Failure.none) & done).sum())
        update = {
            "cells_total": int(done.size),
            "cells_done": int(done.sum()),
            "cells_failed": failed,
            "complete": bool(done.all()),
        }
        self._group.attrs.update(update)
        self.attrs.update(update)
        zarr.consolidate_metadata(str(self.path))
        return dict(self.attrs)


def read_store_attrs(path: Path) -> dict[str, Any] | None:
    """Attributes of the playmap store at ``path``; None if nothing (or an empty folder) is there.

    Raises :class:`InputError` if something else is there.
    """
    if not path.exists():
        return None
    if not path.is_dir():
        raise InputError(str(path), "exists and is not a zarr store (not a directory)")
    if not any(path.iterdir()):
        return None
    import zarr

    try:
        attrs = dict(zarr.open_group(str(path), mode="r").attrs)
    except Exception:
        raise InputError(
            str(path), "exists and is not a playmap store (not a zarr group); refusing to touch it"
        ) from None
    missing = [a for a in schema.REQUIRED_ATTRS if a not in attrs]
    if missing:
        raise InputError(
            str(path),
            f"exists and is not a playmap store (no {missing[0]!r} attribute); "
            "refusing to touch it",
        )
    return attrs


def _drop_unfinished_writes(path: Path) -> None:
    """Remove the temporary files of chunk writes a killed writer left in the store.

    zarr's local store writes each chunk to ``<chunk>.<uuid>.partial`` and renames it into
    place; a writer killed between the two leaves that file behind. No reader uses it, but a
    resumed store would then differ from an uninterrupted one by a stray file. Resuming runs
    under the writer lock (:func:`writer_lock`), so no live writer can own one.
    """
    for tmp in path.rglob("*.partial"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)


def _create(path: Path, template: Any, *, chunks: tuple[int, ...], replace: bool) -> None:
    """Write ``template`` into a hidden sibling folder, then move it to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = path.parent / f".{path.name}.tmp-{uuid.uuid4().hex[:8]}"
    encoding = {name: {"chunks": chunks} for name in schema.STORE_VARIABLES}
    kwargs: dict[str, Any] = {"consolidated": True, "encoding": encoding}
    if _zarr_major() >= 3:
        kwargs["zarr_format"] = ZARR_FORMAT
    # write_empty_chunks: every chunk exists on disk, so the stored fill values never depend on
    # a reader's idea of a missing chunk (int8 regime has no _FillValue, by design).
    template.to_zarr(str(tmp), mode="w-", write_empty_chunks=True, **kwargs)
    if replace or path.exists():
        old = path.parent / f".{path.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)


def _zarr_major() -> int:
    import zarr

    return int(str(zarr.__version__).split(".")[0])


@contextlib.contextmanager
def writer_lock(path: str | Path) -> Iterator[Path]:
    """Hold the single-writer lock of the store at ``path`` (a sibling file ``.NAME.lock``).

    The lock file holds ``host pid``. A lock left by a process that no longer runs on this
    host (a SIGKILLed sweep) is taken over; a live one is refused with :class:`InputError`, so
    two sweeps never write the same store at once.
    """
    path = Path(path)
    above = next((p for p in path.parents if p.is_file()), None)
    if above is not None:  # mkdir would fail with a bare "File exists"
        raise InputError(str(path), f"{above} is a file, not a folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = path.parent / f".{path.name}.lock"
    me = f"{socket.gethostname()} {os.getpid()}"
    for _attempt in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = _lock_owner(lock)
            if owner is not None and _alive(*owner):
                raise InputError(
                    str(path),
                    f"is being written by another sweep (pid {owner[1]} on {owner[0]}); "
                    f"wait for it, or remove {lock.name} if that process is gone",
                ) from None
            lock.unlink(missing_ok=True)  # stale: its writer is gone
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me)
        break
    else:  # pragma: no cover - another writer won the race twice
        raise InputError(str(path), "could not take the writer lock")
    try:
        yield lock
    finally:
        if _lock_owner(lock) == (socket.gethostname(), os.getpid()):
            lock.unlink(missing_ok=True)


def _lock_owner(lock: Path) -> tuple[str, int] | None:
    try:
        host, pid = lock.read_text().split()
        return host, int(pid)
    except (OSError, ValueError):
        return None


def _alive(host: str, pid: int) -> bool:
    if host != socket.gethostname():
        return True  # cannot tell: assume a writer on another machine is alive
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def iter_blocks(store: ResultStore, regions: list[int]) -> Iterator[tuple[int, np.ndarray]]:
    """``(region, flat cell numbers)`` for each of ``regions``, in order."""
    for region in regions:
        yield region, store.region_cells(region)
