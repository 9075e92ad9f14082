"""Helpers of the policy-API tests: a policy server on a real Zenoh router (loopback, free port), and
observation sequences recorded from the plain-MuJoCo Z1 of `prior sim2sim` walking with the policy."""

from __future__ import annotations

import contextlib
import functools
import threading
from pathlib import Path

import numpy as np

from prior_common.protocol.session import open_session
from tests.sim_server.processes import free_endpoint


@contextlib.contextmanager
def serving(service, endpoint: str | None = None):
    """Serve `service` (a BatchingServer) on a router session at a free loopback endpoint; yields the endpoint."""
    endpoint = endpoint or free_endpoint()
    router = open_session("router", listen=endpoint)
    stop = threading.Event()
    thread = threading.Thread(target=service.serve, args=(router, stop), daemon=True)
    thread.start()
    try:
        yield endpoint
    finally:
        stop.set()
        thread.join(5)
        router.close()


@functools.cache
def _model(preset: str, terrain: str | None):
    import mujoco
    import tempfile

    from prior_cli.sim2sim import export_model

    with tempfile.TemporaryDirectory() as tmp:
        return mujoco.MjModel.from_xml_path(str(export_model(Path(tmp) / "z1.xml", preset, terrain, 3)))


def record_sequence(loaded, robots: int = 2, steps: int = 40, reset_at: int | None = 20, terrain: str | None = None,
                    seed: int = 0):
    """(frames, resets, actions): `robots` Z1s of the sim2sim loop (prior_cli/sim2sim.py Robot) walking
    for `steps` control steps with the in-process policy of `loaded` (a LoadedPolicy), each with its own
    command; robot 0 falls over on purpose at `reset_at` (it restarts, its `reset` flag set). Depth
    policies get the camera's 30 Hz frames (repeated between camera frames, as a robot sends them)."""
    from prior_cli.sim2sim import Robot, phase_clock

    preset = loaded.preset if (Path(__file__).parents[2] / "prior_common/config/presets" / f"{loaded.preset}.yaml"
                               ).is_file() else "flat-blind"  # a run's own preset, else the robot's default gains
    model = _model(preset, terrain)
    depth = tuple(loaded.actor.dims.depth) if loaded.actor.estimator.uses_depth else None
    gait, cfg = phase_clock(loaded.config, preset, model, loaded.control_dt)
    rng = np.random.default_rng(seed)
    commands = np.column_stack([rng.uniform(0.2, 0.8, robots), rng.uniform(-0.1, 0.1, robots),
                                rng.uniform(-0.2, 0.2, robots)])
    bots = [Robot(model, loaded.joint_names, loaded.default_joint_pos, depth, cfg.sensors.depth.model_dump())
            for _ in range(robots)]
    phase = gait.__class__(gait.library, gait.cfg, robots, gait.dt)  # one phase per robot, the same clock
    if gait.calibrated:
        phase.set_speed_map(*gait._speed_map)
    phase.reset(None, 0.0, commands)
    policy = loaded.inference_policy(robots)
    prev = np.zeros((robots, 12))
    frames, resets, actions = [], [], []
    images = [None] * robots
    for t in range(steps):
        reset = np.zeros(robots, bool)
        if t == 0:
            reset[:] = True
        if reset_at is not None and t == reset_at:
            reset[0] = True
            bots[0].reset()
            phase.reset([0], 0.0, commands[:1])
            prev[0] = 0.0
        obs = {"proprio": np.stack([b.proprio(commands[i], prev[i]) for i, b in enumerate(bots)]),
               "phase": phase.phase[:, None].astype(np.float32)}
        if depth is not None:
            for i, b in enumerate(bots):
                if images[i] is None or reset[i] or t % 3 != 1:  # 30 Hz of a 50 Hz loop: 2 new frames in 3
                    images[i] = b.depth()
            obs["depth"] = np.stack(images)
        if reset.any():
            policy.reset(np.flatnonzero(reset))
        a = policy(obs)
        frames.append(obs)
        resets.append(reset)
        actions.append(a)
        for i, b in enumerate(bots):
            prev[i] = b.apply(a[i], loaded.action_scale, 10.0)
            b.step(4)
        phase.step(commands)
    return frames, resets, actions


def rows(frame: dict, lo: int, hi: int) -> dict:
    return {k: np.ascontiguousarray(v[lo:hi]) for k, v in frame.items()}
