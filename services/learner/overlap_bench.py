"""`prior bench overlap --json`: iteration time with learner.overlap off and on, and the model.

Two measurements, each arm the same LearnerRunner on the same env (fresh runner per arm, same seed),
`--iterations` per arm, `--rounds` rounds alternating the order (AB, BA, ...):
  local      `--workers` sim-server processes (`--envs` each, niced by `--server-nice`) on this
             machine over loopback Zenoh: servers and learner share its cores;
  remote     a stand-in for sim servers on other machines: SyntheticVecEnv with the same number of
             envs whose step sleeps `--remote-step-ms` (no CPU here; default: the local servers'
             measured reply wait per step in turn), so only the learner's own work competes.
Per arm, medians over the steady iterations (the first of each run left out, and with overlap also
the last, which has no collection beside it): iteration_s, collection_s, update_s, wait_s (with
overlap: the wait for the collection once the update was done); per iteration of all runs: wall
time (first iterations and runner set-up included), CPU seconds of the learner process, of its updates
(in turn) and of the sim servers; round_ratios: in turn / overlap per round (the load of a shared
machine moves both arms of a round alike).
The model: in turn  t = c + u;  overlapped  t = max(c, u) + o, with c and u the in-turn collection
and update times; o (the overhead: contention for the cores, the GIL, the weight copy, the membership
sync) is what the measurement leaves over max(c, u).
Memory: overlap keeps a second rollout storage: bytes_per_sample × num_envs × num_steps_per_env more.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from services.learner.envs.synthetic_env import SyntheticVecEnv


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _server_cpu_s(pids: list[int]) -> float:
    """user + system CPU seconds of these processes so far (Linux /proc; a gone process counts 0)."""
    from services.learner.serving.policy_bench import _cpu_seconds

    return sum(t for t in map(_cpu_seconds, pids) if t == t)


def _run_arm(env: Any, learner_cfg: Any, overlap: bool, iterations: int, server_pids: list[int] = ()) -> dict[str, Any]:
    from services.learner.runner import LearnerRunner

    cfg = learner_cfg.model_copy(update={"overlap": overlap, "max_iterations": 10**9})
    stats: list[dict] = []
    runner = LearnerRunner(env, cfg, print_progress=False, on_iteration=stats.append)
    update_cpu = [0.0]  # the learner's CPU seconds inside updates (all threads; meaningful in turn only)
    update = runner._update

    def timed_update(rollout):
        cpu = time.process_time()
        try:
            return update(rollout)
        finally:
            update_cpu[0] += time.process_time() - cpu

    runner._update = timed_update
    if hasattr(env, "reset_stats"):
        env.reset_stats()
    start, cpu, server_cpu = time.perf_counter(), time.process_time(), _server_cpu_s(list(server_pids))
    runner.learn(iterations)
    wall = time.perf_counter() - start
    cpu, server_cpu = time.process_time() - cpu, _server_cpu_s(list(server_pids)) - server_cpu
    runner.close()
    steady = stats[1:-1] if overlap else stats[1:]
    return {"wall_s": wall, "learner_cpu_s": cpu, "update_cpu_s": update_cpu[0], "server_cpu_s": server_cpu,
            "iterations": len(stats),
            "steady": [{k: s[k] for k in ("iteration_s", "collection_s", "update_s", "wait_s")} for s in steady]}


def _compare(name: str, env: Any, learner_cfg: Any, iterations: int, rounds: int, log: Callable | None,
             server_pids: list[int] = ()) -> dict[str, Any]:
    """Both arms `rounds` times (order alternating); medians over the steady iterations of all rounds,
    CPU seconds per iteration (learner process, sim servers) and the per-round ratio in turn / overlap."""
    pooled: dict[bool, list[dict]] = {False: [], True: []}
    arms: dict[bool, list[dict]] = {False: [], True: []}
    for r in range(rounds):
        for overlap in ((False, True) if r % 2 == 0 else (True, False)):
            arm = _run_arm(env, learner_cfg, overlap, iterations, server_pids)
            pooled[overlap] += arm["steady"]
            arms[overlap].append(arm)
            if log:
                log(f"{name} round {r} overlap={overlap}: {arm['wall_s']:.1f} s for {arm['iterations']} iterations, "
                    f"median {_median([s['iteration_s'] for s in arm['steady']]):.2f} s/iteration, "
                    f"cpu learner {arm['learner_cpu_s']:.1f} s, servers {arm['server_cpu_s']:.1f} s")
    result: dict[str, Any] = {}
    for overlap, arm_name in ((False, "in_turn"), (True, "overlap")):
        steady = pooled[overlap]
        result[arm_name] = {k: round(_median([s[k] for s in steady]), 3)
                            for k in ("iteration_s", "collection_s", "update_s", "wait_s")}
        runs = arms[overlap]
        count = sum(a["iterations"] for a in runs)
        result[arm_name].update(
            iteration_s_p10_p90=[round(float(np.percentile([s["iteration_s"] for s in steady], q)), 3)
                                 for q in (10, 90)],
            wall_s_per_iteration=round(sum(a["wall_s"] for a in runs) / count, 3),
            learner_cpu_s_per_iteration=round(sum(a["learner_cpu_s"] for a in runs) / count, 3),
            server_cpu_s_per_iteration=round(sum(a["server_cpu_s"] for a in runs) / count, 3),
            steady_iterations=len(steady))
        if not overlap:  # in turn nothing runs beside the update: the process's CPU inside it is the update's
            result[arm_name]["update_cpu_s_per_iteration"] = round(sum(a["update_cpu_s"] for a in runs) / count, 3)
    result["round_ratios"] = [round(_median([s["iteration_s"] for s in a["steady"]])
                                    / _median([s["iteration_s"] for s in b["steady"]]), 3)
                              for a, b in zip(arms[False], arms[True])]
    c, u = result["in_turn"]["collection_s"], result["in_turn"]["update_s"]
    measured = result["overlap"]["iteration_s"]
    result["speedup"] = round(result["in_turn"]["iteration_s"] / measured, 3)
    result["model"] = {"in_turn_s": round(c + u, 3), "overlap_bound_s": round(max(c, u), 3),
                       "overhead_s": round(measured - max(c, u), 3),
                       "speedup_bound": round((c + u) / max(c, u), 3)}
    return result


def _bytes_per_sample(learner_cfg: Any, depth: bool) -> float:
    from services.learner.algorithms.storage import PriorRolloutStorage
    from services.learner.models.obs_layout import ObsDims

    env = SyntheticVecEnv(64, depth_shape=(36, 64) if depth else None)
    dims = ObsDims.from_observations(env.get_observations(), depth, 12)
    storage = PriorRolloutStorage(64, learner_cfg.num_steps_per_env, dims, learner_cfg.proprio_history_length,
                                  learner_cfg.depth_history_length, learner_cfg.estimator.gru_dim, depth)
    return storage.bytes_per_sample()


class SleepingEnv(SyntheticVecEnv):
    """SyntheticVecEnv whose step also sleeps `step_s` (sim servers elsewhere: wall time, no CPU here)."""

    def __init__(self, num_envs: int, step_s: float) -> None:
        super().__init__(num_envs, depth_shape=None, episode_length=1000)
        self.step_s = step_s

    def step(self, actions):
        time.sleep(self.step_s)
        return super().step(actions)


def run_overlap_bench(cfg: Any, preset: str, overrides: list[str], workers: int = 2, envs: int = 64,
                      iterations: int = 20, rounds: int = 1, threads: int = 1, server_nice: int = 19,
                      remote_step_ms: float | None = None, skip_local: bool = False,
                      log: Callable | None = None) -> dict[str, Any]:
    import torch

    from prior_common.protocol.router import open_router
    from services.learner.envs.remote_env import RemoteVecEnv

    learner_cfg = cfg.learner
    result: dict[str, Any] = {
        "preset": preset, "workers": workers, "envs_per_worker": envs, "num_envs": workers * envs,
        "num_steps_per_env": learner_cfg.num_steps_per_env, "iterations_per_arm": iterations, "rounds": rounds,
        "torch_threads": learner_cfg.num_threads or torch.get_num_threads(), "server_nice": server_nice,
        "learner_nice": os.nice(0), "cpus": os.cpu_count(),
    }
    step_wait_s = None
    if not skip_local:
        endpoint = _free_endpoint()
        router = open_router(endpoint)
        shared = ["--preset", preset] + [x for o in overrides for x in ("--set", o)]
        servers = [subprocess.Popen([sys.executable, "-m", "services.sim_server", "--connect", endpoint,
                                     "--id", f"overlap-bench{i}", "--envs", str(envs), "--threads", str(threads),
                                     "--episode-hz", "0", *shared],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    preexec_fn=lambda: os.nice(server_nice)) for i in range(workers)]
        try:
            remote = RemoteVecEnv(router, min_servers=workers, wait_for_servers_s=300, preset=cfg.name)
            if len(remote.members) < workers:
                raise RuntimeError(f"only {len(remote.members)} of {workers} sim servers joined")
            remote.reset()
            # per step of the in-turn arm: the servers' reply wait (their stepping, seen from here)
            remote.reset_stats()
            _run_arm(remote, learner_cfg, False, 2)
            transport = remote.reset_stats()
            step_wait_s = transport.wait_s / max(transport.steps, 1)
            local = _compare("local", remote, learner_cfg, iterations, rounds, log, [p.pid for p in servers])
            local["reply_wait_per_step_s"] = round(step_wait_s, 4)
            result["local"] = local
            remote.close()
        finally:
            for p in servers:
                p.terminate()
            for p in servers:
                p.wait(30)
            router.close()
    step_s = remote_step_ms / 1000 if remote_step_ms is not None else (step_wait_s or 0.03)
    simulated = _compare("remote", SleepingEnv(workers * envs, step_s), learner_cfg, iterations, rounds, log)
    simulated["step_sleep_s"] = round(step_s, 4)
    result["remote"] = simulated
    bytes_blind, bytes_depth = _bytes_per_sample(learner_cfg, False), _bytes_per_sample(learner_cfg, True)
    samples = workers * envs * learner_cfg.num_steps_per_env
    result["memory"] = {"bytes_per_sample_no_depth": round(bytes_blind, 1),
                        "bytes_per_sample_depth_36x64": round(bytes_depth, 1),
                        "extra_bytes_this_run": round(bytes_blind * samples if not learner_cfg.use_depth
                                                      else bytes_depth * samples),
                        "extra_bytes_1024_envs_x_24_steps_depth": round(bytes_depth * 1024 * 24)}
    return result


def register_bench(bench_subparsers) -> None:
    """`prior bench overlap [--workers N --envs M --iterations K --rounds R] [--json]` (prior_cli/bench.py)."""
    from prior_common.config.cli_args import add_preset_args

    p = bench_subparsers.add_parser("overlap", help="iteration time with learner.overlap off and on (sim servers "
                                    "here, and a sleeping stand-in for servers elsewhere), and the model")
    p.add_argument("--workers", type=int, default=2, help="sim-server processes")
    p.add_argument("--envs", type=int, default=64, help="envs per sim server")
    p.add_argument("--threads", type=int, default=1, help="MuJoCo threads per sim server")
    p.add_argument("--iterations", type=int, default=20, help="iterations per arm and round")
    p.add_argument("--rounds", type=int, default=1, help="rounds of both arms, the order alternating")
    p.add_argument("--server-nice", type=int, default=19, help="niceness added to the sim servers")
    p.add_argument("--remote-step-ms", type=float, default=None,
                   help="step time of the stand-in for remote servers (default: the local servers' reply wait)")
    p.add_argument("--skip-local", action="store_true", help="only the stand-in for remote servers")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    add_preset_args(p)
    p.set_defaults(func=cmd_bench_overlap)


def cmd_bench_overlap(args) -> int:
    import json

    from prior_common.config.cli_args import load_config

    cfg = load_config(args)
    log = None if args.json else (lambda line: print(f"[bench overlap] {line}", file=sys.stderr, flush=True))
    result = run_overlap_bench(cfg, args.preset, args.overrides, args.workers, args.envs, args.iterations,
                               args.rounds, args.threads, args.server_nice, args.remote_step_ms, args.skip_local, log)
    print(json.dumps(result))
    return 0
