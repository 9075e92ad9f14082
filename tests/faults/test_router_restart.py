"""The router goes away in the middle of training and comes back; nobody is restarted by hand.

- The standalone `prior router` (the learner and the sim servers are its clients, as in docker compose):
  SIGKILL it, start a new one on the same endpoint. Zenoh clients reconnect by themselves (connect
  endpoints retried: within a few seconds, however long the router was away) and declare their tokens and
  queryables again; the learner sees every server leave and come back, joins them again, reset, and trains
  on. The rollout in flight when the router died has lost every env: the learner collects it again.
- The learner's embedded router (`prior learner --listen`): the learner is the router, so the restart is the
  learner's: SIGKILL it, start it again with `--resume`. The sim servers keep running, reconnect to the new
  learner, which joins them and goes on from its last checkpoint.

Each test prints its recovery time (the restarted router's READY, or the kill, to the next iteration)."""

from __future__ import annotations

import random
import signal
import time

from tests.faults.helpers import iterations, last_iteration, tracebacks, wait_iterations
from tests.faults.procs import TINY
from tests.sim_server.processes import free_endpoint


def start_servers(launcher, endpoint, ids, tmp_path, *extra):
    servers = [launcher.start(["sim-server", "--connect", endpoint, "--id", sid, *TINY, *extra],
                              tmp_path / f"server-{sid}.log") for sid in ids]
    for s in servers:
        s.wait_for("READY", 120)
    return servers


def start_router(launcher, endpoint, log):
    router = launcher.start(["router", "--listen", endpoint], log)
    router.wait_for("READY", 60)
    return router


def test_standalone_router_restarted_twice_mid_training(launcher, tmp_path):
    endpoint = free_endpoint()
    router = start_router(launcher, endpoint, tmp_path / "router-0.log")
    servers = start_servers(launcher, endpoint, ["a", "b"], tmp_path)
    learner = launcher.start(["learner", "--connect", endpoint, *TINY, "--out", str(tmp_path / "run"),
                              "--iterations", "100000", "--min-servers", "2"], tmp_path / "learner.log")
    recoveries = []
    try:
        wait_iterations(learner, 3, timeout_s=120)
        rng = random.Random(4)
        for k in range(2):
            # at a random point of an iteration (~0.5 s here): in a rollout (its envs are all lost, it is
            # collected again), in the update, the save or the sync
            wait_iterations(learner, 1, timeout_s=60)
            time.sleep(rng.uniform(0.0, 0.6))
            router.kill()  # SIGKILL: every link breaks at once
            killed_at = last_iteration(learner)
            time.sleep(1.0)
            router = start_router(launcher, endpoint, tmp_path / f"router-{k + 1}.log")
            up = time.monotonic()
            before = len(iterations(learner))
            back = wait_iterations(learner, 2, timeout_s=60, after=before)
            recoveries.append(round(back - up, 1))
            assert last_iteration(learner) >= killed_at + 1
            assert all(s.alive() for s in servers), "a sim server died with the router"
        out = learner.output()
        assert "membership: 2 server(s), 8 envs" in out.rsplit("dropping sim server", 1)[-1], out[-3000:]
        assert not tracebacks(learner), tracebacks(learner)[0]
        learner.signal(signal.SIGINT)
        assert learner.join(30) == 130, learner.output()[-3000:]  # KeyboardInterrupt: a clean stop
    finally:
        for p in (learner, router, *servers):
            p.kill()
    print(f"\nstandalone router restarts: training went on {recoveries} s after the new router was up")


def test_learner_with_embedded_router_restarted_sim_servers_rejoin(launcher, tmp_path):
    endpoint = free_endpoint()
    out = tmp_path / "run"
    argv = ["learner", "--listen", endpoint, *TINY, "--out", str(out), "--iterations", "100000", "--resume"]
    first = launcher.start(argv, tmp_path / "learner-0.log")
    servers = start_servers(launcher, endpoint, ["a", "b"], tmp_path)
    second = None
    try:
        wait_iterations(first, 3, timeout_s=120)
        first.kill()  # SIGKILL: the router goes with it
        killed = time.monotonic()
        second = launcher.start(argv, tmp_path / "learner-1.log")
        end = second.wait_for("[learner] resuming from ", 60)
        second.wait_for("\n", 30, start=end)
        resumed = int(second.output()[end:].splitlines()[0].rsplit(" ", 1)[1])
        assert resumed >= 2
        back = wait_iterations(second, 2, timeout_s=60, after=0)
        assert iterations(second)[:2] == [resumed + 1, resumed + 2]  # on from the checkpoint
        assert all(s.alive() for s in servers), "a sim server did not survive the learner's restart"
        second.wait_for("membership: 2 server(s), 8 envs", 30)  # both, at once or one sync apart
        assert not tracebacks(second), tracebacks(second)[0]
    finally:
        for p in (first, second, *servers):
            if p is not None:
                p.kill()
    print(f"\nembedded router: the restarted learner trained again {back - killed:.1f} s after the kill "
          f"(from iteration {resumed})")
