import msgpack
import numpy as np
import pytest

from prior_common.terrain import GENERATORS, TerrainConfig, TerrainGrid, edge_distance, terrain_edges
from prior_common.terrain.geometry import distance_to_edges
from prior_common.terrain.grid import split_by_weight


def test_columns_split_by_weight():
    grid = TerrainGrid(TerrainConfig(rows=2))  # paper weights 0.2/0.2/0.2/0.1 over 20 columns
    counts = {k: grid.kinds.count(k) for k in dict.fromkeys(grid.kinds)}
    assert counts == {"pyramid_stairs": 6, "inverted_stairs": 6, "boxes": 5, "plane": 3}
    assert "gaps" not in grid.kinds  # weight 0: no column
    assert grid.kinds == sorted(grid.kinds, key=list(counts).index)  # contiguous blocks
    grid = TerrainGrid(TerrainConfig(rows=1, cols=10, proportions={"plane": 1, "gaps": 1, "boxes": 2}))
    assert [grid.kinds.count(k) for k in ("plane", "gaps", "boxes")] == [3, 2, 5]  # the tie goes to plane


def test_split_by_weight_keeps_totals_and_small_types():
    assert sum(split_by_weight({"a": 0.3, "b": 0.3, "c": 0.4}, 7).values()) == 7
    assert split_by_weight({"a": 1.0, "b": 0.001}, 5, at_least_one=True) == {"a": 4, "b": 1}
    assert split_by_weight({"a": 1.0, "b": 0.0}, 5) == {"a": 5}


def test_rows_are_levels(small_grid):
    for row in range(small_grid.rows):
        for col in range(small_grid.cols):
            tile = small_grid.tile(row, col)
            assert (tile.row, tile.col, tile.level, tile.kind) == (row, col, row, small_grid.kinds[col])
            assert tile.difficulty == pytest.approx(row / (small_grid.rows - 1))
    np.testing.assert_allclose(small_grid.origin(2, 3), [16.0, 24.0])
    np.testing.assert_allclose(small_grid.origin(np.array([0, 1]), np.array([4, 0])), [[0, 32], [8, 0]])


def test_grid_is_seeded():
    cfg = TerrainConfig(rows=3, cols=4, proportions={"boxes": 1.0}, seed=5)
    a, b = TerrainGrid(cfg), TerrainGrid(cfg)
    np.testing.assert_array_equal(a.box_pos, b.box_pos)
    c = TerrainGrid(cfg.model_copy(update={"seed": 6}))
    assert not np.array_equal(a.box_pos, c.box_pos)
    assert not np.array_equal(a.box_pos[1, 0], a.box_pos[1, 1])  # tiles of one row differ


def test_tables_match_tiles(small_grid):
    g = small_grid
    k = g.cfg.max_boxes
    assert g.box_pos.shape == (g.rows, g.cols, k, 3) and g.box_size.shape == (g.rows, g.cols, k, 3)
    assert g.edge_table.shape == (g.rows, g.cols, g.max_edges, 6)
    tile = g.tile(3, 2)
    np.testing.assert_array_equal(g.box_pos[3, 2], tile.box_pos)
    assert g.spawn_z[3, 2] == tile.spawn_z
    xy = np.random.default_rng(0).uniform(-4, 4, size=(7, 2))
    h = g.height_at(3, 2, xy.reshape(7, 1, 2))
    assert h.shape == (7, 1)


def test_height_at_and_edge_distance_agree_with_tables(small_grid):
    g = small_grid
    rows, cols = np.array([3, 1, 2]), np.array([1, 2, 4])
    xy = np.random.default_rng(1).uniform(-4, 4, size=(3, 50, 2))
    for drops_only in (False, True):
        from_tables = g.edge_distance_at(rows, cols, xy, drops_only=drops_only)
        from_boxes = edge_distance(g.box_pos[rows, cols], g.box_size[rows, cols], xy, drops_only=drops_only)
        np.testing.assert_allclose(from_tables, from_boxes)


def one_box(center, half, top):
    return np.array([[*center, top / 2]]), np.array([[*half, top / 2]])


