"""Per-env domain randomisation (paper Table II), resampled at reset.

The physical rows are written into per-sim model fields of the batch (Batch.expand), the
initial-state rows into qpos/qvel. Everything is vectorised over the envs being reset.
"""

from __future__ import annotations

import numpy as np

from prior_common.config.schema import RandomizationConfig


class DomainRandomizer:
    def __init__(self, cfg: RandomizationConfig, batch, model, index, rng: np.random.Generator):
        self.cfg, self.rng, self.index = cfg, rng, index
        self.nominal_mass = model.body_mass.copy()
        self.nominal_inertia = model.body_inertia.copy()
        self.nominal_ipos = model.body_ipos.copy()
        self.nominal_gain = model.actuator_gainprm[:, 0].copy()
        self.nominal_bias = model.actuator_biasprm[:, :3].copy()
        self.robot_bodies = index.leg_body_ids
        self.friction_geoms = np.concatenate([[index.floor_geom], index.box_geoms, index.foot_geoms])
        self.joint_dofs = index.joint_dof_adr
        if cfg.enabled:
            self.mass = batch.expand("body_mass")
            self.inertia = batch.expand("body_inertia")
            self.ipos = batch.expand("body_ipos")
            self.friction = batch.expand("geom_friction")
            self.armature = batch.expand("dof_armature")
            self.gain = batch.expand("actuator_gainprm")
            self.bias = batch.expand("actuator_biasprm")
        n = batch.nsim
        self.sampled_friction = np.ones(n)
        self.sampled_payload = np.zeros(n)

    def _u(self, rng_range, size):
        lo, hi = rng_range
        return self.rng.uniform(lo, hi, size)

    def apply(self, ids: np.ndarray, batch) -> None:
        """Resample the physical parameters of envs `ids` and refresh their derived constants."""
        if not self.cfg.enabled or ids.size == 0:
            return
        c, n, b = self.cfg, ids.size, self.robot_bodies
        factor = self._u(c.link_mass, (n, b.size))
        mass = self.nominal_mass[b] * factor
        inertia = self.nominal_inertia[b] * factor[..., None]
        base = self.index.base_body
        payload = self._u(c.payload, n)
        base_col = int(np.flatnonzero(b == base)[0])
        nominal_base = mass[:, base_col].copy()
        mass[:, base_col] = np.maximum(nominal_base + payload, 0.2 * nominal_base)
        inertia[:, base_col] *= (mass[:, base_col] / nominal_base)[:, None]
        self.mass[ids[:, None], b] = mass
        self.inertia[ids[:, None], b] = inertia
        shift = self._u(c.com_shift, (n, 3)) * np.array([1.0, 1.0, 1.0 / 3.0])
        self.ipos[ids, base] = self.nominal_ipos[base] + shift
        mu = self._u(c.friction, n)
        self.friction[ids[:, None], self.friction_geoms, 0] = mu[:, None]
        self.armature[ids[:, None], self.joint_dofs] = self._u(c.armature, (n, self.joint_dofs.size))
        kp = self.nominal_gain * self._u(c.kp_factor, (n, 1))
        kd = -self.nominal_bias[:, 2] * self._u(c.kd_factor, (n, 1))
        self.gain[ids, :, 0] = kp
        self.bias[ids, :, 1] = -kp
        self.bias[ids, :, 2] = -kd
        self.sampled_friction[ids] = mu
        self.sampled_payload[ids] = payload
        batch.set_const(ids)

    def initial_state(self, ids, default_q, spawn_z, base_height, q_limits):
        """Initial qpos (n, nq) pieces: base xy offset, yaw, joint scale; qvel base velocities."""
        c, n = self.cfg, ids.size
        xy = self._u(c.init_xy, (n, 2)) if c.enabled else np.zeros((n, 2))
        yaw = self._u(c.init_yaw, n) if c.enabled else np.zeros(n)
        scale = self._u(c.init_joint_scale, (n, 1)) if c.enabled else np.ones((n, 1))
        q = np.clip(default_q[None] * scale, q_limits[:, 0], q_limits[:, 1])
        lin = self._u(c.init_lin_vel, (n, 3)) if c.enabled else np.zeros((n, 3))
        ang = self._u(c.init_ang_vel, (n, 3)) if c.enabled else np.zeros((n, 3))
        quat = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
        pos = np.concatenate([xy, (spawn_z + base_height)[:, None]], axis=1)
        return pos, quat, q, lin, ang
