"""`prior up` as a user runs it: router + learner + sim servers as real processes on loopback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import unpack
from prior_common.protocol.session import open_session
from tests.sim_server.processes import REPO, alive, free_endpoint

pytestmark = pytest.mark.slow  # real processes or a learning curve: `-m "not slow"` skips them

UP = [sys.executable, "-m", "prior_cli", "up", "--workers", "2", "--envs", "4", "--no-viewer", "--preset",
      "cpu-small", "--set", "sensors.depth.enabled=false", "--set", "learner.use_depth=false"]


def run_watching_status(proc: subprocess.Popen, endpoint: str, timeout_s: float) -> tuple[str, list[dict]]:
    """Wait for `prior up`'s embedded router, collect prior/learner/status until the process exits. On any
    failure the whole process group (`prior up` started with start_new_session) is killed: nothing is left."""
    try:
        return _watch_status(proc, endpoint, timeout_s)
    except BaseException:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        raise


def _watch_status(proc: subprocess.Popen, endpoint: str, timeout_s: float) -> tuple[str, list[dict]]:
    statuses: list[dict] = []
    session = None
    deadline = time.time() + 90
    while session is None and time.time() < deadline and proc.poll() is None:  # the router comes up first
        try:
            session = open_session("client", connect=endpoint, connect_timeout_s=1.0)
        except zenoh.ZError:
            time.sleep(0.5)
    assert session is not None, "could not reach the learner's embedded router"
    sub = session.declare_subscriber(keys.LEARNER_STATUS, lambda s: statuses.append(unpack(s.payload.to_bytes())))
    out, _ = proc.communicate(timeout=timeout_s)
    sub.undeclare()
    session.close()
    return out, statuses


def test_up_trains_k_iterations_publishes_status_and_exits_0(tmp_path):
    endpoint = free_endpoint()
    proc = subprocess.Popen([*UP, "--iterations", "2", "--out", str(tmp_path / "run"), "--listen", endpoint],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    out, statuses = run_watching_status(proc, endpoint, timeout_s=240)
    assert proc.returncode == 0, out[-3000:]
    assert "[learner] it      2/" in out
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").is_file()
    assert statuses and statuses[-1]["iteration"] == 2 and statuses[-1]["mode"] == "train"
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
    try:
        out, _ = proc.communicate(timeout=150)  # a liveness bound: up kills what has not stopped after 10 s
        children = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    finally:  # whatever happened, leave nothing running for the tests after this one
        proc.kill()
        subprocess.run(["pkill", "-9", "-f", str(tmp_path)], capture_output=True)
    assert proc.returncode in (130, 0, -signal.SIGINT), "".join(lines) + out
    assert children == [], f"processes left behind: {children}"


def test_up_play_walks_the_shipped_policy_without_training(tmp_path):
    """`prior up --play` (what `prior viewer` runs when nothing is running): the default preset's shipped policy
    steps the sim server, status is published at the policy's own iteration, and nothing is trained or saved."""
    import json

    from prior_common.policies import DEFAULT_POLICY, POLICY_DIR

    record = json.loads((POLICY_DIR / f"{DEFAULT_POLICY}.json").read_text())
    endpoint = free_endpoint()
    proc = subprocess.Popen([sys.executable, "-m", "prior_cli", "up", "--play", "--play-seconds", "20", "--no-viewer",
                             "--workers", "1", "--envs", "4", "--out", str(tmp_path / "run"), "--listen", endpoint],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    out, statuses = run_watching_status(proc, endpoint, timeout_s=180)
    assert proc.returncode == 0, out[-3000:]
    assert f"[learner] playing {DEFAULT_POLICY}" in out and "[play]" in out
    assert "[learner] it " not in out  # no PPO iteration ran
    assert not (tmp_path / "run" / "checkpoints").exists()
    assert statuses and statuses[-1]["iteration"] == record["iteration"] and statuses[-1]["steps_per_s"] > 0
    assert statuses[-1]["mode"] == "play"
    assert statuses[-1]["steps_per_s"] <= 4 * 50 * 1.3  # paced to real time (4 envs at 50 Hz), not racing


# ---- supervision: SIGTERM, SIGKILL, what listens -------------------------------------------------------------

SMALL_UP = [sys.executable, "-m", "prior_cli", "up", "--workers", "1", "--envs", "4", "--preset", "cpu-small",
            "--set", "sensors.depth.enabled=false", "--set", "learner.use_depth=false"]
GRACE_S = 8.0  # prior up's --stop-grace: SIGINT, then SIGKILL after it
# up itself is done with its processes within the grace and the reaping; its own exit, and the children's
# clean exits, are slow only when a nice-19 test gets ~10 % of a core beside a training run
STOP_BOUND_S = GRACE_S + 2.0
EXIT_BOUND_S = 40.0


def start_up(tmp_path, name: str, endpoint: str, web_port: int) -> subprocess.Popen:
    return subprocess.Popen([*SMALL_UP, "--out", str(tmp_path / name), "--listen", endpoint,
                             "--viewer-port", str(web_port)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def wait_children(proc: subprocess.Popen, endpoint: str, count: int, timeout_s: float = 240) -> list[int]:
    """Until `prior up` has its `count` children and its router answers; their pids."""
    from prior_common.supervision import child_pids

    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        kids = child_pids(proc.pid)
        if len(kids) >= count:
            try:
                open_session("client", connect=endpoint, connect_timeout_s=1.0).close()
                return kids
            except zenoh.ZError:
                pass
        time.sleep(0.5)
    raise AssertionError(f"prior up did not start its {count} processes (exit {proc.poll()})")


def free_port() -> int:
    return int(free_endpoint().rsplit(":", 1)[1])


def test_sigterm_stops_every_child_within_the_bound_and_a_second_up_survives_nothing_after_sigkill(tmp_path):
    """What docker stop, systemd and supervisors send: SIGTERM stops the learner, the sim server and the viewer
    within --stop-grace (then SIGKILL) and frees the port; a second `prior up` on the same port starts; SIGKILL
    of that one leaves none of its children alive (PR_SET_PDEATHSIG). While it runs, everything `prior up` and
    its children listen on is loopback, the viewer's port included."""
    from prior_common.supervision import check_port_free, child_pids, listening_sockets

    endpoint, web = free_endpoint(), free_port()
    procs = []
    try:
        up = start_up(tmp_path, "first", endpoint, web)
        procs.append(up)
        kids = wait_children(up, endpoint, count=3)  # learner, sim server, viewer
        deadline = time.time() + 240  # until the viewer listens too
        while time.time() < deadline and not any(p == web for _, _, p in listening_sockets([up.pid, *kids])):
            time.sleep(0.5)
        sockets = listening_sockets([up.pid, *child_pids(up.pid)], udp=True)  # TCP listeners, unconnected UDP
        assert {p for _, _, p in sockets} >= {int(endpoint.rsplit(":", 1)[1]), web}, sockets
        assert all(addr in ("127.0.0.1", "::1") for _, addr, _ in sockets), f"listening beyond loopback: {sockets}"

        t0 = time.monotonic()
        up.send_signal(signal.SIGTERM)
        out, _ = up.communicate(timeout=60)
        while any(alive(k) for k in kids) and time.monotonic() - t0 < 60:
            time.sleep(0.1)
        took = time.monotonic() - t0
        print(f"SIGTERM of prior up: it and its {len(kids)} processes gone in {took:.1f} s; its output ends:\n"
              + "\n".join(out.splitlines()[-15:]))
        assert up.returncode == 128 + signal.SIGTERM, out[-3000:]
        assert not [k for k in kids if alive(k)], f"left running after SIGTERM: {kids}"
        stopped = [float(line.split()[3]) for line in out.splitlines() if line.startswith("[up] stopped in")]
        assert stopped and stopped[0] < STOP_BOUND_S, out[-3000:]  # every child gone within the grace
        assert took < EXIT_BOUND_S, f"prior up took {took:.1f} s to exit"
        check_port_free(endpoint)  # the port is free again (raises if not)

        second = start_up(tmp_path, "second", endpoint, web)
        procs.append(second)
        kids = wait_children(second, endpoint, count=3)
        time.sleep(2.0)  # well into their startup
        kids = child_pids(second.pid)
        t0 = time.monotonic()
        second.kill()
        second.wait(timeout=10)
        while any(alive(k) for k in kids) and time.monotonic() - t0 < 15:
            time.sleep(0.1)
        print(f"SIGKILL of prior up: its {len(kids)} processes gone in {time.monotonic() - t0:.1f} s")
        assert not [k for k in kids if alive(k)], f"orphans after SIGKILL: {kids}"
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_up_trains_flat_blind_and_plays_the_default_policy_when_nothing_is_named(tmp_path):
    """Without --preset, training runs the default preset (flat-blind, from its shipped policy) and --play the
    shipped default policy (perceptive) on its own config; a named --checkpoint is played as it is."""
    import json

    from prior_cli.main import build_parser
    from prior_cli.up import plan
    from prior_common.config.cli_args import DEFAULT_PRESET
    from prior_common.policies import DEFAULT_POLICY

    def learner_argv(*argv):
        args = build_parser().parse_args(["up", "--no-viewer", "--out", str(tmp_path), *argv])
        return dict(plan(args))["learner"]

    train = learner_argv()
    assert train[train.index("--preset") + 1] == DEFAULT_PRESET == "flat-blind"
    assert train[train.index("--checkpoint") + 1] == "flat-blind"
    play = learner_argv("--play")
    assert DEFAULT_POLICY == "perceptive" and play[play.index("--checkpoint") + 1] == DEFAULT_POLICY
    config = json.loads((tmp_path / "play-config.json").read_text())
    assert play[play.index("--preset") + 1] == str(tmp_path / "play-config.json") and config["name"] == "perceptive"
    named = learner_argv("--play", "--checkpoint", "flat-blind")
    assert named[named.index("--checkpoint") + 1] == "flat-blind"
