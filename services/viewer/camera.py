"""The browsers' cameras and the selected robot's depth camera in the scene.

Follow: a chase view set up behind the selected robot, then moved along with it (the user may
orbit, viser keeps the orientation); Overview: the whole terrain grid from beyond level 0; Free:
left alone. The depth camera is drawn as a frustum whose image is the depth panel's.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from prior_common.protocol.messages import EpisodeFrame

from . import geometry as G
from .scene import Scene

CAMERA_MODES = ("Follow", "Free", "Overview")
FRUSTUM = "/selected/depth_frustum"


class FollowCamera:
    """Places each connected browser's camera for the mode, at most `1 / period` times a second."""

    def __init__(self, period: float):
        self.period = period
        self.target: np.ndarray | None = None
        self.yaw = 0.0
        self._clients: dict[int, tuple] = {}  # client id -> (server, env, mode) the view was set up for
        self._last = 0.0

    def follow(self, qpos: np.ndarray, offset: np.ndarray) -> None:
        """The selected robot's base (its qpos row, its tile's offset) is the target."""
        q = np.asarray(qpos, np.float64)
        self.target = q[:3] + offset
        self.yaw = float(G.yaw_of_wxyz(q[3:7]))

    def reset(self) -> None:
        """Set every browser's view up afresh (another env, mode or server)."""
        self._clients.clear()

    def update(self, clients: dict, mode: str, view: tuple, terrain: dict) -> None:
        """`view`: (server, env) shown now; `terrain`: the grid description, for the overview."""
        target = self.target
        if target is None or mode == "Free":
            return
        key = (*view, mode)
        now = time.monotonic()
        if now - self._last < self.period and all(self._clients.get(cid) == key for cid in clients):
            return
        self._last = now
        for cid, client in list(clients.items()):
            try:
                cam = client.camera
                if self._clients.get(cid) != key:
                    self._clients[cid] = key
                    with client.atomic():
                        if mode == "Overview":
                            desc = terrain
                            ts = float(desc.get("tile_size", 8.0)) if desc else 8.0
                            rows, cols = int(desc.get("rows", 1)), int(desc.get("cols", 1))
                            centre = np.array([(rows - 1) * ts / 2, (cols - 1) * ts / 2, 0.0])
                            span = max(rows, cols) * ts
                            # from beyond level 0 (rows run along +x), high enough to see every column
                            cam.position = centre + np.array([-0.4 * span, 0.0, 0.75 * span])
                            cam.look_at = centre
                        else:
                            back = np.array([-math.cos(self.yaw), -math.sin(self.yaw), 0.0])
                            side = np.array([math.sin(self.yaw), -math.cos(self.yaw), 0.0])
                            cam.position = target + 2.4 * back + 1.2 * side + np.array([0.0, 0.0, 0.9])
                            cam.look_at = target + np.array([0.0, 0.0, -0.1])
                    continue
                if mode == "Follow":
                    look = np.asarray(cam.look_at, float)
                    goal = target + np.array([0.0, 0.0, -0.1])
                    if np.linalg.norm(goal - look) > 5e-3:
                        offset = np.asarray(cam.position, float) - look
                        with client.atomic():
                            cam.position = goal + offset  # moves look_at along (viser keeps the orientation)
            except Exception:  # noqa: BLE001 - a client that just left
                self._clients.pop(cid, None)
        for cid in list(self._clients):
            if cid not in clients:
                self._clients.pop(cid, None)


class DepthFrustum:
    """The selected robot's depth camera as a frustum node; its image is the latest depth panel, ≤ 1 Hz."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self._last_image = 0.0

    def place(self, frame: EpisodeFrame, sel: int, offset: np.ndarray, poses: G.RobotPoses) -> None:
        if poses.camera_pos is None:
            return
        depth = frame.depth
        aspect = depth.shape[1] / depth.shape[0] if depth is not None and depth.ndim == 2 else 64 / 36
        pos = poses.camera_pos[sel] + offset
        h = self.scene.nodes.get(FRUSTUM)
        if h is None:
            self.scene.add(FRUSTUM, self.scene.server.scene.add_camera_frustum(
                FRUSTUM, fov=math.radians(self.scene.sensors.fovy_deg), aspect=aspect, scale=0.22,
                color=(255, 120, 20), thickness=0.008, wxyz=poses.camera_wxyz[sel], position=pos))
        else:
            h.position = pos
            h.wxyz = poses.camera_wxyz[sel]

    def show(self, image: np.ndarray) -> None:
        h: Any = self.scene.nodes.get(FRUSTUM)
        if h is not None and time.monotonic() - self._last_image > 1.0:
            self._last_image = time.monotonic()
            h.image = image
