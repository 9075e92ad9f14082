"""Terrain configuration: the tile grid, the generators' parameters and the curriculum start."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

TERRAIN_KINDS = ("pyramid_stairs", "inverted_stairs", "boxes", "gaps", "plane")

# Rings and frames are built from 4 boxes each (see tiles.py); a gaps tile is a platform plus a frame.
BOXES_PER_FRAME = 4


class TerrainConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    rows: int = Field(10, ge=1, description="Difficulty levels: row r has difficulty r / (rows - 1).")
    cols: int = Field(20, ge=1, description="Columns of the grid, split between terrain types by `proportions`.")
    tile_size: float = Field(8.0, gt=0, description="Side of a square tile (m).")
    border: float = Field(
        20.0,
        ge=0,
        description="How far (m) beyond the tile edge the outermost walkable level of inverted stairs and gaps "
        "extends, so a robot that leaves its tile during an episode (1 m/s for 20 s) walks on flat ground at that "
        "level instead of falling off a cliff. Box size does not change ray or collision cost, only box count does.",
    )
    proportions: dict[str, float] = Field(
        default_factory=lambda: {
            "pyramid_stairs": 0.2,
            "inverted_stairs": 0.2,
            "boxes": 0.2,
            "plane": 0.1,
            "gaps": 0.0,
        },
        description="Terrain type -> weight (normalised). Columns are split by weight (largest remainder); a type "
        f"with weight 0 gets no column. Types: {', '.join(TERRAIN_KINDS)}.",
    )
    step_height: tuple[float, float] = Field(
        (0.05, 0.23), description="Stair riser height (m) at difficulty 0 and 1 (linear in between)."
    )
    step_width: float = Field(0.3, gt=0, description="Stair tread depth (m).")
    stairs_platform: float = Field(
        3.0, gt=0, description="Side (m) of the flat square at the centre of (inverted) pyramid stairs."
    )
    box_height: tuple[float, float] = Field(
        (0.05, 0.20),
        description="Boxes terrain: obstacle heights are U(low, h) with h = lerp(low, high, difficulty) (m).",
    )
    box_footprint: float = Field(0.45, gt=0, description="Boxes terrain: side (m) of a square obstacle (grid cell).")
    box_platform: float = Field(2.0, gt=0, description="Boxes terrain: side (m) of the obstacle-free centre square.")
    box_count: int = Field(
        48,
        ge=0,
        description="Boxes terrain: obstacles per tile, a sparse random subset of the grid cells (a full 0.45 m grid "
        "over 8 x 8 m is ~290 geoms, and ray and collision cost grow linearly with geom count). At most max_boxes.",
    )
    gap_width: tuple[float, float] = Field(
        (0.1, 0.6), description="Gaps terrain: width (m) of the ring gap at difficulty 0 and 1 (linear in between)."
    )
    gap_platform: float = Field(3.0, gt=0, description="Gaps terrain: side (m) of the raised centre square.")
    gap_depth: float = Field(
        0.5, gt=0, description="Gaps terrain: height (m) the walkable area is raised; the gap floor is the z=0 plane."
    )
    max_boxes: int = Field(
        48,
        ge=1,
        description="Box geom slots per env; every tile of the grid must fit (unused slots have size 0).",
    )
    max_init_level: int = Field(0, ge=0, description="Initial terrain level of each env is uniform in [0, this].")
    seed: int | None = Field(None, ge=0, description="Seed of the terrain grid (tile contents are a function of seed, "
                             "row, col); None: the config's seed.")

    @field_validator("step_height", "box_height", "gap_width")
    @classmethod
    def _ordered_range(cls, value: tuple[float, float], info) -> tuple[float, float]:
        low, high = value
        if not (0 <= low <= high):
            raise ValueError(f"{info.field_name} must satisfy 0 <= low <= high, got {value}")
        return value

    @field_validator("proportions")
    @classmethod
    def _known_weights(cls, value: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(value) - set(TERRAIN_KINDS))
        if unknown:
            raise ValueError(f"proportions: unknown terrain type(s) {unknown}; known: {list(TERRAIN_KINDS)}")
        negative = {k: w for k, w in value.items() if w < 0 or not math.isfinite(w)}
        if negative:
            raise ValueError(f"proportions: weights must be finite and >= 0, got {negative}")
        if sum(value.values()) <= 0:
            raise ValueError("proportions: at least one terrain type needs a positive weight")
        return value

    @property
    def used_kinds(self) -> list[str]:
        """Terrain types with a positive weight, in the order of `proportions`."""
        return [k for k, w in self.proportions.items() if w > 0]

    @property
    def stair_steps(self) -> int:
        """Risers of a (inverted) pyramid between the centre platform and the tile edge."""
        return int(math.floor((self.tile_size - self.stairs_platform) / 2 / self.step_width + 1e-9))

    @property
    def box_cell_centres(self) -> list[float]:
        """Centres (m) of the box_footprint grid cells along one axis, symmetric about the tile centre."""
        n = int(math.floor(self.tile_size / self.box_footprint + 1e-9))
        return [(i - (n - 1) / 2) * self.box_footprint for i in range(n)]

    @property
    def box_free_cells_per_side(self) -> list[bool]:
        """Per cell along one axis: False where the cell overlaps the obstacle-free centre band."""
        reach = (self.box_platform + self.box_footprint) / 2
        return [abs(c) >= reach - 1e-9 for c in self.box_cell_centres]

    def boxes_needed(self, kind: str) -> int:
        """Box geoms a tile of this kind uses (the same at every difficulty)."""
        return {
            "pyramid_stairs": self.stair_steps,
            "inverted_stairs": BOXES_PER_FRAME * self.stair_steps,
            "boxes": self.box_count,
            "gaps": 1 + BOXES_PER_FRAME,
            "plane": 0,
        }[kind]

    @model_validator(mode="after")
    def _geometry_fits(self) -> TerrainConfig:
        used = self.used_kinds
        if self.cols < len(used):
            raise ValueError(f"cols={self.cols} is less than the {len(used)} terrain types with a positive weight")
        if self.max_init_level > self.rows - 1:
            raise ValueError(f"max_init_level={self.max_init_level} must be <= rows - 1 = {self.rows - 1}")
        stairs = {"pyramid_stairs", "inverted_stairs"} & set(used)
        if stairs and self.stair_steps < 1:
            raise ValueError(
                f"stairs_platform={self.stairs_platform} and step_width={self.step_width} leave no room for a step "
                f"on a tile_size={self.tile_size} tile"
            )
        if "boxes" in used:
            if self.box_platform >= self.tile_size:
                raise ValueError(f"box_platform={self.box_platform} must be smaller than tile_size={self.tile_size}")
            n = len(self.box_cell_centres)
            blocked = n - sum(self.box_free_cells_per_side)
            free = n * n - blocked * blocked
            if self.box_count > free:
                raise ValueError(f"box_count={self.box_count} exceeds the {free} free box_footprint cells of a tile")
        if "gaps" in used and self.gap_platform / 2 + self.gap_width[1] >= self.tile_size / 2:
            raise ValueError(
                f"gap_platform={self.gap_platform} with gap_width up to {self.gap_width[1]} does not fit in "
                f"tile_size={self.tile_size}"
            )
        for kind in used:
            if self.boxes_needed(kind) > self.max_boxes:
                raise ValueError(
                    f"max_boxes={self.max_boxes} is too small: a {kind} tile needs {self.boxes_needed(kind)} boxes "
                    "(raise max_boxes, or change box_count / stairs_platform / step_width / tile_size)"
                )
        return self

