"""The Z1 stand-in: joint order, size, camera, standing under PD, MJCF export."""

import mujoco
import numpy as np
import pytest

from prior_common.robot import constants as C
from prior_common.robot import z1


def _name(m, kind, i):
    return mujoco.mj_id2name(m, kind, i)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return z1.build_model()


@pytest.fixture(scope="module")
def standing(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("stand").id)
    mujoco.mj_forward(model, d)
    return d


def _on_floor() -> mujoco.MjModel:
    spec = z1.build_spec(kp_overrides=C.KP_OVERRIDES, kd_overrides=C.KD_OVERRIDES)
    floor = spec.worldbody.add_geom()
    floor.name, floor.type, floor.size = "floor", mujoco.mjtGeom.mjGEOM_PLANE, [0, 0, 1]
    return spec.compile()


def _sole_z(m, d) -> float:
    return min(d.site_xpos[m.site(f"{s}_sole").id][2] for s in ("left", "right"))


def test_23_joints_in_documented_order(model):
    assert C.NUM_JOINTS == 23 and C.NUM_ACTIONS == 12
    assert model.njnt == 24 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    hinges = tuple(_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(1, model.njnt))
    assert hinges == C.JOINT_NAMES
    assert all(model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(1, model.njnt))
    # qpos / dof layout: free joint first, then the 23 hinges in order (the env slices on this)
    assert list(model.jnt_qposadr[1:]) == list(range(7, 30))
    assert list(model.jnt_dofadr[1:]) == list(range(6, 29))
    # one position actuator per joint, same order, on that joint
    acts = tuple(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu))
    assert acts == C.JOINT_NAMES
    assert list(model.actuator_trnid[:, 0]) == list(range(1, 24))
    assert C.LEG_JOINT_NAMES == C.JOINT_NAMES[:12]


def test_primitives_only(model):
    allowed = {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE}
    assert model.nmesh == 0
    assert {int(t) for t in model.geom_type} <= {int(t) for t in allowed}


def test_mass_and_height(model, standing):
    assert 30.0 <= model.body_mass.sum() <= 35.0
    m, d = model, standing
    head = m.geom("head_geom").id
    top = d.geom_xpos[head][2] + m.geom_size[head][0]
    assert 1.2 <= top - _sole_z(m, d) <= 1.3
    # legs straight: still within the range
    d2 = mujoco.MjData(m)
    mujoco.mj_forward(m, d2)
    top2 = d2.geom_xpos[head][2] + m.geom_size[head][0]
    assert 1.2 <= top2 - _sole_z(m, d2) <= 1.3


def test_pd_gains_and_torque_limits():
    """The env's robot (RobotConfig defaults): Kp 60 / Kd 2 with the documented per-joint overrides."""
    from prior_common.config import PriorConfig
    from prior_common.env.scene import build_scene

    _, model, _ = build_scene(PriorConfig())
    for i, name in enumerate(C.JOINT_NAMES):
        kp = C.KP_OVERRIDES.get(name, C.KP_DEFAULT)
        kd = C.KD_OVERRIDES.get(name, C.KD_DEFAULT)
        assert model.actuator_gainprm[i, 0] == pytest.approx(kp)
        assert model.actuator_biasprm[i, :3] == pytest.approx([0.0, -kp, -kd])
        assert model.actuator_forcelimited[i]
        assert model.actuator_forcerange[i, 1] == pytest.approx(z1.JOINT_SPECS[name].torque)
        assert model.actuator_forcerange[i, 0] == -model.actuator_forcerange[i, 1] > -200
    # the bare build without overrides is the paper's Kp 60 / Kd 2 everywhere
    bare = z1.build_model(kp_overrides={}, kd_overrides={})
    assert np.allclose(bare.actuator_gainprm[:, 0], 60.0) and np.allclose(bare.actuator_biasprm[:, 2], -2.0)


def test_default_pose_within_joint_ranges(model):
    q = np.array(C.DEFAULT_JOINT_POS)
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    assert np.all(q > lo) and np.all(q < hi)


def test_depth_camera_pose(model, standing):
    m, d = model, standing
    cam = m.camera(C.DEPTH_CAMERA).id
    height = d.cam_xpos[cam][2] - _sole_z(m, d)
    assert height == pytest.approx(0.8, abs=0.03)
    forward = -d.cam_xmat[cam].reshape(3, 3)[:, 2]  # a camera looks along its −z
    pitch_down = np.degrees(np.arcsin(-forward[2]))
    assert pitch_down == pytest.approx(45.0, abs=0.01)
    assert forward[0] > 0 and abs(forward[1]) < 1e-9  # looks ahead, not sideways
    right = d.cam_xmat[cam].reshape(3, 3)[:, 0]
    assert right[1] == pytest.approx(-1.0)  # image x to the robot's right: no roll
    assert m.cam_fovy[cam] == pytest.approx(58.0)


def test_standing_pose_stable_for_5s_under_pd():
    m = _on_floor()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    z0 = d.qpos[2]
    zs, tilts = [], []
    steps = int(round(5.0 / m.opt.timestep))
    for _ in range(steps):
        mujoco.mj_step(m, d)
        zs.append(d.qpos[2])
        w, x, y, _z = d.qpos[3:7]
        tilts.append(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1)))  # angle of body z from world z
    assert d.time == pytest.approx(5.0)
    assert np.all(np.isfinite(d.qpos))
    assert np.max(np.abs(np.array(zs) - z0)) < 0.03
    assert max(tilts) < 0.15
    assert np.abs(d.qpos[:2]).max() < 0.05  # did not walk or slide away
    assert np.abs(d.qpos[7:] - np.array(C.DEFAULT_JOINT_POS)).max() < 0.15


def test_export_mjcf_loads_in_stock_mujoco(tmp_path):
    path = tmp_path / "z1.xml"
    z1.export_mjcf(str(path))
    m = mujoco.MjModel.from_xml_path(str(path))
    ref = z1.build_model()
    assert m.nq == ref.nq and m.nv == ref.nv and m.nu == ref.nu
    assert tuple(_name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(1, m.njnt)) == C.JOINT_NAMES
    assert m.geom("floor").id >= 0
    assert m.body_mass.sum() == pytest.approx(ref.body_mass.sum())
    assert np.allclose(m.jnt_range, ref.jnt_range) and np.allclose(m.actuator_forcerange, ref.actuator_forcerange)


def test_exported_default_robot_stands(tmp_path):
    """`export_mjcf(path)` writes "the robot on a floor"; it should be the robot the env simulates,
    which holds its standing pose. BUG: the default export uses build_spec() without the per-joint
    overrides (Kp 60 everywhere), and constants.py explains that such a robot topples: it does,
    base at 0.08 m after 2 s."""
    path = tmp_path / "z1.xml"
    z1.export_mjcf(str(path))
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    for _ in range(int(round(5.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and abs(d.qpos[2] - z1.STANDING_BASE_HEIGHT) < 0.05


def test_export_mjcf_of_the_env_scene(tmp_path):
    """The env's scene (terrain box slots, camera rangefinder, contact sensors) exports too."""
    from prior_common.config import PriorConfig
    from prior_common.env.scene import build_scene

    spec, model, _ = build_scene(PriorConfig())
    path = tmp_path / "scene.xml"
    z1.export_mjcf(str(path), spec)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert (m.nq, m.ngeom, m.nsensor, m.nsensordata) == (model.nq, model.ngeom, model.nsensor, model.nsensordata)
