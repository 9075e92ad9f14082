"""LocomotionEnv: N Z1 envs on one mujoco.batch.Batch, each on its own terrain tile.

The hot path has no Python loop over envs: physics and depth run in C on the batch's thread
pool (`Batch.step(nstep=decimation)`, the depth rangefinder at 30 Hz inside it), the height
scan and the terrain under the feet are exact lookups in the tile's box geometry (terrain.HeightLookup), and
observations, rewards and terminations are numpy over (N, …) arrays. Done envs are reset in
place; the observation returned for them is the first of their new episode.
"""

from __future__ import annotations

import numpy as np
import mujoco
from mujoco import batch as mjbatch

from prior_common.config.schema import PriorConfig
from prior_common.env import observations as O
from prior_common.env.commands import (commanded_distance, heading_yaw_rate, integrate_commanded_pose, sample_commands,
                                       sample_headings, wrap_angle)
from prior_common.env.randomization import DomainRandomizer
from prior_common.env.rewards import StepState, compute_rewards
from prior_common.env.scene import PARKED_HALF, PARKED_Z, build_scene
from prior_common.env.terminations import TerminationState, compute_terminations
from prior_common.gait.calibration import speed_map
from prior_common.gait.generator import GaitGenerator
from prior_common.robot import constants as C
from prior_common.robot.z1 import STANDING_BASE_HEIGHT
from prior_common.terrain.curriculum import TerrainCurriculum
from prior_common.terrain.geometry import distance_to_edges
from prior_common.terrain.grid import TerrainGrid
from prior_common.terrain.height_lookup import HeightLookup


