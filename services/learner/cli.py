"""`prior learner` and `prior export` (registered by prior_cli/main.py; `prior bench learner` is
registered through services/learner/bench.py:register_bench).

    prior learner --listen ENDPOINT [--preset P] [--set k=v] [--iterations K] [--out DIR] [--resume]
                  [--checkpoint C] [--serve-policy] [--precision auto|fp32|bf16] [--zenoh-config F]
    prior export --checkpoint C --out policy.onnx
"""

from __future__ import annotations

import argparse

PRECISIONS = ("auto", "fp32", "bf16")
PRECISION_HELP = ("override learner.precision (its default, auto: bf16 on CUDA or a CPU with AMX / AVX512-BF16, "
                  "else fp32; bf16 on other CPUs is emulated and several times slower)")


def register(subparsers) -> None:
    from prior_common.config.cli_args import add_preset_args

    p = subparsers.add_parser("learner", help="train over Zenoh: embedded router, sim servers connect to it")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="router endpoint(s), comma separated (default $PRIOR_ZENOH_LISTEN or tcp/127.0.0.1:7447)")
    p.add_argument("--connect", default=None, metavar="ENDPOINT",
                   help="join an external router as a client instead of embedding one (docker compose)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh json5 config (auth, TLS)")
    p.add_argument("--min-servers", type=int, default=1, help="wait for this many sim servers before iteration 1")
    p.add_argument("--wait-servers", type=float, default=120.0, help="seconds to wait for --min-servers")
    p.add_argument("--out", default=None, help="run folder (default runs/<preset name>)")
    p.add_argument("--iterations", type=int, default=None,
                   help="stop after this many iterations in total (default learner.max_iterations)")
    p.add_argument("--resume", action="store_true",
                   help="continue from <out>/checkpoints/latest.pt, same iteration count")
    p.add_argument("--checkpoint", default=None,
                   help="initial weights: a checkpoint, run folder or shipped policy name")
    p.add_argument("--play", action="store_true",
                   help="no training: step the sim servers with the policy's mean action (--checkpoint, default "
                        "the shipped policy of --preset, else the default shipped policy) for a viewer to show")
    p.add_argument("--play-seconds", type=float, default=None, help="with --play: stop after this long")
    p.add_argument("--play-speed", type=float, default=1.0,
                   help="with --play: times real time (default 1: what a viewer should show; 0: as fast as it goes)")
    p.add_argument("--serve-policy", action=argparse.BooleanOptionalAction, default=False,
                   help="answer prior/policy/act and prior/policy/info with the live weights (refreshed every iteration)")
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=PRECISION_HELP)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None, help="override learner.device")
    add_preset_args(p)
    p.set_defaults(func=cmd_learner)

    e = subparsers.add_parser("export", help="estimator + actor of a checkpoint as one ONNX graph (see DEPLOY.md)")
    e.add_argument("--checkpoint", required=True, help="a checkpoint file, run folder or shipped policy name")
    e.add_argument("--out", default="policy.onnx")
    e.set_defaults(func=cmd_export)


def learner_config_from_args(args: argparse.Namespace):
    """The run's PriorConfig with --precision / --device applied to its learner section."""
    from prior_common.config.cli_args import load_config

    cfg = load_config(args)
    updates = {k: getattr(args, k, None) for k in ("precision", "device")}
    updates = {k: v for k, v in updates.items() if v is not None}
    if updates:
        cfg = cfg.model_copy(update={"learner": cfg.learner.model_copy(update=updates)})
    return cfg


def cmd_learner(args: argparse.Namespace) -> int:
    from pathlib import Path

    from services.learner.serving.checkpoint import LATEST, load_checkpoint
    from services.learner.envs.remote_env import RemoteVecEnv
    from prior_common.protocol.router import open_router
    from services.learner.runner import LearnerRunner
    from services.learner.serving.status_publisher import make_publishers

    cfg = learner_config_from_args(args)
    out = Path(args.out or f"runs/{cfg.name}")
    if args.connect:
        from prior_common.protocol.session import open_session

        session = open_session("client", connect=args.connect, config_file=args.zenoh_config)
    else:
        session = open_router(args.listen, config_file=args.zenoh_config)
    # everything after the session inside the try: Ctrl-C / SIGTERM while waiting for the sim servers must close
    # it too, or zenoh's callback threads keep the process alive until SIGKILL
    env = on_estimates = runner = live = None
    try:
        env = RemoteVecEnv(session, min_servers=args.min_servers, wait_for_servers_s=args.wait_servers,
                           preset=cfg.name)
        env.sync_membership()
        # status on prior/learner/status; estimates for the env each sim server streams (it follows select messages)
        on_iteration, on_estimates = make_publishers(session, env)
        runner = LearnerRunner(env, cfg.learner, out_dir=out, config_json=cfg.model_dump_json(),
                               on_iteration=on_iteration, on_estimates=on_estimates)
        if args.serve_policy:  # the runner's actor, handed to the policy API (a copy, refreshed every iteration)
            from services.learner.serving.policy_server import start_live_policy

            live = start_live_policy(session, runner, cfg.model_dump(mode="json"))
        resumed = args.resume and (out / "checkpoints" / LATEST).exists()
        if resumed:
            print(f"[learner] resuming from {out / 'checkpoints' / LATEST} at iteration "
                  f"{runner.load(out / 'checkpoints' / LATEST)}", flush=True)
        elif args.resume and not args.play:
            print(f"[learner] --resume: no checkpoint in {out}/checkpoints, starting at iteration 0", flush=True)
        if not resumed and (args.checkpoint or args.play):
            from services.learner.serving.shipped import DEFAULT_POLICY, resolve_checkpoint, shipped_policies

            name = args.checkpoint or (cfg.name if cfg.name in shipped_policies() else DEFAULT_POLICY)
            ckpt = load_checkpoint(resolve_checkpoint(name), map_location=runner.device)
            from services.learner.models.obs_layout import ObsDims

            if "obs_dims" in ckpt and ObsDims.from_json(ckpt["obs_dims"]) != runner.dims:
                raise SystemExit(f"[learner] {name} was trained on observations {ckpt['obs_dims']}, the sim servers "
                                 f"give {runner.dims.to_json()}: run them with that policy's preset")
            runner.load_weights(name, ckpt=ckpt)
            runner.iteration = int(ckpt.get("iteration", 0)) if args.play else runner.iteration
            print(f"[learner] {'playing' if args.play else 'initial weights from'} {name}", flush=True)
        if live is not None:
            live.update(runner.actor, runner.iteration)  # the weights it starts from
        if args.play:
            runner.play(args.play_seconds, speed=args.play_speed)
            return 0
        total = args.iterations if args.iterations is not None else cfg.learner.max_iterations
        runner.learn(max(0, total - runner.iteration))
    finally:
        if live is not None:
            live.shutdown()
        if runner is not None:
            runner.close()
        if on_estimates is not None:
            on_estimates.close()
        if env is not None:
            env.close()
        session.close()
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from services.learner.serving.export import export_onnx
    from services.learner.serving.shipped import resolve_checkpoint

    path = export_onnx(resolve_checkpoint(args.checkpoint), args.out)
    print(f"[export] wrote {path} (inputs/outputs: DEPLOY.md)")
    return 0
