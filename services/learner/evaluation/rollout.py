"""The rollout loop: the first episode of every env of a LocomotionEnv, summed per env into EpisodeRecords.

Actions come from InferencePolicy (the one inference path; deterministic = the Gaussian mean), or
from any scripted `policy_fn(obs) -> actions (N, 12)`, e.g. `standing_policy` (zeros = the PD standing
pose). A policy_fn with a `mark_done(dones)` method is told about episode ends.
Each env runs exactly one episode; the first episode of every env is the only one counted.

Metrics (per terrain type and level, and overall)
-------------------------------------------------
success_rate, fall_rate (share of episodes ending in a failure termination), fall_reasons (per failure
termination, e.g. tilt or base_contact, the share of episodes it ended; one fall can meet several),
stall_rate (share of episodes that neither fell nor reached the far region: stopped or too slow),
mean_reward (env reward per control step, the training reward incl. all terms), mean_return (per episode), mean_vel_error
(mean |v_xy − v_cmd_xy| in m/s, base frame, per control step), mean_vel_error_1s (the same with v the
base's mean velocity over consecutive 1 s windows, heading frame: tracking without the within-stride
swing of the base), mean_yaw_rate_error (rad/s), mean_yaw_rate_bias (the signed mean of ω_z − ω_z,cmd, rad/s:
a turning bias, which the stride's yaw swing averages out of), mean_progress (the largest
distance of the success measure reached, m), and gait quality:
- joint_rmse: RMS over joints and steps of q − θ_d (rad), θ_d the gait generator's reference;
- foot_slip: mean horizontal speed of feet in contact (m/s);
- foot_clearance: mean peak height of the sole above the terrain under it per swing (m; swings of at
  least 3 control steps); null when there were no swings;
- cost_of_transport: mechanical CoT Σ_t Σ_j |τ_j q̇_j| dt / (m g Σ_t |v_xy| dt), nominal robot mass;
  null when the base travelled < 0.5 m per episode on average (standing);
- action_smoothness: mean Σ_j (a_t − a_{t−1})² per step (the action-rate term, first step excluded);
- height_scan_rmse: RMS over points and steps of m̂ − m (m), the estimator's reconstruction of the height
  scan against the observed one (the critic's), where the policy learns one (`learns_height_scan`); null elsewhere.
With by_outcome, `reward_by_outcome`: for the episodes that succeeded, fell and stalled, their count,
reward per control step and each weighted reward term per control step (what the policy is paid for each
outcome: a policy that earns more per step standing than crossing will learn to stand).
Metrics other than success/fall/reward are taken over the steps where the env is alive after the step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .success import rules_for

MIN_SWING_STEPS = 3
MIN_COT_PATH = 0.5  # m per episode
GRAVITY = 9.81

PolicyFn = Callable[[dict], Any]
PolicyFactory = Callable[[int], PolicyFn]


def standing_policy(obs: dict) -> np.ndarray:
    """The PD standing pose: zero actions (targets = the default joint positions)."""
    return np.zeros((np.asarray(obs["proprio"]).shape[0], 12), dtype=np.float32)



@dataclass
class EpisodeRecords:
    """Per-env sums of the first episode of every env (arrays of shape (N,))."""

    kinds: np.ndarray
    levels: np.ndarray
    reached: np.ndarray  # bool: the far region was reached
    fell: np.ndarray  # bool: the episode ended in a failure termination
    steps: np.ndarray
    reward: np.ndarray
    progress: np.ndarray  # m, the largest distance of the success measure
    alive_steps: np.ndarray
    vel_error: np.ndarray
    yaw_error: np.ndarray
    yaw_bias: np.ndarray  # Σ (ω_z − ω_z,cmd), signed
    joint_sq: np.ndarray  # Σ over steps and joints of (q − θ_d)²
    slip: np.ndarray
    slip_count: np.ndarray
    clearance: np.ndarray
    swings: np.ndarray
    energy: np.ndarray  # J, Σ |τ q̇| dt
    path: np.ndarray  # m, Σ |v_xy| dt
    action_rate: np.ndarray
    action_count: np.ndarray
    window_error: np.ndarray  # Σ over 1 s windows of |mean v_xy − v_cmd_xy|
    windows: np.ndarray
    height_sq: np.ndarray  # Σ over steps and scan points of (m̂ − m)²
    height_points: np.ndarray
    robot_mass: float
    dt: float
    fall_reasons: dict = field(default_factory=dict)  # termination name -> (N,) bool, the reasons a fall met
    reward_terms: dict = field(default_factory=dict)  # reward term -> (N,) Σ of the weighted term
    extra: dict = field(default_factory=dict)

    @property
    def success(self) -> np.ndarray:
        return self.reached & ~self.fell

    @property
    def stalled(self) -> np.ndarray:
        return ~self.reached & ~self.fell

    def reward_by_outcome(self, mask: np.ndarray) -> dict[str, Any]:
        """Per outcome (succeeded, fell, stalled) of the masked episodes: their count, reward per control step
        and each weighted reward term per control step; outcomes without an episode are left out."""
        out = {}
        for name, sel in (("succeeded", self.success), ("fell", self.fell), ("stalled", self.stalled)):
            sel = sel & mask
            steps = int(self.steps[sel].sum())
            if steps == 0:
                continue
            terms = {k: float(v[sel].sum() / steps) for k, v in self.reward_terms.items()}
            out[name] = {"episodes": int(sel.sum()), "reward_per_step": float(self.reward[sel].sum() / steps),
                         "terms_per_step": dict(sorted(terms.items(), key=lambda kv: kv[1]))}
        return out

    def summary(self, mask: np.ndarray | None = None, by_outcome: bool = False) -> dict[str, Any]:
        m = np.ones(self.kinds.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        n = int(m.sum())
        if n == 0:
            return {"episodes": 0}

        def ratio(a, b):
            b = float(np.sum(b[m]))
            return float(np.sum(a[m]) / b) if b > 0 else None

        path = float(self.path[m].sum())
        cot = None
        if path / n >= MIN_COT_PATH:
            cot = float(self.energy[m].sum() / (self.robot_mass * GRAVITY * path))
        joint = ratio(self.joint_sq, self.alive_steps * 12)
        height = ratio(self.height_sq, self.height_points)
        return {
            "episodes": n,
            "success_rate": float(self.success[m].mean()),
            "fall_rate": float(self.fell[m].mean()),
            "fall_reasons": {k: float(v[m].mean()) for k, v in self.fall_reasons.items() if v[m].any()},
            "stall_rate": float(self.stalled[m].mean()),
            "mean_reward": ratio(self.reward, self.steps),
            "mean_return": float(self.reward[m].mean()),
            "mean_vel_error": ratio(self.vel_error, self.alive_steps),
            "mean_vel_error_1s": ratio(self.window_error, self.windows),
            "mean_yaw_rate_error": ratio(self.yaw_error, self.alive_steps),
            "mean_yaw_rate_bias": ratio(self.yaw_bias, self.alive_steps),
            "mean_progress": float(self.progress[m].mean()),
            "mean_episode_s": float(self.steps[m].mean() * self.dt),
            "joint_rmse": None if joint is None else math.sqrt(joint),
            "foot_slip": ratio(self.slip, self.slip_count),
            "foot_clearance": ratio(self.clearance, self.swings),
            "cost_of_transport": cot,
            "action_smoothness": ratio(self.action_rate, self.action_count),
            "height_scan_rmse": None if height is None else math.sqrt(height),
        } | ({"reward_by_outcome": self.reward_by_outcome(m)} if by_outcome else {})



def evaluate(env, policy_fn: PolicyFn, steps: int | None = None, plane_distance: float | None = None) -> EpisodeRecords:
    """Run the first episode of every env of a reset LocomotionEnv to its end (at most `steps` control
    steps, default the episode length) with `policy_fn(obs) -> actions (N, 12)`; success rules from each
    env's tile. The env is usually made by make_tile_env; any LocomotionEnv works."""
    from prior_common.env import observations as O
    from prior_common.terrain.geometry import heights_from_boxes

    n, dt = env.num_envs, env.dt
    steps = env.max_episode_length if steps is None else int(steps)
    obs = env.get_observations() or env.reset()
    rules = rules_for(env, plane_distance)
    per_env = [rules[(int(r), int(c))] for r, c in env.tile]
    thr = np.array([r.distance for r in per_env])
    on_tile = np.array([r.measure == "tile" for r in per_env])
    min_z = np.array([r.min_base_z for r in per_env])
    kinds = np.array([r.kind for r in per_env])
    levels = env.tile[:, 0].copy()

    z = lambda dtype=float: np.zeros(n, dtype=dtype)  # noqa: E731
    rec = EpisodeRecords(kinds=kinds, levels=levels, reached=z(bool), fell=z(bool), steps=z(np.int64), reward=z(),
                         progress=z(), alive_steps=z(np.int64), vel_error=z(), yaw_error=z(), yaw_bias=z(), joint_sq=z(), slip=z(),
                         slip_count=z(np.int64), clearance=z(), swings=z(np.int64), energy=z(), path=z(),
                         action_rate=z(), action_count=z(np.int64), window_error=z(), windows=z(np.int64),
                         height_sq=z(), height_points=z(np.int64),
                         robot_mass=float(env.model.body_mass[env.idx.leg_body_ids].sum()), dt=dt)
    active = np.ones(n, dtype=bool)
    clip = env.cfg.robot.clip_actions
    prev_action = np.zeros((n, 12))
    prev_feet = env._foot_positions().copy()
    peak = np.zeros((n, 2))
    swing_len = np.zeros((n, 2), dtype=np.int64)
    leg_q, leg_dof = env.idx.leg_qpos_adr, env.idx.leg_dof_adr
    window = max(1, int(round(1.0 / dt)))  # control steps per velocity window
    window_xy, window_steps = env.qpos[:, :2].copy(), np.zeros(n, dtype=np.int64)
    mark_done = getattr(policy_fn, "mark_done", None)
    height_estimate = policy_fn.height_scan_estimate if getattr(policy_fn, "learns_height_scan", False) else None
    start = time.perf_counter()
    for t in range(steps):
        if not active.any():
            break
        actions = np.asarray(policy_fn(obs), dtype=np.float32).reshape(n, 12)
        if height_estimate is not None:  # m̂ of this step's observation, against its observed scan
            sq = (np.asarray(height_estimate(), dtype=np.float64) - obs["height_scan"]) ** 2
            rec.height_sq[active] += sq.sum(axis=1)[active]
            rec.height_points[active] += sq.shape[1]
        a = np.clip(np.nan_to_num(actions.astype(np.float64)), -clip, clip)
        obs, reward, terminated, truncated, info = env.step(actions)
        done = terminated | truncated
        act = active.copy()
        rec.steps[act] += 1
        rec.reward[act] += reward[act]
        rec.fell[act & terminated] = True
        for name, met in info.get("terminations", {}).items():
            rec.fall_reasons.setdefault(name, np.zeros(n, dtype=bool))[act & terminated & met] = True
        for name, value in info.get("reward_terms", {}).items():
            rec.reward_terms.setdefault(name, np.zeros(n))[act] += value[act]
        if t > 0:
            rec.action_rate[act] += np.sum((a[act] - prev_action[act]) ** 2, axis=1)
            rec.action_count[act] += 1
        prev_action = a
        alive = act & ~done  # the post-step state of these envs is still their first episode
        if alive.any():
            qpos, qvel = env.qpos, env.qvel
            xy = qpos[:, :2]
            dist = np.where(on_tile, np.max(np.abs(xy), axis=1), np.linalg.norm(xy - env.start_xy, axis=1))
            rec.progress[alive] = np.maximum(rec.progress[alive], dist[alive])
            rec.reached |= alive & (dist >= thr) & (qpos[:, 2] > min_z)
            lin = O.quat_rotate_inverse(qpos[:, 3:7], qvel[:, :3])
            rec.alive_steps[alive] += 1
            window_steps[alive] += 1
            full = alive & (window_steps >= window)
            if full.any():
                yaw = O.yaw_of(qpos[full, 3:7])
                d = (xy[full] - window_xy[full]) / (window * dt)
                v = np.stack([np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1],
                              -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]], axis=1)
                rec.window_error[full] += np.linalg.norm(v - env.commands[full, :2], axis=1)
                rec.windows[full] += 1
                window_xy[full], window_steps[full] = xy[full], 0
            rec.vel_error[alive] += np.linalg.norm(lin[:, :2] - env.commands[:, :2], axis=1)[alive]
            rec.yaw_error[alive] += np.abs(qvel[:, 5] - env.commands[:, 2])[alive]
            rec.yaw_bias[alive] += (qvel[:, 5] - env.commands[:, 2])[alive]
            rec.joint_sq[alive] += np.sum((qpos[:, leg_q] - env.gait.theta_d) ** 2, axis=1)[alive]
            feet = env._foot_positions()
            contact = env._foot_contact()[0]
            speed = np.linalg.norm((feet[:, :, :2] - prev_feet[:, :, :2]) / dt, axis=2)
            rec.slip[alive] += np.sum(speed * contact, axis=1)[alive]
            rec.slip_count[alive] += np.sum(contact, axis=1)[alive]
            height = feet[:, :, 2] - heights_from_boxes(env.box_pos, env.box_size, feet[:, :, :2])
            touchdown = contact & (swing_len >= MIN_SWING_STEPS) & alive[:, None]
            rec.clearance += np.sum(np.where(touchdown, peak, 0.0), axis=1)
            rec.swings += np.sum(touchdown, axis=1)
            swinging = ~contact & alive[:, None]
            peak = np.where(swinging, np.maximum(np.where(swing_len > 0, peak, -np.inf), height), 0.0)
            swing_len = np.where(swinging, swing_len + 1, 0)
            power = np.sum(np.abs(env.actuator_force[:, :12] * qvel[:, leg_dof]), axis=1)
            rec.energy[alive] += power[alive] * dt
            rec.path[alive] += np.linalg.norm(qvel[:, :2], axis=1)[alive] * dt
            prev_feet = feet.copy()
        active &= ~done
        if callable(mark_done):
            mark_done(done)
    rec.extra["wall_s"] = time.perf_counter() - start
    rec.extra["env_steps"] = int(rec.steps.sum())
    return rec

