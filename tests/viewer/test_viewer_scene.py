"""The viewer's scene pieces without a browser: terrain meshes from the description, Z1 geoms posed
from qpos, frames decoded from the wire, Zenoh ingestion that never blocks, and the CLI."""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
import pytest
import trimesh

from prior_common.config.schema import PriorConfig
from prior_common.protocol import keys
from prior_common.protocol.codec import pack
from prior_common.protocol.session import open_session
from prior_common.robot import constants as C
from prior_common.robot import z1
from prior_common.terrain.geometry import heights_from_boxes
from prior_common.terrain.grid import TerrainGrid
from services.viewer import geometry as G
from services.viewer.streams import StreamHub

from .conftest import wait_for


@pytest.fixture(scope="module")
def description():
    cfg = PriorConfig().terrain.model_copy(update={"rows": 3, "cols": 5})
    return TerrainGrid(cfg).description()


def test_terrain_tiles_are_the_visible_surface_of_the_boxes_at_their_grid_origins(description):
    tiles = G.terrain_tiles(description)
    with_boxes = [t for t in description["tiles"] if len(t["box_pos"])]
    assert len(tiles) == len(with_boxes) > 0
    rng = np.random.default_rng(0)
    for mesh, t in zip(tiles, with_boxes):
        assert (mesh.row, mesh.col) == (t["row"], t["col"])
        assert mesh.origin == tuple(t["origin"]) == (t["row"] * description["tile_size"],
                                                     t["col"] * description["tile_size"])
        pos, size, half = t["box_pos"], t["box_size"], description["tile_size"] / 2
        assert np.all(np.abs(mesh.vertices[:, :2]) <= half + 1e-4)  # clipped to the tile square
        quads = mesh.vertices.reshape(-1, 4, 3).astype(np.float64)
        normal = np.cross(quads[:, 1] - quads[:, 0], quads[:, 2] - quads[:, 0])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        top, wall = normal[:, 2] > 0.999, np.abs(normal[:, 2]) < 1e-6
        assert np.all(top | wall)  # only tops facing up and vertical faces
        # every top sits at the terrain height inside it (sampled off the seams)
        f = rng.uniform(0.2, 0.8, (int(top.sum()), 2))
        lo, hi = quads[top].min(1), quads[top].max(1)
        inside = lo[:, :2] + f * (hi[:, :2] - lo[:, :2])
        np.testing.assert_allclose(heights_from_boxes(pos, size, inside), quads[top, 0, 2], atol=1e-4)
        # the tops cover exactly the area above the floor
        area = np.prod(hi[:, :2] - lo[:, :2], axis=1).sum()
        grid = (np.stack(np.meshgrid(*(np.linspace(-half, half, 201)[:-1] + half / 200,) * 2, indexing="ij"), -1)
                .reshape(-1, 2))
        covered = (heights_from_boxes(pos, size, grid) > 0).mean() * (2 * half) ** 2
        assert area == pytest.approx(covered, rel=0.03, abs=0.05)
        # vertical faces face the low side: in front the terrain is at most their bottom, behind at least their top
        w = rng.uniform(0.2, 0.8, (int(wall.sum()), 1))  # a point along the face, off the seams
        centre = quads[wall, 0] + w * (quads[wall, 1] - quads[wall, 0])
        front = heights_from_boxes(pos, size, centre[:, :2] + 1e-3 * normal[wall, :2])
        back = heights_from_boxes(pos, size, centre[:, :2] - 1e-3 * normal[wall, :2])
        assert np.all(front <= quads[wall, :, 2].min(1) + 1e-4) and np.all(back >= quads[wall, :, 2].max(1) - 1e-4)
    pos, colours = G.floor_instances(description)
    assert pos.shape == (len(description["tiles"]), 3) and colours.shape == pos.shape and colours.dtype == np.uint8


