"""`prior bench e2e`: env steps per second through the full service path (N sim-server
processes → Zenoh → RemoteVecEnv → one batched inference) against the same envs and the same
policy stepped in one process, measured in one run."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

from prior_cli.common import add_preset_args, load_config


def register_bench(b) -> None:
    p = b.add_parser("e2e", help="service path (sim servers + Zenoh + central inference) vs in-process")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=64, help="envs per sim server")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--threads", type=int, default=1, help="MuJoCo threads per sim server")
    p.add_argument("--json", action="store_true")
    add_preset_args(p)
    p.set_defaults(func=cmd_e2e)


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _policy(cfg, env):
    import torch

    from services.learner.models.actor_critic import PriorActor
    from services.learner.models.obs_layout import ObsDims
    from services.learner.serving.policy import InferencePolicy

    torch.manual_seed(0)
    obs = env.get_observations()
    dims = ObsDims.from_observations(obs, cfg.learner.use_depth, 12)
    return InferencePolicy(PriorActor(dims, cfg.learner), env.num_envs)


def _run(env, policy, seconds: float) -> tuple[float, float]:
    """(env steps per second, wall seconds of the measured loop)."""
    obs = env.get_observations()
    for _ in range(3):  # warm-up
        obs, _, dones, _ = env.step(policy.act(obs, stochastic=True))
        policy.mark_done(dones)
    if hasattr(env, "reset_stats"):
        env.reset_stats()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        obs, _, dones, _ = env.step(policy.act(obs, stochastic=True))
        policy.mark_done(dones)
        steps += 1
    wall = time.perf_counter() - start
    return steps * env.num_envs / wall, wall


def cmd_e2e(args) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle torch threads must not spin against the servers
    from prior_common.env import LocomotionEnv
    from services.learner.envs.remote_env import RemoteVecEnv
    from prior_common.protocol.router import open_router
    from services.learner.envs.local_env import LocalVecEnv

    cfg = load_config(args)
    endpoint = _free_endpoint()
    router = open_router(endpoint)
    shared = ["--preset", args.preset] + [x for o in args.overrides for x in ("--set", o)]
    from prior_common.supervision import supervised_popen

    servers = [supervised_popen([sys.executable, "-m", "services.sim_server", "--connect", endpoint, "--id",
                                 f"bench{i}", "--envs", str(args.envs), "--threads", str(args.threads), *shared],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(args.workers)]
    try:
        remote = RemoteVecEnv(router, min_servers=args.workers, wait_for_servers_s=120)
        remote.sync_membership()
        remote.reset()
        service, wall = _run(remote, _policy(cfg, remote), args.seconds)
        stats = remote.stats
        transport_share = stats.transport_s() / wall  # serialisation + transport, of all the loop's time
        bytes_per_step = (stats.bytes_sent + stats.bytes_received) / max(stats.env_steps, 1)
    finally:
        for p in servers:
            p.terminate()
        for p in servers:
            p.wait(10)
        router.close()
    local = LocalVecEnv(LocomotionEnv(cfg, num_envs=args.workers * args.envs, num_threads=2))
    inprocess, _ = _run(local, _policy(cfg, local), args.seconds)
    result = {
        "workers": args.workers, "envs_per_worker": args.envs, "preset": args.preset,
        "service_steps_per_s": round(service, 1), "inprocess_steps_per_s": round(inprocess, 1),
        "service_over_inprocess": round(service / inprocess, 3),
        "transport_share": round(transport_share, 4), "bytes_per_env_step": round(bytes_per_step, 1),
    }
    print(json.dumps(result))
    return 0
