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


def sample_headings(cfg: CommandConfig, commands: np.ndarray, rng: np.random.Generator):
    """(steered (n,) bool, heading (n,) rad): which walking commands steer to a heading, and the headings."""
    walking = np.linalg.norm(commands[:, :2], axis=1) > 0
    steered = walking & (rng.random(len(commands)) < cfg.heading_fraction)
    return steered, rng.uniform(-np.pi, np.pi, size=len(commands))


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to (-π, π]."""
    return np.angle(np.exp(1j * x))


def heading_yaw_rate(cfg: CommandConfig, heading: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """The yaw-rate command that turns a base at `yaw` towards `heading`, within the ang_vel_z range."""
    error = wrap_angle(heading - yaw)
    return np.clip(cfg.heading_stiffness * error, cfg.ang_vel_z[0], cfg.ang_vel_z[1])


def integrate_commanded_pose(xy: np.ndarray, yaw: np.ndarray, commands: np.ndarray, dt: float):
    """One step of the pose a robot that tracked its commands exactly would have: (xy (n, 2), yaw (n,))."""
    yaw = yaw + commands[:, 2] * dt
    c, s = np.cos(yaw), np.sin(yaw)
    vx, vy = commands[:, 0], commands[:, 1]
    return xy + dt * np.stack([c * vx - s * vy, s * vx + c * vy], axis=1), yaw


def commanded_distance(start_xy: np.ndarray, commanded_xy: np.ndarray, commands: np.ndarray,
                       remaining_s: np.ndarray) -> np.ndarray:
    """How far from its start an episode's commands would have taken the robot over the full episode length.

    The displacement of the commanded pose so far (a turning command curls the path, so this is less than its
    length) plus the current command's speed over the time an early end cut off.
    """
    so_far = np.linalg.norm(commanded_xy - start_xy, axis=1)
    return so_far + np.linalg.norm(commands[:, :2], axis=1) * np.maximum(remaining_s, 0.0)
