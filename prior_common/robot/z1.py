"""The Z1 stand-in humanoid, built in code with MjSpec from primitives only.

23 actuated hinge joints (order in constants.JOINT_NAMES), sized after the public 23-DoF
humanoids (Booster T1, Unitree G1 23-DoF): ≈1.25 m tall, ≈33 kg. Position PD actuators
(Kp 60, Kd 2 by default, per-joint overrides in RobotConfig.kp_overrides/kd_overrides),
torque limited. A depth camera sits on the torso ≈0.8 m above the ground in the standing pose,
pitched 45° down.

Only the feet, shanks, pelvis and torso collide with the terrain; the robot never collides
with itself (contype 0 on robot geoms, conaffinity 1; terrain geoms contype 1, conaffinity 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from prior_common.robot import constants as C


@dataclass(frozen=True)
class JointSpec:
    axis: tuple[float, float, float]
    range: tuple[float, float]
    torque: float
    armature: float = 0.01


def _leg_joints(side: str) -> dict[str, JointSpec]:
    s = 1.0 if side == "left" else -1.0  # roll/yaw ranges mirror on the right leg
    roll = (-0.4, 0.8) if side == "left" else (-0.8, 0.4)
    yaw = (-0.6, 1.0) if side == "left" else (-1.0, 0.6)
    del s
    return {
        f"{side}_hip_pitch": JointSpec((0, 1, 0), (-1.8, 1.57), 90.0, 0.012),
        f"{side}_hip_roll": JointSpec((1, 0, 0), roll, 60.0, 0.012),
        f"{side}_hip_yaw": JointSpec((0, 0, 1), yaw, 40.0, 0.008),
        f"{side}_knee": JointSpec((0, 1, 0), (-0.05, 2.34), 120.0, 0.015),
        f"{side}_ankle_pitch": JointSpec((0, 1, 0), (-0.87, 0.87), 80.0, 0.006),
        f"{side}_ankle_roll": JointSpec((1, 0, 0), (-0.35, 0.35), 20.0, 0.004),
    }


def _arm_joints(side: str) -> dict[str, JointSpec]:
    roll = (-0.3, 2.2) if side == "left" else (-2.2, 0.3)
    return {
        f"{side}_shoulder_pitch": JointSpec((0, 1, 0), (-2.8, 2.8), 20.0, 0.005),
        f"{side}_shoulder_roll": JointSpec((1, 0, 0), roll, 20.0, 0.005),
        f"{side}_shoulder_yaw": JointSpec((0, 0, 1), (-1.5, 1.5), 15.0, 0.003),
        f"{side}_elbow": JointSpec((0, 1, 0), (-0.2, 2.3), 15.0, 0.003),
    }


JOINT_SPECS: dict[str, JointSpec] = {
    **_leg_joints("left"),
    **_leg_joints("right"),
    "waist_yaw": JointSpec((0, 0, 1), (-1.0, 1.0), 40.0, 0.01),
    "waist_roll": JointSpec((1, 0, 0), (-0.4, 0.4), 40.0, 0.01),
    "waist_pitch": JointSpec((0, 1, 0), (-0.4, 0.6), 40.0, 0.01),
    **_arm_joints("left"),
    **_arm_joints("right"),
}

THIGH_LENGTH = 0.28
SHANK_LENGTH = 0.28
ANKLE_TO_SOLE = 0.05
HIP_OFFSET_Y = 0.09
HIP_OFFSET_Z = -0.07
FOOT_HALF = (0.11, 0.045, 0.02)  # foot box half extents (length, width, height)
FOOT_OFFSET_X = 0.03
# Pelvis height in the default pose: legs bent by the default hip/knee/ankle angles.
STANDING_BASE_HEIGHT = 0.66
CAMERA_PITCH_DEG = 45.0
CAMERA_FOVY_DEG = 58.0
CAMERA_TORSO_POS = (0.09, 0.0, 0.06)  # in the torso frame; torso origin is 0.08 above pelvis

ROBOT_COLLIDES = dict(contype=0, conaffinity=1)
NO_COLLISION = dict(contype=0, conaffinity=0)


def _geom(body, kind, size, pos=(0, 0, 0), mass=None, fromto=None, collide=True, rgba=(0.7, 0.72, 0.78, 1), name=None):
    g = body.add_geom()
    if name:
        g.name = name
    g.type = kind
    g.size = list(size) + [0.0] * (3 - len(size))
    if fromto is not None:
        g.fromto = list(fromto)
    else:
        g.pos = list(pos)
    if mass is not None:
        g.mass = mass
    flags = ROBOT_COLLIDES if collide else NO_COLLISION
    g.contype, g.conaffinity = flags["contype"], flags["conaffinity"]
    g.group = C.ROBOT_GEOM_GROUP
    g.rgba = list(rgba)
    g.condim = 3
    return g


def _joint(body, name, pos=(0, 0, 0)):
    spec = JOINT_SPECS[name]
    j = body.add_joint()
    j.name = name
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = list(spec.axis)
    j.pos = list(pos)
    j.range = list(spec.range)
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    j.armature = spec.armature
    j.damping = [0.05, 0.0, 0.0]
    j.frictionloss = 0.05
    return j


def _add_leg(pelvis, side: str):
    y = HIP_OFFSET_Y if side == "left" else -HIP_OFFSET_Y
    B, G = mujoco.mjtGeom, None
    del G
    hip_pitch = pelvis.add_body(name=f"{side}_hip_pitch_link", pos=[0, y, HIP_OFFSET_Z])
    _joint(hip_pitch, f"{side}_hip_pitch")
    _geom(hip_pitch, B.mjGEOM_SPHERE, [0.045], mass=1.0, collide=False)
    hip_roll = hip_pitch.add_body(name=f"{side}_hip_roll_link")
    _joint(hip_roll, f"{side}_hip_roll")
    _geom(hip_roll, B.mjGEOM_CAPSULE, [0.04], fromto=[0, 0, 0, 0, 0, -0.06], mass=1.0, collide=False)
    thigh = hip_roll.add_body(name=f"{side}_thigh", pos=[0, 0, 0])
    _joint(thigh, f"{side}_hip_yaw")
    _geom(thigh, B.mjGEOM_CAPSULE, [0.045], fromto=[0, 0, -0.06, 0, 0, -THIGH_LENGTH + 0.03], mass=2.6, collide=False)
    shank = thigh.add_body(name=f"{side}_shank", pos=[0, 0, -THIGH_LENGTH])
    _joint(shank, f"{side}_knee")
    _geom(shank, B.mjGEOM_CAPSULE, [0.04], fromto=[0, 0, -0.03, 0, 0, -SHANK_LENGTH + 0.05], mass=1.8,
          name=f"{side}_shank_geom")
    ankle = shank.add_body(name=f"{side}_ankle_link", pos=[0, 0, -SHANK_LENGTH])
    _joint(ankle, f"{side}_ankle_pitch")
    _geom(ankle, B.mjGEOM_SPHERE, [0.025], mass=0.2, collide=False)
    foot = ankle.add_body(name=f"{side}_foot")
    _joint(foot, f"{side}_ankle_roll")
    fx, fy, fz = FOOT_HALF
    _geom(foot, B.mjGEOM_BOX, [fx, fy, fz], pos=[FOOT_OFFSET_X, 0, -ANKLE_TO_SOLE + fz], mass=0.6,
          name=f"{side}_foot_geom", rgba=(0.25, 0.27, 0.3, 1))
    site = foot.add_site(name=f"{side}_sole", pos=[FOOT_OFFSET_X, 0, -ANKLE_TO_SOLE])
    site.size = [0.01, 0.01, 0.01]


def _add_arm(torso, side: str):
    y = 0.16 if side == "left" else -0.16
    B = mujoco.mjtGeom
    sp = torso.add_body(name=f"{side}_shoulder_pitch_link", pos=[0, y, 0.27])
    _joint(sp, f"{side}_shoulder_pitch")
    _geom(sp, B.mjGEOM_SPHERE, [0.035], mass=0.3, collide=False)
    sr = sp.add_body(name=f"{side}_shoulder_roll_link")
    _joint(sr, f"{side}_shoulder_roll")
    _geom(sr, B.mjGEOM_CAPSULE, [0.03], fromto=[0, 0, 0, 0, 0, -0.06], mass=0.3, collide=False)
    upper = sr.add_body(name=f"{side}_upper_arm")
    _joint(upper, f"{side}_shoulder_yaw")
    _geom(upper, B.mjGEOM_CAPSULE, [0.03], fromto=[0, 0, -0.06, 0, 0, -0.2], mass=0.5, collide=False)
    fore = upper.add_body(name=f"{side}_forearm", pos=[0, 0, -0.2])
    _joint(fore, f"{side}_elbow")
    _geom(fore, B.mjGEOM_CAPSULE, [0.025], fromto=[0, 0, 0, 0.18, 0, 0], mass=0.4, collide=False)


def build_spec(kp: float = C.KP_DEFAULT, kd: float = C.KD_DEFAULT,
               kp_overrides: dict[str, float] | None = None, kd_overrides: dict[str, float] | None = None,
               depth_resolution: tuple[int, int] = (64, 36), depth_fovy_deg: float | None = None) -> mujoco.MjSpec:
    """The Z1 as an MjSpec: the robot only (terrain, sensors and options are added by the env)."""
    spec = mujoco.MjSpec()
    spec.modelname = "z1"
    spec.option.timestep = 0.005
    spec.compiler.degree = False
    B = mujoco.mjtGeom
    pelvis = spec.worldbody.add_body(name=C.BASE_BODY, pos=[0, 0, STANDING_BASE_HEIGHT])
    fj = pelvis.add_freejoint()
    fj.name = "root"
    _geom(pelvis, B.mjGEOM_BOX, [0.08, 0.12, 0.06], mass=7.0, name="pelvis_geom")
    site = pelvis.add_site(name="imu", pos=[0, 0, 0])
    site.size = [0.01, 0.01, 0.01]

    for side in ("left", "right"):  # legs first: MuJoCo numbers joints depth-first
        _add_leg(pelvis, side)

    w_yaw = pelvis.add_body(name="waist_yaw_link", pos=[0, 0, 0.08])
    _joint(w_yaw, "waist_yaw")
    _geom(w_yaw, B.mjGEOM_SPHERE, [0.04], mass=0.5, collide=False)
    w_roll = w_yaw.add_body(name="waist_roll_link")
    _joint(w_roll, "waist_roll")
    _geom(w_roll, B.mjGEOM_SPHERE, [0.035], mass=0.5, collide=False)
    torso = w_roll.add_body(name=C.TORSO_BODY)
    _joint(torso, "waist_pitch")
    _geom(torso, B.mjGEOM_BOX, [0.075, 0.13, 0.15], pos=[0, 0, 0.17], mass=7.0, name="torso_geom")
    _geom(torso, B.mjGEOM_SPHERE, [0.085], pos=[0, 0, 0.42], mass=1.5, name="head_geom", collide=False)

    cam = torso.add_camera()
    cam.name = C.DEPTH_CAMERA
    cam.pos = list(CAMERA_TORSO_POS)
    a = np.deg2rad(CAMERA_PITCH_DEG)
    # camera looks along its -z; x to the robot's right, y up; pitched down by a.
    xaxis = np.array([0.0, -1.0, 0.0])
    yaxis = np.array([np.sin(a), 0.0, np.cos(a)])
    zaxis = np.cross(xaxis, yaxis)
    mat = np.stack([xaxis, yaxis, zaxis], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.flatten())
    cam.quat = list(quat)
    cam.fovy = depth_fovy_deg if depth_fovy_deg is not None else CAMERA_FOVY_DEG
    cam.resolution = list(depth_resolution)

    for side in ("left", "right"):
        _add_arm(torso, side)

    kp_overrides = kp_overrides or {}
    kd_overrides = kd_overrides or {}
    for name in C.JOINT_NAMES:
        js = JOINT_SPECS[name]
        act = spec.add_actuator()
        act.name = name
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        p, d = kp_overrides.get(name, kp), kd_overrides.get(name, kd)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm = [p] + [0.0] * 9
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.biasprm = [0.0, -p, -d] + [0.0] * 7
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = list(js.range)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-js.torque, js.torque]

    key = spec.add_key()
    key.name = "stand"
    key.qpos = [0, 0, STANDING_BASE_HEIGHT, 1, 0, 0, 0] + list(C.DEFAULT_JOINT_POS)
    key.ctrl = list(C.DEFAULT_JOINT_POS)
    return spec


def build_model(**kwargs) -> mujoco.MjModel:
    return build_spec(**kwargs).compile()


def export_mjcf(path: str, spec: mujoco.MjSpec | None = None) -> None:
    """Write a spec (by default the bare robot on a floor) as plain MJCF that stock MuJoCo loads."""
    if spec is None:
        spec = build_spec(kp_overrides=C.KP_OVERRIDES, kd_overrides=C.KD_OVERRIDES)
        floor = spec.worldbody.add_geom()
        floor.name = "floor"
        floor.type = mujoco.mjtGeom.mjGEOM_PLANE
        floor.size = [0, 0, 1]
    spec.compile()
    with open(path, "w") as f:
        f.write(spec.to_xml())
