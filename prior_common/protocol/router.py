"""The Zenoh router of a PRIOR system, in-process (the learner embeds one) or standalone:

    prior router --listen tcp/127.0.0.1:7447

Every other process connects to it as a client. Multicast scouting is off; it listens on
127.0.0.1 unless told otherwise (--listen, $PRIOR_ZENOH_LISTEN).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

import zenoh

from prior_common.protocol.session import add_zenoh_arguments, open_session

log = logging.getLogger("prior.router")


def open_router(listen: str | list[str] | None = None, *, connect: str | list[str] | None = None,
                config_file: str | None = None, lease_ms: int | None = None) -> zenoh.Session:
    """A router session inside this process; the session itself can publish and query too."""
    return open_session("router", listen=listen, connect=connect, config_file=config_file, lease_ms=lease_ms)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, connect=False, listen=True)
    p.add_argument("--connect", default=None, metavar="ENDPOINT",
                   help="other routers to connect to, comma separated (default: none)")


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("router", help="run a standalone Zenoh router", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    session = open_router(args.listen, connect=args.connect, config_file=args.zenoh_config)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info("router %s listening on %s", session.zid(), args.listen or "the default endpoint")
    print("READY router", flush=True)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m prior_common.protocol.router", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
