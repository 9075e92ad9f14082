"""Real components for the viewer tests: a Zenoh router on loopback, a sim server subprocess
(`python -m services.sim_server`), a stepper that plays the learner (reset + step queries, so the
server publishes its episode stream), the ViewerApp in this process and headless Chromium.

Chromium: Debian's package (`apt-get install -y chromium chromium-driver`), driven by the
playwright Python package with executable_path=/usr/bin/chromium ($PRIOR_CHROMIUM overrides the
path); tests that need it skip when it is missing.
"""

from __future__ import annotations

import io
import os
import shutil
import socket
import threading
import time

import numpy as np
import pytest
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import pack, unpack
from prior_common.protocol.messages import InfoReply, ResetRequest, StepRequest
from prior_common.protocol.session import open_session
from tests.sim_server.processes import LoopbackRouter

CHROMIUM = os.environ.get("PRIOR_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
CHROMIUM_INSTALL = "apt-get update && apt-get install -y chromium chromium-driver"
VIEWPORT = {"width": 1280, "height": 800}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout_s: float, poll_s: float = 0.1, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    value = predicate()
    assert value, f"timed out after {timeout_s} s waiting for {what}"
    return value


class Stepper:
    """Plays the learner for one sim server: info, reset, then steps at ~rate_hz with small
    sinusoidal actions; after a failure (the server went away) it starts over with a new reset."""

    def __init__(self, session: zenoh.Session, server_id: str, rate_hz: float = 40.0, timeout_s: float = 3.0):
        self.session, self.server_id, self.rate_hz, self.timeout_s = session, server_id, rate_hz, timeout_s
        self.steps = 0
        self.resets = 0
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Stepper:
        self._thread.start()
        return self

    def _query(self, key: str, payload: bytes | None) -> dict:
        replies = list(self.session.get(key, payload=payload, timeout=self.timeout_s))
        if not replies or replies[0].ok is None:
            raise RuntimeError(f"no reply from {key}")
        return unpack(replies[0].ok.payload.to_bytes())

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                info = InfoReply.from_wire(self._query(keys.sim_info(self.server_id), None))
                self._query(keys.sim_reset(self.server_id), pack(ResetRequest().to_wire()))
                self.resets += 1
                counter = 0
                while not self._stop.is_set():
                    t0 = time.monotonic()
                    a = 0.3 * np.sin(counter * 0.12 + np.arange(12, dtype=np.float32))
                    actions = np.broadcast_to(a, (info.num_envs, 12)).astype(np.float32)
                    reply = self._query(keys.sim_step(self.server_id), pack(StepRequest(counter, actions).to_wire()))
                    if reply.get("type") == "error":
                        raise RuntimeError(str(reply))
                    counter += 1
                    self.steps += 1
                    self._stop.wait(max(0.0, 1.0 / self.rate_hz - (time.monotonic() - t0)))
            except Exception:  # noqa: BLE001 - the server is gone or restarting: start over
                self.failures += 1
                self._stop.wait(0.2)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def canvas_stats(png: bytes) -> dict:
    """Pixel statistics of a screenshot: grey-level standard deviation and number of distinct colours."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float32)
    grey = img.mean(axis=2)
    colours = np.unique((img[::4, ::4] // 8).reshape(-1, 3), axis=0).shape[0]
    return {"std": float(grey.std()), "colours": int(colours), "shape": img.shape}


@pytest.fixture(scope="module")
def chromium():
    """A headless Chromium (Debian's binary) driven by playwright; skips when chromium is missing."""
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"Debian chromium is not installed at {CHROMIUM} (install: {CHROMIUM_INSTALL})")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def router():
    loopback = LoopbackRouter()
    yield loopback.endpoint
    loopback.close()


@pytest.fixture(scope="module")
def client_session(router):
    session = open_session("client", connect=router)
    yield session
    session.close()