def test_primitive_meshes_are_closed_and_outward():
    for (v, f), volume in [(G.box_mesh([0.1, 0.2, 0.3]), 8 * 0.1 * 0.2 * 0.3),
                           (G.capsule_mesh(0.05, 0.2), np.pi * 0.05 ** 2 * 0.4 + 4 / 3 * np.pi * 0.05 ** 3),
                           (G.uv_sphere(0.1), 4 / 3 * np.pi * 0.1 ** 3)]:
        mesh = trimesh.Trimesh(v, f, process=True)  # merges the duplicated equator ring
        assert mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(volume, rel=0.08)  # positive: faces point outward


def test_robot_poser_matches_mujoco_and_builds_every_robot_geom():
    model = z1.build_model()
    geoms = G.robot_geoms(model)
    robot = [g for g in range(model.ngeom) if model.geom_group[g] == C.ROBOT_GEOM_GROUP]
    assert [g.geom_id for g in geoms] == robot
    poser = G.RobotPoser(model, geoms)
    rng = np.random.default_rng(0)
    qpos = np.tile(model.key_qpos[0], (3, 1))
    qpos[:, :3] += rng.normal(size=(3, 3))
    quat = rng.normal(size=(3, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] += rng.normal(scale=0.3, size=(3, model.nq - 7))
    poses = poser.poses(qpos.astype(np.float32))
    data = mujoco.MjData(model)
    for i in range(3):
        data.qpos[:] = qpos[i].astype(np.float32)
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(poses.geom_pos[i], data.geom_xpos[robot], atol=1e-5)
        for k, g in enumerate(robot):
            m = np.zeros(9)
            mujoco.mju_quat2Mat(m, poses.geom_wxyz[i, k])
            np.testing.assert_allclose(m, data.geom_xmat[g], atol=1e-5)
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, C.DEPTH_CAMERA)
        np.testing.assert_allclose(poses.camera_pos[i], data.cam_xpos[cam], atol=1e-5)
        # OpenCV frustum frame: +z is the MuJoCo camera's viewing direction (−z)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, poses.camera_wxyz[i])
        np.testing.assert_allclose(m.reshape(3, 3)[:, 2], -data.cam_xmat[cam].reshape(3, 3)[:, 2], atol=1e-5)


def test_primitive_batches_cover_every_geom_and_put_capsule_ends_at_fromto():
    model = z1.build_model()
    geoms = G.robot_geoms(model)
    batches = {b.kind: b for b in G.robot_primitives(geoms)}
    kinds = [g.kind for g in geoms]
    n_caps = kinds.count(mujoco.mjtGeom.mjGEOM_CAPSULE)
    assert batches["box"].geom_index.size == kinds.count(mujoco.mjtGeom.mjGEOM_BOX)
    assert batches["cylinder"].geom_index.size == n_caps
    assert batches["sphere"].geom_index.size == kinds.count(mujoco.mjtGeom.mjGEOM_SPHERE) + 2 * n_caps
    poses = G.RobotPoser(model, geoms).poses(model.key_qpos[:1])
    offset = np.array([[16.0, 8.0, 0.0]])
    pos, wxyz = batches["sphere"].place(poses, offset)
    assert pos.shape == (batches["sphere"].geom_index.size, 3) and wxyz.shape == (pos.shape[0], 4)
    # the capsule ends: geom centre ± half length along its axis, shifted to the tile
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_kinematics(model, data)
    b = batches["sphere"]
    for m in np.flatnonzero(b.offset_z):
        g = geoms[b.geom_index[m]]
        end = data.geom_xpos[g.geom_id] + b.offset_z[m] * data.geom_xmat[g.geom_id].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(pos[m], end + offset[0], atol=1e-5)
        assert abs(b.offset_z[m]) == pytest.approx(g.size[1])


def test_tile_origin_places_envs_side_by_side(description):
    origins = G.tile_origin(description, np.array([[0, 0], [2, 3]]))
    np.testing.assert_allclose(origins, [[0, 0], [2 * description["tile_size"], 3 * description["tile_size"]]])


