"""`prior train`: the learner and its envs in one process (no Zenoh) — the fastest path on a
single machine, and the one the shipped policies were trained with. Same runner, same
checkpoints as `prior learner`."""

from __future__ import annotations

from prior_cli.common import add_preset_args
from services.learner.cli import PRECISION_HELP, PRECISIONS


def register(sub) -> None:
    p = sub.add_parser("train", help="train in-process (env + learner in one process)")
    p.add_argument("--out", required=True, help="run folder: checkpoints/, TensorBoard events, config.json")
    p.add_argument("--iterations", type=int, default=None, help="stop after this many iterations in total")
    p.add_argument("--resume", action="store_true", help="continue from <out>/checkpoints/latest.pt")
    p.add_argument("--init", default=None, metavar="CHECKPOINT",
                   help="initial actor and critic weights (a checkpoint file, run folder or shipped policy of the same "
                        "networks, e.g. the stage before), a fresh optimiser and iteration 0")
    p.add_argument("--init-std", type=float, default=None, metavar="S",
                   help="with --init: start PPO's exploration noise at this std instead of the checkpoint's (a "
                        "policy distilled to act on its mean falls under its teacher's noise)")
    p.add_argument("--threads", type=int, default=None, help="MuJoCo threads (default: the preset's)")
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=PRECISION_HELP)
    add_preset_args(p)
    p.set_defaults(func=cmd_train)


def cmd_train(args) -> int:
    from pathlib import Path

    from prior_common.env import LocomotionEnv
    from services.learner.serving.checkpoint import LATEST
    from services.learner.runner import LearnerRunner
    from services.learner.cli import learner_config_from_args
    from services.learner.envs.local_env import LocalVecEnv

    cfg = learner_config_from_args(args)
    env = LocalVecEnv(LocomotionEnv(cfg, num_threads=args.threads))
    runner = LearnerRunner(env, cfg.learner, out_dir=args.out, config_json=cfg.model_dump_json())
    latest = Path(args.out) / "checkpoints" / LATEST
    if args.resume and latest.exists():
        print(f"[train] resuming from {latest} at iteration {runner.load(latest)}")
        levels = env.terrain_levels()
        if levels:
            print("[train] terrain levels as saved: " + ", ".join(f"{k} {sum(v) / len(v):.2f}" for k, v in levels.items()))
    elif args.resume:
        print(f"[train] --resume: no {latest}, starting at iteration 0")
    if args.init and not (args.resume and latest.exists()):
        from services.learner.serving.shipped import resolve_checkpoint

        path = resolve_checkpoint(args.init)
        runner.load_weights(path, std=args.init_std)
        print(f"[train] initial weights from {path}" + (f", action std {args.init_std}" if args.init_std else ""))
    total = args.iterations if args.iterations is not None else cfg.learner.max_iterations
    runner.learn(max(0, total - runner.iteration))
    runner.close()
    return 0
