"""`prior viewer`: the live browser viewer, and the hooks `prior up` uses to run it.

    prior viewer --connect tcp/127.0.0.1:7447 --port 8080 [--zenoh-config FILE]
    prior viewer [--play [NAME]]     # nothing running: plays a shipped policy (default perceptive) locally

In-process:   app = start_viewer(connect="tcp/...", options=ViewerOptions(port=8080))   ...   app.stop()
Subprocess:   proc = spawn_viewer("tcp/...", port=8080)          ...   proc.terminate()

Nothing heavy (viser, mujoco, zenoh) is imported until a handler runs, so `prior --help` stays fast.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import zenoh

    from services.viewer.app import ViewerApp, ViewerOptions

DEFAULT_PORT = 8080
REPO_ROOT = Path(__file__).resolve().parents[2]


def add_viewer_arguments(p: argparse.ArgumentParser) -> None:
    from prior_common.protocol.session import add_zenoh_arguments

    add_zenoh_arguments(p, connect=True)
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port of the viewer (default {DEFAULT_PORT})")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0: every interface)")
    p.add_argument("--max-fps", type=float, default=30.0, help="scene updates per second at most (≤ 30)")
    p.add_argument("--always-subscribe", action="store_true",
                   help="keep the episode subscription while no browser is connected (default: drop it)")
    p.add_argument("--shadows", action="store_true", help="let the default lights cast shadows (costs the browser)")
    p.add_argument("--play", nargs="?", const="", default=None, metavar="POLICY",
                   help="watch a shipped policy walk instead of a running system: starts a local sim server and "
                        "the policy (prior up --play). The default without --connect when no router answers on "
                        "the default endpoint")
    p.add_argument("--nice", type=int, default=10,
                   help="lower the viewer's CPU priority by this much, so training wins the CPU (default 10; 0: off)")


def register(subparsers) -> None:
    p = subparsers.add_parser("viewer", help="live browser viewer of training (viser, http://localhost:8080)",
                              description="Subscribe to the sim servers' episode streams and the learner's status "
                                          "over Zenoh and show them in the browser.")
    add_viewer_arguments(p)
    p.set_defaults(func=cmd_viewer)


def _router_answers(endpoint: str, timeout_s: float = 1.0) -> bool:
    """Whether something accepts TCP connections at a tcp/HOST:PORT endpoint."""
    import socket

    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def play_command(policy: str, port: int) -> list[str]:
    """`prior up --play` of a shipped policy (with its own training config) on a free loopback port, one sim server."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        free = sock.getsockname()[1]
    return [sys.executable, "-m", "prior_cli", "up", "--play", "--checkpoint", policy, "--out", f"runs/play-{policy}",
            "--workers", "1", "--envs", "16", "--listen", f"tcp/127.0.0.1:{free}", "--viewer-port", str(port)]


def _run_forwarding_signals(argv: list[str]) -> int:
    """Run argv to its end, passing SIGINT/SIGTERM on to it (`prior up` stops its processes on either).
    Started in the background (`nohup prior viewer &`) this process inherits SIGINT ignored, and
    subprocess.call would then outlive a `kill -INT`."""
    from prior_common.supervision import supervised_popen

    proc = supervised_popen(argv)  # it dies with this process, SIGKILL included

    def forward(sig, _frame):
        if proc.poll() is None:
            proc.send_signal(sig)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    return proc.wait()


def cmd_viewer(args: argparse.Namespace) -> int:
    from prior_common.protocol.session import DEFAULT_ENDPOINT, ENV_CONNECT

    play = args.play
    if play is None and args.connect is None and not os.environ.get(ENV_CONNECT) and not _router_answers(DEFAULT_ENDPOINT):
        print(f"[viewer] nothing answers at {DEFAULT_ENDPOINT}: playing the shipped policy instead "
              "(pass --connect ENDPOINT to watch a running system)", flush=True)
        play = ""
    if play is not None:
        from prior_common.policies import DEFAULT_POLICY, shipped_policies

        policy = play or DEFAULT_POLICY
        if policy not in shipped_policies():
            print(f"[viewer] --play {policy}: no such shipped policy (shipped: {', '.join(shipped_policies())})",
                  file=sys.stderr)
            return 2
        return _run_forwarding_signals(play_command(policy, args.port))
    if args.nice > 0 and hasattr(os, "nice"):  # the whole viewer process, Zenoh and viser threads included
        try:
            os.nice(args.nice)
        except OSError:
            pass
    from services.viewer.app import ViewerOptions

    options = ViewerOptions(port=args.port, host=args.host, max_fps=args.max_fps,
                            idle_unsubscribe=not args.always_subscribe, shadows=args.shadows,
                            nice=0 if args.nice > 0 else args.nice)
    return run_viewer(connect=args.connect, zenoh_config=args.zenoh_config, options=options)


