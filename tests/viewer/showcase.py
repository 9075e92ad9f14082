"""A screenshot of the viewer for people to look at: a real sim server (ENVS envs, default 8)
stepped by a learner stand-in, plus a SYNTHETIC learner status and estimate stream (the true
scan + noise as m̂, a made-up velocity estimate) so every panel is filled.

    .venv/bin/python -m tests.viewer.showcase            # OUT=/tmp/prior_viewer_screenshot.png
    CAMERA=Overview ENVS=16 OUT=/tmp/overview.png .venv/bin/python -m tests.viewer.showcase
"""
import os
import time
import numpy as np
from prior_common.protocol import keys
from prior_common.protocol.codec import pack, unpack, decode_arrays
from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, ServerShare
from prior_common.protocol.session import open_session
from tests.viewer.conftest import Stepper, free_port, CHROMIUM_ARGS
from tests.sim_server.processes import ServerProcess
from services.viewer.app import ViewerApp, ViewerOptions
from playwright.sync_api import sync_playwright


def main() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=ep)
    client = open_session("client", connect=ep)
    n = int(os.environ.get("ENVS", 8))
    srv = ServerProcess(ep, "sim-0", "--envs", str(n), "--threads", "1", "--watch", str(n))
    stepper = Stepper(client, "sim-0", rate_hz=30).start()
    latest = {}
    client.declare_subscriber(keys.episodes("sim-0"), lambda s: latest.__setitem__("f", s.payload.to_bytes()))
    app = ViewerApp(open_session("client", connect=ep),
                    ViewerOptions(port=int(os.environ.get("PORT", free_port())), close_session=True)).start()
    rng = np.random.default_rng(0)
    def publish(it):
        client.put(keys.LEARNER_STATUS, pack(LearnerStatus(
            iteration=it, num_envs=n, steps_per_s=6400 + 50 * rng.standard_normal(), mean_reward=2.0 + 0.05 * it,
            mean_episode_length=9.5, terrain_level=1.2, servers=[ServerShare("sim-0", n)],
            terrain_levels={"pyramid_stairs": 1.6, "inverted_stairs": 1.1, "boxes": 0.9, "plane": 1.4}).to_wire()))
        if "f" in latest:
            f = decode_arrays(unpack(latest["f"]))
            hs = np.asarray(f["height_scan"], np.float32)
            hat = (hs + 0.03 * rng.standard_normal(hs.shape)).astype(np.float32)[None]
            v = np.asarray(f["base_lin_vel"][:1], np.float32) + 0.05
            client.put(keys.learner_estimates("sim-0"), pack(LearnerEstimates(
                "sim-0", np.array([f["selected"]], np.int32), height_scan_hat=hat, base_lin_vel_hat=v).to_wire()))
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = b.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(app.url)
        if os.environ.get("CAMERA"): app.panels.camera.value = os.environ["CAMERA"]
        t0 = time.time(); it = 0
        while time.time() - t0 < float(os.environ.get("WATCH_S", 25)):
            it += 1; publish(it); time.sleep(0.5)
        page.evaluate("document.querySelector('.mantine-Notification-closeButton')?.click()")
        app.set_paused(True); time.sleep(3)
        page.screenshot(path=os.environ.get("OUT", "/tmp/prior_viewer_screenshot.png"), timeout=90000)
        print(app.snapshot())
        b.close()
    app.stop(); stepper.stop(); srv.stop(); client.close(); router.close()


if __name__ == "__main__":
    main()
