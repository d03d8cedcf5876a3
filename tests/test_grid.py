"""SweepGrid: a frozen, hashable, prunable value object over SimConfig x axes."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from playmap.config import Axis, SimConfig, SweepConfig, sweep_from_mapping
from playmap.errors import InputError
from playmap.grid import SweepGrid


def make_grid(**tables: dict) -> SweepGrid:
    data = {"gesture": {"duration_s": 0.1}, "grid": tables}
    return SweepGrid.from_sweep_config(sweep_from_mapping(data))


@pytest.fixture
def grid() -> SweepGrid:
    return make_grid(
        force={"start": 0.1, "stop": 1.0, "num": 3, "spacing": "log"},
        beta={"values": [0.05, 0.1]},
    )


def test_iterates_the_product_in_c_order_with_values_set(grid: SweepGrid) -> None:
    cells = list(grid)
    assert len(cells) == grid.size == len(grid) == 6
    expected = list(itertools.product(range(3), range(2)))
    assert [c.index for c in cells] == expected
    assert [c.flat for c in cells] == list(range(6))
    for c in cells:
        assert c.config.gesture.force_n == grid.axes[0].values[c.index[0]]
        assert c.config.gesture.beta == grid.axes[1].values[c.index[1]]
        # everything not swept is the base config's
        assert c.config.gesture.duration_s == grid.base.gesture.duration_s
        assert grid.cell(c.flat) == c


def test_coords_dims_and_index_round_trip(grid: SweepGrid) -> None:
    assert grid.dims == ("force", "beta")
    assert grid.shape == (3, 2)
    coords = grid.coords()
    np.testing.assert_allclose(coords["force"], [0.1, 0.1 * 10**0.5, 1.0])
    assert coords["beta"].dtype == np.float64
    for flat in range(grid.size):
        assert grid.ravel(grid.unravel(flat)) == flat
    with pytest.raises(IndexError):
        grid.unravel(grid.size)


def test_is_hashable_and_hash_follows_content(grid: SweepGrid) -> None:
    same = make_grid(
        force={"start": 0.1, "stop": 1.0, "num": 3, "spacing": "log"},
        beta={"values": [0.05, 0.1]},
    )
    assert grid == same and hash(grid) == hash(same)
    assert len({grid, same}) == 1
    assert grid.sha256() == same.sha256()
    other = make_grid(
        force={"start": 0.1, "stop": 1.0, "num": 3, "spacing": "log"},
        beta={"values": [0.05, 0.11]},
    )
    assert other.sha256() != grid.sha256()
    base_changed = SweepGrid(
        base=grid.base.replace_path("gesture.bow_speed_m_s", 0.2), axes=grid.axes
    )
    assert base_changed.sha256() != grid.sha256()
    # the grid hash is the sweep config's hash
    assert grid.sha256() == SweepConfig(sim=grid.base, axes=grid.axes).sha256()
    with pytest.raises(AttributeError):
        grid.axes = ()  # type: ignore[misc]


def test_prune_keeps_first_values_and_changes_hash(grid: SweepGrid) -> None:
    small = grid.prune(2)
    assert small.shape == (2, 2)
    assert small.axes[0].values == grid.axes[0].values[:2]
    assert small.sha256() != grid.sha256()
    assert grid.prune(10) == grid
    with pytest.raises(ValueError):
        grid.prune(0)


def test_dotted_parameter_in_three_dimensions() -> None:
    g = make_grid(
        force={"values": [0.2, 0.4]},
        beta={"values": [0.08, 0.1, 0.12]},
        **{"friction.mu_s": {"start": 0.6, "stop": 1.0, "num": 4}},
    )
    assert g.dims == ("force", "beta", "friction.mu_s")
    assert g.shape == (2, 3, 4)
    cell = g.cell(g.ravel((1, 2, 3)))
    assert cell.config.friction.mu_s == pytest.approx(1.0)
    assert cell.config.gesture.beta == 0.12
    assert "friction.mu_s" not in g.fixed_parameters()
    assert g.fixed_parameters()["friction.mu_d"] == g.base.friction.mu_d


def test_fixed_parameters_exclude_swept(grid: SweepGrid) -> None:
    fixed = grid.fixed_parameters()
    assert "gesture.force_n" not in fixed and "gesture.beta" not in fixed
    assert fixed["gesture.bow_speed_m_s"] == grid.base.gesture.bow_speed_m_s
    assert fixed["string.preset"] == "cello_d"


def test_check_corners_refuses_a_bad_combination() -> None:
    # each axis is valid with the base values, but beta = 0.02 at fs = 8 kHz is not:
    # the bow-bridge delay would be under 3 samples
    g = make_grid(
        beta={"values": [0.02, 0.2]},
        **{"simulation.sample_rate_hz": {"values": [8000.0, 44100.0]}},
    )
    with pytest.raises(InputError, match=r"beta=0\.02"):
        g.check_corners()
    make_grid(beta={"values": [0.05, 0.2]}).check_corners()


def test_rejects_duplicate_axes_and_empty() -> None:
    base = SimConfig()
    axis = Axis("force", "gesture.force_n", (0.1, 0.2))
    with pytest.raises(InputError):
        SweepGrid(base=base, axes=(axis, axis))
    with pytest.raises(InputError):
        SweepGrid(base=base, axes=())


def test_samples_per_cell_uses_largest_swept_duration() -> None:
    g = make_grid(**{"gesture.duration_s": {"values": [0.1, 0.3]}})
    assert g.samples_per_cell() == math.ceil(0.3 * g.base.simulation.sample_rate_hz)


def test_cells_of_a_batch_equal_cell_by_cell_and_refuse_the_same_cells() -> None:
    # beta = 0.02 at fs = 8 kHz is refused whichever axis comes last: as the last axis's
    # value (the cell's own replace) and inside the shared prefix (beta, fs) of a 3-D grid
    two = make_grid(
        beta={"values": [0.02, 0.2]},
        **{"simulation.sample_rate_hz": {"values": [8000.0, 44100.0]}},
    )
    three = make_grid(
        beta={"values": [0.02, 0.2]},
        **{"simulation.sample_rate_hz": {"values": [8000.0, 44100.0]}},
        force={"values": [0.1, 0.5, 1.0]},
    )
    for g in (two, three):
        flats = [g.size - 1, *range(g.size - 1)]  # out of order, then C order
        got = list(g.cells(flats))
        assert len(got) == len(flats)
        refused = 0
        for flat, item in zip(flats, got, strict=True):
            try:
                expected = g.cell(flat)
            except InputError as exc:
                refused += 1
                assert isinstance(item, InputError) and str(item) == str(exc)
            else:
                assert item == expected
        assert refused == (1 if g is two else 3)
    with pytest.raises(IndexError):
        list(two.cells([0, two.size]))
