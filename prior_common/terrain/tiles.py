"""Terrain tiles built from box geoms (exact vertical edges), one generator per terrain type.

A tile is centred at (0, 0) in its own frame. The world also has an infinite floor plane at z=0, so the
boxes only describe what sticks up from it; every box is a column standing on the floor (bottom at z=0).
Box arrays have a fixed number of slots K = cfg.max_boxes so every env's model has the same layout;
unused slots have size 0 and sit at UNUSED_SLOT_POS, below the floor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prior_common.terrain.config import BOXES_PER_FRAME, TerrainConfig
from prior_common.terrain.geometry import terrain_edges

UNUSED_SLOT_POS = (0.0, 0.0, -1.0)


@dataclass(frozen=True)
class Tile:
    kind: str
    difficulty: float  # in [0, 1]
    box_pos: np.ndarray  # (K, 3) float64 box centres
    box_size: np.ndarray  # (K, 3) float64 half extents (MuJoCo convention); 0 in unused slots
    n_boxes: int  # slots [0, n_boxes) are used
    spawn_z: float  # terrain height at the tile centre
    row: int = 0
    col: int = 0
    level: int = 0
    edges: np.ndarray = field(default=None, repr=False)  # (E, 6) every vertical face, see terrain_edges

    def __post_init__(self):
        if self.edges is None:
            used = slice(0, self.n_boxes)
            object.__setattr__(self, "edges", terrain_edges(self.box_pos[used], self.box_size[used]))


def lerp(low: float, high: float, t: float) -> float:
    return low + (high - low) * t


def column(x0: float, x1: float, y0: float, y1: float, top: float) -> np.ndarray:
    """A box over [x0, x1] x [y0, y1] from the floor up to `top`, as (cx, cy, cz, hx, hy, hz)."""
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, top / 2, (x1 - x0) / 2, (y1 - y0) / 2, top / 2])


def frame(inner: float, outer: float, top: float) -> list[np.ndarray]:
    """A square ring between half-widths `inner` and `outer`: two full-width strips along x, two short ones."""
    assert BOXES_PER_FRAME == 4
    return [
        column(-outer, outer, inner, outer, top),
        column(-outer, outer, -outer, -inner, top),
        column(inner, outer, -inner, inner, top),
        column(-outer, -inner, -inner, inner, top),
    ]


def make_tile(kind: str, difficulty: float, cfg: TerrainConfig, boxes: list[np.ndarray], spawn_z: float) -> Tile:
    k = cfg.max_boxes
    if len(boxes) > k:
        raise ValueError(f"a {kind} tile needs {len(boxes)} boxes but max_boxes={k}")
    pos = np.tile(np.asarray(UNUSED_SLOT_POS), (k, 1))
    size = np.zeros((k, 3))
    if boxes:
        stacked = np.stack(boxes)
        pos[: len(boxes)] = stacked[:, :3]
        size[: len(boxes)] = stacked[:, 3:]
    return Tile(kind=kind, difficulty=float(difficulty), box_pos=pos, box_size=size, n_boxes=len(boxes),
                spawn_z=float(spawn_z))


def pyramid_stairs(difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> Tile:
    """Nested square columns, one per step, rising to a platform at the centre; the floor outside."""
    height = lerp(*cfg.step_height, difficulty)
    n = cfg.stair_steps
    half_platform = cfg.stairs_platform / 2
    boxes = []
    for step in range(1, n + 1):  # step n is the top platform
        half = half_platform + (n - step) * cfg.step_width
        boxes.append(column(-half, half, -half, half, step * height))
    return make_tile("pyramid_stairs", difficulty, cfg, boxes, spawn_z=n * height)


def inverted_stairs(difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> Tile:
    """A pit at floor level in the centre, rings rising outward; the top ring runs `border` past the tile edge."""
    height = lerp(*cfg.step_height, difficulty)
    n = cfg.stair_steps
    half_platform = cfg.stairs_platform / 2
    boxes = []
    for step in range(1, n + 1):
        inner = half_platform + (step - 1) * cfg.step_width
        outer = half_platform + step * cfg.step_width if step < n else cfg.tile_size / 2 + cfg.border
        boxes += frame(inner, outer, step * height)
    return make_tile("inverted_stairs", difficulty, cfg, boxes, spawn_z=0.0)


def boxes(difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> Tile:
    """`box_count` obstacles on random cells of the box_footprint grid, outside a flat centre platform.

    A sparse random subset rather than a full grid: a full 0.45 m grid over 8 x 8 m is ~290 geoms, and ray and
    collision cost grow linearly with the geoms in an env's model. Neighbouring picks merge into larger blocks.
    """
    max_height = lerp(*cfg.box_height, difficulty)
    centres = np.asarray(cfg.box_cell_centres)
    free = np.asarray(cfg.box_free_cells_per_side)
    cx, cy = np.meshgrid(centres, centres, indexing="ij")
    allowed = free[:, None] | free[None, :]  # blocked only where both coordinates are in the centre band
    candidates = np.flatnonzero(allowed.ravel())
    chosen = np.sort(rng.choice(candidates, size=cfg.box_count, replace=False))
    heights = rng.uniform(cfg.box_height[0], max_height, size=cfg.box_count)
    half = cfg.box_footprint / 2
    obstacles = [
        column(x - half, x + half, y - half, y + half, h)
        for x, y, h in zip(cx.ravel()[chosen], cy.ravel()[chosen], heights)
    ]
    return make_tile("boxes", difficulty, cfg, obstacles, spawn_z=0.0)


def gaps(difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> Tile:
    """The walkable area raised by gap_depth: a centre platform, a ring gap down to the floor, then flat ground
    out to `border` past the tile edge. The gap width grows linearly over cfg.gap_width with difficulty."""
    width = lerp(*cfg.gap_width, difficulty)
    half_platform = cfg.gap_platform / 2
    top = cfg.gap_depth
    platform = column(-half_platform, half_platform, -half_platform, half_platform, top)
    outer = frame(half_platform + width, cfg.tile_size / 2 + cfg.border, top)
    return make_tile("gaps", difficulty, cfg, [platform, *outer], spawn_z=top)


def plane(difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> Tile:
    """Flat floor: no boxes."""
    return make_tile("plane", difficulty, cfg, [], spawn_z=0.0)


GENERATORS = {
    "pyramid_stairs": pyramid_stairs,
    "inverted_stairs": inverted_stairs,
    "boxes": boxes,
    "gaps": gaps,
    "plane": plane,
}
