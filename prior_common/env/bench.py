"""`prior bench sim`: control steps per second (summed over envs), depth and height scan on,
measured side by side in one run. The three loops are built first, then timed in interleaved
rounds; each rate is the median over rounds and each ratio the median of the rounds' own ratios,
so a neighbour's load on a shared machine hits all three alike instead of whichever happened to
run at the time:

- ceiling: a bare Batch.step(nstep=decimation) loop over the env's own Batch, after a reset: the
  same model and sensors, each sim's own terrain tile and randomised physics, with only ctrl
  writes between steps (what MuJoCo alone costs for this workload). A Batch of the bare model
  would step robots standing on parked terrain slots with nominal physics, which is cheaper
  than the env's work and so not its ceiling;
- env: LocomotionEnv.step, observations, rewards, terminations and resets included;
- naive: a hand-written loop over one MjModel and MjData per env (the env's own, as for the
  ceiling), mj_step × decimation, and mj_multiRay for the same depth rays (at the same 30 Hz)
  and the same height-scan rays, on one thread.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from prior_common.config.schema import PriorConfig
from prior_common.env import observations as O
from prior_common.robot import constants as C


def _rate(step, seconds: float) -> float:
    """Calls per second of step() over about `seconds`."""
    n, start = 0, time.perf_counter()
    while True:
        step()
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return n / elapsed


def ceiling_loop(cfg: PriorConfig, num_envs: int, threads: int, action_noise: float = 0.2):
    """One control step of the bare Batch loop (see the module docstring)."""
    from prior_common.env import LocomotionEnv

    env = LocomotionEnv(cfg, num_envs=num_envs, num_threads=threads)
    env.reset()
    rng = np.random.default_rng(0)
    default = np.array(C.DEFAULT_JOINT_POS)
    noise = cfg.robot.action_scale * action_noise  # the leg targets move as env_loop's actions move them

    def step():
        ctrl = np.broadcast_to(default, env.ctrl.shape).copy()
        ctrl[:, :C.NUM_ACTIONS] += noise * rng.standard_normal((num_envs, C.NUM_ACTIONS))
        env.ctrl[:] = ctrl
        env.batch.step(nstep=cfg.env.decimation)

    return step


def env_loop(cfg: PriorConfig, num_envs: int, threads: int, action_noise: float = 0.2):
    """One LocomotionEnv.step, and a dict counting steps and resets (falls and time-outs)."""
    from prior_common.env import LocomotionEnv

    env = LocomotionEnv(cfg, num_envs=num_envs, num_threads=threads)
    env.reset()
    rng = np.random.default_rng(0)
    counts = {"steps": 0, "resets": 0}

    def step():
        _, _, terminated, truncated, _ = env.step(action_noise * rng.standard_normal((num_envs, 12)))
        counts["steps"] += 1
        counts["resets"] += int(np.sum(terminated | truncated))

    return step, counts


def camera_rays(model: mujoco.MjModel, data: mujoco.MjData, cam: int, rows: int, cols: int):
    """World-frame origin and unit directions (rows·cols, 3) of a pinhole camera's pixel centres."""
    fovy = np.deg2rad(model.cam_fovy[cam])
    pitch = 2 * np.tan(fovy / 2) / rows
    v = (rows / 2 - (np.arange(rows) + 0.5)) * pitch
    u = ((np.arange(cols) + 0.5) - cols / 2) * pitch
    uu, vv = np.meshgrid(u, v)
    local = np.stack([uu.ravel(), vv.ravel(), -np.ones(uu.size)], axis=1)
    world = local @ data.cam_xmat[cam].reshape(3, 3).T
    return data.cam_xpos[cam].copy(), world / np.linalg.norm(world, axis=1, keepdims=True)


