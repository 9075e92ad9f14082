"""`prior bench …`: speed and memory figures as one JSON object each."""

from __future__ import annotations

import importlib
import json
import sys

from prior_cli.common import add_preset_args, load_config

# Other packages add their own bench subcommands through register_bench(bench_subparsers).
BENCH_MODULES = ("services.learner.bench", "prior_cli.bench_e2e", "services.viewer.bench")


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
    s.add_argument("--json", action="store_true", help="print JSON only")
    add_preset_args(s)
    s.set_defaults(func=cmd_sim)
    for name in BENCH_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name and name.startswith(err.name):
                continue
            raise
        if hasattr(module, "register_bench"):
            module.register_bench(b)


def cmd_sim(args) -> int:
    from prior_common.env.bench import run_sim_bench

    cfg = load_config(args)
    log = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    result = run_sim_bench(cfg, args.envs, args.seconds, args.threads, rounds=args.rounds, log=log,
                           action_noise=args.action_noise)
    print(json.dumps(result))
    return 0