def start_viewer(session: zenoh.Session | None = None, *, connect: str | Sequence[str] | None = None,
                 zenoh_config: str | None = None, options: ViewerOptions | None = None) -> ViewerApp:
    """Start the viewer in this process (non-blocking) and return it; stop it with app.stop().

    With `session` (an open zenoh session of the caller, e.g. the learner's) the viewer shares it and
    leaves it open on stop; otherwise it opens a client session to `connect` and closes it on stop."""
    from services.viewer.app import ViewerApp, ViewerOptions

    own = session is None
    if own:
        from prior_common.protocol.session import open_session

        session = open_session("client", connect=connect, config_file=zenoh_config)
    try:
        return ViewerApp(session, dataclasses.replace(options or ViewerOptions(), close_session=own)).start()
    except BaseException:
        if own:
            session.close()
        raise


def run_viewer(*, connect: str | Sequence[str] | None = None, zenoh_config: str | None = None,
               options: ViewerOptions | None = None, stop: threading.Event | None = None) -> int:
    """Run the viewer until Ctrl-C, SIGTERM or `stop` is set."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    app = start_viewer(connect=connect, zenoh_config=zenoh_config, options=options)
    print(f"[viewer] http://{'localhost' if app.host in ('0.0.0.0', '') else app.host}:{app.port}/ "
          f"(zenoh {connect or os.environ.get('PRIOR_ZENOH_CONNECT') or 'default endpoint'})", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


def viewer_command(connect: str | Sequence[str] | None = None, port: int = DEFAULT_PORT, *,
                   zenoh_config: str | None = None, host: str | None = None, python: str | None = None,
                   extra: Sequence[str] = ()) -> list[str]:
    """The argv that runs the viewer as its own process (`python -m services.viewer ...`)."""
    cmd = [python or sys.executable, "-m", "services.viewer", "--port", str(int(port))]
    if connect:
        cmd += ["--connect", connect if isinstance(connect, str) else ",".join(connect)]
    if zenoh_config:
        cmd += ["--zenoh-config", str(zenoh_config)]
    if host:
        cmd += ["--host", host]
    return cmd + list(extra)


def spawn_viewer(connect: str | Sequence[str] | None = None, port: int = DEFAULT_PORT, *,
                 zenoh_config: str | None = None, host: str | None = None, env: dict[str, str] | None = None,
                 extra: Sequence[str] = (), **popen_kwargs: Any) -> subprocess.Popen:
    """Start the viewer as a subprocess (for `prior up --viewer`); stop it with proc.terminate() (SIGTERM,
    a clean shutdown) and proc.wait()."""
    full_env = dict(os.environ if env is None else env)
    full_env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), full_env.get("PYTHONPATH", "")) if p)
    popen_kwargs.setdefault("cwd", str(REPO_ROOT))
    return subprocess.Popen(viewer_command(connect, port, zenoh_config=zenoh_config, host=host, extra=extra),
                            env=full_env, **popen_kwargs)


def main(argv: Sequence[str] | None = None) -> int:
    from prior_common.supervision import PortInUseError

    p = argparse.ArgumentParser(prog="python -m services.viewer", description="PRIOR live viewer")
    add_viewer_arguments(p)
    try:
        return cmd_viewer(p.parse_args(argv))
    except PortInUseError as err:  # one line, as `prior viewer` prints it
        print(f"viewer: error: {err}", file=sys.stderr)
        return 2
