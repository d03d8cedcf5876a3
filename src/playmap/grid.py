"""The sweep grid as a value object: a base :class:`SimConfig` times a tuple of axes.

A :class:`SweepGrid` is frozen and hashable. It iterates over the Cartesian product of its axes
in C order (the last axis varies fastest) as :class:`Cell` objects, maps a flat cell number to
its index and back, gives the 1-D coordinates of the store, can be pruned to a few values per
axis for smoke runs, and has a stable content hash that resume and "refuse to mix" key on
(the model after pangeo-forge's ``FilePattern``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from playmap.config import Axis, SimConfig, SweepConfig, dotted_items
from playmap.errors import InputError


@dataclass(frozen=True)
class Cell:
    """One grid cell: its ``index`` along each axis, its C-order ``flat`` number, its config."""

    index: tuple[int, ...]
    flat: int
    config: SimConfig


@dataclass(frozen=True)
class SweepGrid:
    """The product of ``axes`` over the ``base`` simulation config.

    Parameters
    ----------
    base
        The simulation config of every cell, before the swept values are set.
    axes
        The swept parameters; each has a store coordinate ``name``, a dotted config ``path``
        and its ``values`` (in the units of that config field).
    """

    base: SimConfig
    axes: tuple[Axis, ...]

    def __post_init__(self) -> None:
        if not self.axes:
            raise InputError("grid", "a sweep needs at least one [grid.<name>] axis")
        names = [a.name for a in self.axes]
        paths = [a.path for a in self.axes]
        if len(set(names)) != len(names) or len(set(paths)) != len(paths):
            raise InputError("grid", "each parameter may be swept by one axis only")
        for a in self.axes:
            if not a.values:
                raise InputError(f"grid.{a.name}", "needs at least one value")

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_sweep_config(cls, config: SweepConfig) -> SweepGrid:
        """The grid of a loaded sweep config."""
        return cls(base=config.sim, axes=tuple(config.axes))

    def to_sweep_config(self) -> SweepConfig:
        """The equivalent :class:`SweepConfig` (axes as explicit value lists)."""
        return SweepConfig(sim=self.base, axes=self.axes)

    # -- shape and coordinates ----------------------------------------------------------------
    @property
    def dims(self) -> tuple[str, ...]:
        """Store dimension names, one per axis (``force``, ``beta``, ``friction.mu_s``...)."""
        return tuple(a.name for a in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values along each axis."""
        return tuple(len(a.values) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of cells."""
        return math.prod(self.shape)

    def __len__(self) -> int:
        return self.size

    def coords(self) -> dict[str, np.ndarray]:
        """1-D float64 coordinate array per dimension, in the config field's units."""
        return {a.name: np.asarray(a.values, dtype=np.float64) for a in self.axes}

    def unravel(self, flat: int) -> tuple[int, ...]:
        """Index tuple of the cell with C-order number ``flat``."""
        if not 0 <= flat < self.size:
            raise IndexError(f"cell {flat} outside a grid of {self.size} cells")
        index = []
        for n in reversed(self.shape):  # np.unravel_index's C order, without its overhead
            flat, i = divmod(int(flat), n)
            index.append(i)
        return tuple(reversed(index))

    def ravel(self, index: tuple[int, ...]) -> int:
        """C-order number of the cell at ``index``."""
        return int(np.ravel_multi_index(index, self.shape))

    # -- cells --------------------------------------------------------------------------------
    def config_at(self, index: tuple[int, ...]) -> SimConfig:
        """The simulation config of the cell at ``index`` (validated)."""
        return self._with_values(self.base, self.axes, index)

    @staticmethod
    def _with_values(
        config: SimConfig, axes: tuple[Axis, ...], index: tuple[int, ...]
    ) -> SimConfig:
        """``config`` with each of ``axes`` set to its value at ``index`` (validated)."""
        for axis, i in zip(axes, index, strict=True):
            config = config.replace_path(axis.path, axis.values[i])
        return config

    def cell(self, flat: int) -> Cell:
        """The cell with C-order number ``flat``."""
        index = self.unravel(flat)
        return Cell(index=index, flat=flat, config=self.config_at(index))

    def cells(self, flats: Iterable[int]) -> Iterator[Cell | InputError]:
        """The cell of each of ``flats``, in order, or the :class:`InputError` that refuses its
        config: the same as :meth:`cell` for each, but consecutive cells that share every axis
        value but the last (C order: a batch's neighbours) share the config built up to that
        axis, so a cell costs one ``replace_path``, not one per axis."""
        prefix_index: tuple[int, ...] | None = None
        prefix: SimConfig | InputError = self.base
        for flat in flats:
            index = self.unravel(flat)
            if index[:-1] != prefix_index:
                prefix_index = index[:-1]
                try:
                    prefix = self._with_values(self.base, self.axes[:-1], prefix_index)
                except InputError as exc:
                    prefix = exc
            if isinstance(prefix, InputError):
                yield prefix
                continue
            try:
                config = self._with_values(prefix, self.axes[-1:], index[-1:])
            except InputError as exc:
                yield exc
            else:
                yield Cell(index=index, flat=flat, config=config)

    def __iter__(self) -> Iterator[Cell]:
        for flat, index in enumerate(itertools.product(*(range(n) for n in self.shape))):
            yield Cell(index=index, flat=flat, config=self.config_at(index))

    def corner_indices(self) -> Iterator[tuple[int, ...]]:
        """The grid index of every corner (each axis at its first or last value)."""
        return itertools.product(*({0, n - 1} for n in self.shape))

    def check_corners(self) -> None:
        """Build the config of every corner of the grid, so that a combination of extreme values
        that no config accepts is refused before any work (raises :class:`InputError`)."""
        for index in self.corner_indices():
            try:
                self.config_at(tuple(index))
            except InputError as exc:
                where = ", ".join(
                    f"{a.name}={a.values[i]:g}" for a, i in zip(self.axes, index, strict=True)
                )
                raise InputError("grid", f"the cell at {where} is invalid: {exc}") from None

    # -- pruning and hashing ------------------------------------------------------------------
    def prune(self, n: int = 2) -> SweepGrid:
        """A grid with only the first ``n`` values of each axis (for smoke runs)."""
        if n < 1:
            raise ValueError("prune(n) needs n >= 1")
        axes = tuple(Axis(a.name, a.path, a.values[:n]) for a in self.axes)
        return SweepGrid(base=self.base, axes=axes)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config with the grid as explicit values (what the hash covers)."""
        return self.to_sweep_config().to_dict()

    def sha256(self) -> str:
        """Stable content hash of the resolved base config, every axis value and the axes'
        order: :meth:`playmap.config.SweepConfig.sha256` of the same sweep."""
        return self.to_sweep_config().sha256()

    def fixed_parameters(self) -> dict[str, Any]:
        """Every config value that is not swept, by dotted path (``None`` values omitted)."""
        swept = {a.path for a in self.axes}
        return {
            path: value
            for path, value in dotted_items(self.base.to_dict()).items()
            if value is not None and path not in swept
        }

    def samples_per_cell(self) -> int:
        """Upper bound of samples simulated per cell (duration x sample rate of the base)."""
        sim = self.base
        duration = sim.gesture.duration_s
        rate = sim.simulation.sample_rate_hz
        for a in self.axes:
            if a.path == "gesture.duration_s":
                duration = max(a.values)
            if a.path == "simulation.sample_rate_hz":
                rate = max(a.values)
        return math.ceil(duration * rate)
