"""`prior viewer` with nothing running plays a shipped policy: how it decides, and a bad name."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from services.viewer.cli import _router_answers, play_command
from tests.sim_server.processes import REPO

pytestmark = pytest.mark.slow  # real processes (and a browser): `-m "not slow"` skips them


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


@pytest.mark.parametrize("target", ["viewer", "group"])
def test_kill_int_stops_the_viewer_and_the_policy_it_plays_even_started_in_the_background(target):
    """`nohup prior viewer &` starts with SIGINT ignored; `kill -INT` on the viewer alone must still stop
    it and every process it started (prior up --play: router/learner, sim server, viewer). "group" is a
    terminal's Ctrl-C: every process gets SIGINT, and prior up a second one forwarded by the viewer."""
    import os
    import signal
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "prior_cli", "viewer", "--play", "--port", str(port)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    lines: list[str] = []
    try:
        deadline = time.time() + 180
        for line in proc.stdout:  # playing: the whole tree is up
            lines.append(line)
            if line.startswith("[play]") or time.time() > deadline:
                break
        assert any(line.startswith("[play]") for line in lines), "".join(lines)
        if target == "viewer":
            proc.send_signal(signal.SIGINT)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        left = ["?"]
        for _ in range(40):  # the last children may still be closing their sessions on a busy machine
            left = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout.split()
            if not left:
                break
            time.sleep(0.5)
        if left:
            left = [subprocess.run(["ps", "-o", "pid,stat,etime,args", "-p", pid], capture_output=True,
                                   text=True).stdout.strip() for pid in left]
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert proc.returncode == 130, "".join(lines) + out
    assert "[up] stopping" in out
    assert left == [], f"processes left behind: {left}"
