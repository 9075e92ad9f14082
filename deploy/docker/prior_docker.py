#!/usr/bin/env python3
"""`prior-docker`: what the compose file runs besides the `prior` processes themselves.

    prior-docker health router|sim|learner|viewer|policy   exit 0 when this container's process answers
    prior-docker learner ARGS...                           `prior learner ARGS...` from the preset's shipped policy
                                                           (--iterations $PRIOR_ITERATIONS where set)
    prior-docker policy-server ARGS...                     `prior policy-server ARGS...` of the preset's shipped policy

Health checks are cheap queries, each to the process of the container it runs in:
  router   a Zenoh client session to it opens (the router answers the handshake with its id)
  sim      the sim server of this container (its id starts with the hostname) answers prior/sim/<id>/info
  learner  a prior/learner/status publication arrives (the learner publishes one per iteration)
  viewer   GET http://127.0.0.1:8080/ answers 200
  policy   prior/policy/info answers (PolicyClient.info())

Environment: PRIOR_PRESET (the preset of every service), PRIOR_CHECKPOINT / PRIOR_POLICY ("auto": the
preset's shipped policy when there is one, "none": from scratch, else a shipped name, a checkpoint or a
run folder), PRIOR_ZENOH_CONNECT (the router). Torch-free: the sim image runs it too.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time

PROTO = os.environ.get("PRIOR_ZENOH_PROTO") or "tcp"  # tls where the compose file turned TLS on
ROUTER_LOCAL = f"{PROTO}/127.0.0.1:7447"
POLICY_LOCAL = f"{PROTO}/127.0.0.1:7448"


def _session(connect: str | None, timeout_s: float):
    from prior_common.protocol.session import open_session

    return open_session("client", connect=connect, connect_timeout_s=timeout_s)


def health_router(args) -> int:
    session = _session(args.connect or ROUTER_LOCAL, args.timeout)
    try:
        routers = list(session.info.routers_zid())
    finally:
        session.close()
    if not routers:
        print("router: no router answered", file=sys.stderr)
        return 1
    print(f"router {routers[0]}")
    return 0


def health_sim(args) -> int:
    from prior_common.protocol import keys
    from prior_common.protocol.codec import unpack

    prefix = "".join(c if c.isalnum() or c in "_.-" else "-" for c in socket.gethostname())[:40] + "-"
    session = _session(args.connect, args.timeout)
    try:
        replies = session.liveliness().get(keys.SIM_LIVELINESS_ALL, timeout=args.timeout)
        found = (keys.server_id_from_key(str(r.ok.key_expr)) or "" for r in replies if r.ok is not None)
        ids = sorted(sid for sid in found if sid.startswith(prefix))
        if not ids:
            print(f"sim: no sim server {prefix}* is alive", file=sys.stderr)
            return 1
        for r in session.get(keys.sim_info(ids[0]), timeout=args.timeout):
            if r.ok is not None:
                info = unpack(r.ok.payload.to_bytes())
                print(f"sim {ids[0]}: {info.get('num_envs')} envs, preset {info.get('preset')}")
                return 0
        print(f"sim: {ids[0]} did not answer its info query", file=sys.stderr)
        return 1
    finally:
        session.close()


def health_learner(args) -> int:
    from prior_common.protocol import keys
    from prior_common.protocol.codec import unpack

    got: list[dict] = []
    event = threading.Event()

    def on_status(sample):
        got.append(unpack(sample.payload.to_bytes()))
        event.set()

    session = _session(args.connect, args.timeout)
    try:
        sub = session.declare_subscriber(keys.LEARNER_STATUS, on_status)
        event.wait(args.timeout)
        sub.undeclare()
    finally:
        session.close()
    if not got:
        print(f"learner: no status within {args.timeout:.0f} s", file=sys.stderr)
        return 1
    s = got[-1]
    print(f"learner: iteration {s.get('iteration')}, {len(s.get('servers') or [])} servers")
    return 0


def health_viewer(args) -> int:
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{args.port}/", timeout=args.timeout) as r:
        ok = r.status == 200 and len(r.read(4096)) > 0
    print(f"viewer: HTTP {r.status}")
    return 0 if ok else 1


def health_policy(args) -> int:
    from prior_common.client import PolicyClient

    client = PolicyClient(connect=args.connect or POLICY_LOCAL, timeout_s=args.timeout)
    try:
        info = client.info()
    finally:
        client.close()
    print(f"policy {info.get('checkpoint')} (iteration {info.get('iteration')}), {info.get('num_actions')} actions")
    return 0


def _policy_choice(var: str) -> str | None:
    """PRIOR_CHECKPOINT / PRIOR_POLICY: 'auto' → the preset's shipped policy (if any), 'none' → none."""
    from prior_common.config.cli_args import DEFAULT_PRESET
    from prior_common.policies import shipped_policies

    value = os.environ.get(var, "auto").strip() or "auto"
    if value == "none":
        return None
    if value == "auto":
        preset = os.environ.get("PRIOR_PRESET") or DEFAULT_PRESET
        return preset if preset in shipped_policies() else None
    return value


def exec_prior(command: str, var: str, extra: list[str], *, fallback_default: bool = False) -> int:
    from prior_common.config.cli_args import DEFAULT_PRESET
    from prior_common.policies import DEFAULT_POLICY

    preset = os.environ.get("PRIOR_PRESET") or DEFAULT_PRESET
    checkpoint = _policy_choice(var)
    if checkpoint is None and fallback_default:
        checkpoint = DEFAULT_POLICY
    argv = ["prior", command]
    if command == "learner":
        argv += ["--preset", preset]
        if os.environ.get("PRIOR_ITERATIONS", "").strip():
            argv += ["--iterations", os.environ["PRIOR_ITERATIONS"].strip()]
    if checkpoint:
        argv += ["--checkpoint", checkpoint]
    argv += extra
    print("[prior-docker] " + " ".join(argv), flush=True)
    os.execvp(argv[0], argv)
    return 127  # not reached


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the wrappers pass everything after their name on, options included
    if argv[:1] == ["learner"]:
        return exec_prior("learner", "PRIOR_CHECKPOINT", argv[1:])
    if argv[:1] == ["policy-server"]:
        return exec_prior("policy-server", "PRIOR_POLICY", argv[1:], fallback_default=True)
    p = argparse.ArgumentParser(prog="prior-docker", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("health", help="exit 0 when this container's process answers a cheap query")
    h.add_argument("role", choices=("router", "sim", "learner", "viewer", "policy"))
    h.add_argument("--connect", default=None, help="router endpoint (default $PRIOR_ZENOH_CONNECT)")
    h.add_argument("--timeout", type=float, default=None, help="seconds (default 5; learner 50)")
    h.add_argument("--port", type=int, default=8080, help="viewer port")
    for name in ("learner", "policy-server"):
        sub.add_parser(name, help=f"prior {name} ARGS... with the preset's shipped policy (PRIOR_CHECKPOINT, "
                                  "PRIOR_POLICY)")
    args = p.parse_args(argv)
    if args.timeout is None:
        args.timeout = 50.0 if args.role == "learner" else 5.0
    started = time.monotonic()
    try:
        rc = globals()[f"health_{args.role}"](args)
    except Exception as err:  # noqa: BLE001 - a health check reports, it does not crash
        print(f"{args.role}: {type(err).__name__}: {err}", file=sys.stderr)
        rc = 1
    if rc == 0:
        print(f"healthy in {time.monotonic() - started:.2f} s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
