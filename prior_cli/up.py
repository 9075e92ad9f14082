"""`prior up`: the whole system on one machine — the learner (with the Zenoh router inside),
N sim servers and the viewer, as separate processes on loopback. Ctrl-C, SIGTERM or SIGHUP stops them
all: each gets SIGINT (a clean stop), and whatever still runs after --stop-grace seconds (8) gets SIGKILL,
so `prior up` is gone within the grace and a second — inside `docker stop`'s 10 s. The children die with it
even when it is SIGKILLed (PR_SET_PDEATHSIG on Linux, else each child watches its parent: see
prior_common/supervision.py). The exit code is the learner's (0 after --iterations), 130 after SIGINT, 128 +
the signal after SIGTERM / SIGHUP. A taken --listen or viewer port is one line naming its holder, before
anything starts."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from prior_cli.common import DEFAULT_PRESET, add_preset_args
from prior_common.policies import DEFAULT_POLICY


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
    p.add_argument("--viewer-host", default="127.0.0.1",
                   help="address the viewer listens on (default 127.0.0.1: this machine only; 0.0.0.0 for all)")
    p.add_argument("--stop-grace", type=float, default=8.0,
                   help="seconds the processes get to stop after Ctrl-C / SIGTERM before SIGKILL (default 8)")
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
    # training: the preset's shipped policy is where it starts (a walking Z1); --play without --checkpoint or
    # --preset: the shipped default policy
    add_preset_args(p, default=None, help=f"preset name or a YAML/JSON path (default: {DEFAULT_PRESET}; with --play, "
                                          f"the shipped default policy {DEFAULT_POLICY} and its own config)")
    p.set_defaults(func=cmd_up)


def _prior(*args: str) -> list[str]:
    return [sys.executable, "-m", "prior_cli", *args]


def play_config(args) -> tuple[str, str]:
    """For --play: (the policy played, its own training config written to <out>/play-config.json), so the
    sim servers and the actor are exactly those it was trained with (whatever the preset says today)."""
    import json
    from pathlib import Path

    from prior_common.policies import shipped_policies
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
    if args.preset is None and not args.play:
        args.preset = DEFAULT_PRESET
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
        procs.append(("viewer", _prior("viewer", "--connect", args.listen, "--port", str(args.viewer_port),
                                       "--host", args.viewer_host, *zcfg)))
    return procs


class _Stop(Exception):
    """Raised in the main thread by the SIGTERM / SIGHUP handler."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_stopping = False


def _raise_stop(signum, _frame):
    """The first SIGINT / SIGTERM / SIGHUP raises (KeyboardInterrupt for SIGINT); later ones do nothing, so
    that a second signal (a terminal's Ctrl-C reaches the whole group, and a forwarding parent sends its own)
    cannot land inside the except block before stop_all() ignores them and cut the clean stop short."""
    global _stopping
    if _stopping:
        return
    _stopping = True
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise _Stop(signum)


def check_ports(args) -> None:
    """Every endpoint `prior up` will listen on is free, else PortInUseError (one line, its holder named)."""
    from prior_common.supervision import check_port_free

    for endpoint in str(args.listen).split(","):
        if endpoint.strip():
            check_port_free(endpoint.strip(), hint="stop that process or pass another --listen endpoint")
    if args.viewer:
        host = args.viewer_host if ":" not in args.viewer_host else f"[{args.viewer_host}]"
        check_port_free(f"tcp/{host}:{args.viewer_port}", hint="stop that process or pass another --viewer-port")


def wait_listening(listen: str, learner: subprocess.Popen, timeout_s: float = 300.0) -> bool:
    """Until the learner's embedded router accepts TCP connections on the first --listen endpoint (True), or
    the learner exited (False). A listen endpoint this cannot dial (0.0.0.0, port 0) gets 1 s instead."""
    import socket

    from prior_common.supervision import parse_endpoint

    try:
        _, host, port = parse_endpoint(str(listen).split(",")[0])
    except ValueError:
        host, port = "", 0
    host = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(host, host)
    deadline = time.monotonic() + (timeout_s if port else 1.0)
    while time.monotonic() < deadline:
        if learner.poll() is not None:
            return False
        if port:
            try:
                with socket.create_connection((host, port), timeout=0.5):
                    return True
            except OSError:
                pass
        time.sleep(0.2)
    return learner.poll() is None


def cmd_up(args) -> int:
    from prior_common.supervision import stop_processes, supervised_popen

    procs: list[tuple[str, subprocess.Popen]] = []
    # Ctrl-C / kill -INT stops everything even when started in the background (`nohup prior up &`), where the
    # shell hands SIGINT down ignored and Python would not raise KeyboardInterrupt; the children then get the
    # default disposition back too. SIGTERM (docker stop, systemd, supervisors) and SIGHUP do the same.
    global _stopping
    _stopping = False
    signal.signal(signal.SIGINT, _raise_stop)
    stop_signals = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    for sig in stop_signals:
        if signal.getsignal(sig) is not signal.SIG_IGN:  # nohup leaves SIGHUP ignored: keep it so
            signal.signal(sig, _raise_stop)

    def stop_all() -> None:
        # a second Ctrl-C / SIGTERM (or a forwarding parent's) must not cut this short
        for sig in (signal.SIGINT, *stop_signals):
            signal.signal(sig, signal.SIG_IGN)
        live = [(name, p) for name, p in procs if p.poll() is None]
        took = stop_processes([p for _, p in live], grace_s=args.stop_grace)
        killed = [name for name, p in live if p.returncode == -signal.SIGKILL]
        print(f"[up] stopped in {took:.1f} s" + (f" (SIGKILL after {args.stop_grace:g} s: {', '.join(killed)})"
                                                if killed else ""), flush=True)

    try:
        steps = plan(args)
        check_ports(args)
        for i, (name, argv) in enumerate(steps):
            procs.append((name, supervised_popen(argv)))
            if i == 0 and not wait_listening(args.listen, procs[0][1]):  # the router first: the viewer does not retry
                code = procs[0][1].wait()
                print(f"[up] the learner exited with {code} before its router listened", flush=True)
                return code or 1
        if args.viewer:
            shown = "localhost" if args.viewer_host in ("127.0.0.1", "0.0.0.0", "::1", "::") else args.viewer_host
            print(f"[up] viewer at http://{shown}:{args.viewer_port}", flush=True)
        learner = procs[0][1]
        while True:
            code = learner.poll()
            if code is not None:
                print(f"[up] learner exited with {code}; stopping the others", flush=True)
                stop_all()
                return code
            for name, p in list(procs[1:]):
                if p.poll() is not None and p.returncode not in (0, -signal.SIGINT, -signal.SIGTERM):
                    print(f"[up] {name} exited with {p.returncode}; the learner goes on with the rest", flush=True)
                    procs.remove((name, p))
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("[up] stopping", flush=True)
        stop_all()
        return 130
    except _Stop as stop:
        print(f"[up] {signal.Signals(stop.signum).name}: stopping", flush=True)
        stop_all()
        return 128 + stop.signum
