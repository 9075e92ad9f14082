"""Height and edge queries on box terrain, batched numpy (no MuJoCo).

Boxes are given as centres and HALF extents, (..., K, 3) each; slots with size z = 0 are unused. The floor is
an infinite plane at z=0. Points are horizontal (x, y) in the tile frame.
"""

from __future__ import annotations

import numpy as np

_MERGE_TOL = 1e-9  # coordinates closer than this are the same line (closes float slivers between abutting boxes)
_PROBE = 1e-6  # how far either side of a box face the heights are compared
_HEIGHT_TOL = 1e-6  # a point stands on an edge's high side when its height is within this
EDGE_COLUMNS = 6  # x0, y0, x1, y1, low-side height, high-side height


def heights_from_boxes(box_pos: np.ndarray, box_size: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Terrain height (..., M) at points xy (..., M, 2): the highest box top over each point, 0 on the floor."""
    box_pos, box_size, xy = np.asarray(box_pos), np.asarray(box_size), np.asarray(xy)
    inside = np.abs(xy[..., :, None, 0] - box_pos[..., None, :, 0]) <= box_size[..., None, :, 0]  # (..., M, K)
    inside &= np.abs(xy[..., :, None, 1] - box_pos[..., None, :, 1]) <= box_size[..., None, :, 1]
    top = np.where(box_size[..., 2] > 0, box_pos[..., 2] + box_size[..., 2], 0.0)[..., None, :]
    return np.max(np.where(inside, top, 0.0), axis=-1, initial=0.0)


def height_cells(box_pos: np.ndarray, box_size: np.ndarray, clip: float | None = None,
                 decimals: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box terrain as a piecewise-constant height field: the sorted x and y coordinates of every box face
    (xs (X,), ys (Y,)) and the height of each cell between consecutive ones (X − 1, Y − 1); the floor (0) lies
    outside. clip: cut to the square |x|, |y| ≤ clip (its sides become faces too); decimals: round the
    coordinates first, so faces a float sliver apart are one."""
    pos, size = np.asarray(box_pos, float).reshape(-1, 3), np.asarray(box_size, float).reshape(-1, 3)
    used = size[:, 2] > 0
    pos, size = pos[used], size[used]
    faces = []
    for axis in (0, 1):
        e = np.concatenate([pos[:, axis] - size[:, axis], pos[:, axis] + size[:, axis]])
        if clip is not None:
            e = np.clip(np.concatenate([e, [-clip, clip]]) if e.size else e, -clip, clip)
        faces.append(np.unique(e if decimals is None else np.round(e, decimals)))
    xs, ys = faces
    if xs.size < 2 or ys.size < 2:
        return xs, ys, np.zeros((max(xs.size - 1, 0), max(ys.size - 1, 0)))
    gx, gy = np.meshgrid((xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2, indexing="ij")
    return xs, ys, heights_from_boxes(pos, size, np.stack([gx.ravel(), gy.ravel()], -1)).reshape(gx.shape)


def terrain_edges(box_pos: np.ndarray, box_size: np.ndarray) -> np.ndarray:
    """Every vertical face of one tile's terrain (E, 6): x0, y0, x1, y1 of its horizontal segment, then the
    terrain heights on its low and high side.

    A face is where the height field jumps; the seam between two touching boxes of the same height is not a
    face. Each box side is cut where other boxes' sides cross it, and each piece is kept if the heights just
    either side of it differ; collinear pieces between the same two heights are then merged.
    """
    used = np.asarray(box_size)[:, 2] > 0
    pos, size = np.asarray(box_pos, dtype=float)[used], np.asarray(box_size, dtype=float)[used]
    lo, hi, top = pos[:, :2] - size[:, :2], pos[:, :2] + size[:, :2], pos[:, 2] + size[:, 2]
    pieces: dict[tuple, list[tuple[float, float]]] = {}  # (axis, line coordinate, low, high) -> intervals
    for axis in (0, 1):  # axis 0: faces at x = c spanning y; axis 1: faces at y = c spanning x
        along = 1 - axis
        for k in range(len(pos)):
            for c in (lo[k, axis], hi[k, axis]):
                span = (lo[k, along], hi[k, along])
                near = (
                    (lo[:, axis] <= c + _PROBE)
                    & (hi[:, axis] >= c - _PROBE)
                    & (lo[:, along] < span[1])
                    & (hi[:, along] > span[0])
                )
                cuts = np.concatenate([span, lo[near, along], hi[near, along]])
                cuts = np.unique(np.round(np.clip(cuts, *span) / _MERGE_TOL) * _MERGE_TOL)
                mids = (cuts[:-1] + cuts[1:]) / 2
                covers_mid = (lo[near, along][None] <= mids[:, None]) & (mids[:, None] <= hi[near, along][None])
                heights = []
                for probe in (c - _PROBE, c + _PROBE):
                    covers = covers_mid & (lo[near, axis] <= probe) & (probe <= hi[near, axis])
                    heights.append(np.max(np.where(covers, top[near][None], 0.0), axis=1, initial=0.0))
                low, high = np.minimum(*heights), np.maximum(*heights)
                line = round(float(c) / _MERGE_TOL) * _MERGE_TOL
                for i in np.flatnonzero(high - low > _MERGE_TOL):
                    key = (axis, line, round(float(low[i]), 9), round(float(high[i]), 9))
                    pieces.setdefault(key, []).append((cuts[i], cuts[i + 1]))
    segments = []
    for (axis, c, low, high), intervals in pieces.items():
        for start, end in _merge_intervals(intervals):
            segments.append((c, start, c, end, low, high) if axis == 0 else (start, c, end, c, low, high))
    return np.array(segments, dtype=float).reshape(-1, EDGE_COLUMNS)


def _merge_intervals(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[list[float]] = []
    for start, end in sorted(intervals):
        if merged and start <= merged[-1][1] + _MERGE_TOL:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return [(s, e) for s, e in merged]


def pad_edges(edges: list[np.ndarray], size: int | None = None) -> np.ndarray:
    """Stack per-env edge arrays into (N, size, 6); padding rows are NaN (ignored by distance_to_edges)."""
    size = max((len(e) for e in edges), default=0) if size is None else size
    out = np.full((len(edges), size, EDGE_COLUMNS), np.nan)
    for i, e in enumerate(edges):
        if len(e) > size:
            raise ValueError(f"env {i} has {len(e)} edges, more than the padded size {size}")
        out[i, : len(e)] = e
    return out


def distance_to_edges(edges: np.ndarray, xy: np.ndarray, heights: np.ndarray | None = None) -> np.ndarray:
    """Horizontal distance (N, M) from points xy (N, M, 2) to the nearest face in edges (N, E, 6).

    Faces of box terrain are axis-aligned segments, so the distance to one is that to a degenerate rectangle:
    hypot of the per-axis overshoots past its extent (the endpoints may come in either order).
    With the terrain heights under the points (N, M), only the faces whose high side is at that height count:
    the drops off the surface each point stands on (step nosing, gap rim, box top edge), not the risers up
    from it. NaN rows of edges are padding; inf where no face counts (a plane tile; the floor with heights).
    """
    xy = np.asarray(xy)
    px, py = xy[:, :, None, 0], xy[:, :, None, 1]  # (N, M, 1)
    e = edges[:, None]  # (N, 1, E, 6)
    x_lo, x_hi = np.minimum(e[..., 0], e[..., 2]), np.maximum(e[..., 0], e[..., 2])
    y_lo, y_hi = np.minimum(e[..., 1], e[..., 3]), np.maximum(e[..., 1], e[..., 3])
    dx = np.maximum(np.maximum(x_lo - px, px - x_hi), 0.0)
    dy = np.maximum(np.maximum(y_lo - py, py - y_hi), 0.0)
    distance = np.hypot(dx, dy)
    counts = ~np.isnan(distance)
    if heights is not None:
        counts &= np.abs(e[..., 5] - np.asarray(heights)[:, :, None]) <= _HEIGHT_TOL
    return np.min(np.where(counts, distance, np.inf), axis=-1, initial=np.inf)


def edge_distance(box_pos: np.ndarray, box_size: np.ndarray, xy: np.ndarray, drops_only: bool = False) -> np.ndarray:
    """Horizontal distance (N, M) from points xy (N, M, 2) to the nearest vertical face of the terrain given by
    boxes (N, K, 3) each: that is the distance to the nearest edge of the flat surface each point stands on,
    a drop or a riser (drops_only: drops only), inf where there is none.

    This derives the edges from the boxes on every call (a Python loop over envs); on a hot path keep the
    per-tile edges (Tile.edges, TerrainGrid.edge_table) and call distance_to_edges.
    """
    edges = pad_edges([terrain_edges(p, s) for p, s in zip(box_pos, box_size)])
    return distance_to_edges(edges, xy, heights_from_boxes(box_pos, box_size, xy) if drops_only else None)