def naive_loop(cfg: PriorConfig, num_envs: int, action_noise: float = 0.2):
    """One control step of: one MjModel and MjData per env, taken from a reset env's Batch (same tiles, same randomised physics,
    same start states), stepped in a Python loop on one thread; depth and height-scan rays by mj_multiRay."""
    from prior_common.env import LocomotionEnv

    depth_cfg = cfg.sensors.depth
    env = LocomotionEnv(cfg, num_envs=num_envs, num_threads=1)
    env.reset()
    idx = env.idx
    models, datas = [], []
    for i in range(num_envs):
        m = env.batch.get_model(i)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)  # this loop casts the depth rays itself
        d = env.batch.get_data(i)
        mujoco.mj_forward(m, d)
        models.append(m)
        datas.append(d)
    model = models[0]
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, C.DEPTH_CAMERA)
    rows, cols = depth_cfg.crop
    n_rays = rows * cols
    scan_xy = O.height_scan_points(cfg.sensors.height_scan.shape, cfg.sensors.height_scan.resolution)
    n_scan = scan_xy.shape[0] + 3
    geomid = np.zeros(max(n_rays, n_scan), dtype=np.int32)
    dist = np.zeros(max(n_rays, n_scan))
    group = np.zeros(6, dtype=np.uint8)
    group[C.TERRAIN_GEOM_GROUP] = 1
    default = np.array(C.DEFAULT_JOINT_POS)
    rng = np.random.default_rng(0)
    period = 1.0 / depth_cfg.rate_hz
    next_depth = np.zeros(num_envs)
    torso = idx.torso_body

    noise = cfg.robot.action_scale * action_noise

    def step():
        for i, (model, d) in enumerate(zip(models, datas)):
            d.ctrl[:] = default
            d.ctrl[:C.NUM_ACTIONS] += noise * rng.standard_normal(C.NUM_ACTIONS)
            for _ in range(cfg.env.decimation):
                mujoco.mj_step(model, d)
                if depth_cfg.enabled and d.time >= next_depth[i]:
                    next_depth[i] += period
                    origin, dirs = camera_rays(model, d, cam, rows, cols)
                    mujoco.mj_multiRay(model, d, origin, dirs.ravel(), None, 1, torso, geomid[:n_rays],
                                       dist[:n_rays], None, n_rays, -1)
            # height scan: the same number of rays in one C call, fanned out from above the base
            origin = d.qpos[:3] + np.array([0.0, 0.0, 5.0])
            target = np.zeros((n_scan, 3))
            target[3:, :2] = d.qpos[:2] + scan_xy
            target[:3, :2] = d.qpos[:2]
            dirs = target - origin
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            mujoco.mj_multiRay(model, d, origin, dirs.ravel(), group, 1, -1, geomid[:n_scan], dist[:n_scan],
                               None, n_scan, -1)

    return step


def run_sim_bench(cfg: PriorConfig, num_envs: int, seconds: float, threads: int, rounds: int = 5,
                  log=None, action_noise: float = 0.2, depth: bool = True) -> dict:
    """`seconds` of timing per loop, split into `rounds` interleaved rounds; rates are medians.
    All three loops move the leg targets by action_noise · N(0, 1) actions: 0.2 makes the robots fall
    every ~2 s (env resets ≈ 5× as often as in training once a policy walks), 0 holds the
    default pose (time-outs only: the steady state of a policy that walks). depth: the depth camera on in
    every loop (the service's step, whatever the preset says), or off in every loop (a privileged teacher's)."""
    cfg = cfg.model_copy(deep=True)
    cfg.sensors.depth.enabled = depth
    env_step, counts = env_loop(cfg, num_envs, threads, action_noise)
    loops = {"ceiling": ceiling_loop(cfg, num_envs, threads, action_noise), "env": env_step,
             "naive": naive_loop(cfg, num_envs, action_noise)}
    for step in loops.values():  # warm-up: first-call allocations, caches
        step()
    rates: dict[str, list[float]] = {name: [] for name in loops}
    for r in range(rounds):
        for name, step in loops.items():
            rates[name].append(_rate(step, seconds / rounds) * num_envs)
        if log:
            log(f"round {r + 1}/{rounds}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()))
    ceiling, env, naive = (float(np.median(rates[k])) for k in ("ceiling", "env", "naive"))
    # ratios: the median over rounds of each round's own ratio, so a load change between rounds cancels
    per_round = {f"{a}_over_{b}": np.array(rates[a]) / np.array(rates[b])
                 for a, b in (("env", "ceiling"), ("env", "naive"), ("ceiling", "naive"))}
    paired = {k: float(np.median(v)) for k, v in per_round.items()}
    return {
        "envs": num_envs, "threads": threads, "depth": list(cfg.sensors.depth.crop) if depth else None,
        "height_scan": list(cfg.sensors.height_scan.shape), "rounds": rounds, "action_noise": action_noise,
        "ceiling": round(ceiling, 1), "env": round(env, 1), "naive": round(naive, 1),
        **{k: round(v, 3) for k, v in paired.items()},
        "env_resets_per_step": round(counts["resets"] / max(counts["steps"], 1), 3),
        "spread": {k: [round(min(v), 1), round(max(v), 1)] for k, v in rates.items()},
        "round_ratios": {k: [round(float(x), 3) for x in v] for k, v in per_round.items()},
        "unit": "control steps per second, summed over envs",
    }
