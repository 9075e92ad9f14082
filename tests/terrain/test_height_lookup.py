"""HeightLookup answers every env's points in its own tile exactly as the boxes do (and so as a downward
ray does: test_terrain_mujoco checks height_at against mj_ray)."""

import numpy as np

from prior_common.terrain.geometry import heights_from_boxes
from prior_common.terrain.height_lookup import HeightLookup


def test_lookup_equals_the_boxes_on_every_tile_in_one_call(small_grid):
    g = small_grid
    lookup = HeightLookup.from_grid(g)
    rng = np.random.default_rng(1)
    tiles = np.repeat(np.arange(g.rows * g.cols), 3)  # every tile, three envs each, mixed in one query
    xy = rng.uniform(-g.tile_size / 2 - 1.0, g.tile_size / 2 + 1.0, size=(tiles.size, 200, 2))
    got = lookup(tiles, xy)
    rows, cols = np.divmod(tiles, g.cols)
    expected = heights_from_boxes(g.box_pos[rows, cols], g.box_size[rows, cols], xy)
    np.testing.assert_array_equal(got, expected)
    assert np.ptp(expected) > 0.5  # the points do land on stairs, boxes and gap floors


def test_points_far_outside_read_the_floor_and_a_plane_reads_zero(small_grid):
    lookup = HeightLookup.from_grid(small_grid)
    plane = small_grid.columns_of["plane"][0]
    far = np.array([[[1e3, -1e3], [-1e3, 1e3]]])
    assert lookup(np.array([0]), far).tolist() == [[0.0, 0.0]]
    assert lookup(np.array([plane]), np.zeros((1, 5, 2))).tolist() == [[0.0] * 5]


def test_a_non_finite_point_reads_nan_and_leaves_the_others_alone(small_grid):
    lookup = HeightLookup.from_grid(small_grid)
    xy = np.zeros((2, 3, 2))
    xy[0, 1] = np.nan
    got = lookup(np.array([5, 5]), xy)
    assert np.isnan(got[0, 1]) and np.isfinite(np.delete(got.ravel(), 1)).all()