def test_edge_distance_on_a_hand_made_box():
    pos, size = one_box((0.0, 0.0), (1.0, 0.5), 0.2)
    points = np.array([[[0.0, 0.0], [0.9, 0.0], [0.0, -0.45], [1.5, 0.0], [1.5, 1.0], [-1.0, 0.2]]])
    d = edge_distance(pos[None], size[None], points)
    np.testing.assert_allclose(d[0], [0.5, 0.1, 0.05, 0.5, np.hypot(0.5, 0.5), 0.0], atol=1e-12)


def test_edge_distance_ignores_seams_and_counts_risers():
    left = [-0.5, 0.0, 0.1], [0.5, 1.0, 0.1]
    right_same = [0.5, 0.0, 0.1], [0.5, 1.0, 0.1]
    right_higher = [0.5, 0.0, 0.15], [0.5, 1.0, 0.15]
    pos = np.array([[left[0], right_same[0]], [left[0], right_higher[0]]])
    size = np.array([[left[1], right_same[1]], [left[1], right_higher[1]]])
    points = np.array([[[0.05, 0.0]], [[0.05, 0.0]]])
    d = edge_distance(pos, size, points)
    np.testing.assert_allclose(d[:, 0], [0.95, 0.05])  # seam between equal boxes is no edge; a riser is


def test_edge_heights_and_drops_only(cfg):
    # a tread of the pyramid: the nosing (drop) is outward, the riser up to the next step inward
    tile = GENERATORS["pyramid_stairs"](1.0, cfg, np.random.default_rng(0))
    step, half_platform, width = cfg.step_height[1], cfg.stairs_platform / 2, cfg.step_width
    on_tread = np.array([[[half_platform + 0.05, 0.0], [half_platform + width - 0.04, 0.0]]])  # tread 7 of 8
    pos, size = tile.box_pos[None], tile.box_size[None]
    np.testing.assert_allclose(edge_distance(pos, size, on_tread)[0], [0.05, 0.04])
    np.testing.assert_allclose(edge_distance(pos, size, on_tread, drops_only=True)[0], [width - 0.05, 0.04])
    floor = np.array([[[cfg.tile_size / 2 - 0.1, 0.0]]])
    assert edge_distance(pos, size, floor)[0, 0] == pytest.approx(0.4 - 0.1)  # the first riser is 0.4 m out
    assert edge_distance(pos, size, floor, drops_only=True)[0, 0] == np.inf  # nothing to fall off
    outer = tile.edges[np.argmax(np.abs(tile.edges[:, 0]))]
    np.testing.assert_allclose(outer[4:], [0.0, step])  # low and high side of the first riser
    np.testing.assert_allclose(np.sort(np.unique(tile.edges[:, 5])), step * np.arange(1, cfg.stair_steps + 1))


def test_edge_distance_batches_with_padding_and_planes():
    pos, size = one_box((0.0, 0.0), (1.0, 1.0), 0.3)
    empty_pos, empty_size = np.array([[0.0, 0.0, -1.0]]), np.zeros((1, 3))
    d = edge_distance(np.stack([pos, empty_pos]), np.stack([size, empty_size]), np.zeros((2, 1, 2)))
    assert d[0, 0] == pytest.approx(1.0) and d[1, 0] == np.inf
    assert terrain_edges(empty_pos, empty_size).shape == (0, 6)


def brute_force_edge_distance(grid, row, col, point, drops_only, radius=1.0, n_radii=100, n_angles=360):
    """Smallest sampled radius at which the height differs from (drops_only: is below) the point's."""
    r = np.linspace(0.0, radius, n_radii + 1)[1:]
    a = np.linspace(0, 2 * np.pi, n_angles, endpoint=False)
    ring = point + np.stack([np.outer(r, np.cos(a)), np.outer(r, np.sin(a))], -1)
    change = grid.height_at(row, col, ring) - grid.height_at(row, col, point)
    differs = np.any(change < -1e-9 if drops_only else np.abs(change) > 1e-9, axis=1)
    return r[np.argmax(differs)] if differs.any() else np.inf


