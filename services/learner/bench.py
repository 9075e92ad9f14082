"""`prior bench learner --envs N --json`: learner throughput on synthetic observations of the real shapes.

inference_steps_per_s   env steps per second through InferencePolicy.act (histories, estimator, GRU,
                        actor, Gaussian sample) for N envs at once
update_samples_per_s    rollout samples (N x num_steps_per_env) per second of PriorPPO.update, all
                        epochs and mini-batches included (i.e. samples / update wall time)
*_bf16                  the same under torch.autocast(bfloat16)
bytes_per_sample        host bytes the rollout storage holds per env step (depth fp16, frames once)
"""

from __future__ import annotations

import time
from typing import Any

import torch

from prior_common.config.learner import LearnerConfig

from services.learner.runner import LearnerRunner
from services.learner.envs.synthetic_env import SyntheticVecEnv


def _measure(cfg: LearnerConfig, num_envs: int, inference_steps: int, seed: int) -> dict[str, float]:
    env = SyntheticVecEnv(num_envs, depth_shape=(36, 64) if cfg.use_depth else None, episode_length=200, seed=seed)
    runner = LearnerRunner(env, cfg, print_progress=False)
    obs = runner._obs
    policy = runner.policy
    policy.act(obs, stochastic=True)  # warm-up
    start = time.perf_counter()
    for _ in range(inference_steps):
        policy.act(obs, stochastic=True)
    inference = num_envs * inference_steps / (time.perf_counter() - start)
    runner.policy.reset()
    runner._iteration(obs)  # one full iteration first: warm-up of the update path
    obs, stats = runner._iteration(runner._obs)
    return {"inference_steps_per_s": inference,
            "update_samples_per_s": stats["samples"] / stats["update_s"],
            "bytes_per_sample": runner.alg.storage.bytes_per_sample()}


def bench_learner(num_envs: int = 1024, cfg: LearnerConfig | None = None, inference_steps: int = 10,
                  seed: int = 0) -> dict[str, Any]:
    """One JSON-able dict: fp32 and bf16 (suffix _bf16) throughputs and bytes per stored sample."""
    base = (cfg or LearnerConfig()).model_copy(update={"device": "cpu"} if not torch.cuda.is_available() else {})
    result: dict[str, Any] = {}
    for precision in ("fp32", "bf16"):
        measured = _measure(base.model_copy(update={"precision": precision}), num_envs, inference_steps, seed)
        suffix = "" if precision == "fp32" else "_bf16"
        result[f"inference_steps_per_s{suffix}"] = round(measured["inference_steps_per_s"], 1)
        result[f"update_samples_per_s{suffix}"] = round(measured["update_samples_per_s"], 1)
        result["bytes_per_sample"] = round(measured["bytes_per_sample"], 1)
    device = "cuda" if base.device in ("auto", "cuda") and torch.cuda.is_available() else "cpu"
    result.update(envs=num_envs, num_steps_per_env=base.num_steps_per_env, num_learning_epochs=base.num_learning_epochs,
                  num_mini_batches=base.num_mini_batches, use_depth=base.use_depth, device=device,
                  torch_threads=torch.get_num_threads())
    return result


def register_bench(bench_subparsers) -> None:
    """`prior bench learner --envs N [--json] [--preset P] [--set k=v]` (prior_cli/bench.py calls this)."""
    from prior_common.config.cli_args import add_preset_args

    p = bench_subparsers.add_parser("learner",
                                   help="learner inference/update throughput (synthetic obs), fp32 and bf16")
    p.add_argument("--envs", type=int, default=1024, help="envs per batch (default 1024, the paper's)")
    p.add_argument("--inference-steps", type=int, default=10, help="timed InferencePolicy.act calls")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    add_preset_args(p)
    p.set_defaults(func=cmd_bench_learner)


def cmd_bench_learner(args) -> int:
    import json

    from prior_common.config.cli_args import load_config

    cfg = load_config(args).learner
    result = bench_learner(args.envs, cfg, args.inference_steps)
    if not args.json:
        print(f"[bench learner] preset {args.preset}: {args.envs} envs, {cfg.num_steps_per_env} steps, "
              f"{cfg.num_learning_epochs} epochs x {cfg.num_mini_batches} mini-batches")
    print(json.dumps(result))
    return 0
