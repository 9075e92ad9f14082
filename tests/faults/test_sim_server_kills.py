"""SIGKILL sim servers at random points of an iteration while a real learner process (`prior learner`, its
embedded router) trains on three of them; every victim is started again at once, half of them with the
same id (a new instance: joined as a new server), half with a new id. Training always goes on: after each
kill the learner drops the victim (its columns left out of that rollout), reports further iterations and
joins the restarted server; at the end it stops cleanly on SIGINT, with no traceback in its output.

The fast variant kills 3 times; the slow one (`-m slow`) 20 times."""

from __future__ import annotations

import random
import re
import signal
import time

import pytest

from tests.faults.helpers import iterations, tracebacks, wait_iterations
from tests.faults.procs import TINY
from tests.sim_server.processes import free_endpoint

MEMBERSHIP = re.compile(r"membership: (\d+) server\(s\), (\d+) envs")


def membership(proc) -> tuple[int, int]:
    found = MEMBERSHIP.findall(proc.output())
    return (int(found[-1][0]), int(found[-1][1])) if found else (0, 0)


def wait_membership(proc, servers: int, timeout_s: float = 60.0) -> float:
    deadline = time.monotonic() + timeout_s
    while membership(proc)[0] != servers:
        if not proc.alive():
            raise AssertionError(f"the learner exited ({proc.exitcode}):\n{proc.output()[-5000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"membership not back to {servers} servers within {timeout_s} s:\n"
                                 f"{proc.output()[-5000:]}")
        time.sleep(0.05)
    return time.monotonic()


def kill_loop(launcher, tmp_path, kills: int, seed: int) -> dict:
    rng = random.Random(seed)
    endpoint = free_endpoint()
    learner = launcher.start(["learner", "--listen", endpoint, *TINY, "--out", str(tmp_path / "run"),
                              "--iterations", "100000", "--min-servers", "3"], tmp_path / "learner.log")
    started = {}

    def start(server_id: str):
        started[server_id] = launcher.start(["sim-server", "--connect", endpoint, "--id", server_id, *TINY],
                                            tmp_path / f"server-{server_id}-{len(started)}.log")
        return started[server_id]

    for sid in ("s0", "s1", "s2"):
        start(sid)
    running = ["s0", "s1", "s2"]
    rejoin_s = []
    try:
        wait_iterations(learner, 2, timeout_s=120)
        for k in range(kills):
            wait_iterations(learner, 1)
            time.sleep(rng.uniform(0.0, 0.6))  # anywhere in the next iteration: a step, the update, a sync
            victim = rng.choice(running)
            started[victim].kill()
            killed = time.monotonic()
            running.remove(victim)
            new_id = victim if k % 2 == 0 else f"s{3 + k}"  # the same id (a new instance) or a new one
            start(new_id).wait_for("READY", 60)
            running.append(new_id)
            wait_membership(learner, 3)
            back = wait_iterations(learner, 1)
            rejoin_s.append(back - killed)
        assert not tracebacks(learner), tracebacks(learner)[0]
        out = learner.output()
        assert out.count("dropping sim server") >= kills
        learner.signal(signal.SIGINT)
        code = learner.join(30)
        assert code == 130, f"the learner ended with {code}:\n{learner.output()[-4000:]}"
    finally:
        learner.kill()
        for proc in started.values():
            proc.kill()
    return {"kills": kills, "iterations": len(iterations(learner)), "rejoin_s": rejoin_s}


def report(result: dict) -> None:
    r = result["rejoin_s"]
    print(f"\n{result['kills']} sim-server kills survived, {result['iterations']} iterations; kill to the next "
          f"iteration with the restarted server joined: median {sorted(r)[len(r) // 2]:.1f} s, max {max(r):.1f} s")


def test_sigkill_sim_servers_at_random_points_3_times(launcher, tmp_path):
    report(kill_loop(launcher, tmp_path, 3, seed=11))


@pytest.mark.slow
def test_sigkill_sim_servers_at_random_points_20_times(launcher, tmp_path):
    report(kill_loop(launcher, tmp_path, 20, seed=12))
