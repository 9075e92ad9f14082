"""`prior viewer` with nothing running plays a shipped policy: how it decides, and a bad name."""

from __future__ import annotations

import socket
import subprocess
import sys

from services.viewer.cli import _router_answers, play_command
from tests.sim_server.processes import REPO


def test_router_answers_only_when_something_listens():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert _router_answers(f"tcp/127.0.0.1:{port}")
    assert not _router_answers(f"tcp/127.0.0.1:{port}")  # closed now


def test_play_command_is_prior_up_play_of_that_policy_on_a_private_port():
    argv = play_command("flat-blind", 8099)
    assert argv[2:5] == ["prior_cli", "up", "--play"]
    assert argv[argv.index("--checkpoint") + 1] == "flat-blind" and "--preset" not in argv  # up uses its own config
    assert argv[argv.index("--viewer-port") + 1] == "8099"
    assert argv[argv.index("--listen") + 1] != "tcp/127.0.0.1:7447"


def test_play_of_an_unknown_policy_names_the_shipped_ones():
    out = subprocess.run([sys.executable, "-m", "prior_cli", "viewer", "--play", "no-such-policy"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "no-such-policy" in out.stderr and "flat-blind" in out.stderr
