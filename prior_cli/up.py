"""`prior up`: the whole system on one machine — the learner (with the Zenoh router inside),
N sim servers and the viewer, as separate processes on loopback. Ctrl-C stops them all; the
exit code is the learner's (0 after --iterations)."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from prior_cli.common import add_preset_args


def register(sub) -> None:
    p = sub.add_parser("up", help="router + learner + N sim servers (+ viewer) on this machine")
    p.add_argument("--workers", type=int, default=2, help="sim-server processes")
    p.add_argument("--envs", type=int, default=None, help="envs per sim server (default: preset num_envs / workers)")
    p.add_argument("--threads", type=int, default=1, help="MuJoCo threads per sim server")
    p.add_argument("--iterations", type=int, default=None, help="PPO iterations, then exit 0")
    p.add_argument("--out", default="runs/up", help="run folder: checkpoints, TensorBoard logs")
    p.add_argument("--listen", default=os.environ.get("PRIOR_ZENOH_LISTEN", "tcp/127.0.0.1:7447"))
    p.add_argument("--viewer", dest="viewer", action="store_true", default=True)
    p.add_argument("--no-viewer", dest="viewer", action="store_false")
    p.add_argument("--viewer-port", type=int, default=8080)
    p.add_argument("--serve-policy", action=argparse.BooleanOptionalAction, default=True,
                   help="the learner answers the policy API (prior/policy/act, info) with its live weights "
                        "(default: on)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--checkpoint", default=None,
                   help="initial weights (a path or a shipped policy name; default: the shipped policy of --preset "
                        "when no --set is given)")
    p.add_argument("--play", action="store_true",
                   help="no training: the learner steps the sim servers with the policy (--checkpoint or the shipped "
                        "one) so the viewer shows it walking")
    p.add_argument("--play-seconds", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument("--zenoh-config", default=None, help="a Zenoh json5 file (auth, TLS) passed to every process")
    add_preset_args(p)  # the default preset's shipped policy: training starts from a walking Z1
    p.set_defaults(func=cmd_up)


def _prior(*args: str) -> list[str]:
    return [sys.executable, "-m", "prior_cli", *args]


def play_config(args) -> tuple[str, str]:
    """For --play: (the policy played, its own training config written to <out>/play-config.json), so the
    sim servers and the actor are exactly those it was trained with (whatever the preset says today)."""
    import json
    from pathlib import Path

    from prior_common.policies import DEFAULT_POLICY, shipped_policies
    from services.learner.serving.shipped import load_policy

    name = args.checkpoint or (args.preset if args.preset in shipped_policies() else DEFAULT_POLICY)
    policy = load_policy(name)
    if not policy.config:
        raise SystemExit(f"prior up --play: {name} carries no config; pass --preset and --checkpoint of a newer run")
    path = Path(args.out) / "play-config.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(policy.config))
    return name, str(path)


def plan(args) -> list[tuple[str, list[str]]]:
    """The processes `prior up` starts, in order: (name, argv)."""
    from prior_cli.common import load_config

    if args.play and args.iterations is not None:
        raise SystemExit("prior up: --iterations means PPO iterations; --play does not train (use --play-seconds)")
    checkpoint, preset = play_config(args) if args.play else (args.checkpoint, args.preset)
    cfg = load_config(argparse.Namespace(preset=preset, overrides=args.overrides))
    envs = args.envs or max(1, cfg.env.num_envs // max(args.workers, 1))
    shared = ["--preset", preset] + [x for o in args.overrides for x in ("--set", o)]
    zcfg = ["--zenoh-config", args.zenoh_config] if args.zenoh_config else []
    learner = ["learner", "--listen", args.listen, "--out", args.out, "--min-servers", str(args.workers), *shared,
               *(["--serve-policy"] if args.serve_policy else []),
               *zcfg]
    if args.play:
        learner.append("--play")
        if args.play_seconds is not None:
            learner += ["--play-seconds", str(args.play_seconds)]
    elif args.iterations is not None:
        learner += ["--iterations", str(args.iterations)]
    if args.resume:
        learner.append("--resume")
    # training starts from the shipped policy of this preset, if any, when the preset is used as it is
    # (--set may change the observations or networks the shipped weights were made for)
    if checkpoint is None and not args.resume and not args.overrides:
        from prior_common.policies import shipped_policies

        if args.preset in shipped_policies():
            checkpoint = args.preset
    if checkpoint:
        learner += ["--checkpoint", checkpoint]
    procs = [("learner", _prior(*learner))]
    for i in range(args.workers):
        procs.append((f"sim-{i}", _prior("sim-server", "--connect", args.listen, "--envs", str(envs), "--threads",
                                         str(args.threads), "--id", f"sim{i}", *shared, *zcfg)))
    if args.viewer:
        procs.append(("viewer", _prior("viewer", "--connect", args.listen, "--port", str(args.viewer_port), *zcfg)))
    return procs


def cmd_up(args) -> int:
    procs: list[tuple[str, subprocess.Popen]] = []
    # Ctrl-C / kill -INT stops everything even when started in the background (`nohup prior up &`), where the
    # shell hands SIGINT down ignored and Python would not raise KeyboardInterrupt; the children then get the
    # default disposition back too.
    signal.signal(signal.SIGINT, signal.default_int_handler)

    def stop_all(sig=signal.SIGINT):
        for _, p in procs:
            if p.poll() is None:
                p.send_signal(sig)
        deadline = time.time() + 10
        for _, p in procs:
            try:
                p.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                p.kill()

    try:
        for i, (name, argv) in enumerate(plan(args)):
            procs.append((name, subprocess.Popen(argv)))
            if i == 0:
                time.sleep(1.0)  # the router listens before the others connect
        if args.viewer:
            print(f"[up] viewer at http://localhost:{args.viewer_port}", flush=True)
        learner = procs[0][1]
        while True:
            code = learner.poll()
            if code is not None:
                print(f"[up] learner exited with {code}; stopping the others", flush=True)
                stop_all()
                return code
            for name, p in procs[1:]:
                if p.poll() is not None and p.returncode not in (0, -signal.SIGINT, -signal.SIGTERM):
                    print(f"[up] {name} exited with {p.returncode}; the learner goes on with the rest", flush=True)
                    procs.remove((name, p))
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("[up] stopping", flush=True)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C (or a forwarding parent's) must not cut this short
        stop_all()
        return 130
