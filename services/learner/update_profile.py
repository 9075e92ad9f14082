"""Where the PPO update's time goes (`prior bench learner --breakdown`).

One real rollout of the SyntheticVecEnv (the real observation shapes, its 30 Hz camera included) is
collected by a real LearnerRunner; then, on the update's own mini-batches, each part of the model is
timed forward + backward on its own, and the whole update is timed with and without the mirror loss.
Every figure is milliseconds per update (all epochs and mini-batches), so the parts add up to about
the measured total; `other` is the rest (losses, KL, clipping, TensorDict bookkeeping).

Parts: `storage_gather` (the H1/H2 stacks built by index from the frame buffers), `proprio_encoder`,
`depth_encoder` (the CNN, on distinct stacks as in the update), `gru` (the recurrent pass over the
columns, the estimate head included), `estimator_decoders` (m_hat and o_hat_{t+1}), `actor_head`,
`critic`, `optimizer` (Adam), `symmetry_loss` (the mirror loss's two extra passes: the difference of
the two measured updates).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch

from prior_common.config.learner import LearnerConfig

from services.learner.envs.synthetic_env import SyntheticVecEnv
from services.learner.models.actor_critic import PriorActor
from services.learner.models.obs_layout import DEPTH_HISTORY, PROPRIO_HISTORY
from services.learner.runner import LearnerRunner
from services.learner.threads import torch_threads, update_threads


def _collect(runner: LearnerRunner) -> None:
    """One rollout into the runner's storage, returns computed, without updating."""
    obs = runner._obs
    with torch.no_grad():
        for _ in range(runner.cfg.num_steps_per_env):
            actions = runner.alg.act(obs)
            obs, rewards, dones, extras = runner.env.step(actions)
            runner.alg.process_env_step(obs, rewards, dones, extras)
        runner.alg.compute_returns(obs)
    runner._obs = obs


def _timed(fn: Callable[[], Any], repeats: int = 3) -> float:
    """Best wall seconds of `repeats` calls after one warm-up call."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _model_parts(actor: PriorActor, critic: torch.nn.Module, batch: Any) -> dict[str, Callable[[], None]]:
    """Forward + backward of each part on one mini-batch (inputs detached: each part alone)."""
    obs, est = batch.observations, actor.estimator
    steps, columns = obs.batch_size
    parts: dict[str, Callable[[], None]] = {}
    if PROPRIO_HISTORY in obs and hasattr(est, "proprio_encoder"):
        proprio = obs[PROPRIO_HISTORY].flatten(-2)
        parts["proprio_encoder"] = lambda: est.proprio_encoder(proprio).sum().backward()
    if getattr(est, "depth_encoder", None) is not None:
        depth = obs[DEPTH_HISTORY]
        parts["depth_encoder"] = lambda: est.depth_encoder(depth).sum().backward()
    if hasattr(est, "memory"):
        features = torch.randn(steps, columns, est.memory.rnn.input_size, requires_grad=True)
        hidden = batch.hidden_states[0]
        parts["gru"] = lambda: est.sequence(features, batch.dones, hidden).sum().backward()
        estimate = torch.randn(steps, columns, est.estimate_dim, requires_grad=True)

        def decoders() -> None:
            total = est.next_proprio_decoder(estimate).sum()
            height = est.decode_height(estimate)
            (total + (height.sum() if height is not None else 0.0)).backward()

        parts["estimator_decoders"] = decoders
    latent = torch.randn(steps, columns, actor.input_dim)
    parts["actor_head"] = lambda: actor.mlp(latent).sum().backward()
    parts["critic"] = lambda: critic(obs).sum().backward()
    return parts


def update_breakdown(cfg: LearnerConfig, num_envs: int, seed: int = 0) -> dict[str, Any]:
    """Milliseconds per update by part (module docstring), the measured totals and samples/s."""
    cfg = cfg.model_copy(update={"device": "cpu"})
    env = SyntheticVecEnv(num_envs, depth_shape=(36, 64) if cfg.use_depth else None, episode_length=200, seed=seed)
    runner = LearnerRunner(env, cfg, print_progress=False)
    runner._obs, _ = runner._iteration(runner._obs)  # warm-up of every path
    with torch_threads(update_threads(cfg)):  # every part at the update's threads (threads.py)
        return _breakdown(runner, cfg, num_envs)


def _breakdown(runner: LearnerRunner, cfg: LearnerConfig, num_envs: int) -> dict[str, Any]:
    alg = runner.alg

    def update(symmetry: float) -> float:
        alg.symmetry_coef = symmetry
        _collect(runner)
        start = time.perf_counter()
        alg.update()
        return time.perf_counter() - start

    with_symmetry = min(update(cfg.symmetry_coef) for _ in range(2))
    without_symmetry = min(update(0.0) for _ in range(2)) if cfg.symmetry_coef > 0 else with_symmetry
    alg.symmetry_coef = cfg.symmetry_coef

    _collect(runner)
    storage = alg.storage
    num_batches = min(cfg.num_mini_batches, storage.num_envs) * cfg.num_learning_epochs
    batch = next(storage.recurrent_mini_batch_generator(cfg.num_mini_batches, 1))
    ms: dict[str, float] = {
        "storage_gather": 1e3 * _timed(lambda: list(storage.recurrent_mini_batch_generator(
            cfg.num_mini_batches, cfg.num_learning_epochs)), repeats=1)}
    for name, fn in _model_parts(runner.actor, runner.critic, batch).items():
        ms[name] = 1e3 * num_batches * _timed(fn)
    params = [p for group in alg.optimizer.param_groups for p in group["params"]]
    for p in params:
        p.grad = torch.zeros_like(p)
    ms["optimizer"] = 1e3 * num_batches * _timed(alg.optimizer.step)
    alg.optimizer.zero_grad()
    storage.clear()
    ms["symmetry_loss"] = 1e3 * max(with_symmetry - without_symmetry, 0.0)
    ms["other"] = 1e3 * with_symmetry - sum(ms.values())
    samples = storage.num_envs * cfg.num_steps_per_env
    return {"update_ms": round(1e3 * with_symmetry, 1),
            "parts_ms": {k: round(v, 1) for k, v in ms.items()},
            "parts_share": {k: round(v / (1e3 * with_symmetry), 3) for k, v in ms.items()},
            "update_samples_per_s": round(samples / with_symmetry, 1),
            "envs": num_envs, "mini_batches_per_update": num_batches, "use_depth": cfg.use_depth,
            "torch_threads": torch.get_num_threads()}
