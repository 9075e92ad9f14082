"""The evaluation benchmark behind `prior eval`: a policy in the batched LocomotionEnv, per terrain type.

Evaluation settings (what differs from training, and what does not)
-------------------------------------------------------------------
- The env is built from the policy's own config (the checkpoint's `config`, i.e. LoadedPolicy.config),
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
- Actions come from InferencePolicy (the one inference path; deterministic = the Gaussian mean), or
  from any scripted `policy_fn(obs) -> actions (N, 12)`, e.g. `standing_policy` (zeros = the PD standing
  pose). A policy_fn with a `mark_done(dones)` method is told about episode ends.
- Each env runs exactly one episode; the first episode of every env is the only one counted.

Traversal success (per episode)
-------------------------------
The base must reach the tile's far region at some step, and the episode must not end in a fall
(a failure termination: base contact, tilt, low base or divergence) before the time-out. Distances are
horizontal; "tile" distance is the Chebyshev distance max(|x|, |y|) of the base from the tile centre
(tiles are square rings around the centre), "start" distance the Euclidean distance from the
episode's start.
- pyramid_stairs, inverted_stairs: tile distance ≥ stairs_platform/2 + n_steps·step_width (3.9 m by
  default), i.e. past the outermost riser: down all steps, or up all steps;
- boxes: tile distance ≥ the obstacle field's outer edge, n_cells·box_footprint/2 (3.825 m by default);
- gaps: tile distance ≥ gap_platform/2 + gap width (of that level) + 0.3 m, and the base higher than
  gap_depth + termination.min_base_height (on the far rim, not down in the gap);
- plane: start distance ≥ `plane_distance` (default: the stairs' extent, 3.9 m).
With a 0.5 m/s command the stairs' 3.9 m take ~8 s; the default 20 s episode leaves time to spare.

Metrics (per terrain type and level, and overall)
-------------------------------------------------
success_rate, fall_rate (share of episodes ending in a failure termination), mean_reward (env reward per
control step, the training reward incl. all terms), mean_return (per episode), mean_vel_error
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
- action_smoothness: mean Σ_j (a_t − a_{t−1})² per step (the action-rate term, first step excluded).
Metrics other than success/fall/reward are taken over the steps where the env is alive after the step.

Mean level (Table IV) and the curriculum probe
----------------------------------------------
`training_mean_level`: the paper's Mean Level, the curriculum level reached in training, read from the
run's TensorBoard logs (curves.training_mean_level: the mean of terrain/level over the last 20 logged
iterations up to the checkpoint's iteration, and per type). Only a checkpoint with its run folder has
one (`--checkpoint RUN_DIR`, a file in RUN_DIR/checkpoints/, or `--run RUN_DIR`); null otherwise.

`curriculum_probe_level`: the eval's own probe, not Table IV's number. The policy's own config unchanged
(curriculum on, training commands, training terrain proportions), `curriculum_envs` envs starting at
uniformly random levels, run for `curriculum_episodes` episode lengths; the mean level (and per type)
at the end. A few episodes mostly move envs by a level or two, so it reports the starting spread
(mean ≈ (rows − 1)/2) shifted by how the policy fares there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prior_common.config import config_from_dict
from prior_common.config.presets import deep_merge
from prior_common.config.schema import PriorConfig

EVAL_TERRAINS = ("pyramid_stairs", "inverted_stairs", "boxes", "plane", "gaps")
PAPER_TERRAINS = ("pyramid_stairs", "inverted_stairs", "boxes", "plane")
PAPER_COLUMNS = {"pyramid_stairs": "Pyramid Stairs", "inverted_stairs": "Inverted Stairs", "boxes": "Boxes",
                 "plane": "Plane", "gaps": "Gaps"}
GAP_RIM_MARGIN = 0.3  # m past the gap's far rim
MIN_SWING_STEPS = 3
MIN_COT_PATH = 0.5  # m per episode
GRAVITY = 9.81

PolicyFn = Callable[[dict], Any]
PolicyFactory = Callable[[int], PolicyFn]


@dataclass
class EvalSettings:
    terrains: tuple[str, ...] = EVAL_TERRAINS
    level: int | None = None  # fixed level; None: the middle row (rows // 2)
    top_level: bool = True  # also evaluate at the top level (rows - 1)
    episodes: int = 10  # per terrain type and level
    command: tuple[float, float, float] = (0.5, 0.0, 0.0)  # vx, vy (m/s), wz (rad/s), base frame
    seconds: float = 20.0  # episode length
    seed: int = 0
    noise: bool = True  # domain randomisation + sensor noise as in training
    plane_distance: float | None = None  # m; None: the stairs' extent
    curriculum_episodes: float = 3.0  # episode lengths of the curriculum probe; 0: skip it
    curriculum_envs: int = 32
    num_threads: int | None = None  # MuJoCo threads; None: the config's
    torch_threads: int | None = 1  # for the policy's forward pass (a small MLP/CNN; None: torch's default)

    def __post_init__(self):
        self.terrains = tuple(self.terrains)
        self.command = tuple(float(c) for c in self.command)  # type: ignore[assignment]
        unknown = sorted(set(self.terrains) - set(EVAL_TERRAINS))
        if unknown or not self.terrains:
            raise ValueError(f"unknown terrain type(s) {unknown}; known: {', '.join(EVAL_TERRAINS)}")
        if len(self.command) != 3:
            raise ValueError(f"command must be (vx, vy, wz), got {self.command}")
        if self.episodes < 1 or self.seconds <= 0:
            raise ValueError("episodes must be >= 1 and seconds > 0")


# ---- success rule ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SuccessRule:
    kind: str
    distance: float  # m
    measure: str  # "tile": Chebyshev distance from the tile centre; "start": distance from the start
    min_base_z: float = -math.inf  # world z the base must exceed when it reaches the distance


def stairs_extent(tcfg) -> float:
    return tcfg.stairs_platform / 2 + tcfg.stair_steps * tcfg.step_width


def success_rule(kind: str, tcfg, difficulty: float, plane_distance: float | None = None,
                 min_base_height: float = 0.3) -> SuccessRule:
    """The far region of a tile of this kind and difficulty (see the module docstring)."""
    if kind in ("pyramid_stairs", "inverted_stairs"):
        return SuccessRule(kind, stairs_extent(tcfg), "tile")
    if kind == "boxes":
        return SuccessRule(kind, len(tcfg.box_cell_centres) * tcfg.box_footprint / 2, "tile")
    if kind == "gaps":
        width = tcfg.gap_width[0] + (tcfg.gap_width[1] - tcfg.gap_width[0]) * difficulty
        return SuccessRule(kind, tcfg.gap_platform / 2 + width + GAP_RIM_MARGIN, "tile",
                           min_base_z=tcfg.gap_depth + min_base_height)
    if kind == "plane":
        return SuccessRule(kind, stairs_extent(tcfg) if plane_distance is None else float(plane_distance), "start")
    raise ValueError(f"no success rule for terrain type {kind!r}")


# ---- scripted controllers -------------------------------------------------------------------------

def standing_policy(obs: dict) -> np.ndarray:
    """The PD standing pose: zero actions (targets = the default joint positions)."""
    return np.zeros((np.asarray(obs["proprio"]).shape[0], 12), dtype=np.float32)


# ---- env construction -----------------------------------------------------------------------------

def _noise_off() -> dict:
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
                     "min_speed": 0.0, "resample_s": float(seconds) + 1.0},
    }
    if not noise:
        over = deep_merge(over, _noise_off())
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


# ---- the episode loop -----------------------------------------------------------------------------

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
    robot_mass: float
    dt: float
    extra: dict = field(default_factory=dict)

    @property
    def success(self) -> np.ndarray:
        return self.reached & ~self.fell

    def summary(self, mask: np.ndarray | None = None) -> dict[str, Any]:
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
        return {
            "episodes": n,
            "success_rate": float(self.success[m].mean()),
            "fall_rate": float(self.fell[m].mean()),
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
        }


def _rules_for(env, plane_distance):
    t = env.cfg.env.termination
    rules = {}
    for row, col in {(int(r), int(c)) for r, c in env.tile}:
        rules[(row, col)] = success_rule(env.grid.kinds[col], env.cfg.terrain, env.grid.difficulty(row),
                                         plane_distance, t.min_base_height)
    return rules


def evaluate(env, policy_fn: PolicyFn, steps: int | None = None, plane_distance: float | None = None) -> EpisodeRecords:
    """Run the first episode of every env of a reset LocomotionEnv to its end (at most `steps` control
    steps, default the episode length) with `policy_fn(obs) -> actions (N, 12)`; success rules from each
    env's tile. The env is usually made by make_tile_env; any LocomotionEnv works."""
    from prior_common.env import observations as O
    from prior_common.terrain.geometry import heights_from_boxes

    n, dt = env.num_envs, env.dt
    steps = env.max_episode_length if steps is None else int(steps)
    obs = env.get_observations() or env.reset()
    rules = _rules_for(env, plane_distance)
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
    start = time.perf_counter()
    for t in range(steps):
        if not active.any():
            break
        actions = np.asarray(policy_fn(obs), dtype=np.float32).reshape(n, 12)
        a = np.clip(np.nan_to_num(actions.astype(np.float64)), -clip, clip)
        obs, reward, terminated, truncated, _ = env.step(actions)
        done = terminated | truncated
        act = active.copy()
        rec.steps[act] += 1
        rec.reward[act] += reward[act]
        rec.fell[act & terminated] = True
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


