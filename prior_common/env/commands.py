"""Velocity commands, sampled per episode and every `resample_s` seconds."""

from __future__ import annotations

import numpy as np

from prior_common.config.schema import CommandConfig


def sample_commands(cfg: CommandConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) commands (vx, vy, wz); a `standing_fraction` of them, and any below `min_speed`, are zero."""
    lo = np.array([cfg.lin_vel_x[0], cfg.lin_vel_y[0], cfg.ang_vel_z[0]])
    hi = np.array([cfg.lin_vel_x[1], cfg.lin_vel_y[1], cfg.ang_vel_z[1]])
    cmd = rng.uniform(lo, hi, size=(n, 3))
    slow = np.linalg.norm(cmd[:, :2], axis=1) < cfg.min_speed
    cmd[slow, :2] = 0.0
    cmd[np.abs(cmd[:, 2]) < 0.5 * cfg.min_speed, 2] = 0.0
    stand = rng.random(n) < cfg.standing_fraction
    cmd[stand] = 0.0
    return cmd