def test_stream_hub_keeps_the_latest_frame_and_never_blocks_the_publisher(router, client_session):
    viewer_session = open_session("client", connect=router)
    hub = StreamHub(viewer_session)
    publisher = client_session.declare_publisher(keys.episodes("hub-a"))
    try:
        hub.set_watching(True)
        wait_for(lambda: publisher.matching_status.matching, 10, what="the subscription to reach the publisher")
        t0 = time.monotonic()
        for i in range(200):
            publisher.put(pack({"type": "episode_frame", "i": i}))
        assert time.monotonic() - t0 < 5.0
        wait_for(lambda: hub.frame("hub-a") is not None and hub.frame("hub-a").seq >= 100, 10, what="frames")
        latest = wait_for(lambda: (f := hub.frame("hub-a")) and b"\xa1i\xcc\xc7" in f.payload and f, 10,
                          what="the last frame (i = 199)")
        assert latest.seq <= 200
        assert "hub-a" in hub.servers()[1]
        hub.set_watching(False)
        assert not hub.watching
    finally:
        publisher.undeclare()
        hub.close()
        viewer_session.close()


def test_cli_registers_viewer_and_builds_the_subprocess_command():
    from services.viewer import cli

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli.register(sub)
    args = parser.parse_args(["viewer", "--connect", "tcp/127.0.0.1:7999", "--port", "8123",
                              "--zenoh-config", "/tmp/z.json5"])
    assert (args.connect, args.port, args.zenoh_config, args.func) == ("tcp/127.0.0.1:7999", 8123, "/tmp/z.json5",
                                                                        cli.cmd_viewer)
    cmd = cli.viewer_command("tcp/127.0.0.1:7999", 8123, zenoh_config="/tmp/z.json5")
    assert cmd[1:] == ["-m", "services.viewer", "--port", "8123", "--connect", "tcp/127.0.0.1:7999",
                       "--zenoh-config", "/tmp/z.json5"]


def test_viewer_subprocess_serves_the_page_and_stops_on_sigterm(router):
    import urllib.request

    from services.viewer import cli

    from .conftest import free_port

    port = free_port()
    proc = cli.spawn_viewer(router, port, host="127.0.0.1")
    try:
        def page():
            try:
                return urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).read()
            except OSError:
                return None
        body = wait_for(page, 40, poll_s=0.5, what="the viewer's HTTP page")
        assert b"<html" in body.lower() or b"<!doctype" in body.lower()
    finally:
        proc.terminate()
        assert proc.wait(timeout=20) == 0


def test_true_yaw_rate_comes_from_every_frame_of_a_sim_faster_than_real_time(router):
    """ωz is not streamed: the viewer differentiates the base yaw over successive frames. Frames are
    ≤ 30 Hz of wall time, so a sim at 2.4× real time moves 0.08 s between frames (the panel, at 4 Hz,
    sees 0.6 s steps: too far apart to difference)."""
    from prior_common.protocol.messages import EpisodeFrame
    from services.viewer.app import ViewerApp, ViewerOptions

    from .conftest import free_port

    app = ViewerApp(open_session("client", connect=router),
                    ViewerOptions(port=free_port(), host="127.0.0.1", close_session=True))
    try:
        nq = z1.build_model().nq
        frame = None
        for k in range(20):
            t, yaw = 0.08 * k, 0.5 * 0.08 * k  # 0.5 rad/s about z, standing in place
            qpos = np.zeros((2, nq), np.float32)
            qpos[:, 2], qpos[:, 3], qpos[:, 6] = 0.7, np.cos(yaw / 2), np.sin(yaw / 2)
            frame = EpisodeFrame("fast", step=4 * k, sim_time=t, env_ids=np.array([0, 1], np.int32), qpos=qpos,
                                 command=np.zeros((2, 3), np.float32), base_lin_vel=np.zeros((2, 3), np.float32))
            app._frame = frame
            app._record(frame, time.monotonic())
        app._update_panels(frame)
        assert app.panels.yaw.rate == pytest.approx(0.5, abs=1e-3)
        assert "| true | +0.00 | +0.00 | +0.50 |" in app.panels.vel_md.content, app.panels.vel_md.content
        assert app.panels.depth.label.startswith("depth camera: off")  # the frames carry no depth: say so
    finally:
        app.stop()
