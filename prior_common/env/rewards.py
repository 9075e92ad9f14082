"""Reward terms: small pure functions of the batched step state, (N,) each.

Each term is registered by name; the config gives its weight and params
(PriorConfig.rewards.terms). The env computes Σ_i w_i · r_i(state) · dt and logs every
weighted term. A weight of 0 (or leaving a term out) switches it off: the paper's ablations
"w/o reference gait" and "w/o landing state reward" are presets that drop those terms.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from prior_common.config.schema import default_reward_terms
from prior_common.robot.constants import leg_joint_indices


@dataclass
class StepState:
    """What the reward functions see after a control step (numpy, N envs); `failed` from the termination terms."""

    dt: float
    commands: np.ndarray  # (N, 3) vx, vy, wz
    base_lin_vel: np.ndarray  # (N, 3) base frame
    base_ang_vel: np.ndarray  # (N, 3) base frame
    projected_gravity: np.ndarray  # (N, 3)
    base_height: np.ndarray  # (N,) above the terrain under the base
    q: np.ndarray  # (N, 12) leg joint positions
    qd: np.ndarray  # (N, 12)
    qd_prev: np.ndarray  # (N, 12)
    dq: np.ndarray  # (N, 12) q − q of the previous control step
    q_limits: np.ndarray  # (12, 2) soft limits
    q_default: np.ndarray  # (12,) the default leg pose
    torques: np.ndarray  # (N, 12)
    action: np.ndarray  # (N, 12)
    prev_action: np.ndarray  # (N, 12)
    foot_pos: np.ndarray  # (N, 2, 3)
    foot_vel: np.ndarray  # (N, 2, 3)
    foot_height: np.ndarray  # (N, 2) sole above the terrain under it
    foot_contact: np.ndarray  # (N, 2) bool
    foot_force: np.ndarray  # (N, 2, 3) world frame
    first_contact: np.ndarray  # (N, 2) bool: touched down this step
    air_time_at_touchdown: np.ndarray  # (N, 2) s, the swing that just ended (0 where no touchdown)
    foot_edge_distance: np.ndarray  # (N, 2) m to the nearest terrain edge (inf: none)
    failed: np.ndarray  # (N,) bool, terminated by a failure (not a time-out)
    # gait reference (prior_common.gait.GaitGenerator)
    theta_d: np.ndarray  # (N, 12)
    dtheta_d: np.ndarray  # (N, 12)
    contact_ref: np.ndarray  # (N, 2)
    standing: np.ndarray  # (N,) bool
    ankle_idx: np.ndarray = field(default_factory=lambda: np.array([4, 10]))
    # (N, 2) sole above the highest terrain from under it to swing_height's `lookahead` ahead along its
    # horizontal travel (the env computes it where lookahead > 0; None: foot_height)
    foot_height_ahead: np.ndarray | None = None
    # (N,) base above the mean of the height-scan points (the env computes it where base_height's scan_weight > 0)
    base_height_scan: np.ndarray | None = None
    # (N,) heading − yaw (rad, wrapped) of envs steered to a heading, 0 for the others; where a term's
    # `heading_weight` is > 0 (the env computes it then; None: the commands are taken in the base frame)
    heading_error: np.ndarray | None = None
    # (N,) bearing of the base from its episode start − yaw (rad, wrapped) where it is over 0.5 m from the start
    # and its command is steered or of yaw rate 0, else 0; where a term's `bearing_weight` is > 0
    bearing_error: np.ndarray | None = None


RewardFn = Callable[[StepState, dict], np.ndarray]
REWARD_FUNCTIONS: dict[str, RewardFn] = {}


def reward(fn: RewardFn) -> RewardFn:
    REWARD_FUNCTIONS[fn.__name__] = fn
    return fn


def _moving(s: StepState) -> np.ndarray:
    return np.linalg.norm(s.commands, axis=1) > 0.05


# ---- task tracking ------------------------------------------------------------------------

def commanded_planar_velocity(s: StepState, p: dict) -> np.ndarray:
    """(N, 2) the commanded (vx, vy) in the base frame, turned by `heading_weight` × heading_error (w 1: the
    heading frame of a steered command) and `bearing_weight` × bearing_error (1: the command taken along the
    way the base has come from its start, i.e. away from it). Walking at the commanded speed in another direction
    (along a pyramid's steps instead of down them, in circles in a pit) then earns what walking that far off the
    command earns."""
    v = s.commands[:, :2]
    angle = np.zeros(len(v))
    for name, error in (("heading_weight", s.heading_error), ("bearing_weight", s.bearing_error)):
        w = float(p.get(name, 0.0))
        if w != 0 and error is not None:
            angle = angle + w * error
    if not angle.any():
        return v
    c, sn = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - sn * v[:, 1], sn * v[:, 0] + c * v[:, 1]], axis=1)


@reward
def track_lin_vel_xy(s, p):
    err = np.sum((commanded_planar_velocity(s, p) - s.base_lin_vel[:, :2]) ** 2, axis=1)
    return np.exp(-err / p.get("sigma", 0.25))


@reward
def track_ang_vel_z(s, p):
    """exp(−(ω_cmd − ω)²/σ). With `lin_gate_sigma` > 0 it is paid in proportion to how well the commanded
    planar velocity is tracked, × exp(−|v_cmd − v|²/lin_gate_sigma): a robot standing still when asked to
    walk earns neither term (ungated, it keeps the yaw term in full, and standing at the top of a flight
    of stairs can pay more per step than descending it). `heading_weight` and `bearing_weight` as track_lin_vel_xy's, for the gate."""
    err = (s.commands[:, 2] - s.base_ang_vel[:, 2]) ** 2
    r = np.exp(-err / p.get("sigma", 0.25))
    gate = float(p.get("lin_gate_sigma", 0.0))
    if gate > 0:
        r = r * np.exp(-np.sum((commanded_planar_velocity(s, p) - s.base_lin_vel[:, :2]) ** 2, axis=1) / gate)
    return r


# ---- stability ----------------------------------------------------------------------------

@reward
def lin_vel_z(s, p):
    return s.base_lin_vel[:, 2] ** 2


@reward
def ang_vel_xy(s, p):
    return np.sum(s.base_ang_vel[:, :2] ** 2, axis=1)


@reward
def orientation(s, p):
    return np.sum(s.projected_gravity[:, :2] ** 2, axis=1)


@reward
def base_height(s, p):
    """(base height − target)², the height above the point under the base blended with the height above the mean of
    the height scan (legged_gym's measured heights) by `scan_weight` (0: the point). On a stair the point drops by a
    riser as the base passes the nosing; the scan's mean moves smoothly but drops on the approach to a descent (its
    window sees the steps below first), so neither is neutral there (training/terrain-teacher/README.md, B13)."""
    w = float(p.get("scan_weight", 0.0))
    h = s.base_height if w == 0 or s.base_height_scan is None else (1 - w) * s.base_height + w * s.base_height_scan
    return (h - p.get("target", 0.64)) ** 2


@reward
def termination(s, p):
    return s.failed.astype(np.float64)


@reward
def alive(s, p):
    return np.ones_like(s.base_height)


# ---- smoothness ---------------------------------------------------------------------------

@reward
def action_rate(s, p):
    return np.sum((s.action - s.prev_action) ** 2, axis=1)


@reward
def joint_acc(s, p):
    return np.sum(((s.qd - s.qd_prev) / s.dt) ** 2, axis=1)


@reward
def joint_torque(s, p):
    return np.sum(s.torques**2, axis=1)


# ---- safety -------------------------------------------------------------------------------

@reward
def joint_limits(s, p):
    lo, hi = s.q_limits[:, 0], s.q_limits[:, 1]
    return np.sum(np.clip(lo - s.q, 0, None) + np.clip(s.q - hi, 0, None), axis=1)


JOINT_DEVIATION_DEFAULT = ("hip_roll", "hip_yaw")


@reward
def joint_deviation(s, p):
    """Σ |q − q_default| over the joints named in params["joints"] (leg joint suffixes such as
    "hip_roll", both sides). Keeps hip roll/yaw near neutral, as Isaac Lab's humanoid configs do:
    without it an early policy can settle into a splayed-leg shuffle that the gait terms,
    exp(−λe), no longer pull it out of."""
    idx = leg_joint_indices(p.get("joints", JOINT_DEVIATION_DEFAULT))
    return np.sum(np.abs(s.q[:, idx] - s.q_default[idx]), axis=1)


@reward
def feet_distance(s, p):
    d = np.linalg.norm(s.foot_pos[:, 0, :2] - s.foot_pos[:, 1, :2], axis=1)
    return np.clip(p.get("min", 0.12) - d, 0, None)


# ---- landing state (paper Table I) ----------------------------------------------------------

@reward
def feet_air_time(s, p):
    """r_air: swings longer than `threshold` are rewarded at touchdown (gait rhythm); 0 standing."""
    r = np.sum((s.air_time_at_touchdown - p.get("threshold", 0.3)) * s.first_contact, axis=1)
    return np.minimum(r, p.get("max", 0.4)) * _moving(s)


@reward
def feet_slide(s, p):
    """r_slide: horizontal speed of feet in contact."""
    speed = np.linalg.norm(s.foot_vel[:, :, :2], axis=2)
    return np.sum(speed * s.foot_contact, axis=1)


@reward
def double_air(s, p):
    """r_dbl-air: both feet off the ground at once (hopping instead of walking)."""
    return np.all(~s.foot_contact, axis=1).astype(np.float64)


@reward
def swing_height(s, p):
    """r_swing: squared error of the swing foot's clearance to `target` while moving. With `lookahead`
    (m) > 0 the clearance is over the highest terrain from under the foot to that far ahead along its
    travel: a foot approaching a riser is asked to clear the step it is about to land on, not the one
    it left (the paper's terrain-adaptive footstep rewards; at lookahead 0 a flat-ground target of
    8 cm lets a policy scuff its toes into every riser taller than its habitual 4-5 cm lift)."""
    height = s.foot_height if s.foot_height_ahead is None or not p.get("lookahead", 0.0) else s.foot_height_ahead
    err = (height - p.get("target", 0.08)) ** 2
    return np.sum(err * ~s.foot_contact, axis=1) * _moving(s)


@reward
def stumble(s, p):
    """r_stumble: a foot pushed sideways harder than `ratio` × its vertical load (hit a riser)."""
    horizontal = np.linalg.norm(s.foot_force[:, :, :2], axis=2)
    vertical = np.abs(s.foot_force[:, :, 2])
    return np.any(horizontal > p.get("ratio", 2.0) * vertical + 1e-6, axis=1).astype(np.float64)


@reward
def foot_edge(s, p):
    """r_edge (left + right): feet in contact within `margin` of a terrain edge (step nosing, gap rim)."""
    near = s.foot_edge_distance < p.get("margin", 0.06)
    return np.sum(near & s.foot_contact, axis=1).astype(np.float64)


# ---- gait-aware (paper Table III): r = exp(−λ e), λ the term's params["lambda"] -------------------

@reward
def gait_pos(s, p):
    e = np.sum((s.q - s.theta_d) ** 2, axis=1)
    return np.exp(-p.get("lambda", 5.0) * e)


@reward
def gait_vel(s, p):
    actual = np.concatenate([s.base_lin_vel[:, :2], s.base_ang_vel[:, 2:3]], axis=1)
    e = np.sum((actual - s.commands) ** 2, axis=1)
    return np.exp(-p.get("lambda", 4.0) * e)


@reward
def gait_delta(s, p):
    e = np.sum(np.abs(s.dq - s.dtheta_d), axis=1)
    return np.exp(-p.get("lambda", 5.0) * e)


@reward
def gait_ankle(s, p):
    i = s.ankle_idx
    e = np.sum((s.q[:, i] - s.theta_d[:, i]) ** 2, axis=1)
    return np.exp(-p.get("lambda", 20.0) * e)


@reward
def gait_contact(s, p):
    e = np.mean(np.abs(s.foot_contact.astype(np.float64) - s.contact_ref), axis=1)
    return np.exp(-p.get("lambda", 3.0) * e)


# The config names the terms (schema.default_reward_terms); this module implements one function for each.
if set(REWARD_FUNCTIONS) != set(default_reward_terms()):
    raise ImportError(f"reward terms implemented {sorted(REWARD_FUNCTIONS)} differ from the config's "
                      f"{sorted(default_reward_terms())}")


def compute_rewards(state: StepState, terms: dict, only_positive: bool = False):
    """Σ w·r·dt over the configured terms; returns (total (N,), {name: weighted term (N,)})."""
    total = np.zeros(state.base_height.shape[0])
    parts = {}
    for name, term in terms.items():
        if term.weight == 0.0:
            continue
        value = REWARD_FUNCTIONS[name](state, term.params) * (term.weight * state.dt)
        parts[name] = value
        total += value
    if only_positive:
        total = np.clip(total, 0, None)
    return total, parts
