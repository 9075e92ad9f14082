"""`prior bench …`: speed and memory figures as one JSON object each."""

from __future__ import annotations

import importlib
import json
import sys

from prior_cli.common import add_preset_args, load_config

# Other packages add their own bench subcommands through register_bench(bench_subparsers).
BENCH_MODULES = ("services.learner.bench", "services.learner.evaluation.time_to_walk", "prior_cli.bench_e2e",
                 "services.viewer.bench", "services.learner.overlap_bench")
BENCH_MODULES += ("prior_cli.fuzz", "prior_cli.soak")  # hostile input at volume; the kill-and-restart soak
OPTIONAL_DEPENDENCIES = ("torch", "tensordict", "rsl_rl", "viser")


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks that print one JSON object")
    b = p.add_subparsers(dest="bench_command", required=True)
    s = b.add_parser("sim", help="batched env vs a bare Batch.step loop vs a naive per-env loop")
    s.add_argument("--envs", type=int, default=64)
    s.add_argument("--seconds", type=float, default=5.0)
    s.add_argument("--threads", type=int, default=2)
    s.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds; rates are medians")
    s.add_argument("--action-noise", type=float, default=0.2,
                   help="σ of the random actions of all three loops (0: the default pose, robots stand; 0.2: they "
                        "fall every ~2 s and the env resets often)")
    s.add_argument("--no-depth", action="store_true",
                   help="no depth camera in any loop (a privileged teacher's step: terrain-teacher); by default the "
                        "depth camera is on whatever the preset says")
    s.add_argument("--json", action="store_true", help="print JSON only")
    add_preset_args(s)
    s.set_defaults(func=cmd_sim)
    q = b.add_parser("policy", help="the policy API under K concurrent clients (latency, throughput, batching)")
    q.add_argument("--clients", type=int, default=1, help="concurrent clients, each its own Zenoh session")
    q.add_argument("--seconds", type=float, default=5.0)
    q.add_argument("--robots", type=int, default=1, help="robots per call")
    src = q.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", default=None,
                     help="policy to serve with torch (default: the shipped flat-blind, whose figures the README gives)")
    src.add_argument("--onnx", default=None, metavar="FILE", help="an exported graph, served with onnxruntime")
    q.add_argument("--window-ms", type=float, default=1.0, help="the server's batching window")
    q.add_argument("--processes", type=int, default=None, help="client processes (default min(clients, 4, CPUs))")
    q.add_argument("--threads", type=int, default=1, help="the server's intra-op threads")
    q.add_argument("--json", action="store_true", help="print JSON only")
    q.set_defaults(func=cmd_policy)
    for name in BENCH_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            # not installed, or needs what is not (torch: `prior policy-server --onnx` runs without it)
            if err.name and (name.startswith(err.name) or err.name.split(".")[0] in OPTIONAL_DEPENDENCIES):
                continue
            raise
        if hasattr(module, "register_bench"):
            module.register_bench(b)


def cmd_sim(args) -> int:
    from prior_common.env.bench import run_sim_bench

    cfg = load_config(args)
    log = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    result = run_sim_bench(cfg, args.envs, args.seconds, args.threads, rounds=args.rounds, log=log,
                           action_noise=args.action_noise, depth=not args.no_depth)
    print(json.dumps(result))
    return 0


def cmd_policy(args) -> int:
    from services.learner.serving.policy_bench import run_policy_bench

    checkpoint = args.checkpoint or (None if args.onnx else "flat-blind")
    result = run_policy_bench(clients=args.clients, seconds=args.seconds, checkpoint=checkpoint, onnx=args.onnx,
                              robots=args.robots, window_ms=args.window_ms, processes=args.processes,
                              threads=args.threads)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0
