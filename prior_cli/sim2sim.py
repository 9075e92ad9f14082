"""`prior sim2sim --connect ENDPOINT`: one Z1 in a plain MuJoCo loop, walking on the policy API.

The transfer check humanoid-gym users run, kept apart from the training env on purpose:

- the model is `prior sim export-mjcf` output (the Z1 and, with --terrain, its tile) loaded with
  `mujoco.MjModel.from_xml_path`, stepped with `mujoco.mj_step` (control period / physics timestep
  steps per action);
- the observation is built here from DEPLOY.md's contract only (o_t's 45 entries and scales, the gait
  phase advanced by Δt/T, depth as normalised planar distance from our own ray casting of the camera at
  30 Hz, a frame re-sent unchanged between camera frames), not from prior_common.env;
- actions come from `prior/policy/act` (PolicyClient) once per control period, paced at wall-clock
  50 Hz unless --no-realtime, and are applied as DEPLOY.md says: θ_target = q_default + scale · clip(a).

It reports the distance walked, falls, the velocity error (the same definitions as `prior eval`:
|v_xy − v_cmd| per step in the base frame, and over 1 s windows in the heading frame) and the round
trip latency of the API calls. A fall (tilt > 1 rad or the base below 0.3 m above the ground) resets
the robot and the policy's state (reset true), and the next episode begins.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# DEPLOY.md, "One proprio frame o_t (45)"
ANG_VEL_SCALE = 0.25
JOINT_VEL_SCALE = 0.05
COMMAND_SCALE = np.array([2.0, 2.0, 0.25])
MAX_TILT_RAD = 1.0
MIN_BASE_HEIGHT_M = 0.30
SPAWN_LIFT_M = 0.02


def register(sub) -> None:
    from prior_common.protocol.session import add_zenoh_arguments

    p = sub.add_parser("sim2sim", help="one Z1 in a plain MuJoCo loop (export-mjcf), acting through the policy API")
    add_zenoh_arguments(p, connect=True)
    p.add_argument("--terrain", default=None, help="a terrain tile under the robot (default: the bare plane)")
    p.add_argument("--level", type=int, default=5, help="difficulty row of that tile")
    p.add_argument("--command", default="0.5,0,0", help="VX,VY,WZ (m/s, m/s, rad/s)")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    p.add_argument("--episode-s", type=float, default=None, help="episode time limit (default: --seconds)")
    p.add_argument("--mjcf", default=None, help="an export-mjcf file to use instead of exporting one now")
    p.add_argument("--preset", default=None,
                   help="config for the export's PD gains and the gait phase when the server sends no config "
                        "(default: the served policy's)")
    p.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=True,
                   help="pace the loop at the control rate in wall-clock time (default on)")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for one action")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.set_defaults(func=cmd_sim2sim)


def parse_command(text: str) -> np.ndarray:
    parts = [float(x) for x in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"--command needs VX,VY,WZ, got {text!r}")
    return np.array(parts)


# ----------------------------------------------------------------------------- the model

def export_model(out: Path, preset: str, terrain: str | None, level: int) -> Path:
    """`prior sim export-mjcf --out OUT --preset P [--terrain T --level L]`."""
    import contextlib

    from prior_cli.sim import cmd_export

    args = argparse.Namespace(out=str(out), terrain=terrain, level=level, preset=preset, overrides=[])
    with contextlib.redirect_stdout(sys.stderr):  # its "wrote ..." line; stdout carries the JSON
        cmd_export(args)
    return out


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class Robot:
    """The exported Z1 in plain MuJoCo: names resolved once, our own sensing."""

    def __init__(self, model, joint_names: list[str], default_leg_q: list[float], depth_shape=None,
                 depth_cfg: dict | None = None):
        import mujoco

        self.mj = mujoco
        self.model, self.data = model, mujoco.MjData(model)
        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
        if min(jid) < 0:
            raise ValueError(f"the MJCF lacks leg joints {[n for n, j in zip(joint_names, jid) if j < 0]}")
        self.leg_qpos = np.array([model.jnt_qposadr[j] for j in jid])
        self.leg_dof = np.array([model.jnt_dofadr[j] for j in jid])
        act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in joint_names]
        if min(act) < 0:
            raise ValueError("the MJCF lacks actuators named after the leg joints")
        self.leg_act = np.array(act)
        self.default_leg_q = np.asarray(default_leg_q, float)
        self.key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "stand")
        self.pelvis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        self.torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self.camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "depth_camera")
        self.ground_group = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # terrain geoms (group 0), not the robot
        self.depth_shape = depth_shape
        if depth_shape is not None:
            d = depth_cfg or {}
            full_rows, _ = d.get("full_resolution", (45, 80))
            rows, cols = depth_shape
            self.near, self.far = float(d.get("near", 0.0)), float(d.get("far", 3.0))
            focal = (full_rows / 2) / math.tan(math.radians(float(d.get("fovy_deg", 58.0))) / 2)  # pixels
            u = (np.arange(cols) + 0.5 - cols / 2) / focal  # right
            v = -(np.arange(rows) + 0.5 - rows / 2) / focal  # up; row 0 at the top
            gu, gv = np.meshgrid(u, v)
            rays = np.stack([gu, gv, -np.ones_like(gu)], -1).reshape(-1, 3)  # camera frame: looks along -z
            self.ray_norm = np.linalg.norm(rays, axis=1)
            self.rays_cam = rays / self.ray_norm[:, None]
            self.depth_every = 1.0 / float(d.get("rate_hz", 30.0))
        self.reset()

    def reset(self) -> None:
        m, d = self.model, self.data
        if self.key >= 0:
            self.mj.mj_resetDataKeyframe(m, d, self.key)
        else:
            self.mj.mj_resetData(m, d)
        d.qpos[:3] = m.qpos0[:3] + [0.0, 0.0, SPAWN_LIFT_M]  # the export's spawn height (a tile's included)
        self.default_ctrl = d.ctrl.copy()
        self.default_ctrl[self.leg_act] = self.default_leg_q
        d.ctrl[:] = self.default_ctrl
        self.mj.mj_forward(m, d)

    # ---- state, from qpos/qvel only
    @property
    def rotation(self) -> np.ndarray:
        return quat_to_mat(self.data.qpos[3:7])

    def base_velocity(self) -> np.ndarray:
        """Linear velocity in the base frame (the free joint's is in the world frame)."""
        return self.rotation.T @ self.data.qvel[:3]

    def projected_gravity(self) -> np.ndarray:
        return self.rotation.T @ np.array([0.0, 0.0, -1.0])

    def yaw(self) -> float:
        w, x, y, z = self.data.qpos[3:7]
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def ground_height(self) -> float:
        """Terrain height under the base: a ray down from 2 m above it onto the terrain geoms."""
        geomid = np.zeros(1, np.int32)
        start = np.array([self.data.qpos[0], self.data.qpos[1], self.data.qpos[2] + 2.0])
        dist = self.mj.mj_ray(self.model, self.data, start, np.array([0.0, 0.0, -1.0]), self.ground_group, 1, -1,
                              geomid)
        return float(start[2] - dist) if dist >= 0 else 0.0

    def proprio(self, command: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        """o_t (45) exactly as DEPLOY.md's table."""
        d = self.data
        return np.concatenate([d.qvel[3:6] * ANG_VEL_SCALE,  # free joint: angular velocity in the body frame
                               self.projected_gravity(), command * COMMAND_SCALE,
                               d.qpos[self.leg_qpos] - self.default_leg_q, d.qvel[self.leg_dof] * JOINT_VEL_SCALE,
                               prev_action]).astype(np.float32)

    def depth(self) -> np.ndarray:
        """Normalised planar depth (rows, cols) of the head camera, by casting one ray per pixel."""
        m, d = self.model, self.data
        rot = d.cam_xmat[self.camera].reshape(3, 3)
        vec = (self.rays_cam @ rot.T).reshape(-1)
        n = self.rays_cam.shape[0]
        dist, geomid = np.zeros(n), np.zeros(n, np.int32)
        self.mj.mj_multiRay(m, d, d.cam_xpos[self.camera].copy(), vec, None, 1, self.torso, geomid, dist, None, n,
                            self.far * 2 + 10.0)
        planar = np.where(dist < 0, np.inf, dist / self.ray_norm)  # distance to the camera plane
        out = np.clip((planar - self.near) / (self.far - self.near), 0.0, 1.0)
        return out.reshape(self.depth_shape).astype(np.float32)

    def apply(self, action: np.ndarray, scale: float, clip: float) -> np.ndarray:
        a = np.clip(np.nan_to_num(np.asarray(action, float)), -clip, clip)
        self.data.ctrl[:] = self.default_ctrl
        self.data.ctrl[self.leg_act] = self.default_leg_q + scale * a
        return a

    def step(self, substeps: int) -> None:
        for _ in range(substeps):
            self.mj.mj_step(self.model, self.data)


# ----------------------------------------------------------------------------- the phase

def phase_clock(config: dict, preset: str | None, model, dt: float):
    """The gait phase generator of DEPLOY.md (prior_common.gait.GaitGenerator, with the run's gait
    config and its stride-speed calibration when the run used it)."""
    from prior_common.config.schema import PriorConfig
    from prior_common.gait.calibration import speed_map
    from prior_common.gait.generator import GaitGenerator

    if config:
        cfg = PriorConfig.model_validate(config)
    else:
        from prior_common.config.presets import load_preset

        cfg = load_preset(preset or "flat-blind")
    gen = GaitGenerator(None, cfg.gait, 1, dt)
    if cfg.gait.stride_speed_calibration:
        gen.set_speed_map(*speed_map(gen, model, cfg.gait.calibration_bridge_speed))
    return gen, cfg


# ----------------------------------------------------------------------------- the loop

def run_sim2sim(client, command: np.ndarray, seconds: float, terrain: str | None = None, level: int = 5,
                mjcf: str | None = None, preset: str | None = None, realtime: bool = True,
                episode_s: float | None = None, log=None) -> dict:
    import mujoco

    from prior_common.client import StateExpired

    info = client.info_typed()
    preset_given = preset is not None
    with tempfile.TemporaryDirectory() as tmp:
        source = preset
        if source is None and info.config:  # the served run's own config (its PD gains), as a JSON preset file
            source = str(Path(tmp) / f"{info.config.get('name', 'served')}.json")
            Path(source).write_text(json.dumps(info.config))
        source = source or info.preset or "flat-blind"
        path = Path(mjcf) if mjcf else export_model(Path(tmp) / "z1.xml", source, terrain, level)
        model = mujoco.MjModel.from_xml_path(str(path))
    preset = preset or info.preset or "flat-blind"
    dt = info.control_dt
    substeps = max(1, int(round(dt / model.opt.timestep)))
    spec = info.observation_spec
    depth_shape = tuple(spec["depth"].shape) if "depth" in spec else None
    gait, cfg = phase_clock(info.config, preset, model, dt)
    robot = Robot(model, info.joint_names, info.default_joint_pos, depth_shape, cfg.sensors.depth.model_dump())
    cmd = np.asarray(command, float)
    steps = int(round(seconds / dt))
    episode_steps = int(round((episode_s or seconds) / dt))
    window = max(1, int(round(1.0 / dt)))

    latencies, server_ms, batches = [], [], []
    falls, episodes = 0, 1
    distances, progress = [], 0.0
    vel_err_sum, vel_err_n, win_err_sum, win_n, yaw_rate_sum, vx_sum = 0.0, 0, 0.0, 0, 0.0, 0.0
    path_len = 0.0
    overruns = 0
    iterations = set()

    def new_episode():
        robot.reset()
        gait.reset(None, phase=0.0, commands=cmd[None])
        return robot.data.qpos[:2].copy()

    start_xy = new_episode()
    prev_action = np.zeros(12)
    reset, t_ep = True, 0
    frame, next_frame_t = None, 0.0
    win_xy, win_steps = start_xy.copy(), 0
    last_xy = start_xy.copy()
    wall0 = time.perf_counter()
    next_tick = wall0
    for step in range(steps):
        obs = {"proprio": robot.proprio(cmd, prev_action)[None], "phase": np.array([[gait.phase[0]]], np.float32)}
        if depth_shape is not None:
            sim_t = t_ep * dt
            if frame is None or reset or sim_t + 1e-9 >= next_frame_t:  # a new camera frame at 30 Hz
                frame = robot.depth()
                next_frame_t = (0.0 if reset else next_frame_t) + robot.depth_every
            obs["depth"] = frame[None]
        t0 = time.perf_counter()
        try:
            reply = client.act_reply(obs, reset=np.array([reset]))
        except StateExpired:  # the server lost our state (restart, TTL): a new episode for the policy
            reply = client.act_reply(obs, reset=np.array([True]))
        latencies.append(time.perf_counter() - t0)
        server_ms.append(reply.server_ms)
        batches.append(reply.batch)
        iterations.add(reply.iteration)
        prev_action = robot.apply(reply.actions[0], info.action_scale, info.clip_actions)
        reset = False
        robot.step(substeps)
        gait.step(cmd[None])
        t_ep += 1

        # metrics, as prior eval takes them (services/learner/evaluation/rollout.py)
        xy = robot.data.qpos[:2].copy()
        path_len += float(np.linalg.norm(xy - last_xy))
        last_xy = xy
        tilt = robot.projected_gravity()[2] > -math.cos(MAX_TILT_RAD)
        fell = bool(tilt or robot.data.qpos[2] - robot.ground_height() < MIN_BASE_HEIGHT_M
                    or not np.all(np.isfinite(robot.data.qpos)))
        if fell:
            falls += 1
            if log:
                log(f"[sim2sim] fall at t = {(step + 1) * dt:.2f} s ({'tilt' if tilt else 'low base'})")
        else:
            v = robot.base_velocity()
            vel_err_sum += float(np.linalg.norm(v[:2] - cmd[:2]))
            vel_err_n += 1
            yaw_rate_sum += float(robot.data.qvel[5])
            vx_sum += float(v[0])
            if episodes == 1:
                progress = max(progress, float(np.linalg.norm(xy - start_xy)))
            win_steps += 1
            if win_steps >= window:
                yaw = robot.yaw()
                dxy = (xy - win_xy) / (window * dt)
                vh = np.array([math.cos(yaw) * dxy[0] + math.sin(yaw) * dxy[1],
                               -math.sin(yaw) * dxy[0] + math.cos(yaw) * dxy[1]])
                win_err_sum += float(np.linalg.norm(vh - cmd[:2]))
                win_n += 1
                win_xy, win_steps = xy.copy(), 0
        ended = fell or t_ep >= episode_steps
        if ended or step + 1 == steps:
            distances.append(float(np.linalg.norm(xy - start_xy)))
            if ended and step + 1 < steps:
                start_xy = new_episode()
                last_xy, win_xy, win_steps = start_xy.copy(), start_xy.copy(), 0
                prev_action, reset, t_ep, frame = np.zeros(12), True, 0, None
                episodes += 1
        if realtime:  # 50 Hz in wall-clock time; a late step starts the schedule over (no catching up)
            next_tick += dt
            now = time.perf_counter()
            if now < next_tick:
                time.sleep(next_tick - now)
            else:
                overruns += 1
                next_tick = now
    wall = time.perf_counter() - wall0
    lat = np.asarray(latencies) * 1e3
    return {
        "terrain": terrain or "plane", "level": level if terrain else None, "command": cmd.tolist(),
        "seconds": steps * dt, "steps": steps, "control_dt": dt, "physics_substeps": substeps,
        "policy": {"checkpoint": info.checkpoint, "iteration": sorted(iterations), "preset": info.preset,
                   "backend": info.backend, "symmetric_inference": info.symmetric_inference},
        "episodes": episodes, "falls": falls, "fall_free": falls == 0,
        "distance_m": float(sum(distances)), "progress_first_episode_m": progress, "path_m": path_len,
        "mean_vel_error": vel_err_sum / max(vel_err_n, 1), "mean_vel_error_1s": win_err_sum / max(win_n, 1),
        "mean_forward_velocity": vx_sum / max(vel_err_n, 1), "mean_yaw_rate": yaw_rate_sum / max(vel_err_n, 1),
        "latency_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                       "p99": float(np.percentile(lat, 99)), "max": float(lat.max()), "mean": float(lat.mean()),
                       "server_mean": float(np.mean(server_ms))},
        "batch_mean": float(np.mean(batches)), "realtime": realtime, "wall_s": wall,
        "realtime_factor": steps * dt / wall, "overruns": overruns if realtime else None,  # steps later than 20 ms
        "mjcf": "given" if mjcf else "prior sim export-mjcf --preset " + (
            "<the served run's config>" if info.config and not preset_given else preset)
                + (f" --terrain {terrain} --level {level}" if terrain else ""),
    }


def cmd_sim2sim(args) -> int:
    from prior_common.client import PolicyClient

    command = parse_command(args.command)
    log = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    client = PolicyClient(connect=args.connect, zenoh_config=args.zenoh_config, timeout_s=args.timeout)
    try:
        result = run_sim2sim(client, command, args.seconds, args.terrain, args.level, args.mjcf, args.preset,
                             args.realtime, args.episode_s, log)
        try:
            client.release()
        except Exception:  # noqa: BLE001 - the server may be gone already
            pass
    finally:
        client.close()
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0
