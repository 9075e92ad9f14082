"""The viewer end to end in a real browser: a Zenoh router, a sim server subprocess stepped by a
learner stand-in (so it streams `prior/episodes/<id>`), the ViewerApp, and headless Chromium.

The tests share one set of processes (module fixtures) and run in file order; the restart test
comes last. Each stays well under a minute on a 2-core machine.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from prior_common.protocol import keys
from prior_common.protocol.codec import pack
from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, ServerShare
from services.viewer.app import ViewerApp, ViewerOptions
from tests.sim_server.processes import ServerProcess

from .conftest import VIEWPORT, Stepper, canvas_stats, free_port, wait_for

pytestmark = pytest.mark.slow  # real processes (and a browser): `-m "not slow"` skips them

pytestmark = pytest.mark.timeout(120)

SERVER_ID = "viewer-sim"
MIN_STD, MIN_COLOURS = 8.0, 40  # a blank (single-colour) canvas has std 0 and 1 colour


class Sim:
    """The sim server under test: `python -m services.sim_server` (the cpu-small settings of
    tests/sim_server, 2 envs) and a stepper that plays the learner, so it streams."""

    def __init__(self, endpoint: str, session):
        self.endpoint, self.session = endpoint, session
        self.proc = self.stepper = None

    def start(self) -> Sim:
        self.proc = ServerProcess(self.endpoint, SERVER_ID, "--envs", "2")
        if self.stepper is None:
            self.stepper = Stepper(self.session, SERVER_ID).start()
        return self

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.stop()
            time.sleep(0.2)  # its reader thread reaches EOF
            try:
                self.proc.proc.stdout.close()
            except (OSError, ValueError):
                pass
            self.proc = None

    def close(self) -> None:
        self.stop()
        if self.stepper is not None:
            self.stepper.stop()


@pytest.fixture(scope="module")
def sim(router, client_session):
    s = Sim(router, client_session).start()
    yield s
    s.close()


@pytest.fixture(scope="module")
def viewer(router, sim):
    from prior_common.protocol.session import open_session

    app = ViewerApp(open_session("client", connect=router),
                    ViewerOptions(port=free_port(), host="127.0.0.1", max_fps=15, close_session=True))
    app.start()
    yield app
    app.stop()


def browser_nodes(page) -> list[str]:
    return page.evaluate("() => window.__viserSceneTree ? Object.keys(window.__viserSceneTree.getState()) : []")


def open_page(chromium, app: ViewerApp):
    page = chromium.new_page(viewport=VIEWPORT)
    page.goto(app.url)
    page.wait_for_selector("canvas", timeout=30_000)
    return page


def wait_for_scene(page, app: ViewerApp, timeout_s: float = 45.0) -> list[str]:
    """Until the app has rendered frames for a connected browser and the browser holds the robot and
    terrain nodes; returns the browser's node names."""
    wait_for(lambda: app.snapshot()["clients"] >= 1, timeout_s, what="the browser to connect")
    wait_for(lambda: app.snapshot()["robots"] == 2 and app.snapshot()["terrain_tiles"] > 0, timeout_s,
             what=f"robots and terrain (snapshot {app.snapshot()})")

    def complete():
        names = browser_nodes(page)
        return names if any(n.startswith("/robots/") for n in names) and "/terrain/floor" in names else None

    return wait_for(complete, timeout_s, poll_s=0.5, what="the robot and terrain nodes in the browser")


def canvas_screenshot(page, app: ViewerApp, path: str | None = None) -> dict:
    """Freeze the view (so software WebGL settles on one frame), take the canvas, resume."""
    app.set_paused(True)
    try:
        time.sleep(1.0)
        box = page.locator("canvas").first.bounding_box()
        # the scene part left of the control panel; a page (not element) shot does not wait for the
        # element to be "stable" over two animation frames, which software WebGL makes slow
        clip = {"x": box["x"], "y": box["y"], "width": box["width"] * 0.6, "height": box["height"]}
        png = page.screenshot(clip=clip, timeout=45_000, path=path, animations="disabled")
    finally:
        app.set_paused(False)
    return canvas_stats(png)


def test_page_shows_terrain_and_robots(chromium, viewer, sim, tmp_path):
    page = open_page(chromium, viewer)
    try:
        names = wait_for_scene(page, viewer)
        server_names = viewer.scene_node_names()
        # server side: the Z1 as three batched primitive meshes, the floor, one mesh per tile, the frustum
        assert {"/robots/spheres", "/robots/boxes", "/robots/cylinders"} <= set(server_names)
        assert "/terrain/floor" in server_names and any(n.startswith("/terrain/tiles/r0_") for n in server_names)
        assert "/selected/depth_frustum" in server_names
        # browser side: the same nodes arrived in the page's scene tree
        assert "/robots/boxes" in names and any(n.startswith("/terrain/tiles/") for n in names)
        snap = viewer.snapshot()
        assert snap["server_id"] == SERVER_ID and snap["env_ids"] == [0, 1] and snap["decode_errors"] == 0
        # robots are posed: one instance per env and box geom (pelvis, feet, torso), above the ground
        boxes = viewer.scene.nodes["/robots/boxes"]
        n_boxes = next(b for b in viewer.scene.robot_batches if b.kind == "box").geom_index.size
        assert boxes.batched_positions.shape == (2 * n_boxes, 3) and np.all(np.isfinite(boxes.batched_positions))
        assert np.all(boxes.batched_positions[:, 2] > -0.2)
        # the panels got the sensors
        assert viewer.panels.depth.image.shape[0] >= 36 and viewer.panels.depth.image.std() > 0
        assert "depth" in page.content() and "PRIOR live" in page.content()
        stats = canvas_screenshot(page, viewer, str(tmp_path / "viewer.png"))
        assert stats["std"] > MIN_STD and stats["colours"] > MIN_COLOURS, stats
    finally:
        page.close()


