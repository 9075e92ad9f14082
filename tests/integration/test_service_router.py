"""`prior router` as a process: clients reach each other through it; it stops cleanly. And the
`prior` CLI knows the sim-server and router commands."""

import signal
import subprocess
import sys

import pytest

from prior_common.protocol.session import open_session
from tests.sim_server.processes import REPO, die_with_parent, free_endpoint, wait_until

pytestmark = pytest.mark.slow  # real sim-server processes: `-m "not slow"` skips them


def test_standalone_router_relays_between_clients_and_stops_cleanly():
    endpoint = free_endpoint()
    proc = subprocess.Popen([sys.executable, "-m", "prior_common.protocol.router", "--listen", endpoint], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=die_with_parent)
    try:
        lines = [proc.stdout.readline() for _ in range(2)]  # a log line, then READY
        assert any(line.startswith("READY") for line in lines), lines
        a = open_session("client", connect=endpoint)
        b = open_session("client", connect=endpoint)
        try:
            queryable = a.declare_queryable("prior/test/ping", lambda q: q.reply(q.key_expr, b"pong"))
            got = []
            assert wait_until(lambda: got.extend(r.ok.payload.to_bytes() for r in b.get("prior/test/ping", timeout=2)
                                                 if r.ok) or bool(got), timeout_s=10)
            assert got[0] == b"pong"
            queryable.undeclare()
        finally:
            a.close()
            b.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_prior_cli_registers_sim_server_and_router():
    from prior_cli.main import build_parser
    from prior_common.protocol import router
    from services.sim_server import cli

    parser = build_parser()
    args = parser.parse_args(["sim-server", "--connect", "tcp/10.0.0.1:7447", "--envs", "8", "--threads", "2",
                              "--preset", "cpu-small", "--id", "w1", "--set", "env.episode_s=5"])
    assert args.func is cli.run and (args.connect, args.envs, args.threads, args.id) == ("tcp/10.0.0.1:7447", 8, 2, "w1")
    assert args.overrides == ["env.episode_s=5"]
    args = parser.parse_args(["router", "--listen", "tcp/0.0.0.0:7447"])
    assert args.func is router.run and args.listen == "tcp/0.0.0.0:7447"
