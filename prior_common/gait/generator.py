"""GaitGenerator: phase-conditioned reference joint trajectories (paper §III-B-2), numpy over envs.

Per env, from the command (vx, vy, wz):
  gait speed   s = ||(vx, lateral_speed_scale·vy, yaw_speed_scale_m·wz)||       (config.py)
  anchors      u = [v_th, u_1, …, u_n]: the standing template sits at v_th, walks at their
               nominal speeds; l = the last anchor ≤ s, u = the next one
  blend        α = clip((s − u_l)/(u_u − u_l + ε), 0, 1)    (α = 0 above the fastest template)
  period       T = (1 − α) T_l + α T_u
  direction    d = −1 for a backward command (vx < 0), else +1
  phase        φ ← (φ + d·Δt/T) mod 1: backward commands play the templates backward in time, so
               the stance feet move forward relative to the pelvis and the stride moves the base
               backward (the gait speed s is unsigned); the lateral and yaw offsets flip their
               amplitude with d so that they still push the base the commanded way
  reference    θ_d(φ) = (1 − α) θ_l(φ) + α θ_u(φ) + lateral/yaw offsets (config.py)
               θ_l(φ): linear interpolation of the template's P+1 phase samples
  calibrated   optionally s ← interp(s, speed map) above v_th first (calibration.py)
Standing: s ≤ v_th gives exactly θ_stand. Between v_th and the slowest walk the reference
blends from θ_stand into that walk with the same α, so starting and stopping is as smooth as
any other speed change (no switch at the threshold). Stance ratio and contact windows blend
the same way (standing: ρ = 1, both feet down).

Outputs (N = num_envs; all float64 numpy arrays, angles in rad):
  phase (N,) in [0, 1)             φ; the left heel strikes at φ = 0, the right at 0.5
  theta_d (N, 12)                  absolute leg-joint targets, LEG_JOINT_NAMES order
  dtheta_d (N, 12)                 change of theta_d over the last step (rad per control step);
                                   after reset: theta_dot_d · dt
  theta_dot_d (N, 12)              dθ_d/dt from the templates' periodic derivative (rad/s)
  phase_rate (N,)                  dφ/dt = d/T (1/s), negative for backward commands
  contact_ref (N, 2)               r^L(φ), r^R(φ) in {0, 1} (left, right)
  contact_ref_soft (N, 2)          the same with Gaussian edges of width contact_softness, [0, 1]
  stance_ratio (N,)                ρ(v) = mean over feet of the stance fraction
  standing (N,) bool               s ≤ v_th
  period (N,) s, gait_speed (N,) m/s, commands (N, 3)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prior_common.gait.config import GaitConfig
from prior_common.gait.preprocess import wrap_phase
from prior_common.gait.templates import GaitLibrary
from prior_common.robot.constants import LEG_JOINT_NAMES

_J = {name: i for i, name in enumerate(LEG_JOINT_NAMES)}


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    """Φ(x) via Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), vectorised."""
    z = np.abs(x) / np.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * z)
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    erf = 1.0 - poly * np.exp(-z * z)
    return 0.5 * (1.0 + np.sign(x) * erf)


class GaitGenerator:
    def __init__(self, library: GaitLibrary | str | Path | None, cfg: GaitConfig | None, num_envs: int, dt: float):
        self.cfg = cfg or GaitConfig()
        if library is None or isinstance(library, (str, Path)):
            library = GaitLibrary.load(library if library is not None else self.cfg.resolved_library_path())
        self.library = library
        self.num_envs, self.dt = int(num_envs), float(dt)
        ts = library.all
        if library.walks[0].nominal_speed <= self.cfg.v_th:
            raise ValueError("the slowest walking template must be faster than v_th")
        self._anchor = np.array([self.cfg.v_th] + [t.nominal_speed for t in library.walks])
        self._speed_map: tuple[np.ndarray, np.ndarray] | None = None
        self._period = np.array([t.period for t in ts])
        self._theta = np.stack([t.theta for t in ts])  # (K, P+1, 12)
        self._theta_dot = np.stack([t.dtheta for t in ts])
        self._mu = np.stack([t.contact_mu for t in ts])  # (K, 2)
        self._sigma = np.stack([t.contact_sigma for t in ts])
        self._num_phase = self._theta.shape[1] - 1
        self.theta_stand = library.stand.theta[0].copy()
        self.ankle_indices = np.array([_J[j] for j in self.cfg.ankle_joints])

        n = self.num_envs
        self._phase = np.zeros(n)
        self._commands = np.zeros((n, 3))
        self._out = self.evaluate(self._phase, self._commands)
        self._dtheta = self._out["theta_dot_d"] * self.dt

    # ---- pure evaluation --------------------------------------------------------------------

    def speed_of(self, commands: np.ndarray) -> np.ndarray:
        c = np.asarray(commands, float)
        return np.sqrt(c[:, 0] ** 2 + (self.cfg.lateral_speed_scale * c[:, 1]) ** 2
                       + (self.cfg.yaw_speed_scale_m * c[:, 2]) ** 2)

    anchors = property(lambda self: self._anchor)
    calibrated = property(lambda self: self._speed_map is not None)

    def set_speed_map(self, command_speeds: np.ndarray, gait_speeds: np.ndarray) -> None:
        """Gait speed = interp(s, command_speeds, gait_speeds) above v_th from now on (calibration.py)."""
        c, g = np.asarray(command_speeds, float), np.asarray(gait_speeds, float)
        if c.shape != g.shape or c.ndim != 1 or np.any(np.diff(c) <= 0) or np.any(np.diff(g) < 0):
            raise ValueError("speed map: two increasing 1-D arrays of the same length expected")
        self._speed_map = (c, g)
        self._out = self.evaluate(self._phase, self._commands)
        self._dtheta = self._out["theta_dot_d"] * self.dt

    def warp(self, s: np.ndarray) -> np.ndarray:
        """The reference's gait speed for command speed s (identity without a speed map)."""
        if self._speed_map is None:
            return s
        return np.where(s > self.cfg.v_th, np.interp(s, *self._speed_map), s)

    def blend(self, commands: np.ndarray):
        """(l, u, α, s): neighbouring template indices (0 = stand), blend factor, gait speed."""
        s = self.warp(self.speed_of(commands))
        last = len(self._anchor) - 1
        lo = np.clip(np.searchsorted(self._anchor, s, side="right") - 1, 0, last)
        hi = np.minimum(lo + 1, last)
        gap = self._anchor[hi] - self._anchor[lo] + self.cfg.epsilon
        alpha = np.where(hi > lo, np.clip((s - self._anchor[lo]) / gap, 0.0, 1.0), 0.0)
        return lo, hi, alpha, s

    @staticmethod
    def direction_of(commands: np.ndarray) -> np.ndarray:
        """+1, or −1 where the command walks backward (vx < 0): the sign of dφ/dt."""
        return np.where(np.asarray(commands, float).reshape(-1, 3)[:, 0] < 0, -1.0, 1.0)

    def period_for(self, commands: np.ndarray) -> np.ndarray:
        lo, hi, a, _ = self.blend(commands)
        return (1 - a) * self._period[lo] + a * self._period[hi]

    def evaluate(self, phase: np.ndarray, commands: np.ndarray) -> dict[str, np.ndarray]:
        """Reference at given phases (N,) and commands (N, 3); no state is touched."""
        phase = np.mod(np.asarray(phase, float), 1.0)
        commands = np.asarray(commands, float).reshape(-1, 3)
        lo, hi, a, s = self.blend(commands)
        period = (1 - a) * self._period[lo] + a * self._period[hi]

        x = phase * self._num_phase
        k = np.minimum(x.astype(int), self._num_phase - 1)
        w = (x - k)[:, None]

        def sample(table, idx):  # a + w (b − a): exact at the samples and on constant templates
            left = table[idx, k]
            return left + w * (table[idx, k + 1] - left)

        def mix(lo_val, hi_val):  # (1 − α) x_l + α x_u, written to be exact at α = 0
            return lo_val + a2 * (hi_val - lo_val)

        a2 = a[:, None]
        theta = mix(sample(self._theta, lo), sample(self._theta, hi))
        direction = self.direction_of(commands)
        theta_dot = mix(sample(self._theta_dot, lo), sample(self._theta_dot, hi)) * direction[:, None]
        self._add_turn_offsets(theta, theta_dot, phase, commands, lo, a, period, direction)

        # Standing's windows (σ = 0.5) cover the whole cycle wherever they are centred; blending from its
        # μ = (0.5, 0.5) would move the two feet's windows by different amounts, so they would not be
        # half a cycle apart (the gait not mirror-symmetric) between v_th and the slowest walk.
        mu_lo = np.where((lo == 0)[:, None], self._mu[hi], self._mu[lo])
        mu = mu_lo + a2 * wrap_phase(self._mu[hi] - mu_lo)
        sigma = mix(self._sigma[lo], self._sigma[hi])
        dist = np.abs(wrap_phase(phase[:, None] - mu))  # (N, 2) in [0, 0.5]
        contact = (dist <= sigma).astype(float)
        soft_w = max(self.cfg.contact_softness, 1e-9)
        soft = np.clip(_normal_cdf((sigma - dist) / soft_w) + _normal_cdf((sigma - (1 - dist)) / soft_w), 0, 1)
        return {
            "theta_d": theta, "theta_dot_d": theta_dot, "period": period, "gait_speed": s,
            "phase_rate": direction / period,
            "contact_ref": contact, "contact_ref_soft": soft,
            "stance_ratio": (2 * sigma).mean(axis=1), "standing": s <= self.cfg.v_th,
        }

    def _add_turn_offsets(self, theta, theta_dot, phase, commands, lo, a, period, direction):
        """Hip roll/yaw offsets for lateral and yaw commands (config.py), faded out toward standing.
        Played backward in time (direction −1) an offset would push the other way, so its sign flips."""
        cfg = self.cfg
        walk = np.where(lo == 0, a, 1.0) * direction  # 0 when standing, ±1 from the slowest walk up
        roll_amp = walk * cfg.lateral_gain * commands[:, 1] * period / (4 * cfg.robot_leg_length_m)
        yaw_amp = walk * cfg.yaw_gain * commands[:, 2] * period / 4
        for side, leg_phase in (("left", phase), ("right", phase - 0.5)):
            c, s = np.cos(2 * np.pi * leg_phase), np.sin(2 * np.pi * leg_phase)
            rate = -2 * np.pi * s * direction / period  # d/dt of cos(2π φ(t))
            for joint, amp, sign in (("hip_roll", roll_amp, 1), ("ankle_roll", roll_amp, -1), ("hip_yaw", yaw_amp, 1)):
                j = _J[f"{side}_{joint}"]
                theta[:, j] += sign * amp * c
                theta_dot[:, j] += sign * amp * rate

    # ---- stateful API for the env -----------------------------------------------------------

    def reset(self, ids=None, phase=None, commands=None) -> None:
        """Reset envs `ids` (all if None) to `phase` (scalar or (n,); default 0) and `commands`."""
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids, dtype=int).reshape(-1)
        if ids.size == 0:
            return
        self._phase[ids] = 0.0 if phase is None else np.mod(phase, 1.0)
        if commands is not None:
            self._commands[ids] = np.asarray(commands, float).reshape(-1, 3)
        out = self.evaluate(self._phase[ids], self._commands[ids])
        for key, val in out.items():
            self._out[key][ids] = val
        self._dtheta[ids] = out["theta_dot_d"] * self.dt

    def step(self, commands: np.ndarray) -> None:
        """Advance every env one control step under commands (N, 3) = (vx, vy, wz)."""
        commands = np.asarray(commands, float).reshape(self.num_envs, 3)
        prev = self._out["theta_d"]
        self._commands = commands.copy()
        self._phase = np.mod(self._phase + self.dt * self.direction_of(commands) / self.period_for(commands), 1.0)
        self._out = self.evaluate(self._phase, commands)
        self._dtheta = self._out["theta_d"] - prev

    phase = property(lambda self: self._phase)
    commands = property(lambda self: self._commands)
    dtheta_d = property(lambda self: self._dtheta)
    theta_d = property(lambda self: self._out["theta_d"])
    theta_dot_d = property(lambda self: self._out["theta_dot_d"])
    contact_ref = property(lambda self: self._out["contact_ref"])
    contact_ref_soft = property(lambda self: self._out["contact_ref_soft"])
    stance_ratio = property(lambda self: self._out["stance_ratio"])
    standing = property(lambda self: self._out["standing"])
    period = property(lambda self: self._out["period"])
    gait_speed = property(lambda self: self._out["gait_speed"])