# ---- the curriculum probe -------------------------------------------------------------------------

def curriculum_probe(cfg: PriorConfig, policy_factory: PolicyFactory, settings: EvalSettings) -> dict[str, Any]:
    """Mean terrain level after a short run under the policy's own curriculum from uniform start levels
    (see the module docstring: not the training's mean level)."""
    from prior_common.env import LocomotionEnv

    over: dict = {"env": {"curriculum": True}}
    if not settings.noise:
        over = deep_merge(over, _noise_off())
    ccfg = config_from_dict(deep_merge(cfg.model_dump(mode="json"), over), f"curriculum eval of {cfg.name}")
    n = settings.curriculum_envs
    env = LocomotionEnv(ccfg, num_envs=n, num_threads=settings.num_threads, seed=settings.seed)
    rng = np.random.default_rng(settings.seed)
    env.curriculum.levels[:] = rng.integers(0, env.grid.rows, size=n)
    obs = env.reset()
    policy = policy_factory(n)
    mark_done = getattr(policy, "mark_done", None)
    steps = int(round(settings.curriculum_episodes * env.max_episode_length))
    ended = 0
    reward_sum = 0.0
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(np.asarray(policy(obs), dtype=np.float32))
        done = terminated | truncated
        ended += int(done.sum())
        reward_sum += float(reward.mean())
        if callable(mark_done):
            mark_done(done)
    return {"mean_level": env.curriculum.mean_level(), "per_type": env.curriculum.mean_level_per_type(),
            "episodes_ended": ended, "steps": steps, "envs": n, "start_levels": "uniform",
            "mean_reward": reward_sum / max(steps, 1)}


