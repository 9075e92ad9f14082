"""The evaluation env: the policy's own LocomotionEnv with every env pinned on one (terrain type, level) tile.

The env is built from the policy's own config (the checkpoint's `config`, i.e. LoadedPolicy.config),
so observations (depth crop, noise, history inputs) are exactly those the policy was trained on.
Only these fields change:
  * terrain: the grid keeps its rows (levels), step/box/gap parameters and seed; its columns become one
    per evaluated terrain type (proportions 1 each) and `max_boxes` is raised to what those tiles need.
    A tile's content depends on (terrain seed, row, col), so a tile of type k at level L is the same
    in every evaluation with the same terrain list;
  * env.curriculum = False: no level moves; every env is pinned to one tile (level, type column);
  * env.episode_s = `seconds`: one evaluation episode per env (the time-out ends it);
  * commands: fixed. The command ranges collapse to the one `command` (vx, vy, wz), standing_fraction 0,
    min_speed 0 and no resampling, so the env's own sampler yields exactly that command and the
    gait reference (θ_d) follows it as in training. The command is in the base frame: with the
    training's random initial yaw, a robot walks off in a random direction;
  * nothing else: domain randomisation (initial pose, masses, friction, PD gains, ...), proprio noise
    and depth noise stay on as in training (`noise=False` / `--no-noise` turns all of them off).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from prior_common.config import config_from_dict
from prior_common.config.presets import deep_merge
from prior_common.config.schema import PriorConfig

from .success import EVAL_TERRAINS


def noise_off() -> dict:
    """The overrides that turn domain randomisation and sensor noise off."""
    return {"randomization": {"enabled": False}, "sensors": {"noise": {"enabled": False}}}


def eval_config(cfg: PriorConfig, terrains: Sequence[str], command: Sequence[float], seconds: float,
                noise: bool = True) -> PriorConfig:
    """The policy's config with the evaluation changes of the module docstring."""
    tcfg = cfg.terrain
    vx, vy, wz = (float(c) for c in command)
    over = {
        "terrain": {"proportions": {k: (1.0 if k in terrains else 0.0) for k in EVAL_TERRAINS},
                    "cols": len(terrains), "max_boxes": max(1, max(tcfg.boxes_needed(k) for k in terrains))},
        "env": {"curriculum": False, "episode_s": float(seconds)},
        "commands": {"lin_vel_x": [vx, vx], "lin_vel_y": [vy, vy], "ang_vel_z": [wz, wz], "standing_fraction": 0.0,
                     "min_speed": 0.0, "resample_s": float(seconds) + 1.0,
                     "heading_fraction": 0.0},
    }
    if not noise:
        over = deep_merge(over, noise_off())
    return config_from_dict(deep_merge(cfg.model_dump(mode="json"), over), f"eval of {cfg.name}")


def make_tile_env(cfg: PriorConfig, tiles: Sequence[tuple[str, int]], episodes: int, *, command=(0.5, 0.0, 0.0),
                  seconds: float = 20.0, seed: int = 0, noise: bool = True, num_threads: int | None = None):
    """A LocomotionEnv with `episodes` envs pinned on each (terrain type, level) tile, reset.

    Returns (env, kinds (N,) str, levels (N,) int)."""
    from prior_common.env import LocomotionEnv

    terrains = list(dict.fromkeys(k for k, _ in tiles))
    ecfg = eval_config(cfg, terrains, command, seconds, noise)
    n = len(tiles) * episodes
    env = LocomotionEnv(ecfg, num_envs=n, num_threads=num_threads, seed=seed)
    top = env.grid.rows - 1
    kinds = np.repeat([k for k, _ in tiles], episodes)
    levels = np.repeat([min(max(int(lv), 0), top) for _, lv in tiles], episodes).astype(np.int64)
    env.curriculum.levels[:] = levels
    env.curriculum.cols[:] = [env.grid.columns_of[k][0] for k in kinds]
    env.reset()
    return env, kinds, levels
