"""Depth: the camera rangefinder against geometry computed by hand, and crop == render-then-crop.

Pixel model (MuJoCo's pinhole camera): pixel (i, j) of an H × W image with vertical FOV fovy casts
the ray (x, y, −1) in the camera frame, x = (j + ½ − W/2)·p, y = (H/2 − i − ½)·p, p = 2·tan(fovy/2)/H;
`data="depth"` is the distance along the camera's −z axis, i.e. the ray parameter t for that
un-normalised direction.
"""

import mujoco
import numpy as np
import pytest
from tests.env.env_helpers import CLEAN, PLANE, make_config, quat_yaw_roll_pitch

from prior_common.env import LocomotionEnv
from prior_common.env.scene import FULL_DEPTH_CAMERA, crop_fovy_deg
from prior_common.robot import constants as C

TELEPORT = dict(pos=(0.3, -0.2, 0.9), quat=quat_yaw_roll_pitch(yaw=0.5, roll=0.15, pitch=0.1))


def _plane_env(full_footprint=False, num_envs=2) -> LocomotionEnv:
    env = LocomotionEnv(make_config(CLEAN, PLANE), num_envs=num_envs, num_threads=1, seed=0,
                        full_footprint=full_footprint)
    env.reset()
    assert env.grid.kinds[env.tile[0, 1]] == "plane"
    return env


def _camera(env, sim, name):
    m, d = env.batch.get_model(sim), env.batch.get_data(sim)
    mujoco.mj_forward(m, d)
    cid = m.camera(name).id
    R = d.cam_xmat[cid].reshape(3, 3).copy()
    return d.cam_xpos[cid].copy(), R, float(m.cam_fovy[cid]), tuple(m.cam_resolution[cid])


def _rays(R, fovy_deg, rows, cols):
    p = 2 * np.tan(np.radians(fovy_deg) / 2) / rows
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    local = np.stack([(j + 0.5 - cols / 2) * p, (rows / 2 - i - 0.5) * p, -np.ones((rows, cols))], axis=-1)
    return local @ R.T  # world directions whose component along the view axis is 1


def _teleport(env, sim, pos, quat):
    q = env.qpos[sim].copy()
    q[:3], q[3:7] = pos, quat
    env.qpos[sim] = q
    env.batch.forward()


def _full_raw(env):
    rows, cols = env.cfg.sensors.depth.full_resolution
    a = env.idx.full_depth_adr
    return env.sensordata[:, a:a + rows * cols].reshape(-1, rows, cols).copy()


def test_plane_only_terrain_builds():
    """terrain.proportions = {"plane": 1.0} validates, so an env must build on it (regression: with no
    edges in any tile, TerrainGrid's edge table reshape with -1 used to raise)."""
    cfg = make_config(CLEAN, {"terrain": {"proportions": {"plane": 1.0}, "rows": 2, "cols": 1}})
    env = LocomotionEnv(cfg, num_envs=2, num_threads=1)
    env.reset()
    assert np.all(env.raw_depth() > 0)


def test_camera_geometry_of_the_crop_camera():
    env = _plane_env()
    d = env.cfg.sensors.depth
    pos, R, fovy, res = _camera(env, 0, C.DEPTH_CAMERA)
    assert res == (d.crop[1], d.crop[0])  # MuJoCo's resolution is (width, height)
    assert fovy == pytest.approx(crop_fovy_deg(d.fovy_deg, d.full_resolution[0], d.crop[0]))
    # crop fovy keeps the full footprint's pixel pitch
    p_full = 2 * np.tan(np.radians(d.fovy_deg) / 2) / d.full_resolution[0]
    assert 2 * np.tan(np.radians(fovy) / 2) / d.crop[0] == pytest.approx(p_full, rel=1e-12)
    assert pos[2] == pytest.approx(0.80 + 0.02, abs=0.01)  # standing pose, spawned 2 cm high


