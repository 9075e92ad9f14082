"""Traversal success: the far region of a tile, per terrain type and level.

The base must reach the tile's far region at some step, and the episode must not end in a fall
(a failure termination: base contact, tilt, low base or divergence) before the time-out. Distances are
horizontal; "tile" distance is the Chebyshev distance max(|x|, |y|) of the base from the tile centre
(tiles are square rings around the centre), "start" distance the Euclidean distance from the
episode's start.
- pyramid_stairs, inverted_stairs: tile distance ≥ stairs_platform/2 + n_steps·step_width (3.9 m by
  default), i.e. past the outermost riser: down all steps, or up all steps;
- boxes: tile distance ≥ the obstacle field's outer edge, n_cells·box_footprint/2 (3.825 m by default);
- gaps: tile distance ≥ gap_platform/2 + gap width (of that level) + 0.3 m, and the base higher than
  gap_depth + termination.min_base_height (on the far rim, not down in the gap);
- plane: start distance ≥ `plane_distance` (default: the stairs' extent, 3.9 m).
With a 0.5 m/s command the stairs' 3.9 m take ~8 s; the default 20 s episode leaves time to spare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EVAL_TERRAINS = ("pyramid_stairs", "inverted_stairs", "boxes", "plane", "gaps")  # the types with a rule
PAPER_TERRAINS = ("pyramid_stairs", "inverted_stairs", "boxes", "plane")  # Table IV's columns
GAP_RIM_MARGIN = 0.3  # m past the gap's far rim


@dataclass(frozen=True)
class SuccessRule:
    kind: str
    distance: float  # m
    measure: str  # "tile": Chebyshev distance from the tile centre; "start": distance from the start
    min_base_z: float = -math.inf  # world z the base must exceed when it reaches the distance


def stairs_extent(tcfg) -> float:
    return tcfg.stairs_platform / 2 + tcfg.stair_steps * tcfg.step_width


def success_rule(kind: str, tcfg, difficulty: float, plane_distance: float | None = None,
                 min_base_height: float = 0.3) -> SuccessRule:
    """The far region of a tile of this kind and difficulty (see the module docstring)."""
    if kind in ("pyramid_stairs", "inverted_stairs"):
        return SuccessRule(kind, stairs_extent(tcfg), "tile")
    if kind == "boxes":
        return SuccessRule(kind, len(tcfg.box_cell_centres) * tcfg.box_footprint / 2, "tile")
    if kind == "gaps":
        width = tcfg.gap_width[0] + (tcfg.gap_width[1] - tcfg.gap_width[0]) * difficulty
        return SuccessRule(kind, tcfg.gap_platform / 2 + width + GAP_RIM_MARGIN, "tile",
                           min_base_z=tcfg.gap_depth + min_base_height)
    if kind == "plane":
        return SuccessRule(kind, stairs_extent(tcfg) if plane_distance is None else float(plane_distance), "start")
    raise ValueError(f"no success rule for terrain type {kind!r}")


def rules_for(env, plane_distance: float | None = None) -> dict[tuple[int, int], SuccessRule]:
    """The rule of every (row, col) tile an env of this LocomotionEnv stands on."""
    t = env.cfg.env.termination
    rules = {}
    for row, col in {(int(r), int(c)) for r, c in env.tile}:
        rules[(row, col)] = success_rule(env.grid.kinds[col], env.cfg.terrain, env.grid.difficulty(row),
                                         plane_distance, t.min_base_height)
    return rules
