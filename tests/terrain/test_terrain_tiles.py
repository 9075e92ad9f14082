import numpy as np
import pytest

from prior_common.terrain import GENERATORS, UNUSED_SLOT_POS, heights_from_boxes
from prior_common.terrain.tiles import Tile


def make(kind, difficulty, cfg, seed=0) -> Tile:
    return GENERATORS[kind](difficulty, cfg, np.random.default_rng(seed))


def height(tile: Tile, x, y) -> float:
    return float(heights_from_boxes(tile.box_pos, tile.box_size, np.array([[x, y]]))[0])


@pytest.mark.parametrize("kind", sorted(GENERATORS))
@pytest.mark.parametrize("difficulty", [0.0, 0.5, 1.0])
def test_tile_fits_slots_and_is_deterministic(kind, difficulty, cfg):
    tile = make(kind, difficulty, cfg, seed=7)
    k = cfg.max_boxes
    assert tile.box_pos.shape == (k, 3) and tile.box_size.shape == (k, 3)
    assert tile.n_boxes == cfg.boxes_needed(kind) <= k
    assert np.all(tile.box_size[: tile.n_boxes] > 0)
    assert np.all(tile.box_size[tile.n_boxes :] == 0)
    assert np.all(tile.box_pos[tile.n_boxes :] == UNUSED_SLOT_POS)
    # every box stands on the floor
    np.testing.assert_allclose(tile.box_pos[: tile.n_boxes, 2], tile.box_size[: tile.n_boxes, 2])
    again = make(kind, difficulty, cfg, seed=7)
    np.testing.assert_array_equal(tile.box_pos, again.box_pos)
    np.testing.assert_array_equal(tile.box_size, again.box_size)
    assert tile.spawn_z == pytest.approx(height(tile, 0.0, 0.0))


def test_boxes_depend_on_the_seed(cfg):
    assert not np.array_equal(make("boxes", 0.5, cfg, 1).box_pos, make("boxes", 0.5, cfg, 2).box_pos)


def riser_heights(tile: Tile, cfg) -> np.ndarray:
    """Heights along +x from the centre to the tile edge, one sample per tread, differenced."""
    half_platform = cfg.stairs_platform / 2
    xs = [0.0] + [half_platform + (i + 0.5) * cfg.step_width for i in range(cfg.stair_steps)]
    return np.abs(np.diff([height(tile, x, 0.0) for x in xs]))


@pytest.mark.parametrize("kind", ["pyramid_stairs", "inverted_stairs"])
def test_step_heights_follow_difficulty(kind, cfg):
    for difficulty, expected in [(0.0, cfg.step_height[0]), (1.0, cfg.step_height[1])]:
        np.testing.assert_allclose(riser_heights(make(kind, difficulty, cfg), cfg), expected, atol=1e-12)


def test_pyramid_centre_height(cfg):
    for difficulty in (0.0, 0.3, 1.0):
        tile = make("pyramid_stairs", difficulty, cfg)
        step = cfg.step_height[0] + difficulty * (cfg.step_height[1] - cfg.step_height[0])
        assert tile.spawn_z == pytest.approx(cfg.stair_steps * step)
        assert height(tile, 0.0, 0.0) == pytest.approx(cfg.stair_steps * step)
        assert height(tile, cfg.tile_size / 2 - 0.01, 0.0) == 0.0  # floor outside the last riser


def test_inverted_stairs_pit_and_border(cfg):
    tile = make("inverted_stairs", 1.0, cfg)
    top = cfg.stair_steps * cfg.step_height[1]
    assert height(tile, 0.0, 0.0) == 0.0
    assert height(tile, cfg.tile_size / 2, 0.0) == pytest.approx(top)
    # the top level runs on past the tile edge, so a robot walking off the tile keeps flat ground
    far = cfg.tile_size / 2 + cfg.border - 0.01
    assert height(tile, far, far) == pytest.approx(top)
    assert height(tile, -far, 0.3) == pytest.approx(top)


def gap_profile(tile: Tile, cfg, n=2000) -> tuple[np.ndarray, np.ndarray]:
    xs = np.linspace(0.0, cfg.tile_size / 2, n)
    return xs, heights_from_boxes(tile.box_pos, tile.box_size, np.stack([xs, np.zeros(n)], -1))


def test_gap_width_grows_with_difficulty(cfg):
    widths = []
    for difficulty in (0.0, 0.5, 1.0):
        tile = make("gaps", difficulty, cfg)
        xs, h = gap_profile(tile, cfg)
        in_gap = h == 0.0
        widths.append(in_gap.sum() * (xs[1] - xs[0]))
        expected = cfg.gap_width[0] + difficulty * (cfg.gap_width[1] - cfg.gap_width[0])
        assert widths[-1] == pytest.approx(expected, abs=0.01)
        assert xs[in_gap].min() == pytest.approx(cfg.gap_platform / 2, abs=0.01)
        assert h[0] == cfg.gap_depth and tile.spawn_z == cfg.gap_depth
        far = cfg.tile_size / 2 + cfg.border - 0.01
        assert height(tile, far, -far) == cfg.gap_depth
        # the gap is a ring: also zero along the diagonal
        mid = cfg.gap_platform / 2 + expected / 2
        assert height(tile, mid, mid) == 0.0 and height(tile, -mid, 0.2) == 0.0
    assert widths[0] < widths[1] < widths[2]


def test_boxes_heights_and_platform(cfg):
    for difficulty in (0.0, 1.0):
        tile = make("boxes", difficulty, cfg, seed=4)
        tops = (tile.box_pos[:, 2] + tile.box_size[:, 2])[: tile.n_boxes]
        high = cfg.box_height[0] + difficulty * (cfg.box_height[1] - cfg.box_height[0])
        assert tops.min() >= cfg.box_height[0] - 1e-12 and tops.max() <= high + 1e-12
        np.testing.assert_allclose(tile.box_size[: tile.n_boxes, :2], cfg.box_footprint / 2)
        # no obstacle on the centre platform, none outside the tile
        half = cfg.box_platform / 2
        g = np.linspace(-half, half, 41)
        xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
        assert np.all(heights_from_boxes(tile.box_pos, tile.box_size, xy) == 0.0)
        extent = np.abs(tile.box_pos[: tile.n_boxes, :2]) + tile.box_size[: tile.n_boxes, :2]
        assert extent.max() <= cfg.tile_size / 2
        # distinct cells
        assert len({tuple(p) for p in np.round(tile.box_pos[: tile.n_boxes, :2], 6)}) == tile.n_boxes


def test_plane_is_empty(cfg):
    tile = make("plane", 1.0, cfg)
    assert tile.n_boxes == 0 and len(tile.edges) == 0 and tile.spawn_z == 0.0
