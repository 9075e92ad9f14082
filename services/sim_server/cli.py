"""`prior sim-server`: host a batch of Z1 envs and serve them over Zenoh.

    prior sim-server --connect tcp/127.0.0.1:7447 --envs 64 --threads 2 [--preset P] [--id ID]
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading

from prior_common.config.cli_args import add_preset_args, load_config
from prior_common.protocol.session import add_zenoh_arguments, open_session
from services.sim_server.server import DEFAULT_MAX_REQUEST_BYTES, SimServer

log = logging.getLogger("prior.sim_server")


def default_server_id() -> str:
    host = "".join(c if c.isalnum() or c in "_.-" else "-" for c in socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, connect=True)
    p.add_argument("--envs", type=int, default=None, help="number of envs (default: the preset's env.num_envs)")
    p.add_argument("--threads", type=int, default=None, help="Batch threads (default: the preset's env.num_threads)")
    add_preset_args(p)
    p.add_argument("--id", default=None, help="server id, the <id> in prior/sim/<id> (default HOST-PID)")
    p.add_argument("--seed", type=int, default=None, help="env seed (default: the preset's seed)")
    p.add_argument("--episode-hz", type=float, default=30.0, help="viewer stream rate cap (0: off)")
    p.add_argument("--watch", type=int, default=16, help="envs shown in the viewer stream")
    p.add_argument("--max-request-bytes", type=int, default=DEFAULT_MAX_REQUEST_BYTES,
                   help="larger requests are refused")
    p.add_argument("--connect-timeout", type=float, default=60.0,
                   help="seconds to keep trying to reach the router at start (-1: forever)")


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("sim-server", help="serve a batch of envs over Zenoh",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def make_env(args):
    from prior_common.env import LocomotionEnv

    cfg = load_config(args)
    return LocomotionEnv(cfg, num_envs=args.envs, num_threads=args.threads, seed=args.seed)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    server_id = args.id or default_server_id()
    env = make_env(args)
    session = open_session("client", connect=args.connect, config_file=args.zenoh_config,
                           connect_timeout_s=args.connect_timeout)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    server = SimServer(env, session, server_id, preset=env.cfg.name, max_request_bytes=args.max_request_bytes,
                       episode_rate_hz=args.episode_hz, watched_envs=args.watch)
    server.declare()
    log.info("sim server %s (instance %s) ready: %d envs, %s threads, preset %s", server_id, server.instance,
             env.num_envs, args.threads, env.cfg.name)
    print(f"READY {server_id}", flush=True)  # a line for scripts and tests that start us
    try:
        server.serve(stop)
    finally:
        server.undeclare()
        session.close()
        log.info("sim server %s stopped after %d requests (%d refused)", server_id, server.requests, server.errors)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.sim_server", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