@contextmanager
def torch_threads(n: int | None):
    """torch intra-op threads set to n inside the block (None: unchanged), restored after."""
    if n is None:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---- the whole benchmark --------------------------------------------------------------------------

def evaluate_policy(cfg: PriorConfig, policy_factory: PolicyFactory, settings: EvalSettings | None = None,
                    log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fixed-tile episodes per terrain type at the fixed level and the top level, then the curriculum probe.

    policy_factory(num_envs) -> policy_fn (an InferencePolicy, or a scripted controller)."""
    s = settings or EvalSettings()
    rows = cfg.terrain.rows
    top = rows - 1
    level = rows // 2 if s.level is None else min(max(int(s.level), 0), top)
    levels = [level] + ([top] if s.top_level and top != level else [])
    tiles = [(k, lv) for k in s.terrains for lv in levels]
    start = time.perf_counter()
    env, kinds, lvls = make_tile_env(cfg, tiles, s.episodes, command=s.command, seconds=s.seconds, seed=s.seed,
                                     noise=s.noise, num_threads=s.num_threads)
    rec = evaluate(env, policy_factory(env.num_envs), plane_distance=s.plane_distance)
    rules = {k: asdict(success_rule(k, env.cfg.terrain, env.grid.difficulty(level), s.plane_distance,
                                    env.cfg.env.termination.min_base_height)) for k in s.terrains}
    del env
    if log:
        log(f"[eval] {rec.extra['env_steps']} env steps on {len(tiles)} tiles in {rec.extra['wall_s']:.1f} s")

    result: dict[str, Any] = {}
    for k in s.terrains:
        entry = rec.summary((kinds == k) & (lvls == level))
        entry["level"] = level
        top_summary = rec.summary((kinds == k) & (lvls == top)) if top in levels else entry
        entry["success_rate_top"] = top_summary["success_rate"]
        entry["fall_rate_top"] = top_summary["fall_rate"]
        entry["top_level"] = top
        if top != level and top in levels:
            entry["top"] = top_summary
        entry["rule"] = rules[k]
        result[k] = entry
    overall = rec.summary()
    cur = None
    if s.curriculum_episodes > 0:
        cur = curriculum_probe(cfg, policy_factory, s)
        for k, v in cur["per_type"].items():
            if k in result:
                result[k]["curriculum_probe_level"] = v
        if log:
            log(f"[eval] curriculum probe: mean level {cur['mean_level']:.3f} after {cur['steps']} steps")
    result["training_mean_level"] = None  # from a run's logs: evaluate_checkpoint
    result["training_level"] = None
    result["curriculum_probe_level"] = None if cur is None else cur["mean_level"]
    result["mean_reward"] = overall["mean_reward"]
    result["fall_rate"] = overall["fall_rate"]
    result["mean_vel_error"] = overall["mean_vel_error"]
    result["success_rate"] = overall["success_rate"]
    result["overall"] = overall
    result["curriculum_probe"] = cur
    settings_json = asdict(s)
    settings_json.update(levels=levels, rows=rows, seconds_per_episode=s.seconds,
                         wall_s=time.perf_counter() - start)
    result["settings"] = settings_json
    return jsonable(result)


def run_folder(checkpoint: str | None, path: Path) -> Path | None:
    """The run folder a checkpoint belongs to: the folder given, or the one above a file in checkpoints/;
    None for a shipped policy."""
    if checkpoint and Path(checkpoint).is_dir():
        return Path(checkpoint)
    return path.parent.parent if path.parent.name == "checkpoints" else None


def add_training_level(result: dict[str, Any], run: str | Path, until: int | None = None) -> dict[str, Any]:
    """`training_mean_level` (and per type, and `training_level` with the iterations read) from the run's logs."""
    from .curves import training_mean_level

    try:
        level = training_mean_level(run, until=until)
    except FileNotFoundError:  # a run folder without TensorBoard logs
        level = None
    result["training_mean_level"] = None if level is None else level["mean_level"]
    result["training_level"] = None if level is None else {**level, "run": str(run)}
    for k, v in (level or {}).get("per_type", {}).items():
        if isinstance(result.get(k), dict):
            result[k]["training_mean_level"] = v
    return result


def evaluate_checkpoint(checkpoint: str | None, settings: EvalSettings | None = None, *,
                        cfg: PriorConfig | None = None, overrides: dict | None = None, run: str | Path | None = None,
                        log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The benchmark of a checkpoint (shipped policy name, file or run folder; None: the shipped default).
    The env comes from the checkpoint's own config (with `overrides` merged over it) unless `cfg` is given.
    The training mean level comes from `run`'s logs, by default the checkpoint's own run folder."""
    from services.learner.serving.policy import make_inference_policy
    from services.learner.serving.shipped import DEFAULT_POLICY, load_policy, resolve_checkpoint, shipped_policies

    try:
        path = resolve_checkpoint(checkpoint)
    except FileNotFoundError as err:
        if checkpoint is None:
            raise FileNotFoundError(
                f"no policy is shipped yet (prior_common/policies/{DEFAULT_POLICY}.pt is missing; shipped: "
                f"{', '.join(shipped_policies()) or 'none'}): pass --checkpoint RUN_DIR|FILE, or --controller "
                "standing for the scripted PD standing pose") from None
        raise err
    loaded = load_policy(str(path))
    if cfg is None:
        if not loaded.config:
            raise ValueError(f"{path} carries no config to build the env from: pass --preset")
        cfg = config_from_dict(deep_merge(loaded.config, overrides or {}), str(path))
    actor = loaded.actor
    settings = settings or EvalSettings()
    with torch_threads(settings.torch_threads):
        symmetric = cfg.learner.symmetric_inference  # the checkpoint's own, or as --set / --preset give it
        result = evaluate_policy(cfg, lambda n: make_inference_policy(actor, n, "cpu", symmetric=symmetric),
                                 settings, log=log)
    result["checkpoint"] = {"path": str(path), "iteration": loaded.iteration, "preset": loaded.preset,
                            "symmetric_inference": symmetric}
    run = run or run_folder(checkpoint, path)
    return add_training_level(result, run, until=loaded.iteration) if run is not None else result


# ---- output ---------------------------------------------------------------------------------------

def jsonable(value):
    """NaN/inf → None, numpy scalars → Python, tuples → lists (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    return value


def _f(value, digits=3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [list(header)] + [[_f(c) if not isinstance(c, str) else c for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in cells[1:]])


PAPER_HEADER = ["Mean Level", "Pyramid Stairs", "Inverted Stairs", "Boxes", "Plane", "Mean Reward"]
EXTRA_HEADER = ["Gaps", "Fall rate", "Vel err (m/s)", "Joint RMSE (rad)", "Slip (m/s)", "Clearance (m)", "CoT",
                "Action rate", "Curriculum probe level"]


def paper_row(result: dict) -> list:
    """Table IV's columns (Mean Level from the training logs, success rates at the fixed level) and the extra
    ones, for one result."""
    o = result.get("overall", {})
    succ = lambda k: result[k]["success_rate"] if k in result else None  # noqa: E731
    return [result.get("training_mean_level"), *(succ(k) for k in PAPER_TERRAINS), result.get("mean_reward"),
            succ("gaps"), result.get("fall_rate"), result.get("mean_vel_error"), o.get("joint_rmse"), o.get("foot_slip"),
            o.get("foot_clearance"), o.get("cost_of_transport"), o.get("action_smoothness"),
            result.get("curriculum_probe_level")]


def format_report(result: dict) -> str:
    s = result.get("settings", {})
    lines = []
    ck = result.get("checkpoint")
    if ck:
        lines.append(f"checkpoint {ck['path']} (iteration {ck['iteration']}, preset {ck['preset']})")
    lines.append(f"command {tuple(s.get('command', ()))}, {s.get('seconds')} s episodes, {s.get('episodes')} per tile, "
                 f"levels {s.get('levels')}, noise {'on' if s.get('noise') else 'off'}, seed {s.get('seed')}")
    lines.append("")
    lines.append(markdown_table(PAPER_HEADER + EXTRA_HEADER, [paper_row(result)]))
    lines.append("")
    header = ["Terrain", "Level", "Success", "Falls", "Reward/step", "Vel err", "Vel err 1 s", "Progress (m)", "Joint RMSE",
              "Slip", "Clearance", "CoT", "Action rate", "Training level", "Probe level"]
    rows = []
    for k in EVAL_TERRAINS:
        if k not in result:
            continue
        e = result[k]
        groups = [(e["level"], e)] + ([(e["top_level"], e["top"])] if "top" in e else [])
        for lv, g in groups:
            rows.append([k, str(lv), g["success_rate"], g["fall_rate"], g["mean_reward"], g["mean_vel_error"],
                         g.get("mean_vel_error_1s"), g["mean_progress"], g["joint_rmse"], g["foot_slip"], g["foot_clearance"],
                         g["cost_of_transport"], g["action_smoothness"], e.get("training_mean_level"),
                         e.get("curriculum_probe_level")])
    lines.append(markdown_table(header, rows))
    lines.append("")
    tl = result.get("training_level")
    if tl:
        lines.append(f"Mean Level: {tl['mean_level']:.3f}, training logs of {tl['run']}, mean of iterations "
                     f"{tl['first_iteration']}–{tl['iteration']} ({tl['iterations']} logged, window {tl['window']})")
    else:
        lines.append("Mean Level: – (no run logs: pass --checkpoint RUN_DIR or --run RUN_DIR)")
    cur = result.get("curriculum_probe")
    if cur:
        lines.append(f"curriculum probe (not the Mean Level): mean level {cur['mean_level']:.3f} after {cur['steps']} "
                     f"steps from uniform start levels ({cur['envs']} envs, {cur['episodes_ended']} episodes ended)")
    return "\n".join(lines)
