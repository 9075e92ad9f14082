"""Shared helpers for the gait tests: a synthetic retargeted walking clip."""

import numpy as np
import pytest

from prior_common.gait.config import SHIPPED_LIBRARY, GaitConfig
from prior_common.gait.templates import GaitLibrary


@pytest.fixture(scope="session")
def shipped_library() -> GaitLibrary:
    return GaitLibrary.load(SHIPPED_LIBRARY)


def synthetic_walk(template, fps=100.0, cycles=4.5, noise=0.005, seed=0):
    """A GMR-style clip replaying `template`: the lower ankle stays planted on z = 0.

    The first cycle ramps the joint motion up from the standing pose (a start-up transient that
    clip_range should skip). Returns (dict with fps, root_pos, root_rot, dof_pos (T, 23)).
    """
    cfg = GaitConfig().clip
    rng = np.random.default_rng(seed)
    n = int(cycles * template.period * fps)
    t = np.arange(n) / fps
    phase = np.mod(t / template.period, 1.0)
    grid = np.linspace(0.0, 1.0, template.theta.shape[0])
    theta = np.stack([np.interp(phase, grid, template.theta[:, j]) for j in range(12)], axis=1)
    ramp = np.clip(t / template.period, 0.3, 1.0)[:, None]
    mean = template.theta.mean(axis=0)
    theta = mean + ramp * (theta - mean) + noise * rng.standard_normal(theta.shape)

    def leg(col0):
        a1 = -theta[:, col0]
        a2 = a1 - theta[:, col0 + 3]
        x = cfg.thigh_length_m * np.sin(a1) + cfg.shank_length_m * np.sin(a2)
        z = cfg.thigh_length_m * np.cos(a1) + cfg.shank_length_m * np.cos(a2)
        return x, z

    (xl, zl), (xr, zr) = leg(0), leg(6)
    left_down = zl >= zr  # the longer leg reaches the ground
    root_z = np.maximum(zl, zr)
    dx = np.where(left_down[1:], np.diff(xl), np.diff(xr))  # the foot that is down keeps still
    root_x = np.concatenate([[0.0], np.cumsum(-dx)])
    dof = np.zeros((n, 23))
    dof[:, :12] = theta
    return {
        "fps": fps,
        "root_pos": np.stack([root_x, np.zeros(n), root_z], axis=1),
        "root_rot": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        "dof_pos": dof,
        "local_body_pos": None,
        "link_body_list": None,
    }