@pytest.mark.parametrize("pose", ["standing", "teleported"])
def test_depth_of_a_plane_equals_geometry(pose):
    env = _plane_env()
    if pose == "teleported":
        _teleport(env, 0, **TELEPORT)
    raw = env.raw_depth()[0]
    pos, R, fovy, (cols, rows) = _camera(env, 0, C.DEPTH_CAMERA)
    dirs = _rays(R, fovy, rows, cols)
    assert np.all(dirs[..., 2] < 0)  # every ray of this pose goes down to the plane
    expected = -pos[2] / dirs[..., 2]
    assert raw.shape == expected.shape == tuple(env.cfg.sensors.depth.crop)
    # the central pixels in particular, then every pixel
    c = (slice(rows // 2 - 1, rows // 2 + 1), slice(cols // 2 - 1, cols // 2 + 1))
    assert np.abs(raw[c] - expected[c]).max() < 0.01
    assert np.abs(raw - expected).max() < 0.01
    assert np.abs(raw - expected).max() < 1e-6  # in fact exact up to rounding
    if pose == "standing":  # 45° pitch: the central ray hits ≈ 0.82/sin 45° ahead
        assert raw[c].mean() == pytest.approx(0.82 / np.sin(np.radians(45)), rel=0.02)


def test_normalised_depth_observation():
    """obs["depth"] = clip((raw − near) / (far − near), 0, 1); a miss reads 1 (far)."""
    env = _plane_env()
    _teleport(env, 0, pos=(0.0, 0.0, 0.9), quat=quat_yaw_roll_pitch(pitch=-0.9))  # looks up: sky pixels
    d = env.cfg.sensors.depth
    raw = env.raw_depth()
    depth = env._depth()
    assert depth.dtype == np.float32 and depth.shape == (2,) + tuple(d.crop)
    assert np.any(raw[0] < 0), "the tilted camera should see the sky"
    expected = np.clip((np.where(raw < 0, d.far, raw) - d.near) / (d.far - d.near), 0, 1)
    assert np.allclose(depth, expected, atol=1e-6)
    assert np.all(depth[0][raw[0] < 0] == 1.0)
    assert depth.min() >= 0.0 and depth.max() <= 1.0


def test_depth_of_a_step_at_known_height():
    """A box 0.15 m high spanning x ∈ [1, 3], y ∈ [−3, 3] in front of the robot: each pixel reads the
    nearest of the floor, the box's front face and its top."""
    h, x0, x1, w = 0.15, 1.0, 3.0, 3.0
    env = LocomotionEnv(make_config(CLEAN, PLANE), num_envs=2, num_threads=1, seed=0)
    row, col = 0, env.curriculum.cols[0]
    assert env.grid.kinds[col] == "plane"
    env.grid.box_pos[row, col, 0] = ((x0 + x1) / 2, 0.0, h / 2)
    env.grid.box_size[row, col, 0] = ((x1 - x0) / 2, w, h / 2)
    env.reset()
    raw = env.raw_depth()[0]
    pos, R, fovy, (cols, rows) = _camera(env, 0, C.DEPTH_CAMERA)
    v = _rays(R, fovy, rows, cols)
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = []
        t = -pos[2] / v[..., 2]  # floor z = 0, outside the box footprint
        p = pos + t[..., None] * v
        cands.append(np.where((t > 0) & ~((p[..., 0] >= x0) & (p[..., 0] <= x1) & (np.abs(p[..., 1]) <= w)), t, np.inf))
        t = (h - pos[2]) / v[..., 2]  # top z = h
        p = pos + t[..., None] * v
        cands.append(np.where((t > 0) & (p[..., 0] >= x0) & (p[..., 0] <= x1) & (np.abs(p[..., 1]) <= w), t, np.inf))
        t = (x0 - pos[0]) / v[..., 0]  # front face x = x0
        p = pos + t[..., None] * v
        cands.append(np.where((t > 0) & (p[..., 2] >= 0) & (p[..., 2] <= h) & (np.abs(p[..., 1]) <= w), t, np.inf))
    cands = np.stack(cands)
    expected = cands.min(axis=0)
    which = cands.argmin(axis=0)
    assert np.all(np.isfinite(expected))
    assert (which == 0).sum() > 50 and (which == 1).sum() > 50 and (which == 2).sum() > 10
    assert np.abs(raw - expected).max() < 0.01
    # the floor pixels are unchanged by the box, the top pixels read shallower than the floor would
    floor_only = -pos[2] / v[..., 2]
    assert np.all(raw[which == 1] < floor_only[which == 1] - 0.05)


@pytest.mark.parametrize("pose", ["standing", "teleported"])
def test_crop_equals_render_then_crop(pose):
    """Columns 8..71 of the 45 × 80 footprint are pixel-aligned with the 64 crop columns; the 36 kept
    rows sit half a pixel off (odd margin 9), between full rows i+4 and i+5. For a plane, inverse
    depth is affine in the image coordinates, so 1/crop = mean of 1/full over those two rows."""
    env = _plane_env(full_footprint=True)
    if pose == "teleported":  # yaw + roll: depth varies along the columns too
        _teleport(env, 0, **TELEPORT)
    d = env.cfg.sensors.depth
    (fr, fc), (cr, cc) = d.full_resolution, d.crop
    r0, c0 = (fr - cr) // 2, (fc - cc) // 2
    assert (fr - cr) % 2 == 1 and (fc - cc) % 2 == 0 and (r0, c0) == (4, 8)
    crop, full = env.raw_depth()[0], _full_raw(env)[0]
    assert full.shape == (fr, fc) and np.all(full > 0) and np.all(crop > 0)
    window = full[r0:r0 + cr + 1, c0:c0 + cc]
    mid = 2.0 / (1.0 / window[:-1] + 1.0 / window[1:])
    assert np.abs(1.0 / crop - 1.0 / mid).max() < 1e-9
    assert np.abs(crop - mid).max() < 1e-9
    if pose == "teleported":
        assert np.ptp(crop[cr // 2]) > 0.05  # the check does see column structure
    # the full camera itself against the geometry
    pos, R, fovy, (cols, rows) = _camera(env, 0, FULL_DEPTH_CAMERA)
    assert fovy == pytest.approx(d.fovy_deg) and (rows, cols) == (fr, fc)
    expected = -pos[2] / _rays(R, fovy, rows, cols)[..., 2]
    assert np.abs(full - expected).max() < 1e-6
    # the noise-free normalised footprint
    assert np.allclose(env.full_depth()[0], np.clip(full / d.far, 0, 1), atol=1e-6)


def test_depth_refreshes_at_rate_hz_between_control_steps():
    """30 Hz depth under 50 Hz control: the crop does not change on every control step."""
    cfg = make_config(CLEAN, PLANE)
    env = LocomotionEnv(cfg, num_envs=1, num_threads=1, seed=0)
    env.reset()
    frames = [env.raw_depth()[0]]
    for _ in range(15):  # 0.3 s
        env.step(np.full((1, 12), 0.5))
        frames.append(env.raw_depth()[0])
    changed = sum(not np.array_equal(a, b) for a, b in zip(frames, frames[1:]))
    # 0.3 s at 30 Hz is 9 refreshes; each lands within one of the 15 control steps
    assert 7 <= changed <= 11, changed