class LocomotionEnv:
    def __init__(self, cfg: PriorConfig, num_envs: int | None = None, num_threads: int | None = None,
                 seed: int | None = None, full_footprint: bool = False):
        self.cfg = cfg
        self.num_envs = n = int(num_envs or cfg.env.num_envs)
        self.seed = cfg.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.dt = cfg.env.control_dt
        self.max_episode_length = int(round(cfg.env.episode_s / self.dt))
        self.spec, self.model, self.idx = build_scene(cfg, full_footprint)
        threads = cfg.env.num_threads if num_threads is None else num_threads
        self.batch = mjbatch.Batch(self.model, n, threads)
        b = self.batch
        # Bind derived fields before the first call, or they read zeros until the next one.
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.sensordata, self.xpos, self.xmat = b.bind("sensordata"), b.bind("xpos"), b.bind("xmat")
        self.actuator_force = b.bind("actuator_force")
        self.geom_pos, self.geom_size = b.expand("geom_pos"), b.expand("geom_size")
        self.geom_rbound, self.geom_aabb = b.expand("geom_rbound"), b.expand("geom_aabb")

        self.grid = TerrainGrid(cfg.terrain)
        self.curriculum = TerrainCurriculum(cfg.terrain, self.grid, n, self.rng)
        self.randomizer = DomainRandomizer(cfg.randomization, b, self.model, self.idx, self.rng)
        self.gait = GaitGenerator(None, cfg.gait, n, self.dt)
        if cfg.gait.stride_speed_calibration:
            self.gait.set_speed_map(*speed_map(self.gait, self.model, cfg.gait.calibration_bridge_speed))
        self.terms = {k: t for k, t in cfg.rewards.terms.items() if t.weight != 0.0}

        m = self.model
        self.default_q = np.array(C.DEFAULT_JOINT_POS)
        self.default_leg_q = self.default_q[: C.NUM_ACTIONS]
        jr = m.jnt_range[[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in C.JOINT_NAMES]]
        self.q_limits_all = jr
        mid, half = jr[:12].mean(1), (jr[:12, 1] - jr[:12, 0]) / 2
        self.q_limits = np.stack([mid - 0.95 * half, mid + 0.95 * half], axis=1)
        self.noise_scale = O.proprio_noise_scale(cfg.sensors.noise)
        hs = cfg.sensors.height_scan
        self.scan_shape = hs.shape
        self.scan_points = O.height_scan_points(self.scan_shape, hs.resolution)
        self.heights = HeightLookup.from_grid(self.grid)
        self.sole_offset = np.array([0.03, 0.0, -0.05])  # ankle-roll body frame → sole centre

        # per-env buffers
        self.actions = np.zeros((n, 12))
        self.prev_actions = np.zeros((n, 12))
        self.commands = np.zeros((n, 3))
        self.heading = np.zeros(n)  # target heading of the steered commands (rad)
        self.steered = np.zeros(n, dtype=bool)  # ω_z of this env's command comes from its heading error
        self.episode_length = np.zeros(n, dtype=np.int64)
        self.judged = np.ones(n, dtype=bool)  # False: a staggered first episode, which the curriculum does not judge
        self.episode_return = np.zeros(n)
        self.start_xy = np.zeros((n, 2))
        self.commanded_xy = np.zeros((n, 2))  # where exact tracking of the episode's commands would be
        self.commanded_yaw = np.zeros(n)
        self.air_time = np.zeros((n, 2))
        self.was_contact = np.ones((n, 2), dtype=bool)
        self.prev_foot_pos = np.zeros((n, 2, 3))
        self.prev_qd = np.zeros((n, 12))
        self.prev_q = np.zeros((n, 12))
        self.depth_bias = np.zeros(n)
        self._depth_raw: np.ndarray | None = None  # the frame behind _depth_obs
        self._depth_obs: np.ndarray | None = None
        self._depth_stale = np.ones(n, dtype=bool)  # reset since: redraw the noise with the new bias
        self.box_pos = np.zeros((n, cfg.terrain.max_boxes, 3))
        self.box_size = np.zeros((n, cfg.terrain.max_boxes, 3))
        self.edges = np.zeros((n,) + self.grid.edge_table.shape[2:])
        self.tile = np.zeros((n, 2), dtype=np.int64)
        self.diverged = np.zeros(n, dtype=bool)
        self.total_steps = 0
        self._obs: dict[str, np.ndarray] = {}
        self._first_reset = True
        self._step_heights = None  # (base, feet, scan) terrain heights of the current step's evaluation
        self._step_kinematics = None  # and its base and leg kinematics

    # ---- public API -----------------------------------------------------------------------

    @property
    def observation_spec(self) -> dict[str, tuple[tuple[int, ...], str]]:
        spec = {
            "proprio": ((O.PROPRIO_DIM,), "float32"), "proprio_clean": ((O.PROPRIO_DIM,), "float32"),
            "phase": ((1,), "float32"), "height_scan": ((int(np.prod(self.scan_shape)),), "float32"),
            "base_lin_vel": ((3,), "float32"), "privileged": ((8,), "float32"),
        }
        if self.cfg.sensors.depth.enabled:
            spec["depth"] = (tuple(self.cfg.sensors.depth.crop), "float32")
        return spec

    def reset(self, stagger: bool = False) -> dict[str, np.ndarray]:
        """Restart every env (a learner's restart, not the end of episodes: the curriculum does not judge it).

        stagger: each env's episode clock starts at a uniform draw in [0, max_episode_length) (legged_gym's
        `init_at_random_ep_len`), so that the episodes do not all end together. Without it every env starts
        its episode at once and, since most episodes time out, they stay in step: each 24-step rollout then
        holds one half second of episode time (every env just spawned, or every env at its 10 s command change)
        instead of a spread of them. Those first, shortened episodes are not judged by the curriculum, nor counted in
        the logged episode length and return."""
        self.reset_ids(np.arange(self.num_envs), judge=False)
        if stagger:
            self.episode_length[:] = self.rng.integers(0, self.max_episode_length, self.num_envs)
            self.judged[:] = False
        self._first_reset = False
        self._obs = self._observe()
        return self._obs

    def terrain_levels(self) -> dict[str, list[int]] | None:
        """The curriculum's state, each terrain type's env levels (a checkpoint keeps it); None without one."""
        return self.curriculum.levels_per_type() if self.cfg.env.curriculum else None

    def restore_terrain_levels(self, saved: dict[str, list[int]]) -> int:
        """Put the envs at a run's saved levels (TerrainCurriculum.restore_levels); they move there at their
        next reset (a resumed learner resets every env). Returns how many envs took a saved level."""
        return self.curriculum.restore_levels(saved) if self.cfg.env.curriculum else 0

    def get_observations(self) -> dict[str, np.ndarray]:
        return self._obs

    def reset_ids(self, ids: np.ndarray, judge: bool = True) -> None:
        """Reset these envs; with `judge` (episodes that ended), the curriculum first moves them."""
        ids = np.asarray(ids, dtype=np.int64)
        if ids.size == 0:
            return
        if judge and not self._first_reset and self.cfg.env.curriculum:
            self._judge(ids[self.judged[ids]])
        self.judged[ids] = True
        self._place_terrain(ids)
        self.randomizer.apply(ids, self.batch)
        b = self.batch
        b.reset(ids, keyframe=0, stage=mujoco.mjtStage.mjSTAGE_NONE)
        rows, cols = self.tile[ids, 0], self.tile[ids, 1]
        pos, quat, q, lin, ang = self.randomizer.initial_state(
            ids, self.default_q, self.grid.spawn_z[rows, cols], np.full(ids.size, STANDING_BASE_HEIGHT + 0.02),
            self.q_limits_all)
        qpos = self.qpos[ids]
        qpos[:, :3], qpos[:, 3:7] = pos, quat
        qpos[:, self.idx.joint_qpos_adr] = q
        self.qpos[ids] = qpos
        qvel = np.zeros((ids.size, self.model.nv))
        qvel[:, :3], qvel[:, 3:6] = lin, ang
        self.qvel[ids] = qvel
        ctrl = self.ctrl[ids]
        ctrl[:] = self.default_q
        self.ctrl[ids] = ctrl
        b.forward(ids)

        self._new_commands(ids)
        self.gait.reset(ids, phase=0.0, commands=self.commands[ids])
        self.actions[ids] = 0.0
        self.prev_actions[ids] = 0.0
        self.episode_length[ids] = 0
        self.episode_return[ids] = 0.0
        self.start_xy[ids] = pos[:, :2]
        self.commanded_xy[ids] = pos[:, :2]
        self.commanded_yaw[ids] = O.yaw_of(quat)
        self.air_time[ids] = 0.0
        self.was_contact[ids] = True
        self.prev_qd[ids] = 0.0
        self.prev_q[ids] = q[:, :12]
        self.diverged[ids] = False
        d = self.cfg.sensors.depth
        self._depth_stale[ids] = True
        self.depth_bias[ids] = self.rng.uniform(d.bias[0], d.bias[1], ids.size) if self.cfg.sensors.noise.enabled else 0.0
        self.prev_foot_pos[ids] = self._foot_positions(ids)

    def _judge(self, ids: np.ndarray) -> None:
        """The curriculum moves these envs, whose episodes ended, by how far they walked."""
        if ids.size == 0:
            return
        walked = np.linalg.norm(self.qpos[ids, :2] - self.start_xy[ids], axis=1)
        # over the full episode length (Rudin et al., Isaac Lab), not the time it lasted: a robot that
        # tracks well and then falls early has walked less than half of it and is demoted. The distance
        # is the commanded pose's displacement, not speed × time: a yaw command curls the path, and a
        # robot that followed it exactly must not be demoted for ending near its start.
        remaining_s = (self.max_episode_length - self.episode_length[ids]) * self.dt
        commanded = commanded_distance(self.start_xy[ids], self.commanded_xy[ids], self.commands[ids], remaining_s)
        self.curriculum.update(ids, walked, commanded)

    def step(self, actions: np.ndarray):
        """One control step of every env: (obs, reward, terminated, truncated, info). Done envs are reset in
        place (their obs is the new episode's first). info: "log" (scalar means over the batch), "time_outs",
        "episode_return_done" (the returns of the envs done, in env order), "terminations" (name -> (N,) bool,
        the failure terminations each env met this step, before its reset) and "reward_terms" (name -> (N,),
        each weighted reward term of this step; they sum to the reward unless rewards.only_positive clips it)."""
        cfg, n = self.cfg, self.num_envs
        actions = np.asarray(actions, dtype=np.float64).reshape(n, 12)
        bad = ~np.all(np.isfinite(actions), axis=1)
        actions = np.where(bad[:, None], 0.0, np.clip(actions, -cfg.robot.clip_actions, cfg.robot.clip_actions))
        self.prev_actions[:] = self.actions
        self.actions[:] = actions
        ctrl = np.broadcast_to(self.default_q, (n, C.NUM_JOINTS)).copy()
        ctrl[:, :12] += cfg.robot.action_scale * actions
        self.ctrl[:] = ctrl
        try:
            self.batch.step(nstep=cfg.env.decimation)
        except mjbatch.SimulationError as err:  # those sims kept their pre-call state
            self.diverged[np.asarray(err.ids, dtype=np.int64)] = True
        self.total_steps += 1
        self.episode_length += 1
        self.commanded_xy, self.commanded_yaw = integrate_commanded_pose(
            self.commanded_xy, self.commanded_yaw, self.commands, self.dt)

        self._resample_commands()
        self.gait.step(self.commands)
        state, failed, reasons, timed_out = self._evaluate()
        reward, parts = compute_rewards(state, self.terms, cfg.rewards.only_positive)
        diverged = reasons["diverged"]
        if np.any(diverged):  # a blown-up sim earns only the termination penalty
            for name, value in parts.items():
                if name != "termination":
                    value[diverged] = 0.0
            reward = np.where(diverged, parts["termination"] if "termination" in parts else 0.0, reward)
        self.episode_return += reward
        self.prev_foot_pos[:] = state.foot_pos
        self.prev_qd[:] = state.qd
        self.prev_q[:] = state.q

        done = failed | timed_out
        done_ids = np.flatnonzero(done)
        log = self._log(parts, reasons, failed, done_ids, state.base_lin_vel)
        finished_returns = self.episode_return[done_ids].copy()
        if done_ids.size:
            self.reset_ids(done_ids)
        pushed = self._push()
        self._steer()
        self._obs = self._observe(np.union1d(done_ids, pushed) if pushed.size else done_ids)
        self._step_heights = self._step_kinematics = None
        info = {"log": log, "time_outs": timed_out & ~failed, "episode_return_done": finished_returns,
                "terminations": reasons, "reward_terms": parts}
        return self._obs, reward.astype(np.float32), failed, timed_out & ~failed, info

    # ---- terrain ------------------------------------------------------------------------------

    def _place_terrain(self, ids: np.ndarray) -> None:
        rows, cols = self.curriculum.levels[ids], self.curriculum.cols[ids]
        self.tile[ids, 0], self.tile[ids, 1] = rows, cols
        pos, size = self.grid.box_pos[rows, cols].copy(), self.grid.box_size[rows, cols].copy()
        self.box_pos[ids], self.box_size[ids] = pos, size
        self.edges[ids] = self.grid.edge_table[rows, cols]
        unused = size[..., 2] <= 0
        pos[unused] = (0.0, 0.0, PARKED_Z)
        size[unused] = PARKED_HALF
        g = self.idx.box_geoms
        self.geom_pos[ids[:, None], g] = pos
        self.geom_size[ids[:, None], g] = size
        self.geom_rbound[ids[:, None], g] = np.linalg.norm(size, axis=-1)
        aabb = np.zeros(size.shape[:-1] + (6,))
        aabb[..., 3:] = size
        self.geom_aabb[ids[:, None], g] = aabb

    def terrain_description(self) -> dict:
        d = self.grid.description()
        d["env_tiles"] = self.tile.astype(np.int32)
        return d

    # ---- sensing ------------------------------------------------------------------------------

    def _foot_positions(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Sole centres (n, 2, 3) of envs ids (default all): the foot bodies' frames applied to the sole offset."""
        ids = slice(None) if ids is None else ids
        xp = self.xpos[ids][:, self.idx.foot_bodies]
        rot = self.xmat[ids][:, self.idx.foot_bodies].reshape(-1, 2, 3, 3)
        return xp + rot @ self.sole_offset

    def _terrain_heights(self, ids: np.ndarray | None = None, feet: np.ndarray | None = None):
        """Terrain height (exact, from the tile's boxes) under the base (n,), the soles (n, 2) and
        the yaw-aligned height-scan points (n, P) of envs ids (default all); feet: their sole
        positions if already computed."""
        feet = self._foot_positions(ids) if feet is None else feet
        ids = slice(None) if ids is None else ids
        qpos = self.qpos[ids]
        base = qpos[:, :3]
        yaw = O.yaw_of(qpos[:, 3:7])
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        px, py = self.scan_points[:, 0][None], self.scan_points[:, 1][None]
        scan_xy = np.stack([base[:, :1] + c * px - s * py, base[:, 1:2] + s * px + c * py], axis=-1)
        xy = np.concatenate([base[:, None, :2], feet[:, :, :2], scan_xy], axis=1)  # (n, 3+P, 2)
        h = self.heights(self.tile[ids, 0] * self.grid.cols + self.tile[ids, 1], xy)
        return h[:, 0], h[:, 1:3], h[:, 3:]

    def _base_height_scan(self, scan_h: np.ndarray) -> np.ndarray | None:
        """The base (n,) above the mean of its height-scan points, where base_height's `scan_weight` uses it; else None."""
        term = self.terms.get("base_height")
        if term is None or float(term.params.get("scan_weight", 0.0)) == 0 or scan_h.shape[1] == 0:
            return None
        return np.nan_to_num(self.qpos[:, 2] - scan_h.mean(axis=1))

    def _some_term_sets(self, param: str) -> bool:
        return any(float(term.params.get(param, 0.0)) > 0 for term in self.terms.values())

    def _heading_error(self) -> np.ndarray | None:
        """heading − yaw (n,) of steered envs, 0 elsewhere, where a term tracks velocity in the heading frame."""
        if not self._some_term_sets("heading_weight"):
            return None
        return np.where(self.steered, wrap_angle(self.heading - O.yaw_of(self.qpos[:, 3:7])), 0.0)

    def _bearing_error(self, radius: float = 0.5) -> np.ndarray | None:
        """bearing from the episode's start − yaw (n,) where a term tracks velocity away from the start: envs over
        `radius` from it whose command is straight or steered (one told to turn in place or circle is not)."""
        if not self._some_term_sets("bearing_weight"):
            return None
        d = self.qpos[:, :2] - self.start_xy
        error = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - O.yaw_of(self.qpos[:, 3:7]))
        applies = (np.linalg.norm(d, axis=1) > radius) & (self.steered | (self.commands[:, 2] == 0))
        return np.where(applies, error, 0.0)

    def _foot_height_ahead(self, feet: np.ndarray, feet_vel: np.ndarray, feet_h: np.ndarray) -> np.ndarray | None:
        """Soles (n, 2) above the highest terrain from under them to swing_height's `lookahead` ahead along
        their horizontal travel (the base's heading for a foot moving slower than 0.1 m/s); None at lookahead 0."""
        term = self.terms.get("swing_height")
        lookahead = float(term.params.get("lookahead", 0.0)) if term is not None else 0.0
        if lookahead <= 0:
            return None
        yaw = O.yaw_of(self.qpos[:, 3:7])
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)[:, None, :]  # (n, 1, 2)
        v = np.nan_to_num(feet_vel[:, :, :2])
        speed = np.linalg.norm(v, axis=-1, keepdims=True)
        direction = np.where(speed > 0.1, v / np.maximum(speed, 1e-9), heading)  # (n, 2, 2)
        # samples every 5 cm: finer than any riser's tread, so no step edge falls between two of them
        steps = np.linspace(0.0, lookahead, int(np.ceil(lookahead / 0.05)) + 1)[1:]
        xy = feet[:, :, None, :2] + direction[:, :, None, :] * steps[None, None, :, None]  # (n, 2, S, 2)
        n = feet.shape[0]
        ahead = self.heights(self.tile[:, 0] * self.grid.cols + self.tile[:, 1], xy.reshape(n, -1, 2))
        ground = np.maximum(feet_h, np.fmax.reduce(ahead.reshape(n, 2, -1), axis=2))
        return np.nan_to_num(feet[:, :, 2] - ground)

    def _depth(self, peek: bool = False) -> np.ndarray | None:
        """The normalised, noisy depth image (N, rows, cols). The rangefinder renews a frame at 30 Hz
        while control runs at 50 Hz, so only envs whose frame changed (or that were reset: new
        bias) are normalised and noised again; a repeated frame keeps its noise, as a camera's does.
        peek: the same image, leaving the kept frames as they are (an extra observation)."""
        d = self.cfg.sensors.depth
        if not d.enabled:
            return None
        rows, cols = d.crop
        raw = self.sensordata[:, self.idx.depth_adr:self.idx.depth_adr + rows * cols].reshape(-1, rows, cols)
        if self._depth_raw is None:
            self._depth_raw, self._depth_obs = raw.copy(), np.zeros(raw.shape, np.float32)
            self._depth_stale[:] = True
        ids = np.flatnonzero(self._depth_stale | np.any(raw != self._depth_raw, axis=(1, 2)))
        if ids.size:
            fresh = raw[ids]
            depth = O.normalise_depth(fresh, d.near, d.far)
            if self.cfg.sensors.noise.enabled:
                depth = O.depth_noise(depth, self.depth_bias[ids], d.noise_std, d.hole_prob, d.near, d.far, self.rng)
            if peek:
                out = self._depth_obs.copy()
                out[ids] = depth
                return out
            self._depth_raw[ids], self._depth_obs[ids] = fresh, depth
        if not peek:
            self._depth_stale[:] = False
        return self._depth_obs.copy()

    def full_depth(self) -> np.ndarray:
        """Noise-free 45×80 footprint (normalised), only on an env built with full_footprint=True."""
        d = self.cfg.sensors.depth
        rows, cols = d.full_resolution
        raw = self.sensordata[:, self.idx.full_depth_adr:self.idx.full_depth_adr + rows * cols].reshape(-1, rows, cols)
        return O.normalise_depth(raw, d.near, d.far)

    def raw_depth(self) -> np.ndarray:
        """Rangefinder depth (m, −1 on a miss) of the kept window, before normalisation and noise."""
        rows, cols = self.cfg.sensors.depth.crop
        return self.sensordata[:, self.idx.depth_adr:self.idx.depth_adr + rows * cols].reshape(-1, rows, cols).copy()

    def _kinematics(self, ids: np.ndarray | None = None):
        ids = slice(None) if ids is None else ids
        qpos, qvel = self.qpos[ids], self.qvel[ids]
        quat = qpos[:, 3:7]
        lin = O.quat_rotate_inverse(quat, qvel[:, :3])  # free joint: world linear velocity
        ang = qvel[:, 3:6].copy()  # free joint: body-frame angular velocity
        gravity = O.quat_rotate_inverse(quat, np.broadcast_to([0.0, 0.0, -1.0], (quat.shape[0], 3)))
        q = qpos[:, self.idx.leg_qpos_adr]
        qd = qvel[:, self.idx.leg_dof_adr]
        return quat, lin, ang, gravity, q, qd

    def _observe(self, reset_ids: np.ndarray | None = None, peek: bool = False) -> dict[str, np.ndarray]:
        """Observations of every env. Inside step the terrain heights of this step's evaluation are
        reused, except for the envs just reset or pushed (reset_ids); peek: see _depth."""
        if self._step_heights is None or reset_ids is None:
            quat, lin, ang, gravity, q, qd = self._kinematics()
            base_h, _, scan_h = self._terrain_heights()
        else:
            quat, lin, ang, gravity, q, qd = (k.copy() for k in self._step_kinematics)
            base_h, _, scan_h = (h.copy() for h in self._step_heights)
            if reset_ids.size:
                for whole, part in zip((quat, lin, ang, gravity, q, qd), self._kinematics(reset_ids)):
                    whole[reset_ids] = part
                base_h[reset_ids], _, scan_h[reset_ids] = self._terrain_heights(reset_ids)
        clean = O.proprio(ang, gravity, self.commands, q - self.default_leg_q, qd, self.actions)
        noisy = clean
        if self.cfg.sensors.noise.enabled:
            noisy = clean + self.rng.uniform(-1, 1, clean.shape).astype(np.float32) * self.noise_scale
        scan = np.clip(self.qpos[:, 2:3] - self.cfg.sensors.height_scan.offset - scan_h, -1.0, 1.0)
        contact, force = self._foot_contact()
        privileged = np.concatenate([
            contact.astype(np.float64), np.linalg.norm(force, axis=2) / 400.0,
            self.randomizer.sampled_friction[:, None], (self.qpos[:, 2] - base_h)[:, None],
            self.randomizer.sampled_payload[:, None] / 5.0, self.gait.stance_ratio[:, None]], axis=1)
        obs = {
            "proprio": noisy.astype(np.float32), "proprio_clean": clean,
            "phase": self.gait.phase[:, None].astype(np.float32),
            "height_scan": scan.astype(np.float32), "base_lin_vel": lin.astype(np.float32),
            "privileged": privileged.astype(np.float32),
        }
        depth = self._depth(peek)
        if depth is not None:
            obs["depth"] = depth
        return obs

    def _foot_contact(self):
        adr = self.idx.foot_contact_adr
        sd = self.sensordata
        found = np.stack([sd[:, a] for a in adr], axis=1) > 0
        force = np.stack([sd[:, a + 1:a + 4] for a in adr], axis=1)
        return found, force

    # ---- dynamics bookkeeping --------------------------------------------------------------------

    def _resample_commands(self) -> None:
        every = int(round(self.cfg.commands.resample_s / self.dt))
        ids = np.flatnonzero(self.episode_length % every == 0)
        if ids.size:
            self._new_commands(ids)

    def _push(self) -> np.ndarray:
        """randomization.push_interval_s: every that many seconds of an episode the base's planar velocity is set to
        U(±push_vel) per axis (legged_gym's push), after this step's rewards, so the next step starts pushed and this
        step's observation shows it. Returns the envs pushed."""
        r = self.cfg.randomization
        if not (r.enabled and r.push_interval_s > 0):
            return np.zeros(0, dtype=np.int64)
        every = max(1, int(round(r.push_interval_s / self.dt)))
        ids = np.flatnonzero((self.episode_length > 0) & (self.episode_length % every == 0))
        if ids.size:
            qvel = self.qvel[ids]
            qvel[:, :2] = self.rng.uniform(-r.push_vel, r.push_vel, (ids.size, 2))
            self.qvel[ids] = qvel
            self.batch.forward(ids)
        return ids

    def _new_commands(self, ids: np.ndarray) -> None:
        cfg = self.cfg.commands
        self.commands[ids] = sample_commands(cfg, ids.size, self.rng)
        if cfg.heading_fraction > 0:
            self.steered[ids], self.heading[ids] = sample_headings(cfg, self.commands[ids], self.rng)
            self._steer(ids)

    def _steer(self, ids: np.ndarray | None = None) -> None:
        """Set the yaw-rate command of steered envs from their heading error (every step, before observing)."""
        ids = np.flatnonzero(self.steered) if ids is None else ids[self.steered[ids]]
        if ids.size:
            yaw = O.yaw_of(self.qpos[ids, 3:7])
            self.commands[ids, 2] = heading_yaw_rate(self.cfg.commands, self.heading[ids], yaw)

    def _evaluate(self):
        cfg = self.cfg
        self._step_kinematics = quat, lin, ang, gravity, q, qd = self._kinematics()
        feet = self._foot_positions()
        self._step_heights = self._terrain_heights(feet=feet)
        base_h, feet_h, scan_h = self._step_heights
        contact, force = self._foot_contact()
        self.air_time += self.dt
        first = contact & ~self.was_contact
        air_at_touchdown = np.where(first, self.air_time, 0.0)
        self.air_time[contact] = 0.0
        self.was_contact[:] = contact
        edge = distance_to_edges(self.edges, feet[:, :, :2])
        feet_vel = (feet - self.prev_foot_pos) / self.dt

        height = self.qpos[:, 2] - base_h
        failed, reasons = compute_terminations(TerminationState(
            projected_gravity=gravity, base_height=height, base_contact=self.sensordata[:, self.idx.base_contact_adr],
            qpos=self.qpos, qvel=self.qvel, sim_error=self.diverged), cfg.env.termination)
        diverged = reasons["diverged"]
        timed_out = self.episode_length >= self.max_episode_length

        state = StepState(
            dt=self.dt, commands=self.commands, base_lin_vel=lin, base_ang_vel=ang, projected_gravity=gravity,
            base_height=np.nan_to_num(height), q=np.nan_to_num(q), qd=np.nan_to_num(qd), qd_prev=self.prev_qd,
            dq=np.nan_to_num(q - self.prev_q), q_limits=self.q_limits, q_default=self.default_leg_q,
            torques=self.actuator_force[:, :12], action=self.actions, prev_action=self.prev_actions,
            foot_pos=feet, foot_vel=feet_vel, foot_height=feet[:, :, 2] - feet_h,
            foot_contact=contact, foot_force=force, first_contact=first, air_time_at_touchdown=air_at_touchdown,
            foot_edge_distance=edge, failed=failed, theta_d=self.gait.theta_d, dtheta_d=self.gait.dtheta_d,
            contact_ref=self.gait.contact_ref, standing=self.gait.standing, ankle_idx=self.gait.ankle_indices,
            foot_height_ahead=self._foot_height_ahead(feet, feet_vel, feet_h),
            base_height_scan=self._base_height_scan(scan_h), heading_error=self._heading_error(),
            bearing_error=self._bearing_error(),
        )
        if np.any(diverged):  # keep NaNs out of rewards; those envs are reset right after
            for name in ("base_lin_vel", "base_ang_vel", "projected_gravity", "foot_vel", "foot_height", "torques",
                         "foot_pos", "foot_force", "qd_prev"):
                setattr(state, name, np.nan_to_num(getattr(state, name), nan=0.0, posinf=0.0, neginf=0.0))
            state.foot_edge_distance = np.nan_to_num(state.foot_edge_distance, nan=np.inf)
        return state, failed, reasons, timed_out

    def _log(self, parts, reasons, failed, done_ids, base_lin_vel) -> dict[str, float]:
        names = list(parts)  # one reduction for all terms: this runs every step
        means = np.stack([parts[k] for k in names]).mean(axis=1) if names else ()
        log = {f"reward/{k}": float(m) for k, m in zip(names, means)}
        log["terrain/level"] = self.curriculum.mean_level()
        for kind, level in self.curriculum.mean_level_per_type().items():
            log[f"terrain/level/{kind}"] = level
        whole = done_ids[self.judged[done_ids]]  # a staggered first episode's clock did not start at 0
        if whole.size:
            log["episode/length"] = float(self.episode_length[whole].mean() * self.dt)
            log["episode/return"] = float(self.episode_return[whole].mean())
        if done_ids.size:
            for name, mask in reasons.items():
                log[f"termination/{name}"] = float(mask[done_ids].mean())
        log["commands/speed"] = float(np.linalg.norm(self.commands[:, :2], axis=1).mean())
        ok = ~reasons["diverged"]
        if np.any(ok):
            error = np.linalg.norm(base_lin_vel[:, :2] - self.commands[:, :2], axis=1)
            log["tracking/lin_vel_error"] = float(error[ok].mean())
        return log

    # ---- viewer ---------------------------------------------------------------------------------

    def episode_frame(self, env_ids: np.ndarray, selected: int = 0) -> dict:
        env_ids = np.asarray(env_ids, dtype=np.int64)
        obs = self._obs
        frame = {
            "env_ids": env_ids.astype(np.int32), "qpos": self.qpos[env_ids].astype(np.float32),
            "tile": self.tile[env_ids].astype(np.int32), "command": self.commands[env_ids].astype(np.float32),
            "base_lin_vel": obs["base_lin_vel"][env_ids] if obs else np.zeros((env_ids.size, 3), np.float32),
            "phase": self.gait.phase[env_ids].astype(np.float32),
            "episode_return": self.episode_return[env_ids].astype(np.float32),
            "selected": int(selected),
        }
        if obs:
            frame["height_scan"] = obs["height_scan"][selected].reshape(self.scan_shape)
            if "depth" in obs:
                frame["depth"] = obs["depth"][selected]
        return frame
