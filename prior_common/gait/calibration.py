"""Stride-speed calibration: command speed -> the reference speed that walks at it on the robot.

The templates' nominal speeds come from dynamic similarity (config.py): a human bin's v* scaled
by sqrt(g·L). Played on the Z1's legs, the strides are shorter than that: with the pelvis held
upright, a stance foot moves backwards at 0.46 m/s under the 0.5 m/s reference and at 0.91 m/s
under the "Free" template (nominal 1.04). A policy rewarded both for following the reference and
for tracking the command settles in between (the first shipped flat-blind walked at 0.44 m/s
when commanded 0.5).

`stride_speed` measures the speed a reference implies: the mean backward velocity of the stance
feet relative to the pelvis over one gait cycle, by forward kinematics of the robot model (the
speed a non-slipping foot would push the base at). `speed_map` tabulates it over the gait-speed
range and inverts it, so `GaitGenerator.set_speed_map` can pick the reference whose stride
matches the command. Below `bridge_speed` the stride of the stand-to-walk blend shrinks to
nothing, so the map runs linearly from v_th (standing, unchanged) to the calibrated value at
`bridge_speed`: starting and stopping stay continuous.
"""

from __future__ import annotations

import mujoco
import numpy as np

from prior_common.robot import constants as C

PHASE_SAMPLES = 200


def _robot_parts(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, int]:
    """(leg qpos addresses, foot geoms, base body) of the Z1 in `model` (the robot alone or an env's scene)."""
    legs = np.array([model.jnt_qposadr[model.joint(name).id] for name in C.LEG_JOINT_NAMES])
    feet = np.array([model.geom(f"{side}_foot_geom").id for side in ("left", "right")])
    return legs, feet, model.body(C.BASE_BODY).id


def stride_speed(generator, model: mujoco.MjModel, speeds: np.ndarray) -> np.ndarray:
    """Signed base speed (m/s) implied by the generator's reference (its speed map included, if set)
    at each forward command speed in `speeds` (K,); negative for a backward command."""
    legs, feet_geoms, base = _robot_parts(model)
    data = mujoco.MjData(model)
    phase = np.arange(PHASE_SAMPLES) / PHASE_SAMPLES
    out = np.zeros(len(speeds))
    for i, s in enumerate(np.asarray(speeds, float)):
        ref = generator.evaluate(phase, np.tile([s, 0.0, 0.0], (PHASE_SAMPLES, 1)))
        feet = np.zeros((PHASE_SAMPLES, len(feet_geoms)))
        for k in range(PHASE_SAMPLES):
            data.qpos[:] = model.qpos0
            data.qpos[legs] = ref["theta_d"][k]
            mujoco.mj_kinematics(model, data)
            feet[k] = data.geom_xpos[feet_geoms, 0] - data.xpos[base, 0]
        # central difference over the periodic cycle: d(x)/dφ · dφ/dt (negative dφ/dt backward)
        velocity = (np.roll(feet, -1, 0) - np.roll(feet, 1, 0)) * PHASE_SAMPLES / 2 * ref["phase_rate"][:, None]
        stance = ref["contact_ref"] > 0.5
        out[i] = -velocity[stance].mean() if stance.any() else 0.0
    return out


def speed_map(generator, model: mujoco.MjModel, bridge_speed: float, num: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(command speeds, gait speeds), both increasing, for `np.interp`: the gait speed whose
    stride moves the base at the command speed; linear from (v_th, v_th) to `bridge_speed`.
    Measured on the raw templates: call it before the generator's set_speed_map."""
    if generator.calibrated:
        raise ValueError("speed_map measures the raw templates: this generator already has a speed map")
    v_th = generator.cfg.v_th
    top = float(generator.anchors[-1])
    gait = np.linspace(v_th, top, num)
    implied = np.maximum.accumulate(stride_speed(generator, model, gait))  # forward: the map is for |command|
    if bridge_speed <= v_th or bridge_speed >= implied[-1]:
        raise ValueError(f"gait.calibration_bridge_speed {bridge_speed} must lie in (v_th {v_th}, the fastest "
                         f"stride speed {implied[-1]:.3f})")
    walking = implied > bridge_speed
    bridge_gait = float(np.interp(bridge_speed, implied, gait))
    commands = np.r_[v_th, bridge_speed, implied[walking]]
    gaits = np.r_[v_th, bridge_gait, gait[walking]]
    keep = np.r_[True, np.diff(commands) > 1e-9]  # strictly increasing for np.interp
    return commands[keep], gaits[keep]


def stride_report(cfg, speeds=(-0.5, -0.3, -0.2, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)) -> dict:
    """`prior gait stride`: the stride speed of the raw and the calibrated reference per command speed."""
    from prior_common.gait.generator import GaitGenerator
    from prior_common.robot.z1 import build_model

    model = build_model()
    gen = GaitGenerator(None, cfg, num_envs=1, dt=0.02)
    speeds = np.asarray(speeds, float)
    raw = stride_speed(gen, model, speeds)
    gen.set_speed_map(*speed_map(gen, model, cfg.calibration_bridge_speed))
    calibrated = stride_speed(gen, model, speeds)
    return {"command_mps": speeds.round(3).tolist(), "stride_raw_mps": raw.round(3).tolist(),
            "stride_calibrated_mps": calibrated.round(3).tolist(),
            "gait_speed_calibrated_mps": (np.sign(speeds) * gen.warp(np.abs(speeds))).round(3).tolist(),
            "bridge_speed_mps": cfg.calibration_bridge_speed}


def plot_stride(report: dict, out) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    c = report["command_mps"]
    ax.plot(c, c, "k:", label="the command")
    ax.plot(c, report["stride_raw_mps"], "o-", label="raw templates (Froude-scaled nominal speeds)")
    ax.plot(c, report["stride_calibrated_mps"], "s-", label="calibrated (gait.stride_speed_calibration)")
    ax.set_xlabel("commanded forward speed (m/s)")
    ax.set_ylabel("stride speed on the Z1 (m/s)")
    ax.set_title("speed the reference gait's stance feet push the base at")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return str(out)
