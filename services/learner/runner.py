"""PRIOR's training loop, owned by the learner rather than rsl-rl's OnPolicyRunner, because the remote
env is elastic (envs/base.py ElasticVecEnv): sim servers join and leave, so num_envs may change between iterations and columns
may die during a rollout.

Per iteration:
 1. env.sync_membership(); if num_envs changed (or the last rollout lost columns), rebuild the
    rollout storage and the per-env histories/GRU state and call env.reset();
 2. collect num_steps_per_env steps (InferencePolicy samples, PriorPPO records);
 3. drop the columns whose env.valid_mask is False, compute GAE, run the PPO + estimator update;
 4. progress line, TensorBoard scalars, `on_iteration(stats)`, checkpoint every save_interval.

Two modes (`learn`): in turn (collect, update, collect, ...), or with learner.overlap the next rollout
is collected on a background thread while the update runs, acting with the weights from before that
update (one iteration of policy lag; overlap.py). A membership change drains the overlap: the rollout
in hand is updated on alone, then steps 1-2 run in turn again.

`on_estimates(env_ids, height_scan_hat)` is called during collection (at most every
`estimates_interval_s`) with numpy arrays: env_ids (n,) int64, height_scan_hat (n, 187) float32,
for the envs in `estimate_env_ids` (learner-side indices, settable at any time). An on_estimates
with an `env_ids()` method (services/learner/serving/status_publisher.py: EstimatesPublisher) picks the envs
itself at every call and gets `(env_ids, height_scan_hat or None, velocity_hat (n, 3) float32)`.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import defaultdict, deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig

from services.learner.models.actor_critic import (PriorCritic, build_actor, first_layer_input_norms,
                                                   rescale_height_scan_inputs)
from services.learner.serving.checkpoint import CHECKPOINT_FORMAT, LATEST, atomic_save, load_checkpoint
from services.learner.models.obs_layout import ObsDims
from services.learner.serving.policy import InferencePolicy, make_inference_policy
from services.learner.algorithms.distillation import PriorDistillation, load_teacher
from services.learner.algorithms.ppo import PriorPPO
from services.learner.algorithms.storage import TEACHER_ACTIONS, PriorRolloutStorage
from services.learner.envs.base import ElasticVecEnv
from services.learner.overlap import LaggedActing
from services.learner.precision import with_resolved_precision
from services.learner.threads import torch_threads, update_threads

IterationCallback = Callable[[dict[str, Any]], None]
EstimatesCallback = Callable[[np.ndarray, np.ndarray], None]


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class RolloutLog:
    """Mean over a rollout of every scalar in extras["log"] (NaN/None entries skipped). Keys lose
    rsl-rl's leading "/" ("/reward/feet_slide" -> "reward/feet_slide")."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = defaultdict(float)
        self.counts: dict[str, int] = defaultdict(int)

    def add(self, log: Mapping[str, Any] | None) -> None:
        for name, value in (log or {}).items():
            if isinstance(value, torch.Tensor):
                value = value.float().mean().item()
            try:
                value = float(value)
            except (TypeError, ValueError):
                continue
            if math.isfinite(value):
                name = name.lstrip("/")
                self.sums[name] += value
                self.counts[name] += 1

    def means(self) -> dict[str, float]:
        return {name: self.sums[name] / self.counts[name] for name in self.sums}


@dataclass
class Rollout:
    """A collected rollout, its returns computed, waiting for its update."""

    storage: PriorRolloutStorage
    num_envs: int  # the envs it stepped
    samples: int  # env steps kept for the update (dead columns left out)
    env_log: dict[str, float]
    mean_step_reward: float
    seconds: float
    lagged: bool  # collected beside the update before it, with the weights from before that update


