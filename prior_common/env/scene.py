"""The simulated scene of one env: the Z1, a floor plane, a fixed pool of terrain box slots and
the sensors. Every sim of a batch uses this model; per-sim terrain is written into the slots.

Depth: the camera casts only the kept centre window. A pinhole camera of the crop's resolution
with fovy_crop = 2·atan(tan(fovy/2)·crop_rows/full_rows) has exactly the rays of the full
footprint's centred window (same pixel pitch, same centre). With 45 → 36 rows the margin is
odd (9), so that window sits half a pixel off the full image's pixel rows; the columns (80 → 64)
are pixel-aligned. tests/env/test_depth.py checks both against a full-footprint render.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from prior_common.config.schema import PriorConfig
from prior_common.robot import constants as C
from prior_common.robot import z1

PARKED_Z = -50.0  # unused box slots sit far below the floor
PARKED_HALF = 1e-3
FULL_DEPTH_CAMERA = "depth_camera_full"


def crop_fovy_deg(fovy_deg: float, full_rows: int, crop_rows: int) -> float:
    return math.degrees(2 * math.atan(math.tan(math.radians(fovy_deg) / 2) * crop_rows / full_rows))


@dataclass
class SceneIndex:
    """Ids and sensordata slices the env reads every step."""

    box_geoms: np.ndarray  # (K,) geom ids of the terrain slots
    floor_geom: int
    foot_geoms: np.ndarray  # (2,)
    foot_bodies: np.ndarray  # (2,)
    base_body: int
    torso_body: int
    depth_adr: int | None
    depth_shape: tuple[int, int] | None
    full_depth_adr: int | None
    foot_contact_adr: np.ndarray  # (2,) start of [found, fx, fy, fz]
    base_contact_adr: np.ndarray  # (n,) 'found' of pelvis/torso contact sensors
    leg_qpos_adr: np.ndarray  # (12,)
    leg_dof_adr: np.ndarray  # (12,)
    joint_qpos_adr: np.ndarray  # (23,)
    joint_dof_adr: np.ndarray
    leg_body_ids: np.ndarray  # bodies whose mass is randomised (all robot links)


def build_scene(cfg: PriorConfig, full_footprint: bool = False) -> tuple[mujoco.MjSpec, mujoco.MjModel, SceneIndex]:
    d = cfg.sensors.depth
    crop_rows, crop_cols = d.crop
    full_rows, full_cols = d.full_resolution
    spec = z1.build_spec(kp=cfg.robot.kp, kd=cfg.robot.kd, kp_overrides=cfg.robot.kp_overrides,
                         kd_overrides=cfg.robot.kd_overrides, depth_resolution=(crop_cols, crop_rows),
                         depth_fovy_deg=crop_fovy_deg(d.fovy_deg, full_rows, crop_rows))
    spec.option.timestep = cfg.env.physics_dt
    # Terrain boxes move per sim; the static BVH of the world body would go stale, so midphase is
    # off. Only feet, shanks, pelvis and torso collide with terrain, so the pair count stays small.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_MIDPHASE
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # we detect and terminate
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480

    def terrain_geom(name, kind, size, pos):
        g = spec.worldbody.add_geom()
        g.name, g.type, g.size, g.pos = name, kind, list(size), list(pos)
        g.contype, g.conaffinity, g.group = 1, 0, C.TERRAIN_GEOM_GROUP
        g.condim = 3
        g.rgba = [0.55, 0.6, 0.65, 1]
        return g

    terrain_geom("floor", mujoco.mjtGeom.mjGEOM_PLANE, [0, 0, 1], [0, 0, 0])
    for k in range(cfg.terrain.max_boxes):
        terrain_geom(f"terrain_box_{k}", mujoco.mjtGeom.mjGEOM_BOX, [PARKED_HALF] * 3, [0, 0, PARKED_Z])

    if d.enabled:
        s = spec.add_sensor()
        s.name, s.type = "depth", mujoco.mjtSensor.mjSENS_RANGEFINDER
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_CAMERA, C.DEPTH_CAMERA
        s.intprm = _rangefinder_depth_prm()
        s.interval = [1.0 / d.rate_hz, 0.0]
        s.delay = d.delay_s
        # interval only takes effect with a history buffer; delay needs enough samples to reach back.
        s.nsample = max(1, int(math.ceil(d.delay_s * d.rate_hz)) + 1)
    if full_footprint:
        torso = spec.body(C.TORSO_BODY)
        ref = spec.camera(C.DEPTH_CAMERA)
        cam = torso.add_camera()
        cam.name, cam.pos, cam.quat = FULL_DEPTH_CAMERA, list(ref.pos), list(ref.quat)
        cam.fovy, cam.resolution = d.fovy_deg, [full_cols, full_rows]
        s = spec.add_sensor()
        s.name, s.type = "depth_full", mujoco.mjtSensor.mjSENS_RANGEFINDER
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_CAMERA, FULL_DEPTH_CAMERA
        s.intprm = _rangefinder_depth_prm()

    for side in ("left", "right"):
        _contact_sensor(spec, f"{side}_foot_contact", f"{side}_foot_geom", found_force=True)
    for geom in ("pelvis_geom", "torso_geom"):
        _contact_sensor(spec, f"{geom}_contact", geom, found_force=False)

    model = spec.compile()
    return spec, model, _index(model, cfg, full_footprint)


_DEPTH_PRM = None


def _rangefinder_depth_prm():
    """intprm of a rangefinder that reports `data="depth"` (read once from a compiled MJCF)."""
    global _DEPTH_PRM
    if _DEPTH_PRM is None:
        xml = ('<mujoco><worldbody><body><camera name="c" resolution="2 2"/></body></worldbody>'
               '<sensor><rangefinder camera="c" data="depth"/></sensor></mujoco>')
        spec = mujoco.MjSpec.from_string(xml)
        _DEPTH_PRM = list(spec.sensors[0].intprm)
    return _DEPTH_PRM


_CONTACT_PRM: dict[bool, tuple] = {}


def _contact_sensor(spec, name, geom, found_force: bool):
    if found_force not in _CONTACT_PRM:
        data = "found force" if found_force else "found"
        xml = (f'<mujoco><worldbody><geom name="g" type="sphere" size="1"/></worldbody><sensor>'
               f'<contact geom1="g" data="{data}" reduce="netforce" num="1"/></sensor></mujoco>')
        s0 = mujoco.MjSpec.from_string(xml).sensors[0]
        _CONTACT_PRM[found_force] = (list(s0.intprm), s0.objtype, s0.reftype, s0.dim)
    intprm, objtype, reftype, dim = _CONTACT_PRM[found_force]
    s = spec.add_sensor()
    s.name, s.type = name, mujoco.mjtSensor.mjSENS_CONTACT
    s.objtype, s.objname = objtype, geom
    s.reftype = reftype
    s.intprm = intprm
    s.dim = dim


def _index(m: mujoco.MjModel, cfg: PriorConfig, full: bool) -> SceneIndex:
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    bid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    jnt = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731

    def sensor_adr(name):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
        return None if sid < 0 else int(m.sensor_adr[sid])

    joint_ids = [jnt(n) for n in C.JOINT_NAMES]
    robot_bodies = [i for i in range(1, m.nbody)]
    return SceneIndex(
        box_geoms=np.array([gid(f"terrain_box_{k}") for k in range(cfg.terrain.max_boxes)]),
        floor_geom=gid("floor"),
        foot_geoms=np.array([gid("left_foot_geom"), gid("right_foot_geom")]),
        foot_bodies=np.array([bid(n) for n in C.FOOT_BODIES]),
        base_body=bid(C.BASE_BODY),
        torso_body=bid(C.TORSO_BODY),
        depth_adr=sensor_adr("depth"),
        depth_shape=tuple(cfg.sensors.depth.crop) if cfg.sensors.depth.enabled else None,
        full_depth_adr=sensor_adr("depth_full") if full else None,
        foot_contact_adr=np.array([sensor_adr("left_foot_contact"), sensor_adr("right_foot_contact")]),
        base_contact_adr=np.array([sensor_adr("pelvis_geom_contact"), sensor_adr("torso_geom_contact")]),
        leg_qpos_adr=np.array([m.jnt_qposadr[j] for j in joint_ids[: C.NUM_ACTIONS]]),
        leg_dof_adr=np.array([m.jnt_dofadr[j] for j in joint_ids[: C.NUM_ACTIONS]]),
        joint_qpos_adr=np.array([m.jnt_qposadr[j] for j in joint_ids]),
        joint_dof_adr=np.array([m.jnt_dofadr[j] for j in joint_ids]),
        leg_body_ids=np.array(robot_bodies),
    )
