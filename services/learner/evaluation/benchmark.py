"""The evaluation benchmark behind `prior eval`: a policy in the batched LocomotionEnv, per terrain type.

Its parts, each with its definitions in its docstring:
- tile_env.py  the policy's own env with every env pinned on one (terrain type, level) tile
- success.py   traversal success: the far region of each tile
- rollout.py   the first episode of every env, and the metrics summed over it
- report.py    strict JSON and the plain report
This module runs them: fixed-tile episodes per terrain type at a fixed level and at the top level,
the curriculum probe, and the training's Mean Level from the run's logs.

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

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prior_common.config import config_from_dict
from prior_common.config.presets import deep_merge
from prior_common.config.schema import PriorConfig

from .report import jsonable
from .rollout import PolicyFactory, evaluate
from .success import EVAL_TERRAINS, success_rule
from .tile_env import make_tile_env, noise_off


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
    by_outcome: bool = False  # reward per term for the episodes that succeeded, fell and stalled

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



# ---- the curriculum probe -------------------------------------------------------------------------

def curriculum_probe(cfg: PriorConfig, policy_factory: PolicyFactory, settings: EvalSettings) -> dict[str, Any]:
    """Mean terrain level after a short run under the policy's own curriculum from uniform start levels
    (see the module docstring: not the training's mean level)."""
    from prior_common.env import LocomotionEnv

    over: dict = {"env": {"curriculum": True}}
    if not settings.noise:
        over = deep_merge(over, noise_off())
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
        entry = rec.summary((kinds == k) & (lvls == level), by_outcome=s.by_outcome)
        entry["level"] = level
        top_summary = rec.summary((kinds == k) & (lvls == top), by_outcome=s.by_outcome) if top in levels else entry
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