class LearnerRunner:
    """Train PRIOR on an rsl-rl VecEnv (LocalVecEnv in-process or RemoteVecEnv over Zenoh).

    runner = LearnerRunner(env, cfg.learner, out_dir="runs/x", config_json=cfg.model_dump_json(),
                           on_iteration=publish_status, on_estimates=publish_estimates)
    runner.load(find_checkpoint("runs/x"))   # optional: resume
    runner.learn()                            # until cfg.max_iterations, or learn(k) for k more
    """

    def __init__(self, env: ElasticVecEnv, cfg: LearnerConfig, out_dir: str | Path | None = None, *,
                 config_json: str | None = None, on_iteration: IterationCallback | None = None,
                 on_estimates: EstimatesCallback | None = None, estimate_env_ids: Iterable[int] = (0,),
                 estimates_interval_s: float = 0.1, print_progress: bool = True,
                 wait_for_envs_s: float = 0.5) -> None:
        self.env = env
        self.cfg = cfg
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.config_json = config_json or "{}"
        self.on_iteration = on_iteration
        self.on_estimates = on_estimates
        self.estimate_env_ids = list(estimate_env_ids)
        self.estimates_interval_s = estimates_interval_s
        self.print_progress = print_progress
        self.wait_for_envs_s = wait_for_envs_s
        self.device = resolve_device(cfg.device)
        self.cfg = cfg = with_resolved_precision(cfg, self.device, log=print if print_progress else None)
        self._update_threads = update_threads(cfg)
        if cfg.num_threads:
            torch.set_num_threads(cfg.num_threads)
        torch.manual_seed(cfg.seed if cfg.seed is not None else 1)

        self._wait_for_envs()
        obs = env.get_observations()
        self.dims = ObsDims.from_observations(obs, cfg.use_depth, int(env.num_actions))
        self.actor = build_actor(self.dims, cfg).to(self.device)
        self.critic = PriorCritic(self.dims, cfg).to(self.device)
        self.num_envs = int(env.num_envs)
        self._playing = False  # play(): deterministic acting only
        self.alg = self._algorithm(self._storage(self.num_envs), self._inference_policy(self.num_envs))
        # learner.overlap: the acting side, on a lagged copy of the weights, with a storage pair (overlap.py)
        self._lagged = LaggedActing(self.alg) if cfg.overlap else None
        self._rebuild_lagged()
        self.iteration = 0
        self._stop_at = cfg.max_iterations  # the progress line's "it k/stop"; learn() sets it
        self._obs = obs
        # the last rollout lost columns or was cut short: rebuild and reset before the next. At the start too when
        # the episodes are staggered: the env was built with every episode starting at once
        self._buffers_stale = cfg.stagger_episodes
        self._writer: Any = None
        self._last_estimates_time = 0.0
        self._callback_errors: set[str] = set()
        self._episode_returns: deque[float] = deque(maxlen=100)  # the last 100 finished episodes
        self._episode_lengths: deque[float] = deque(maxlen=100)
        self._reset_episode_tracking()

    # ---- public API ----------------------------------------------------------------------------
    @property
    def acting(self) -> PriorPPO | PriorDistillation:
        """What collects rollouts: the algorithm itself, or with learner.overlap its lagged view (overlap.py)."""
        return self.alg if self._lagged is None or self._playing else self._lagged.view

    @property
    def policy(self) -> InferencePolicy:
        """The policy that acts in rollouts (and play)."""
        return self.acting.policy

    def learn(self, num_iterations: int | None = None) -> None:
        """Run `num_iterations` more iterations (default: until cfg.max_iterations in total)."""
        stop = self.cfg.max_iterations if num_iterations is None else self.iteration + num_iterations
        self._stop_at = stop
        self.alg.train_mode()
        if self._lagged is None:
            self._learn_in_turn(stop)  # collect, update, collect, update, ...
        else:
            self._learn_overlapped(stop)  # update on rollout k while rollout k + 1 is collected
        if self._writer is not None:
            self._writer.flush()

    def _learn_in_turn(self, stop: int) -> None:
        while self.iteration < stop:
            if self._sync_membership():
                self._obs = self._reset_env()
            self._obs, stats = self._iteration(self._obs)
            if stats is not None:
                self._end_iteration(stats, stop)

    def _learn_overlapped(self, stop: int) -> None:
        """learner.overlap: the collector thread collects rollout k + 1 with the weights from before
        update k while update k runs. Before a rollout that would start beside an update the membership
        is synced; a change (or lost columns) drains: update k runs alone, then the buffers are rebuilt
        and rollout k + 1 is collected in the foreground, with the current weights."""
        assert self._lagged is not None
        lagged = self._lagged
        rollout: Rollout | None = None  # collected, not updated on yet
        changed: bool | None = None  # the membership sync for the next rollout, once it ran
        pending: Future[Rollout] | None = None
        try:
            while self.iteration < stop:
                start = time.perf_counter()
                if rollout is None:  # the first rollout, or the one after a drain: in the foreground
                    if self._sync_membership(changed):
                        self._obs = self._reset_env()
                    rollout = self._collect(lagged.begin(), self.iteration)
                changed = self._membership_changed() if self.iteration + 1 < stop else None
                if changed is False:  # the next rollout beside this update
                    pending = lagged.submit(self._collect, lagged.begin(), self.iteration + 1, True)
                losses, update_s = self._update(rollout)
                waited = time.perf_counter()
                following = pending.result() if pending is not None else None  # re-raises the collector's error
                pending = None
                done = time.perf_counter()
                if losses is not None:
                    self._end_iteration(self._iteration_stats(rollout, losses, update_s, done - start,
                                                              wait_s=done - waited), stop)
                rollout = following
        except BaseException:
            lagged.stop(pending)
            self._buffers_stale = True  # a rollout may have been cut short: rebuild and reset before the next
            raise

    def play(self, seconds: float | None = None, report_every_s: float = 5.0, speed: float = 1.0) -> dict[str, Any]:
        """Step the env with the policy's mean action, without learning, for `seconds` (None: until
        interrupted), at `speed` × real time (the env's `step_dt`; 0: as fast as it goes), so a viewer
        shows natural motion. Estimates and status are published as in training; the status's
        iteration stays at the loaded checkpoint's. Returns the last report."""
        self.alg.policy.actor.eval()
        self._playing = True
        self.alg.policy = self._inference_policy(self.num_envs)
        deadline = None if seconds is None else time.monotonic() + seconds
        obs, env_log, steps = self._obs, RolloutLog(), 0
        start = last = paced_start = time.perf_counter()
        paced_steps = 0
        stats: dict[str, Any] = {}
        while deadline is None or time.monotonic() < deadline:
            if self._sync_membership():
                obs = self._reset_env()
            with torch.no_grad():
                actions = self.policy.act(obs)
                obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                self.policy.mark_done(dones)
            self._track_episodes(rewards, dones)
            env_log.add(extras.get("log"))
            self._publish_estimates()
            steps += 1
            step_dt = float(self.env.step_dt)
            if speed > 0 and step_dt > 0:
                paced_steps += 1
                ahead = paced_start + paced_steps * step_dt / speed - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
                elif ahead < -1.0:  # fell behind by a second (a slow step): pace from here, do not race
                    paced_start, paced_steps = time.perf_counter(), 0
            now = time.perf_counter()
            if now - last >= report_every_s or (deadline is not None and time.monotonic() >= deadline):
                env_means = env_log.means()
                stats = {
                    "mode": "play", "iteration": self.iteration, "num_envs": self.num_envs,
                    "steps_per_s": steps * self.num_envs / max(now - last, 1e-9),
                    **self._episode_stats(env_means),
                    "episodes": len(self._episode_lengths), "seconds": now - start,
                }
                if self.print_progress:
                    print(f"[play] {now - start:7.1f} s | {self.num_envs} envs | {stats['steps_per_s']:7.0f} steps/s "
                          f"| episode return {stats['mean_reward']:8.3f} | length {stats['mean_episode_length']:6.1f} "
                          f"| terrain {stats['terrain_level']:5.2f}", flush=True)
                if self.on_iteration is not None:
                    self._call("on_iteration", self.on_iteration, stats)
                env_log, steps, last = RolloutLog(), 0, now
        self._obs = obs
        return stats

    def save(self, path: str | Path | None = None) -> Path:
        """Atomic checkpoint; by default <out_dir>/checkpoints/model_<iteration>.pt and latest.pt."""
        ckpt = self.alg.save()
        ckpt.update(format=CHECKPOINT_FORMAT, iteration=self.iteration, learning_rate=float(self.alg.learning_rate),
                    learner_config=self.cfg.model_dump_json(), config=self.config_json,
                    obs_dims=self.dims.to_json(), torch_rng_state=torch.get_rng_state())
        levels = self.env.terrain_levels() if hasattr(self.env, "terrain_levels") else None
        if levels is not None:  # an in-process env's curriculum (sim servers keep their own across learner restarts)
            ckpt["terrain_levels"] = levels
        if path is not None:
            return atomic_save(ckpt, path)
        assert self.out_dir is not None, "no out_dir: pass a path"
        folder = self.out_dir / "checkpoints"
        written = atomic_save(ckpt, folder / f"model_{self.iteration:06d}.pt")
        atomic_save(ckpt, folder / LATEST)
        config_file = self.out_dir / "config.json"
        if not config_file.exists():
            config_file.write_text(json.dumps({"learner": json.loads(ckpt["learner_config"]),
                                               "config": json.loads(self.config_json)}, indent=2))
        return written

    def load_weights(self, path: str | Path, std: float | None = None, ckpt: dict | None = None) -> None:
        """Actor and critic weights of another run (the stage before, a shipped policy): iteration 0 and a
        fresh optimiser, starting at the lower of this run's learning rate and the checkpoint's. A trained
        policy sits where its adaptive schedule left the rate: a fresh Adam at the config's 1e-3 moves every
        weight by ~1e-3 at once and throws it off in one update (KL 11.8 and episodes 680 → 67 steps,
        measured from the shipped flat-blind); the schedule raises the rate again while the KL stays low.
        `std`: the action noise to start from instead of the checkpoint's; `ckpt`: the loaded checkpoint."""
        ckpt = ckpt if ckpt is not None else load_checkpoint(path, map_location=self.device)
        if ObsDims.from_json(ckpt["obs_dims"]) != self.dims:
            raise ValueError(f"{path} was trained on {ckpt['obs_dims']}, this env gives {self.dims.to_json()}")
        ckpt = self._at_this_height_scan_scale(ckpt)
        self.actor.load_state_dict(ckpt["actor_state_dict"])
        self.critic.load_state_dict(ckpt["critic_state_dict"])
        if ckpt.get("learning_rate") is not None:
            self.alg.learning_rate = min(self.alg.learning_rate, float(ckpt["learning_rate"]))
            for group in self.alg.optimizer.param_groups:
                group["lr"] = self.alg.learning_rate
        if std is not None:
            with torch.no_grad():
                self.actor.distribution.std_param.fill_(std)  # type: ignore[union-attr]

    def _resumed_learning_rate(self, ckpt: dict) -> float:
        """The saved rate (where PPO's adaptive schedule left it), unless the configured rate differs from the
        one the checkpoint was trained under: then the user changed it for this resumption and it wins."""
        def configured(learner_cfg: dict) -> float | None:
            return (learner_cfg.get("distillation", {}) if self.cfg.algorithm == "distillation"
                    else learner_cfg).get("learning_rate")
        now = configured(self.cfg.model_dump())
        if now != configured(json.loads(ckpt["learner_config"])):
            print(f"[learner] learning rate {now:g} from the config (the checkpoint ran at "
                  f"{float(ckpt['learning_rate']):g})", flush=True)
            return float(now)
        return float(ckpt["learning_rate"])

    def _at_this_height_scan_scale(self, ckpt: dict) -> dict:
        """The checkpoint with its actor's and critic's height-scan inputs rescaled where it read the scan at
        another learner.height_scan_scale: the same function under this run's scale."""
        trained_scale = json.loads(ckpt["learner_config"]).get("height_scan_scale", 1.0)
        return {**ckpt, **{key: rescale_height_scan_inputs(model, ckpt[key], trained_scale)
                           for model, key in ((self.actor, "actor_state_dict"), (self.critic, "critic_state_dict"))}}

    def load(self, path: str | Path) -> int:
        """Restore models, optimiser, learning rate, RNG, the iteration count and (an in-process env's)
        terrain curriculum levels; returns the iteration."""
        ckpt = load_checkpoint(path, map_location=self.device)
        if ObsDims.from_json(ckpt["obs_dims"]) != self.dims:
            raise ValueError(f"checkpoint was trained on {ckpt['obs_dims']}, this env gives {self.dims.to_json()}")
        # a checkpoint kept in the repository may leave out the optimiser's state (Adam's moments are twice the
        # weights): the run goes on with a fresh optimiser at the saved learning rate
        has_optimizer = "optimizer_state_dict" in ckpt
        if not has_optimizer:
            print(f"[learner] {path}: no optimiser state saved, resuming with a fresh optimiser", flush=True)
        self.alg.load(self._at_this_height_scan_scale(ckpt), {"actor": True, "critic": True, "optimizer": has_optimizer,
                                                              "iteration": True}, strict=True)
        self.alg.learning_rate = self._resumed_learning_rate(ckpt)
        for group in self.alg.optimizer.param_groups:
            group["lr"] = self.alg.learning_rate
        torch.set_rng_state(ckpt["torch_rng_state"].cpu())
        self.iteration = int(ckpt["iteration"])
        if ckpt.get("terrain_levels") and hasattr(self.env, "restore_terrain_levels"):
            if self.env.restore_terrain_levels(ckpt["terrain_levels"]):
                self._buffers_stale = True  # the envs go to their saved tiles: reset them before the next rollout
        return self.iteration

    # ---- one iteration ---------------------------------------------------------------------------
    def _iteration(self, obs: TensorDict) -> tuple[TensorDict, dict[str, Any] | None]:
        """One iteration in turn: collect, then update (learner.overlap off; `prior bench learner`).
        Stats None: the rollout lost every env and was not learned from (the iteration is collected again)."""
        self._obs = obs
        start = time.perf_counter()
        rollout = self._collect(self.alg, self.iteration)
        losses, update_s = self._update(rollout)
        if losses is None:
            return self._obs, None
        return self._obs, self._iteration_stats(rollout, losses, update_s, time.perf_counter() - start)

    def _collect(self, acting: PriorPPO | PriorDistillation, iteration: int, lagged: bool = False) -> Rollout:
        """num_steps_per_env steps with `acting` (self.alg, or the lagged view) into its storage, from
        self._obs on; dead columns dropped, returns computed. With learner.overlap this runs on the
        collector thread: it touches only `acting`, the env, self._obs and the episode and estimate
        bookkeeping, which the runner's thread leaves alone until it has the result."""
        start = time.perf_counter()
        env_log = RolloutLog()
        step_reward_sum = 0.0
        env_device = self.env.device
        if isinstance(acting, PriorDistillation):
            acting.iteration = iteration  # the teacher acts during its first iterations
        obs = self._obs
        with torch.no_grad():
            for _ in range(self.cfg.num_steps_per_env):
                if self._lagged is not None:
                    self._lagged.check_cancelled()
                actions = acting.act(obs)
                obs, rewards, dones, extras = self.env.step(actions.to(env_device))
                acting.process_env_step(obs, rewards, dones, extras)
                step_reward_sum += float(rewards.float().mean())
                self._track_episodes(rewards, dones)
                env_log.add(extras.get("log"))
                self._publish_estimates()
            self._obs = last_obs = obs
            valid = self.env.valid_mask
            if not bool(valid.all()):
                columns = valid.bool().nonzero().squeeze(-1).cpu()
                acting.storage.keep_columns(columns)
                last_obs = obs[columns.to(obs.device)]
                self._buffers_stale = True
            if acting.storage.num_envs:
                acting.compute_returns(last_obs)
        return Rollout(acting.storage, self.num_envs, acting.storage.num_envs * self.cfg.num_steps_per_env,
                       env_log.means(), step_reward_sum / self.cfg.num_steps_per_env, time.perf_counter() - start,
                       lagged)

    def _update(self, rollout: Rollout) -> tuple[dict[str, float] | None, float]:
        """The PPO (or distillation) update of the live weights on `rollout`; returns (losses, seconds).
        A rollout that lost every env (all its sim servers failed in it) has nothing to learn from: no
        update, losses None, the iteration count unchanged (the buffers are rebuilt before the next)."""
        if rollout.samples == 0:
            print("[learner] the rollout lost every env (its sim servers failed): no update; collecting again",
                  flush=True)
            return None, 0.0
        start = time.perf_counter()
        self.alg.storage = rollout.storage
        if isinstance(self.alg, PriorDistillation):
            self.alg.iteration = self.iteration
        with torch_threads(self._update_threads):
            losses = self.alg.update()
        self.iteration += 1
        return losses, time.perf_counter() - start

    def _iteration_stats(self, rollout: Rollout, losses: dict[str, float], update_s: float, iteration_s: float,
                         wait_s: float = 0.0) -> dict[str, Any]:
        """iteration_s: wall time of the iteration (collection + update in turn; with overlap, from the
        end of the last one, its update beside the next collection); wait_s: the part of it spent
        waiting for that collection once the update was done."""
        return {
            "iteration": self.iteration,
            "num_envs": rollout.num_envs,
            "samples": rollout.samples,
            "steps_per_s": rollout.samples / max(iteration_s, 1e-9),
            "collection_s": rollout.seconds,
            "update_s": update_s,
            "iteration_s": iteration_s,
            "wait_s": wait_s,
            "lagged": rollout.lagged,
            "mean_step_reward": rollout.mean_step_reward,
            **self._episode_stats(rollout.env_log),
            "losses": losses,
        }

    def _end_iteration(self, stats: dict[str, Any], stop: int) -> None:
        self._report(stats)
        if self.out_dir is not None and (self.iteration % self.cfg.save_interval == 0 or self.iteration == stop):
            self.save()

    def _episode_stats(self, env_means: dict[str, float]) -> dict[str, Any]:
        """Means over the last 100 finished episodes and the env's terrain levels (training and play)."""
        nan = float("nan")
        return {
            "mean_reward": float(np.mean(self._episode_returns)) if self._episode_returns else nan,
            "mean_episode_length": float(np.mean(self._episode_lengths)) if self._episode_lengths else nan,
            "terrain_level": env_means.get("terrain/level", nan),
            "terrain_levels": {k.removeprefix("terrain/level/"): v for k, v in env_means.items()
                               if k.startswith("terrain/level/")},
            "env_log": env_means,
        }

    # ---- membership ------------------------------------------------------------------------------
    def _wait_for_envs(self) -> None:
        announced = False
        while int(self.env.num_envs) == 0:
            if not announced:
                print("[learner] waiting for sim servers ...", flush=True)
                announced = True
            time.sleep(self.wait_for_envs_s)
            self.env.sync_membership()

    def _membership_changed(self) -> bool:
        """env.sync_membership(), once before every rollout; True when the buffers must be rebuilt first
        (servers joined or left, or the last rollout lost columns or was cut short)."""
        changed = bool(self.env.sync_membership())
        return changed or int(self.env.num_envs) != self.num_envs or self._buffers_stale

    def _sync_membership(self, changed: bool | None = None) -> bool:
        """Before a rollout: on a membership change (`changed`, when _membership_changed already ran for
        this rollout), rebuild the storage and the per-env histories/GRU state for the env's envs, waiting
        while it has none. True: rebuilt, env.reset() is due."""
        if not (self._membership_changed() if changed is None else changed):
            return False
        self._wait_for_envs()
        self.num_envs = int(self.env.num_envs)
        self.alg.storage, self.alg.policy = self._storage(self.num_envs), self._inference_policy(self.num_envs)
        self._rebuild_lagged()
        self._buffers_stale = False
        self._reset_episode_tracking()
        return True

    def _reset_env(self) -> TensorDict:
        obs = self.env.reset(stagger=self.cfg.stagger_episodes)
        if ObsDims.from_observations(obs, self.cfg.use_depth, self.dims.num_actions) != self.dims:
            raise ValueError("the env's observation sizes changed; servers with another config joined?")
        return obs

    def _algorithm(self, storage: PriorRolloutStorage, policy: InferencePolicy) -> PriorPPO | PriorDistillation:
        """PPO (PRIOR's single stage) or DAgger from a privileged teacher, as learner.algorithm says."""
        if self.cfg.algorithm == "distillation":
            teacher, teacher_cfg = load_teacher(self.cfg.distillation.teacher, self.dims, self.device)
            return PriorDistillation(self.actor, self.critic, teacher, storage, policy, self.cfg, self.device,
                                     symmetric_teacher=teacher_cfg.symmetric_inference)
        return PriorPPO(self.actor, self.critic, storage, policy, self.cfg, self.device)

    def _storage(self, num_envs: int) -> PriorRolloutStorage:
        labels = {TEACHER_ACTIONS: self.dims.num_actions} if self.cfg.algorithm == "distillation" else None
        return PriorRolloutStorage(num_envs, self.cfg.num_steps_per_env, self.dims,
                                   self.cfg.proprio_history_length, self.cfg.depth_history_length,
                                   self.actor.estimator.gru_dim, self.cfg.use_depth, device="cpu",
                                   extra_vectors=labels)

    def _rebuild_lagged(self) -> None:
        """learner.overlap: the collector's storage pair (the algorithm's storage and one more) and its
        policy on the lagged copy of the actor (rollouts sample from a plain InferencePolicy)."""
        if self._lagged is not None:
            policy = make_inference_policy(self._lagged.actor, self.num_envs, self.device, self.cfg.precision)
            self._lagged.rebuild((self.alg.storage, self._storage(self.num_envs)), policy)

    def _inference_policy(self, num_envs: int) -> InferencePolicy:
        # playing acts deterministically: mirror-averaged if the config says so (policy.py)
        return make_inference_policy(self.actor, num_envs, self.device, self.cfg.precision,
                                     symmetric=self._playing and self.cfg.symmetric_inference)

    # ---- bookkeeping and reporting ---------------------------------------------------------------
    def _reset_episode_tracking(self) -> None:
        self._current_return = torch.zeros(self.num_envs)
        self._current_length = torch.zeros(self.num_envs)

    def _track_episodes(self, rewards: torch.Tensor, dones: torch.Tensor) -> None:
        self._current_return += rewards.float().cpu().reshape(-1)
        self._current_length += 1
        done = dones.cpu().reshape(-1).bool()
        if bool(done.any()):
            self._episode_returns.extend(self._current_return[done].tolist())
            self._episode_lengths.extend(self._current_length[done].tolist())
            self._current_return[done] = 0.0
            self._current_length[done] = 0.0

    def _publish_estimates(self) -> None:
        if self.on_estimates is None:
            return
        now = time.monotonic()
        if now - self._last_estimates_time < self.estimates_interval_s:
            return
        self._last_estimates_time = now
        choose = getattr(self.on_estimates, "env_ids", None)
        try:
            wanted = choose() if callable(choose) else self.estimate_env_ids
        except Exception as error:  # as a failing callback: reported once, training goes on
            self._callback_failed("on_estimates.env_ids", error)
            return
        env_ids = [int(i) for i in wanted if 0 <= i < self.num_envs]
        if not env_ids:
            return
        height_scan_hat = self.policy.height_scan_estimate(env_ids)
        m_hat = None if height_scan_hat is None else height_scan_hat.float().cpu().numpy().astype(np.float32)
        if callable(choose):
            v_hat = self.policy.velocity_estimate(env_ids).float().cpu().numpy().astype(np.float32)
            self._call("on_estimates", self.on_estimates, np.asarray(env_ids, dtype=np.int64), m_hat, v_hat)
        elif m_hat is not None:
            self._call("on_estimates", self.on_estimates, np.asarray(env_ids, dtype=np.int64), m_hat)

    def _call(self, name: str, callback: Callable, *args: Any) -> None:
        try:
            callback(*args)
        except Exception as error:  # a publishing failure must not stop training
            self._callback_failed(name, error)

    def _callback_failed(self, name: str, error: Exception) -> None:
        if name not in self._callback_errors:
            self._callback_errors.add(name)
            print(f"[learner] {name} callback failed (reported once): {error!r}", file=sys.stderr, flush=True)

    def _report(self, stats: dict[str, Any]) -> None:
        losses = stats["losses"]
        if self.print_progress:
            print(f"[learner] it {stats['iteration']:>6d}/{self._stop_at} | {stats['num_envs']} envs "
                  f"| {stats['steps_per_s']:8.0f} steps/s | reward {stats['mean_reward']:8.3f} "
                  f"(per step {stats['mean_step_reward']:.4f}) | ep len {stats['mean_episode_length']:7.1f} "
                  f"| terrain {stats['terrain_level']:5.2f} | collect {stats['collection_s']:6.2f} s "
                  f"update {stats['update_s']:6.2f} s | est {losses.get('estimator/total', float('nan')):.4f} "
                  f"kl {losses.get('kl', float('nan')):.4f} lr {losses['learning_rate']:.1e} "
                  f"std {losses['action_std']:.3f}"
                  + (f" sym {losses['symmetry']:.4f}" if "symmetry" in losses else "")
                  + (f" bc {losses['behavior']:.4f} (rms {losses['action_error']:.3f})" if "behavior" in losses else ""),
                  flush=True)
        writer = self._tensorboard()
        if writer is not None:
            it = stats["iteration"]
            for name, value in stats["env_log"].items():
                writer.add_scalar(name, value, it)
            for name in ("surrogate", "value", "entropy", "symmetry", "behavior", "action_error"):
                if name in losses:
                    writer.add_scalar(f"loss/{name}", losses[name], it)
            for name, value in losses.items():
                if name.startswith("estimator/"):
                    writer.add_scalar(name, value, it)
            if "kl" in losses:  # PPO
                writer.add_scalar("policy/kl", losses["kl"], it)
            writer.add_scalar("policy/learning_rate", losses["learning_rate"], it)
            writer.add_scalar("policy/action_std", losses["action_std"], it)
            for name in ("mean_reward", "mean_episode_length", "mean_step_reward"):
                if math.isfinite(stats[name]):
                    writer.add_scalar(f"train/{name}", stats[name], it)
            for name in ("steps_per_s", "collection_s", "update_s", "iteration_s", "num_envs"):
                writer.add_scalar(f"perf/{name}", stats[name], it)
            for role, model in (("actor", self.actor), ("critic", self.critic)):
                for group, norm in first_layer_input_norms(model).items():
                    writer.add_scalar(f"weights/{role}/{group}", norm, it)
        if self.on_iteration is not None:
            self._call("on_iteration", self.on_iteration, stats)

    def _tensorboard(self) -> Any:
        if self.out_dir is None:
            return None
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.out_dir / "tensorboard"), purge_step=self.iteration)
        return self._writer

    def close(self) -> None:
        if self._lagged is not None:
            self._lagged.close()  # ends the collector thread (a rollout in flight stops at its next step)
        if self._writer is not None:
            self._writer.close()
            self._writer = None
