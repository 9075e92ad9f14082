"""The 3D scene of the watched sim server: its terrain and robots, the selected robot's overlays.

Nodes (z up, grid frame: tile (row, col) centred at x = row·tile_size, y = col·tile_size):
  /terrain/floor             one quad per tile (batched), coloured by terrain type and level
  /terrain/tiles/r{R}_c{C}   the tile's boxes as one mesh (their visible surface, no overdraw)
  /terrain/labels/...        terrain type per column, level per row
  /robots/{spheres,boxes,cylinders}  the Z1's geoms as scaled unit primitives (capsule = cylinder +
                             2 spheres), three batched meshes for all watched envs
  /selected/...              depth-camera frustum (camera.py), height-scan points, velocity arrows
  /overview/env_<k>          a label over each robot while the camera is in Overview
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from prior_common.config.schema import PriorConfig
from prior_common.env.observations import height_scan_points
from prior_common.env.scene import crop_fovy_deg
from prior_common.protocol.messages import EpisodeFrame
from prior_common.robot import z1

from . import geometry as G
from .streams import ServerInfo

SELECTED_COLOR = (255, 140, 30)
ROBOT_TINT = (235, 238, 244)


@dataclass
class SensorParams:
    near: float
    far: float
    fovy_deg: float  # of the streamed (cropped) depth image
    scan_shape: tuple[int, int]
    scan_resolution: float
    scan_offset: float

    @classmethod
    def from_info(cls, info: ServerInfo | None) -> SensorParams:
        d0, h0 = PriorConfig().sensors.depth, PriorConfig().sensors.height_scan
        config = info.config if info else {}
        sensors = config.get("sensors", config) if isinstance(config, dict) else {}
        depth = sensors.get("depth", {}) if isinstance(sensors, dict) else {}
        scan = sensors.get("height_scan", {}) if isinstance(sensors, dict) else {}
        full = tuple(depth.get("full_resolution", d0.full_resolution))
        crop = tuple(depth.get("crop", d0.crop))
        fovy = crop_fovy_deg(float(depth.get("fovy_deg", d0.fovy_deg)), int(full[0]), int(crop[0]))
        near, far = float(depth.get("near", d0.near)), float(depth.get("far", d0.far))
        if info is not None and info.depth is not None:
            near, far = info.depth.near_m, info.depth.far_m
        return cls(near, far, fovy, tuple(scan.get("shape", h0.shape)), float(scan.get("resolution", h0.resolution)),
                   float(scan.get("offset", h0.offset)))


class Scene:
    """The viewer's scene nodes by name; what the viewer thread builds and moves. `overlay_period`:
    seconds between updates of the selected robot's overlays and the overview labels."""

    def __init__(self, server: viser.ViserServer, overlay_period: float):
        self.server = server
        self.overlay_period = overlay_period
        self.nodes: dict[str, Any] = {}
        self._lock = threading.Lock()  # guards `nodes` against readers on other threads
        model = z1.build_model()
        self.robot_geoms = G.robot_geoms(model)
        self.poser = G.RobotPoser(model, self.robot_geoms)
        self.robot_batches = G.robot_primitives(self.robot_geoms)
        self.scan_lut = G.colormap("viridis")
        self.terrain: dict = {}
        self.sensors = SensorParams.from_info(None)
        self.robot_count = 0
        self._robot_selected = -1
        self._last_overlay = 0.0
        self._last_labels = 0.0

    # ---- node bookkeeping ---------------------------------------------------------------------

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self.nodes)

    def add(self, name: str, handle: Any) -> Any:
        with self._lock:  # a node added again under the same name replaces the old one (viser does too)
            self.nodes[name] = handle
        return handle

    def remove_prefix(self, prefix: str) -> None:
        with self._lock:
            names = [n for n in self.nodes if n.startswith(prefix)]
            handles = [self.nodes.pop(n) for n in names]
        for h in handles:
            try:
                h.remove()
            except Exception:  # noqa: BLE001
                pass

    # ---- terrain ------------------------------------------------------------------------------

    def build_terrain(self, info: ServerInfo) -> None:
        desc = info.terrain
        self.terrain = desc
        self.sensors = SensorParams.from_info(info)
        self.remove_prefix("/terrain/")
        scene = self.server.scene
        ts = float(desc.get("tile_size", 8.0))
        pos, colors = G.floor_instances(desc)
        if pos.shape[0]:
            v, f = G.quad_mesh(ts / 2, ts / 2)
            wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (pos.shape[0], 1))
            self.add("/terrain/floor", scene.add_batched_meshes_simple(
                "/terrain/floor", v, f, wxyz, pos, batched_colors=colors, lod="off", material="toon3",
                cast_shadow=False, receive_shadow=False))
        for tile in G.terrain_tiles(desc):
            name = f"/terrain/tiles/r{tile.row}_c{tile.col}"
            self.add(name, scene.add_mesh_simple(
                name, tile.vertices, tile.faces, color=tile.color, material="toon3",
                position=(tile.origin[0], tile.origin[1], 0.0), cast_shadow=False))
        # labels: terrain type per column (before row 0), level per row (beside col 0)
        kinds = desc.get("kinds") or []
        rows = int(desc.get("rows", 0))
        for col, kind in enumerate(kinds):
            if col > 0 and kinds[col - 1] == kind:
                continue
            name = f"/terrain/labels/kind_c{col}"
            self.add(name, scene.add_label(name, kind.replace("_", " "), position=(-ts * 0.6, col * ts, 0.3),
                                           anchor="center-center"))
        for row in range(rows):
            name = f"/terrain/labels/level_r{row}"
            self.add(name, scene.add_label(name, f"level {row}", position=(row * ts, -ts * 0.6, 0.3),
                                           anchor="center-center"))

    # ---- robots -------------------------------------------------------------------------------

    def clear_robots(self) -> None:
        self.remove_prefix("/robots/")
        self.robot_count = 0

    def render_robots(self, frame: EpisodeFrame, sel: int) -> tuple[G.RobotPoses, np.ndarray] | None:
        """Pose every watched robot (row `sel` in the selected colour, -1: none); returns the poses and
        each robot's tile offset, None for a frame without robots."""
        qpos = np.asarray(frame.qpos)
        n = qpos.shape[0]
        if n == 0:
            return None
        poses = self.poser.poses(qpos)
        tiles = frame.tile if frame.tile is not None else np.zeros((n, 2), np.int32)
        offset = np.zeros((n, 3))
        offset[:, :2] = G.tile_origin(self.terrain, tiles)
        scene = self.server.scene
        rebuild = n != self.robot_count
        recolor = rebuild or sel != self._robot_selected
        for b in self.robot_batches:
            name = f"/robots/{b.node}"
            pos, wxyz = b.place(poses, offset)
            if recolor:
                base = (b.color.astype(float) * 0.45 + np.array(ROBOT_TINT) * 0.55)
                colors = np.tile(base, (n, 1))
                if sel >= 0:
                    m = b.color.shape[0]
                    colors[sel * m:(sel + 1) * m] = np.array(SELECTED_COLOR) * 0.8 + b.color * 0.2
                colors = colors.astype(np.uint8)
            if rebuild:
                self.add(name, scene.add_batched_meshes_simple(
                    name, b.vertices, b.faces, wxyz, pos, batched_scales=np.tile(b.scale, (n, 1)),
                    batched_colors=colors, lod="off", cast_shadow=False, receive_shadow=False))
            else:
                h = self.nodes[name]
                h.batched_positions = pos
                if b.kind != "sphere":  # a sphere looks the same in any orientation: skip the bytes
                    h.batched_wxyzs = wxyz
                if recolor:
                    h.batched_colors = colors
        self.robot_count, self._robot_selected = n, sel
        return poses, offset

    def render_overview_labels(self, frame: EpisodeFrame, offset: np.ndarray, overview: bool) -> None:
        """In the overview the robots are specks: a label over each (at the overlay rate)."""
        if not overview:
            if any(n.startswith("/overview/") for n in self.nodes):
                self.remove_prefix("/overview/")
            return
        if time.monotonic() - self._last_labels < self.overlay_period:
            return
        self._last_labels = time.monotonic()
        ids = [int(i) for i in frame.env_ids]
        current = {f"/overview/env_{i}" for i in ids}
        for name in [n for n in self.nodes if n.startswith("/overview/") and n not in current]:
            self.remove_prefix(name)
        for k, env in enumerate(ids):
            pos = np.asarray(frame.qpos[k, :3], np.float64) + offset[k] + np.array([0.0, 0.0, 1.2])
            name = f"/overview/env_{env}"
            h = self.nodes.get(name)
            if h is None:
                self.add(name, self.server.scene.add_label(name, f"env {env}", position=pos, anchor="bottom-center"))
            else:
                h.position = pos

    def render_selected(self, frame: EpisodeFrame, sel: int, offset: np.ndarray) -> None:
        """The selected robot's height-scan points and velocity arrows (at the overlay rate)."""
        if time.monotonic() - self._last_overlay < self.overlay_period:
            return
        self._last_overlay = time.monotonic()
        scene = self.server.scene
        sp = self.sensors
        q = np.asarray(frame.qpos[sel], np.float64)
        base = q[:3] + offset
        yaw = float(G.yaw_of_wxyz(q[3:7]))
        c, s = math.cos(yaw), math.sin(yaw)
        # height scan points (true terrain height around the base), coloured like the panel
        if frame.height_scan is not None and int(frame.selected) == int(frame.env_ids[sel]):
            scan = np.asarray(frame.height_scan, np.float64).reshape(-1)
            pts = height_scan_points(sp.scan_shape, sp.scan_resolution)
            if pts.shape[0] == scan.size:
                world = np.empty((scan.size, 3))
                world[:, 0] = base[0] + c * pts[:, 0] - s * pts[:, 1]
                world[:, 1] = base[1] + s * pts[:, 0] + c * pts[:, 1]
                world[:, 2] = base[2] - sp.scan_offset - scan + 0.01
                colors = self.scan_lut[(G.height_colour_index(-scan, -scan) * 255).astype(np.uint8)]
                name = "/selected/height_scan"
                h = self.nodes.get(name)
                if h is None or h.points.shape != world.shape:
                    self.add(name, scene.add_point_cloud(name, world.astype(np.float32), colors, point_size=0.022,
                                                         point_shape="circle", precision="float32"))
                else:
                    h.points = world.astype(np.float32)
                    h.colors = colors
        # command (orange) and true (blue) planar base velocity as arrows from above the head
        arrows = []
        colors = []
        top = base + np.array([0.0, 0.0, 0.75])

        def planar(v: np.ndarray) -> np.ndarray:
            return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0])

        if frame.command is not None:
            arrows.append([top, top + planar(np.asarray(frame.command[sel], float))])
            colors.append((255, 140, 30))
        if frame.base_lin_vel is not None:
            arrows.append([top, top + planar(np.asarray(frame.base_lin_vel[sel], float))])
            colors.append((40, 110, 220))
        if arrows:
            pts = np.asarray(arrows, np.float32)
            pts[:, 1] += (np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1) < 1e-3)[:, None] * np.array([1e-3, 0, 0])
            name = "/selected/velocity"
            h = self.nodes.get(name)
            if h is None or h.points.shape != pts.shape:
                self.add(name, scene.add_arrows(name, pts, np.asarray(colors, np.uint8), shaft_radius=0.015,
                                                head_radius=0.04, head_length=0.08))
            else:
                h.points = pts
