"""`prior bench sim`: control steps per second (summed over envs), depth and height scan on,
measured side by side in one run:

- ceiling: a bare Batch.step(nstep=decimation) loop of the env's own model and sensors, with
  only ctrl writes between steps (what MuJoCo alone costs);
- env: LocomotionEnv.step, observations, rewards, terminations and resets included;
- naive: a hand-written loop over one MjData per env, mj_step × decimation, and mj_multiRay
  for the same depth rays (at the same 30 Hz) and the same height-scan rays, on one thread.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from prior_common.config.schema import PriorConfig
from prior_common.env import observations as O
from prior_common.env.scene import build_scene
from prior_common.robot import constants as C


def _timed(step, seconds: float, warmup: int = 3) -> float:
    for _ in range(warmup):
        step()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - start)


def bench_ceiling(cfg: PriorConfig, num_envs: int, threads: int, seconds: float) -> float:
    _, model, _ = build_scene(cfg)
    batch = mjbatch.Batch(model, num_envs, threads)
    ctrl = batch.bind("ctrl")
    batch.bind("sensordata")
    batch.reset(keyframe=0)
    rng = np.random.default_rng(0)
    default = np.array(C.DEFAULT_JOINT_POS)

    def step():
        ctrl[:] = default + 0.05 * rng.standard_normal(ctrl.shape)
        batch.step(nstep=cfg.env.decimation)

    return _timed(step, seconds) * num_envs


def bench_env(cfg: PriorConfig, num_envs: int, threads: int, seconds: float) -> float:
    from prior_common.env import LocomotionEnv

    env = LocomotionEnv(cfg, num_envs=num_envs, num_threads=threads)
    env.reset()
    rng = np.random.default_rng(0)
    return _timed(lambda: env.step(0.2 * rng.standard_normal((num_envs, 12))), seconds) * num_envs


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


def bench_naive(cfg: PriorConfig, num_envs: int, seconds: float) -> float:
    depth_cfg = cfg.sensors.depth
    bare = cfg.model_copy(deep=True)
    bare.sensors.depth.enabled = False
    _, model, idx = build_scene(bare)
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    for d in datas:
        mujoco.mj_resetDataKeyframe(model, d, 0)
        mujoco.mj_forward(model, d)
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

    def step():
        for i, d in enumerate(datas):
            d.ctrl[:] = default + 0.05 * rng.standard_normal(model.nu)
            for _ in range(cfg.env.decimation):
                mujoco.mj_step(model, d)
                if d.time >= next_depth[i]:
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

    return _timed(step, seconds, warmup=1) * num_envs


def run_sim_bench(cfg: PriorConfig, num_envs: int, seconds: float, threads: int) -> dict:
    cfg = cfg.model_copy(deep=True)
    cfg.sensors.depth.enabled = True
    ceiling = bench_ceiling(cfg, num_envs, threads, seconds)
    env = bench_env(cfg, num_envs, threads, seconds)
    naive = bench_naive(cfg, num_envs, seconds)
    return {
        "envs": num_envs, "threads": threads, "depth": list(cfg.sensors.depth.crop),
        "height_scan": list(cfg.sensors.height_scan.shape),
        "ceiling": round(ceiling, 1), "env": round(env, 1), "naive": round(naive, 1),
        "env_over_ceiling": round(env / ceiling, 3), "env_over_naive": round(env / naive, 3),
        "unit": "control steps per second, summed over envs",
    }