@pytest.mark.parametrize("drops_only", [False, True])
@pytest.mark.parametrize("kind", ["inverted_stairs", "boxes", "gaps", "pyramid_stairs"])
def test_edge_distance_matches_brute_force(small_grid, kind, drops_only):
    g = small_grid
    col = g.columns_of[kind][0]
    points = np.random.default_rng(2).uniform(-3.5, 3.5, size=(6, 2))
    points[0] = [1.6, 1.6]  # a frame corner of the inverted stairs / the gap ring
    d = g.edge_distance_at(np.array([3]), np.array([col]), points[None], drops_only=drops_only)[0]
    for p, exact in zip(points, d):
        estimate = brute_force_edge_distance(g, 3, col, p, drops_only)
        if np.isinf(estimate):
            assert exact >= 1.0 - 0.011
        else:
            assert estimate - 0.011 <= exact <= estimate + 1e-9


def ndarray_default(obj):
    if isinstance(obj, np.ndarray):
        return {"__nd__": True, "dtype": obj.dtype.str, "shape": list(obj.shape), "data": obj.tobytes()}
    raise TypeError(type(obj))


def ndarray_hook(obj):
    if obj.get("__nd__"):
        return np.frombuffer(obj["data"], dtype=obj["dtype"]).reshape(obj["shape"])
    return obj


def test_description_round_trips_through_msgpack(small_grid):
    desc = small_grid.description()
    back = msgpack.unpackb(msgpack.packb(desc, default=ndarray_default), object_hook=ndarray_hook)
    assert back["rows"] == small_grid.rows and back["cols"] == small_grid.cols
    assert back["kinds"] == small_grid.kinds and back["tile_size"] == small_grid.tile_size
    assert len(back["tiles"]) == small_grid.rows * small_grid.cols
    for before, after in zip(desc["tiles"], back["tiles"]):
        assert before["box_pos"].dtype == np.float32
        np.testing.assert_array_equal(before["box_pos"], after["box_pos"])
        np.testing.assert_array_equal(before["box_size"], after["box_size"])
        assert {k: v for k, v in before.items() if not k.startswith("box")} == {
            k: v for k, v in after.items() if not k.startswith("box")
        }


def test_description_clips_boxes_to_the_tile(small_grid):
    half = small_grid.tile_size / 2
    for tile in small_grid.description()["tiles"]:
        extent = np.abs(tile["box_pos"][:, :2]) + tile["box_size"][:, :2]
        assert np.all(extent <= half + 1e-5)
    unclipped = small_grid.description(clip_to_tile=False)["tiles"]
    inverted = next(t for t in unclipped if t["kind"] == "inverted_stairs")
    assert np.max(np.abs(inverted["box_pos"][:, :2]) + inverted["box_size"][:, :2]) > half


def test_faces_are_sorted_axis_aligned_segments_and_distances_match_the_general_formula(small_grid):
    """distance_to_edges relies on every face being axis-aligned with x0 ≤ x1, y0 ≤ y1."""
    g = small_grid
    table = g.edge_table.reshape(-1, g.max_edges, 6)
    real = ~np.isnan(table[..., 0])
    e = table[real]
    assert np.all((e[:, 0] == e[:, 2]) | (e[:, 1] == e[:, 3]))
    assert np.all(e[:, 0] <= e[:, 2]) and np.all(e[:, 1] <= e[:, 3])
    xy = np.random.default_rng(2).uniform(-4, 4, size=(table.shape[0], 30, 2))
    got = distance_to_edges(table, xy)
    start, direction = table[:, None, :, 0:2], table[:, None, :, 2:4] - table[:, None, :, 0:2]
    rel = xy[:, :, None, :] - start
    t = np.clip(np.sum(rel * direction, -1) / np.maximum(np.sum(direction ** 2, -1), 1e-300), 0, 1)
    general = np.linalg.norm(rel - t[..., None] * direction, axis=-1)
    expected = np.min(np.where(np.isnan(general), np.inf, general), axis=-1)
    np.testing.assert_allclose(got, expected, atol=1e-12)
