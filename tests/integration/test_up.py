"""`prior up` as a user runs it: router + learner + sim servers as real processes on loopback."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import unpack
from prior_common.protocol.session import open_session
from tests.sim_server.processes import REPO, free_endpoint

UP = [sys.executable, "-m", "prior_cli", "up", "--workers", "2", "--envs", "4", "--no-viewer", "--preset",
      "cpu-small", "--set", "sensors.depth.enabled=false", "--set", "learner.use_depth=false"]


def test_up_trains_k_iterations_publishes_status_and_exits_0(tmp_path):
    endpoint = free_endpoint()
    proc = subprocess.Popen([*UP, "--iterations", "2", "--out", str(tmp_path / "run"), "--listen", endpoint],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    statuses: list[dict] = []
    session = None
    deadline = time.time() + 30
    while session is None and time.time() < deadline:  # the learner's router comes up first
        try:
            session = open_session("client", connect=endpoint, connect_timeout_s=1.0)
        except zenoh.ZError:
            time.sleep(0.5)
    assert session is not None, "could not reach the learner's embedded router"
    sub = session.declare_subscriber(keys.LEARNER_STATUS, lambda s: statuses.append(unpack(s.payload.to_bytes())))
    out, _ = proc.communicate(timeout=240)
    sub.undeclare()
    session.close()
    assert proc.returncode == 0, out[-3000:]
    assert "[learner] it      2/" in out
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").is_file()
    assert statuses and statuses[-1]["iteration"] == 2
    assert {s["id"] for s in statuses[-1]["servers"]} == {"sim0", "sim1"}


def test_ctrl_c_stops_every_process(tmp_path):
    proc = subprocess.Popen([*UP, "--out", str(tmp_path / "run"), "--listen", free_endpoint()], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    deadline = time.time() + 180
    for line in proc.stdout:  # wait until training has started
        lines.append(line)
        if "[learner] it      1/" in line or time.time() > deadline:
            break
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode in (130, 0, -signal.SIGINT), "".join(lines) + out
    children = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert children == [], f"processes left behind: {children}"
