"""The grid of terrain tiles: rows are difficulty levels, columns are terrain types by weight.

Each env simulates only its own tile, centred at its world origin; a tile's place in the grid (`origin`) is
for viewers and logs. Tile (row, col) depends only on (cfg.seed, row, col) and the generator parameters.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from prior_common.terrain.config import TerrainConfig
from prior_common.terrain.geometry import EDGE_COLUMNS, distance_to_edges, edge_distance, heights_from_boxes, pad_edges
from prior_common.terrain.tiles import GENERATORS, Tile

__all__ = ["TerrainGrid", "split_by_weight", "edge_distance", "distance_to_edges"]


def split_by_weight(weights: dict[str, float], total: int, at_least_one: bool = False) -> dict[str, int]:
    """Split `total` items between the positive-weight keys by largest remainder (ties go to earlier keys);
    with at_least_one, every positive-weight key gets one item taken from the key with the most."""
    keys = [k for k, w in weights.items() if w > 0]
    share = np.array([weights[k] for k in keys], dtype=float)
    quota = share / share.sum() * total
    counts = np.floor(quota).astype(int)
    by_remainder = sorted(range(len(keys)), key=lambda i: (-(quota[i] - counts[i]), i))
    for i in by_remainder[: total - counts.sum()]:
        counts[i] += 1
    if at_least_one:
        for i in range(len(keys)):
            if counts[i] == 0:
                counts[int(np.argmax(counts))] -= 1
                counts[i] = 1
    return {k: int(c) for k, c in zip(keys, counts)}


class TerrainGrid:
    def __init__(self, cfg: TerrainConfig):
        self.cfg = cfg
        self.rows, self.cols, self.tile_size = cfg.rows, cfg.cols, cfg.tile_size
        counts = split_by_weight(cfg.proportions, cfg.cols, at_least_one=True)
        self.kinds: list[str] = [kind for kind, n in counts.items() for _ in range(n)]
        self.columns_of: dict[str, list[int]] = {k: [c for c, x in enumerate(self.kinds) if x == k] for k in counts}
        self._tiles = [[self._build(row, col) for col in range(self.cols)] for row in range(self.rows)]

        # Whole-grid tables, so an env can gather its tiles' terrain with one fancy index: table[levels, cols].
        tiles = [t for row in self._tiles for t in row]
        shape = (self.rows, self.cols)
        self.box_pos = np.stack([t.box_pos for t in tiles]).reshape(*shape, cfg.max_boxes, 3)
        self.box_size = np.stack([t.box_size for t in tiles]).reshape(*shape, cfg.max_boxes, 3)
        self.spawn_z = np.array([t.spawn_z for t in tiles]).reshape(shape)
        self.max_edges = max(1, max(len(t.edges) for t in tiles))  # one NaN row on a plane-only grid
        self.edge_table = pad_edges([t.edges for t in tiles], self.max_edges).reshape(*shape, self.max_edges, EDGE_COLUMNS)

    def difficulty(self, row: int) -> float:
        return row / (self.rows - 1) if self.rows > 1 else 0.0

    def _build(self, row: int, col: int) -> Tile:
        kind = self.kinds[col]
        rng = np.random.default_rng(np.random.SeedSequence([self.cfg.seed or 0, row, col]))
        tile = GENERATORS[kind](self.difficulty(row), self.cfg, rng)
        return dataclasses.replace(tile, row=row, col=col, level=row)

    def tile(self, row: int, col: int) -> Tile:
        return self._tiles[row][col]

    def origin(self, row, col) -> np.ndarray:
        """Tile centre(s) in the grid frame (..., 2): x = row * tile_size, y = col * tile_size."""
        return np.stack(np.broadcast_arrays(np.asarray(row, float), np.asarray(col, float)), -1) * self.tile_size

    def height_at(self, row: int, col: int, xy: np.ndarray) -> np.ndarray:
        """Terrain height at points xy (..., 2) in the tile's own frame (tile centre at the origin)."""
        xy = np.asarray(xy, dtype=float)
        tile = self.tile(row, col)
        return heights_from_boxes(tile.box_pos, tile.box_size, xy.reshape(-1, 2)).reshape(xy.shape[:-1])

    def edge_distance_at(self, rows: np.ndarray, cols: np.ndarray, xy: np.ndarray, drops_only: bool = False):
        """Distance (N, M) from points xy (N, M, 2) (tile frame) to the nearest vertical face of tile
        (rows[i], cols[i]) from the precomputed edges (drops_only: only drops off the surface each point
        stands on); inf where there is none."""
        heights = None
        if drops_only:
            heights = heights_from_boxes(self.box_pos[rows, cols], self.box_size[rows, cols], xy)
        return distance_to_edges(self.edge_table[rows, cols], xy, heights)

    def description(self, clip_to_tile: bool = True) -> dict:
        """A msgpack-able dict for viewers: per tile its kind, level, origin and boxes (centres and HALF sizes,
        float32, tile frame). With clip_to_tile the boxes are cut to the tile square, so tiles laid out at their
        origins do not overlap (the simulated terrain runs `border` further out on some types)."""
        half = self.tile_size / 2
        tiles = []
        for row in self._tiles:
            for t in row:
                pos, size = t.box_pos[: t.n_boxes], t.box_size[: t.n_boxes]
                if clip_to_tile:
                    lo = np.maximum(pos[:, :2] - size[:, :2], -half)
                    hi = np.minimum(pos[:, :2] + size[:, :2], half)
                    keep = np.all(hi > lo, axis=1)
                    pos = np.concatenate([(lo + hi) / 2, pos[:, 2:]], axis=1)[keep]
                    size = np.concatenate([(hi - lo) / 2, size[:, 2:]], axis=1)[keep]
                tiles.append({
                    "row": t.row,
                    "col": t.col,
                    "kind": t.kind,
                    "level": t.level,
                    "difficulty": t.difficulty,
                    "origin": [float(v) for v in self.origin(t.row, t.col)],
                    "spawn_z": t.spawn_z,
                    "box_pos": pos.astype(np.float32),
                    "box_size": size.astype(np.float32),
                })
        return {
            "tile_size": float(self.tile_size),
            "border": float(self.cfg.border),
            "rows": self.rows,
            "cols": self.cols,
            "kinds": list(self.kinds),
            "tiles": tiles,
        }
