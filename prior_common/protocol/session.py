"""Zenoh session configuration shared by every PRIOR process.

Defaults: multicast scouting off; a router listens on tcp/127.0.0.1:7447; clients connect to
tcp/127.0.0.1:7447. Endpoints come from arguments, else the environment variables
PRIOR_ZENOH_CONNECT / PRIOR_ZENOH_LISTEN (comma separated); PRIOR_ZENOH_CONFIG names an
optional Zenoh json5 file (user/password auth, TLS, access control, ...) used as the base
config. Explicit arguments win over that file for mode, endpoints and scouting.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENV_CONNECT = "PRIOR_ZENOH_CONNECT"
ENV_LISTEN = "PRIOR_ZENOH_LISTEN"
ENV_CONFIG = "PRIOR_ZENOH_CONFIG"
MODES = ("router", "client", "peer")


def _endpoints(value: str | Sequence[str] | None, env_var: str | None) -> list[str] | None:
    if value is None and env_var:
        value = os.environ.get(env_var) or None
    if value is None:
        return None
    items = value.split(",") if isinstance(value, str) else list(value)
    return [e.strip() for e in items if e and e.strip()]


def build_config(
    mode: str = "client",
    *,
    connect: str | Sequence[str] | None = None,
    listen: str | Sequence[str] | None = None,
    config_file: str | None = None,
    lease_ms: int | None = None,
    connect_timeout_s: float | None = None,
) -> zenoh.Config:
    """A zenoh.Config for ``mode`` ("router", "client" or "peer").

    connect / listen: endpoints (a list or a comma-separated string) or None for the
    environment variable, else the default (router listens on 127.0.0.1:7447, client connects
    to it, peer listens on an ephemeral 127.0.0.1 port). config_file: a Zenoh json5 config to
    start from (None: $PRIOR_ZENOH_CONFIG if set); a router reads only $PRIOR_ZENOH_LISTEN,
    a client only $PRIOR_ZENOH_CONNECT. lease_ms: link lease (how soon a silent
    peer counts as gone). connect_timeout_s: how long a client keeps trying to reach a router
    at open (-1: forever).
    """
    if mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {MODES}, got {mode!r}")
    config_file = config_file or os.environ.get(ENV_CONFIG) or None
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")

    # A router does not read $PRIOR_ZENOH_CONNECT (it would dial itself when a launcher sets it
    # for its clients); a client does not read $PRIOR_ZENOH_LISTEN.
    connect_eps = _endpoints(connect, ENV_CONNECT if mode != "router" else None)
    listen_eps = _endpoints(listen, ENV_LISTEN if mode != "client" else None)
    if mode == "router":
        listen_eps = listen_eps if listen_eps is not None else [DEFAULT_ENDPOINT]
    elif mode == "client":
        connect_eps = connect_eps if connect_eps is not None else [DEFAULT_ENDPOINT]
        listen_eps = listen_eps or []
    else:
        listen_eps = listen_eps if listen_eps is not None else ["tcp/127.0.0.1:0"]
    if connect_eps is not None:
        config.insert_json5("connect/endpoints", json.dumps(connect_eps))
    if listen_eps is not None:
        config.insert_json5("listen/endpoints", json.dumps(listen_eps))
    if lease_ms is not None:
        config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if connect_timeout_s is not None:
        ms = -1 if connect_timeout_s < 0 else int(connect_timeout_s * 1000)
        config.insert_json5("connect/timeout_ms", str(ms))
    return config


def open_session(mode: str = "client", **kwargs) -> zenoh.Session:
    """zenoh.open(build_config(mode, **kwargs)). Close it with session.close()."""
    return zenoh.open(build_config(mode, **kwargs))


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, connect: bool = True, listen: bool = False) -> None:
    """--connect / --listen / --zenoh-config options with the environment variable fallbacks."""
    if connect:
        parser.add_argument("--connect", default=None, metavar="ENDPOINT",
                            help=f"router endpoint(s), comma separated (default ${ENV_CONNECT} or {DEFAULT_ENDPOINT})")
    if listen:
        parser.add_argument("--listen", default=None, metavar="ENDPOINT",
                            help=f"endpoint(s) to listen on, comma separated (default ${ENV_LISTEN} or "
                                 f"{DEFAULT_ENDPOINT})")
    parser.add_argument("--zenoh-config", default=None, metavar="FILE",
                        help=f"Zenoh json5 config file for auth/TLS (default ${ENV_CONFIG})")
