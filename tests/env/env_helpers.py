"""Helpers for tests/env. Small, fast env configs: a 3 × 4 terrain grid (the grid build dominates env construction)."""

import numpy as np

from prior_common.config import config_from_dict
from prior_common.config.presets import deep_merge

SMALL = {"terrain": {"rows": 3, "cols": 4}, "env": {"num_threads": 1}}
# Randomisation and every noise off (depth noise is gated on randomization.enabled).
CLEAN = {"randomization": {"enabled": False}, "sensors": {"noise": {"enabled": False}}}
# Flat ground only.
PLANE = {"terrain": {"proportions": {"plane": 1.0}, "rows": 2, "cols": 1}}


def make_config(*overrides: dict):
    data = SMALL
    for o in overrides:
        data = deep_merge(data, o)
    return config_from_dict(data, "test")


def quat_yaw_roll_pitch(yaw=0.0, roll=0.0, pitch=0.0) -> np.ndarray:
    """wxyz of R = Rz(yaw) · Rx(roll) · Ry(pitch)."""
    import mujoco

    out = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    qx = np.array([np.cos(roll / 2), np.sin(roll / 2), 0, 0])
    qy = np.array([np.cos(pitch / 2), 0, np.sin(pitch / 2), 0])
    for q in (qx, qy):
        r = np.zeros(4)
        mujoco.mju_mulQuat(r, out, q)
        out = r
    return out