def test_learner_status_and_estimates_reach_the_panels(chromium, viewer, sim, client_session):
    page = open_page(chromium, viewer)
    try:
        wait_for_scene(page, viewer)
        # typed as services/learner/serving/status_publisher.py sends them
        status = LearnerStatus(iteration=42, num_envs=2, steps_per_s=12345.0, mean_reward=3.5, mean_episode_length=8.5,
                               terrain_levels={"pyramid_stairs": 2.5, "boxes": 1.0}, servers=[ServerShare(SERVER_ID, 2)])
        hat = np.linspace(-0.2, 0.3, 2 * 17 * 11, dtype=np.float32).reshape(2, 17, 11)
        est = LearnerEstimates(SERVER_ID, np.array([0, 1], np.int32), height_scan_hat=hat,
                               base_lin_vel_hat=np.array([[0.4, 0.0, 0.0], [0.1, 0.1, 0.0]], np.float32))

        def published_and_shown():
            client_session.put(keys.LEARNER_STATUS, pack(status.to_wire()))
            client_session.put(keys.learner_estimates(SERVER_ID), pack(est.to_wire()))
            return ("12,345" in viewer.panels.status_md.content and "pyramid stairs" in viewer.panels.status_md.content
                    and f"{SERVER_ID} (2 envs)" in viewer.panels.status_md.content
                    and "estimator" in viewer.panels.scan.label and "+0.40" in viewer.panels.vel_md.content)

        wait_for(published_and_shown, 30, poll_s=0.5, what="the learner streams in the panels")
        assert viewer.snapshot()["status"]["iteration"] == 42
        # the height-scan image now holds the true scan and m̂ side by side (both coloured, not the blank)
        img = viewer.panels.scan.image
        right = img[:, img.shape[1] // 2 + 10:]
        assert right.std() > 5
        wait_for(lambda: "12,345" in page.content(), 30, poll_s=0.5, what="the status table in the page")
    finally:
        page.close()


def test_browser_reconnect_sees_the_live_scene_and_idle_viewer_unsubscribes(chromium, viewer, sim):
    page = open_page(chromium, viewer)
    wait_for_scene(page, viewer)
    page.close()
    # no browser: the viewer drops its episode subscription (the sim server then skips the stream)
    wait_for(lambda: not viewer.snapshot()["watching"], 15, what="the episode subscription to be dropped")
    rendered = viewer.snapshot()["frames_rendered"]
    page = open_page(chromium, viewer)
    try:
        names = wait_for_scene(page, viewer)
        assert "/robots/spheres" in names
        wait_for(lambda: viewer.snapshot()["frames_rendered"] > rendered + 5, 20, what="live frames again")
        stats = canvas_screenshot(page, viewer)
        assert stats["std"] > MIN_STD and stats["colours"] > MIN_COLOURS, stats
    finally:
        page.close()


def test_picking_an_env_makes_the_server_stream_it(chromium, viewer, sim):
    page = open_page(chromium, viewer)
    try:
        wait_for_scene(page, viewer)
        assert viewer.snapshot()["streamed_env"] == 0
        viewer.panels.env.value = "1"  # as the browser's dropdown does
        wait_for(lambda: viewer.snapshot()["streamed_env"] == 1, 20, what="the server to stream env 1")
        # one condition, not a wait and then an assert: a frame renders the depth panel before the velocity table,
        # so a check between the two sees env 1's depth beside the table of the frame before (streamed env 0)
        wait_for(lambda: "env 1" in viewer.panels.depth.label and "**env 1**" in viewer.panels.vel_md.content
                 and "server streams env" not in viewer.panels.vel_md.content, 20,
                 what="the panels to show the streamed env 1")
        assert viewer.snapshot()["selected_env"] == 1
    finally:
        page.close()


def test_viewer_survives_a_sim_server_restart(chromium, viewer, sim):
    page = open_page(chromium, viewer)
    try:
        wait_for_scene(page, viewer)
        viewer.panels.env.value = "1"  # picked before the restart (a no-op after the previous test)
        wait_for(lambda: viewer.snapshot()["streamed_env"] == 1, 20, what="the server to stream env 1")
        generation = viewer.snapshot()["info_generation"]
        sim.stop()
        wait_for(lambda: SERVER_ID not in viewer.hub.servers()[2], 20, what="the server's liveliness to go")
        sim.start()
        wait_for(lambda: viewer.snapshot()["info_generation"] > generation, 45,
                 what=f"a fresh info fetch after the restart ({viewer.snapshot()})")
        rendered = viewer.snapshot()["frames_rendered"]
        wait_for(lambda: viewer.snapshot()["frames_rendered"] > rendered + 5, 30, what="frames of the new server")
        # the restarted server streams env 0 again; the viewer asks it for the picked env 1 once more
        wait_for(lambda: viewer.snapshot()["streamed_env"] == 1, 20, what="env 1 streamed again")
        snap = viewer.snapshot()
        assert snap["server_id"] == SERVER_ID and snap["robots"] == 2 and snap["terrain_tiles"] > 0
        assert "viewer" not in snap["errors"], snap["errors"]
        stats = canvas_screenshot(page, viewer)
        assert stats["std"] > MIN_STD and stats["colours"] > MIN_COLOURS, stats
    finally:
        page.close()
