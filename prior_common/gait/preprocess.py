"""Preprocessing of motion into periodic gait templates (paper §III-B-1).

Pipeline for a retargeted clip (template_from_clip):
  1. foot contacts from a planar leg model: ankle height and ground speed (detect_contacts);
  2. segment at left-foot touchdowns; clip_range keeps one stable cycle (the 2nd by default);
  3. 1-D Gaussian filter on the raw joint, root and velocity sequences ('nearest' ends);
  4. template_from_cycle (also used for the human data, already one cycle).

template_from_cycle: remove the linear drift across the cycle so it closes on itself, resample
to P+1 phases, Gaussian filter in 'wrap' mode (periodic), θ̇ from the periodic central
difference. The last sample is a copy of the first, so θ(0) = θ(1) exactly.
"""

from __future__ import annotations

import warnings

import numpy as np

from prior_common.gait.config import ClipContactConfig, GaitConfig, PreprocessConfig
from prior_common.gait.templates import GaitTemplate


# ---- signal helpers -------------------------------------------------------------------------

def gaussian_filter1d(x: np.ndarray, sigma: float, mode: str = "wrap") -> np.ndarray:
    """Gaussian filter along axis 0 (σ in samples, kernel ±4σ); mode 'wrap' or 'nearest'."""
    if mode not in ("wrap", "nearest"):
        raise ValueError(f"mode must be 'wrap' or 'nearest', got {mode!r}")
    x = np.asarray(x, dtype=float)
    if sigma <= 0 or x.shape[0] < 2:
        return x.copy()
    radius = int(4.0 * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 * (offsets / sigma) ** 2)
    weights /= weights.sum()
    n = x.shape[0]
    idx = np.arange(n)[:, None] + offsets[None, :]
    idx = np.mod(idx, n) if mode == "wrap" else np.clip(idx, 0, n - 1)
    return np.tensordot(weights, x[idx.T], axes=(0, 0))


def close_cycle(x: np.ndarray) -> np.ndarray:
    """Subtract the linear drift so x[-1] == x[0] (x: (M+1, ...) over one cycle)."""
    x = np.asarray(x, dtype=float)
    ramp = np.linspace(0.0, 1.0, x.shape[0]).reshape((-1,) + (1,) * (x.ndim - 1))
    out = x - ramp * (x[-1] - x[0])
    out[-1] = out[0]
    return out


def resample_cycle(x: np.ndarray, num_phase: int) -> np.ndarray:
    """Linear resampling of a closed cycle (M+1, J), uniform in phase, to (num_phase+1, J)."""
    src = np.linspace(0.0, 1.0, x.shape[0])
    dst = np.linspace(0.0, 1.0, num_phase + 1)
    return np.stack([np.interp(dst, src, col) for col in np.asarray(x, float).reshape(len(x), -1).T], axis=1)


def periodic_derivative(x: np.ndarray, period: float) -> np.ndarray:
    """d/dt of a closed cycle (P+1, J) over `period` seconds, periodic central difference."""
    body = x[:-1]
    p = body.shape[0]
    d = (np.roll(body, -1, axis=0) - np.roll(body, 1, axis=0)) * (p / (2.0 * period))
    return np.concatenate([d, d[:1]], axis=0)


def wrap_phase(x: np.ndarray) -> np.ndarray:
    """Map to [−0.5, 0.5)."""
    return np.mod(np.asarray(x) + 0.5, 1.0) - 0.5


def contact_from_mask(mask: np.ndarray) -> tuple[float, float]:
    """(μ, σ) of a stance mask sampled uniformly over one cycle (periodic, no end sample)."""
    mask = np.asarray(mask, bool)
    frac = float(mask.mean())
    if frac in (0.0, 1.0):
        return 0.5, 0.5 * frac
    phase = np.arange(mask.size) / mask.size
    z = np.exp(2j * np.pi * phase[mask]).mean()  # circular mean of the stance samples
    return float(np.mod(np.angle(z) / (2 * np.pi), 1.0)), 0.5 * frac


# ---- template from one cycle ----------------------------------------------------------------

def template_from_cycle(
    name: str, theta: np.ndarray, period: float, nominal_speed: float,
    contact_mu, contact_sigma, cfg: PreprocessConfig,
    v: np.ndarray | None = None, omega: np.ndarray | None = None,
) -> GaitTemplate:
    """theta (M+1, 12) [and v, omega (M+1, 3)] uniform in phase over one cycle, ends included."""
    p = cfg.num_phase_samples
    sigma = cfg.phase_filter_sigma * p

    def periodic(x):
        x = resample_cycle(close_cycle(x), p)
        body = gaussian_filter1d(x[:-1], sigma, mode="wrap")
        return np.concatenate([body, body[:1]], axis=0)

    m1 = theta.shape[0]
    v = np.zeros((m1, 3)) if v is None else v
    omega = np.zeros((m1, 3)) if omega is None else omega
    theta_c = periodic(theta)
    return GaitTemplate(
        name=name, nominal_speed=float(nominal_speed), period=float(period),
        theta=theta_c, dtheta=periodic_derivative(theta_c, period),
        v=periodic(v), omega=periodic(omega),
        contact_mu=np.asarray(contact_mu, float), contact_sigma=np.asarray(contact_sigma, float),
    )


# ---- retargeted clips -------------------------------------------------------------------------

