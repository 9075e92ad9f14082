import numpy as np
import pytest

from prior_common.terrain import TerrainConfig, TerrainCurriculum, TerrainGrid


@pytest.fixture(scope="module")
def grid():
    return TerrainGrid(TerrainConfig(rows=5, cols=7, max_init_level=2))  # paper weights: 2/2/2/1 columns


def make(grid, n=70, seed=0):
    return TerrainCurriculum(grid.cfg, grid, n, np.random.default_rng(seed))


def test_initial_levels_and_columns(grid):
    cur = make(grid)
    assert cur.levels.shape == cur.cols.shape == (70,)
    assert cur.levels.min() >= 0 and cur.levels.max() <= 2 and len(set(cur.levels)) == 3
    kinds = np.asarray(grid.kinds)[cur.cols]
    counts = {k: int((kinds == k).sum()) for k in grid.columns_of}
    assert counts == {"pyramid_stairs": 20, "inverted_stairs": 20, "boxes": 20, "plane": 10}
    assert set(cur.cols) == set(range(grid.cols))  # every column used
    np.testing.assert_array_equal(make(grid).levels, cur.levels)  # same rng seed, same start


def test_small_batches_keep_the_proportions(grid):
    cur = make(grid, n=7)
    kinds = list(np.asarray(grid.kinds)[cur.cols])
    assert [kinds.count(k) for k in ("pyramid_stairs", "inverted_stairs", "boxes", "plane")] == [2, 2, 2, 1]


def test_promotion_demotion_and_clipping(grid):
    cur = make(grid, n=4)
    cur.levels[:] = [1, 1, 1, 0]
    half_tile = grid.tile_size / 2
    walked = np.array([half_tile + 0.1, 1.0, 3.0, 0.0])
    commanded = np.array([20.0, 10.0, 4.0, 10.0])
    levels, cols = cur.update(np.arange(4), walked, commanded)
    # promoted (even though below half the command), demoted, stays, clipped at 0
    np.testing.assert_array_equal(levels, [2, 0, 1, 0])
    np.testing.assert_array_equal(cur.levels, [2, 0, 1, 0])
    np.testing.assert_array_equal(cols, cur.cols)


def test_only_the_given_envs_move(grid):
    cur = make(grid, n=6)
    cur.levels[:] = 2
    levels, _ = cur.update(np.array([4, 1]), np.array([10.0, 10.0]), np.array([1.0, 1.0]))
    np.testing.assert_array_equal(levels, [3, 3])
    np.testing.assert_array_equal(cur.levels, [2, 3, 2, 2, 3, 2])


def test_past_the_top_goes_to_a_random_level(grid):
    cur = make(grid, n=200, seed=1)
    cur.levels[:] = grid.rows - 1
    levels, _ = cur.update(np.arange(200), np.full(200, 100.0), np.zeros(200))
    assert levels.min() >= 0 and levels.max() <= grid.rows - 1
    assert len(set(levels)) == grid.rows  # spread over all levels, not stuck at the top


def test_mean_levels(grid):
    cur = make(grid)
    cur.levels[:] = np.where(np.asarray(grid.kinds)[cur.cols] == "plane", 4, 1)
    assert cur.mean_level() == pytest.approx((60 * 1 + 10 * 4) / 70)
    per_type = cur.mean_level_per_type()
    assert per_type == {"pyramid_stairs": 1.0, "inverted_stairs": 1.0, "boxes": 1.0, "plane": 4.0}
    np.testing.assert_allclose(cur.origins([0]), grid.origin(cur.levels[:1], cur.cols[:1]))
