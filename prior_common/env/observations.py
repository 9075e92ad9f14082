"""Observation terms: pure functions over batched arrays, and their fixed scales."""

from __future__ import annotations

import functools

import numpy as np

from prior_common.robot import constants as C

# Scales keep every proprio entry O(1) for the networks (legged_gym's choices).
ANG_VEL_SCALE = 0.25
JOINT_VEL_SCALE = 0.05
COMMAND_SCALE = np.array([2.0, 2.0, 0.25])
PROPRIO_DIM = 45
PROPRIO_LAYOUT = C.PROPRIO_LAYOUT  # the robot's proprioception, in order (robot/constants.py)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (N, 3) arrays; np.cross's axis handling costs more than the product at this size."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world vectors v (N, 3) into the frames of quaternions q (N, 4), wxyz."""
    w, u = q[:, :1], q[:, 1:]
    v = np.broadcast_to(v, u.shape)
    t = 2.0 * cross(u, v)
    return v - w * t + cross(u, t)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, u = q[:, :1], q[:, 1:]
    v = np.broadcast_to(v, u.shape)
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def yaw_of(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def proprio(ang_vel, gravity, commands, q_rel, qd, prev_action) -> np.ndarray:
    """o_t (N, 45): base ang vel, projected gravity, command, leg q − q_default, leg q̇, a_{t−1}."""
    return np.concatenate([ang_vel * ANG_VEL_SCALE, gravity, commands * COMMAND_SCALE, q_rel,
                           qd * JOINT_VEL_SCALE, prev_action], axis=1).astype(np.float32)


def proprio_noise_scale(noise) -> np.ndarray:
    """Per-entry uniform noise amplitude of o_t, in the scaled units of proprio()."""
    return np.concatenate([
        np.full(3, noise.ang_vel * ANG_VEL_SCALE), np.full(3, noise.gravity), np.zeros(3),
        np.full(12, noise.joint_pos), np.full(12, noise.joint_vel * JOINT_VEL_SCALE), np.zeros(12),
    ]).astype(np.float32)


def height_scan_points(shape: tuple[int, int], resolution: float) -> np.ndarray:
    """Grid (P, 2) in the yaw frame, x forward (rows), y left (cols), centred on the base."""
    nx, ny = shape
    xs = (np.arange(nx) - (nx - 1) / 2) * resolution
    ys = (np.arange(ny) - (ny - 1) / 2) * resolution
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def normalise_depth(raw: np.ndarray, near: float, far: float) -> np.ndarray:
    """Rangefinder depth (−1 on a miss) to [0, 1]: 0 at `near`, 1 at `far` or beyond or a miss."""
    d = raw.astype(np.float32)
    d -= np.float32(near)
    d /= np.float32(far) - np.float32(near)  # the same float32 difference as at raw = far: exactly 1 there
    np.clip(d, 0.0, 1.0, out=d)
    d[raw < 0] = 1.0  # a miss reads far, exactly
    return d


@functools.cache
def gaussian_quantiles(bits: int = 16) -> np.ndarray:
    """The 2^bits mid-point quantiles of N(0, 1), rescaled to unit variance (float32); built once."""
    from statistics import NormalDist

    inv = NormalDist().inv_cdf
    q = np.array([inv((i + 0.5) / 2 ** bits) for i in range(2 ** bits)])
    return (q / q.std()).astype(np.float32)


def standard_normal_f32(shape, rng: np.random.Generator) -> np.ndarray:
    """Independent N(0, 1) draws in float32 by inverse transform on a 16-bit uniform: each value is a
    random quantile of 65,536 (tails cut at ±4.3σ). Six times cheaper than rng.standard_normal per
    pixel, which made this the largest cost of the env step after physics."""
    table = gaussian_quantiles()
    return np.take(table, rng.integers(0, table.size, shape, dtype=np.uint16))


def depth_noise(depth: np.ndarray, bias: np.ndarray, std: float, hole_prob: float, near: float, far: float,
                rng: np.random.Generator) -> np.ndarray:
    """Paper Table II: per-episode bias (N,), Gaussian σ, holes (read as far), on normalised depth."""
    scale = far - near
    noisy = standard_normal_f32(depth.shape, rng)  # in place from here: one buffer
    noisy *= np.float32(std / scale)
    noisy += depth
    noisy += (bias / scale).astype(np.float32)[:, None, None]
    if hole_prob > 0:  # a binomial count of distinct pixels: far cheaper than one uniform draw per pixel
        holes = rng.choice(noisy.size, rng.binomial(noisy.size, hole_prob), replace=False)
        noisy.reshape(-1)[holes] = 1.0
    return np.clip(noisy, 0.0, 1.0, out=noisy)