def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v (..., 3) by unit quaternions q (..., 4) in xyzw order."""
    xyz, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(xyz, v)
    return v + w * t + np.cross(xyz, t)


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return quat_rotate(np.concatenate([-q[..., :3], q[..., 3:4]], axis=-1), v)


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Normalise and flip signs so consecutive quaternions lie in the same hemisphere."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    flip = np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=-1) < 0]) % 2 == 1
    return np.where(flip[:, None], -q, q)


def body_angular_velocity(q: np.ndarray, fps: float) -> np.ndarray:
    """ω in the body frame from xyzw quaternions (T, 4): ω = 2 Im(q* ⊗ q̇)."""
    qd = np.gradient(q, 1.0 / fps, axis=0)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xd, yd, zd, wd = np.moveaxis(qd, -1, 0)
    return 2.0 * np.stack([
        w * xd - x * wd - y * zd + z * yd,
        w * yd + x * zd - y * wd - z * xd,
        w * zd - x * yd + y * xd - z * wd,
    ], axis=-1)


def ankle_positions(root_pos, root_rot, leg_q, ccfg: ClipContactConfig) -> np.ndarray:
    """World ankle positions (T, 2, 3) from a planar sagittal leg (hip pitch, knee) per side.

    Thigh angle from the pelvis' down axis, forward positive: a1 = −hip_pitch; shank:
    a2 = a1 − knee (Z1 sign convention). Hips sit ±hip_half_width_m to the side of the root.
    """
    out = []
    for side, col0 in ((1.0, 0), (-1.0, 6)):
        a1 = -leg_q[:, col0 + 0]
        a2 = a1 - leg_q[:, col0 + 3]
        lt, ls = ccfg.thigh_length_m, ccfg.shank_length_m
        rel = np.stack([
            lt * np.sin(a1) + ls * np.sin(a2),
            np.full_like(a1, side * ccfg.hip_half_width_m),
            -(lt * np.cos(a1) + ls * np.cos(a2)),
        ], axis=-1)
        out.append(root_pos + quat_rotate(root_rot, rel))
    return np.stack(out, axis=1)


def _merge_short_runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """Flip interior runs (of either value) shorter than min_len frames."""
    mask = mask.copy()
    if min_len <= 1:
        return mask
    for _ in range(3):
        edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
        bounds = np.r_[0, edges, mask.size]
        changed = False
        for a, b in zip(bounds[1:-2], bounds[2:-1]):  # interior runs only
            if b - a < min_len:
                mask[a:b] = ~mask[a]
                changed = True
        if not changed:
            break
    return mask


def detect_contacts(ankles: np.ndarray, fps: float, ccfg: ClipContactConfig) -> np.ndarray:
    """(T, 2) bool: ankle within height_threshold of its lowest point and slow over the ground."""
    z = ankles[..., 2]
    speed = np.linalg.norm(np.gradient(ankles[..., :2], 1.0 / fps, axis=0), axis=-1)
    low = z <= z.min(axis=0, keepdims=True) + ccfg.height_threshold_m
    mask = low & (speed <= ccfg.speed_threshold_mps)
    n = max(1, int(round(ccfg.min_duration_s * fps)))
    return np.stack([_merge_short_runs(mask[:, k], n) for k in range(2)], axis=1)


def segment_cycles(left_contact: np.ndarray) -> list[tuple[int, int]]:
    """Full cycles [start, end] (frames, end inclusive) between consecutive left touchdowns."""
    td = np.flatnonzero(left_contact[1:] & ~left_contact[:-1]) + 1
    return list(zip(td[:-1].tolist(), td[1:].tolist()))


def clip_range(cycles: list[tuple[int, int]], index: int) -> tuple[int, int]:
    """The index-th full cycle (paper: the 2nd or 3rd); the last one if the clip is shorter."""
    if not cycles:
        raise ValueError("no full gait cycle found (need two left-foot touchdowns)")
    if index >= len(cycles):
        warnings.warn(f"clip has {len(cycles)} full cycles; using the last instead of #{index + 1}")
        index = len(cycles) - 1
    return cycles[index]


def template_from_clip(clip, cfg: GaitConfig) -> GaitTemplate:
    """One template from a retargeted clip (loaders.MotionClip)."""
    pcfg = cfg.preprocess
    fps = clip.fps
    sig = pcfg.raw_filter_sigma_s * fps
    q_root = continuous_quaternions(clip.root_rot)
    leg_q = gaussian_filter1d(clip.leg_dof_pos, sig, mode="nearest")
    root_pos = gaussian_filter1d(clip.root_pos, sig, mode="nearest")
    q_root = continuous_quaternions(gaussian_filter1d(q_root, sig, mode="nearest"))

    contacts = detect_contacts(ankle_positions(root_pos, q_root, leg_q, cfg.clip), fps, cfg.clip)
    start, end = clip_range(segment_cycles(contacts[:, 0]), pcfg.cycle_index)
    sl = slice(start, end + 1)

    v_base = quat_rotate_inverse(q_root, np.gradient(root_pos, 1.0 / fps, axis=0))
    omega = body_angular_velocity(q_root, fps)
    mus, sigmas = zip(*(contact_from_mask(contacts[start:end, k]) for k in range(2)))
    mean_v, mean_w = v_base[start:end].mean(axis=0), omega[start:end].mean(axis=0)
    speed = float(np.linalg.norm([mean_v[0], cfg.lateral_speed_scale * mean_v[1], cfg.yaw_speed_scale_m * mean_w[2]]))
    return template_from_cycle(
        clip.name, leg_q[sl], period=(end - start) / fps, nominal_speed=speed,
        contact_mu=mus, contact_sigma=sigmas, cfg=pcfg, v=v_base[sl], omega=omega[sl],
    )
