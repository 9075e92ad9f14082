"""Distance-based terrain curriculum (legged_gym / Isaac Lab): each env has a level (grid row) and a column."""

from __future__ import annotations

import numpy as np

from prior_common.terrain.config import TerrainConfig
from prior_common.terrain.grid import TerrainGrid, split_by_weight


class TerrainCurriculum:
    """Per-env terrain level and column.

    Envs are split between terrain types by weight (largest remainder, so small batches keep the proportions)
    and spread evenly over each type's columns; a column never changes. Initial levels are uniform in
    [0, cfg.max_init_level].
    """

    def __init__(self, cfg: TerrainConfig, grid: TerrainGrid, num_envs: int, rng: np.random.Generator):
        self.cfg, self.grid, self.rng = cfg, grid, rng
        self.num_envs = num_envs
        self.cols = np.empty(num_envs, dtype=np.int64)
        start = 0
        for kind, n in split_by_weight(cfg.proportions, num_envs).items():
            columns = np.asarray(grid.columns_of[kind])
            self.cols[start : start + n] = columns[(np.arange(n) * len(columns)) // max(n, 1)]
            start += n
        self.levels = rng.integers(0, min(cfg.max_init_level, grid.rows - 1) + 1, size=num_envs)
        kinds = np.asarray(grid.kinds)[self.cols]  # an env's column, so its type, never changes
        self._type_masks = {k: kinds == k for k in grid.columns_of if np.any(kinds == k)}

    def update(
        self, env_ids: np.ndarray, distance_walked: np.ndarray, commanded_distance: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Move the given envs at the end of their episodes and return their new (levels, cols).

        distance_walked: horizontal distance from the episode's start; commanded_distance: |v_cmd| times the
        maximum episode length (not the time the episode lasted, so an early fall demotes). Promote past half a tile; demote below half the commanded distance (unless promoted);
        past the top level, go to a random level; never below 0.
        """
        env_ids = np.asarray(env_ids, dtype=np.int64)
        distance_walked = np.asarray(distance_walked, dtype=float)
        promote = distance_walked > self.grid.tile_size / 2
        demote = (distance_walked < 0.5 * np.asarray(commanded_distance, dtype=float)) & ~promote
        levels = self.levels[env_ids] + promote.astype(np.int64) - demote.astype(np.int64)
        past_top = levels >= self.grid.rows
        levels[past_top] = self.rng.integers(0, self.grid.rows, size=int(past_top.sum()))
        self.levels[env_ids] = np.maximum(levels, 0)
        return self.levels[env_ids].copy(), self.cols[env_ids].copy()

    def origins(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        """Grid-frame centres (n, 2) of the envs' current tiles."""
        ids = slice(None) if env_ids is None else env_ids
        return self.grid.origin(self.levels[ids], self.cols[ids])

    def mean_level(self) -> float:
        return float(self.levels.mean()) if self.num_envs else 0.0

    def levels_per_type(self) -> dict[str, list[int]]:
        """Each terrain type's env levels, in env order: the curriculum's state (a checkpoint keeps it)."""
        return {k: self.levels[mask].tolist() for k, mask in self._type_masks.items()}

    def restore_levels(self, saved: dict[str, list[int]]) -> int:
        """Levels of a run before (`levels_per_type`): a type with as many envs as saved takes them in order,
        one with another count draws its envs' levels from the saved ones; a type not saved keeps its levels.
        Levels past this grid's top are clipped to it. Returns how many envs took a saved level."""
        if not isinstance(saved, dict):
            raise ValueError(f"saved terrain levels must be a {{type: [level, ...]}} mapping, got {type(saved).__name__}")
        restored = 0
        for kind, levels in saved.items():
            values = np.asarray(levels)
            if values.ndim != 1 or values.size == 0 or not np.issubdtype(values.dtype, np.integer) or np.any(values < 0):
                raise ValueError(f"saved terrain levels of {kind!r} must be a non-empty list of levels >= 0, got {levels!r}")
            mask = self._type_masks.get(kind)
            if mask is None:
                continue
            n = int(mask.sum())
            picked = values if values.size == n else self.rng.choice(values, size=n)
            self.levels[mask] = np.minimum(picked, self.grid.rows - 1)
            restored += n
        return restored

    def mean_level_per_type(self) -> dict[str, float]:
        """Mean level of the envs on each terrain type that has envs."""
        return {k: float(self.levels[mask].mean()) for k, mask in self._type_masks.items()}
