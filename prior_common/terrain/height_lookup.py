"""Exact terrain height at many points of many tiles, without ray casts.

Box terrain is static and axis-aligned, so each tile's height field is piecewise constant on the
grid cut by its boxes' x and y faces. `HeightLookup` stores, per tile, those sorted face
coordinates and the height of every cell between them; a query is two `searchsorted` calls and a
gather over all envs at once. The result equals a downward ray cast against the tile's boxes and
the floor (heights_from_boxes) everywhere except exactly on a face, where either side may be read.

All tiles share two flat sorted arrays: tile t's face coordinates are shifted by t·_TILE_STRIDE,
so one searchsorted over the concatenation answers every env's query in its own tile.
"""

from __future__ import annotations

import numpy as np

from prior_common.terrain.geometry import height_cells

_TILE_STRIDE = 1.0e4  # m; larger than any tile with its border, so the shifted ranges never overlap


class HeightLookup:
    def __init__(self, box_pos: np.ndarray, box_size: np.ndarray):
        """box_pos, box_size: (T, K, 3) centres and HALF extents per tile, tile frame; size z = 0 is unused."""
        box_pos, box_size = np.asarray(box_pos, float), np.asarray(box_size, float)
        xs_all, ys_all, cells = [], [], []
        self.x_start = np.zeros(len(box_pos), np.int64)
        self.y_start = np.zeros(len(box_pos), np.int64)
        self.cell_start = np.zeros(len(box_pos), np.int64)
        self.nx_cells = np.zeros(len(box_pos), np.int64)
        self.ny_cells = np.zeros(len(box_pos), np.int64)
        nx_total = ny_total = n_cells = 0
        for t, (pos, size) in enumerate(zip(box_pos, box_size)):
            xs, ys, inner = height_cells(pos, size)
            h = np.zeros((xs.size + 1, ys.size + 1))  # the floor beyond the outermost faces
            h[1:-1, 1:-1] = inner
            self.x_start[t], self.y_start[t], self.cell_start[t] = nx_total, ny_total, n_cells
            self.nx_cells[t], self.ny_cells[t] = h.shape
            xs_all.append(xs + t * _TILE_STRIDE)
            ys_all.append(ys + t * _TILE_STRIDE)
            cells.append(h.ravel())
            nx_total, ny_total, n_cells = nx_total + len(xs), ny_total + len(ys), n_cells + h.size
        self.xs = np.concatenate(xs_all) if xs_all else np.zeros(0)
        self.ys = np.concatenate(ys_all) if ys_all else np.zeros(0)
        self.heights = np.concatenate(cells) if cells else np.zeros(0)

    @classmethod
    def from_grid(cls, grid) -> "HeightLookup":
        """Tiles of a TerrainGrid, numbered row-major: tile id = row · grid.cols + col."""
        k = grid.box_pos.shape[-2]
        return cls(grid.box_pos.reshape(-1, k, 3), grid.box_size.reshape(-1, k, 3))

    def __call__(self, tiles: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Heights (N, M) at points xy (N, M, 2), each env's points in its own tile tiles[i] (tile frame);
        NaN at non-finite points (a diverged env)."""
        tiles = np.asarray(tiles, np.int64)[:, None]
        xy = np.asarray(xy, float)
        shift = tiles * _TILE_STRIDE
        ix = np.searchsorted(self.xs, xy[..., 0] + shift, side="right") - self.x_start[tiles]
        iy = np.searchsorted(self.ys, xy[..., 1] + shift, side="right") - self.y_start[tiles]
        ix = np.clip(ix, 0, self.nx_cells[tiles] - 1)  # NaN sorts last: keep the index inside the tile
        iy = np.clip(iy, 0, self.ny_cells[tiles] - 1)
        h = self.heights[self.cell_start[tiles] + ix * self.ny_cells[tiles] + iy]
        return np.where(np.isfinite(xy).all(axis=-1), h, np.nan)

