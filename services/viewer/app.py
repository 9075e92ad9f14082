"""The live viewer: viser app over the Zenoh streams of sim servers and the learner.

    app = ViewerApp(session, port=8080).start()   # session: an open zenoh.Session (client)
    ...
    app.stop()

Threads: Zenoh callbacks store the newest payload per key (services/viewer/streams.py); one
viewer thread decodes and renders at most `max_fps` times a second, and only while a browser
is connected (with none, the episode subscription is undeclared and the thread idles, so a
viewer costs the training nothing). viser keeps the scene state, so a browser that reconnects
sees the live scene again at once.

Scene (z up, grid frame: tile (row, col) centred at x = row·tile_size, y = col·tile_size):
  /terrain/floor             one quad per tile (batched), coloured by terrain type and level
  /terrain/tiles/r{R}_c{C}   the tile's boxes as one mesh (their visible surface, no overdraw)
  /terrain/labels/...        terrain type per column, level per row
  /robots/{spheres,boxes,cylinders}  the Z1's geoms as scaled unit primitives (capsule = cylinder +
                             2 spheres), three batched meshes for all watched envs
  /selected/...              depth-camera frustum, height-scan points, velocity arrows
  /overview/env_<k>          a label over each robot while the camera is in Overview
"""

from __future__ import annotations

import math
import os
import threading
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import zenoh

from prior_common.config.schema import PriorConfig
from prior_common.env.observations import height_scan_points
from prior_common.env.scene import crop_fovy_deg
from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, decode_arrays, depth_from_mm, pack, unpack
from prior_common.protocol.messages import EpisodeFrame, SelectRequest
from prior_common.robot import z1

from . import geometry as G
from .streams import ServerInfo, StreamHub

# A camera update racing a browser's disconnect lands on a closed connection; viser warns, nothing breaks.
warnings.filterwarnings("ignore", message=r"Queued a SetCamera\w+ on a closed connection", category=UserWarning)

NO_SERVER = "(no sim server)"
CAMERA_MODES = ("Follow", "Free", "Overview")
SWITCH_AFTER_S = 15.0  # a watched server gone this long while others live: switch to a live one
SELECT_RETRY_S = 2.0  # a select the stream does not show after this long is sent again ...
SELECT_TRIES = 3  # ... this many times at most (two viewers that want different envs do not fight forever)
SELECTED_COLOR = (255, 140, 30)
VELOCITY_SERIES = ("vx cmd", "vx true", "vx est", "vy cmd", "vy true", "vy est")  # the selected robot's plot
ROBOT_TINT = (235, 238, 244)


def _colormap(name: str) -> np.ndarray:
    try:
        import matplotlib

        cmap = matplotlib.colormaps[name]
        return (np.asarray(cmap(np.linspace(0, 1, 256)))[:, :3] * 255).astype(np.uint8)
    except Exception:  # noqa: BLE001 - a grey ramp when matplotlib is missing
        ramp = np.linspace(0, 255, 256).astype(np.uint8)
        return np.stack([ramp] * 3, axis=1)


def _height_colour_index(height: np.ndarray, reference: np.ndarray, min_span: float = 0.4) -> np.ndarray:
    """Terrain heights → [0, 1] for a colour map: the reference's median at 0.5 (flat ground is mid
    colour), a span of at least `min_span` metres."""
    ref = np.asarray(reference, np.float64)
    mid = float(np.median(ref))
    span = max(float(np.ptp(ref)), min_span)
    return np.clip(0.5 + (np.asarray(height, np.float64) - mid) / span, 0.0, 1.0)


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


@dataclass
class History:
    """Rolling time series (x = seconds of wall time) for the uplot panels."""

    window_s: float
    t: deque = field(default_factory=deque)
    values: dict[str, deque] = field(default_factory=dict)

    def add(self, t: float, values: dict[str, float]) -> None:
        for name in values:
            if name not in self.values:
                self.values[name] = deque([math.nan] * len(self.t))
        self.t.append(t)
        for name, series in self.values.items():
            v = values.get(name, math.nan)
            series.append(float(v) if v is not None and math.isfinite(v) else math.nan)
        while self.t and self.t[0] < t - self.window_s:
            self.t.popleft()
            for series in self.values.values():
                series.popleft()

    def clear(self) -> None:
        self.t.clear()
        self.values.clear()

    def arrays(self, names: list[str], now: float | None = None) -> tuple[np.ndarray, ...]:
        """(x, *series); x relative to `now` (seconds ago, ≤ 0) unless now is None."""
        x = np.asarray(self.t, np.float64) - (0.0 if now is None else now)
        out = [x]
        for n in names:
            a = np.asarray(self.values.get(n, [math.nan] * len(x)), np.float64)
            if a.size and np.isnan(a).any():  # uplot draws gaps for null; forward-fill for msgpack
                idx = np.where(~np.isnan(a), np.arange(a.size), 0)
                np.maximum.accumulate(idx, out=idx)
                a = a[idx]
                a[np.isnan(a)] = 0.0
            out.append(a)
        return tuple(out)


PALETTE = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324", "#469990",
           "#800000", "#808000", "#000075", "#a9a9a9", "#bfef45", "#fabed4", "#dcbeff", "#aaffc3", "#ffd8b1"]


class ViewerApp:
    """Live browser viewer of PRIOR training (see the module docstring)."""

    def __init__(self, session: zenoh.Session, port: int = 8080, host: str = "0.0.0.0", *, max_fps: float = 30.0,
                 panel_hz: float = 4.0, plot_hz: float = 2.0, camera_hz: float = 15.0, history_s: float = 60.0,
                 idle_unsubscribe: bool = True, shadows: bool = False, nice: int = 10, close_session: bool = False,
                 verbose: bool = False):
        self.session = session
        self.port, self.host = port, host
        self.max_fps = min(float(max_fps), 30.0)
        self.panel_period = 1.0 / panel_hz
        self.plot_period = 1.0 / plot_hz
        self.camera_period = 1.0 / camera_hz
        self.nice = nice
        self._last_camera = 0.0
        self.idle_unsubscribe = idle_unsubscribe
        self.close_session = close_session
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()  # guards the counters read by other threads

        model = z1.build_model()
        self.robot_geoms = G.robot_geoms(model)
        self.poser = G.RobotPoser(model, self.robot_geoms)
        self.robot_batches = G.robot_primitives(self.robot_geoms)
        self.depth_lut = _colormap("turbo_r")
        self.scan_lut = _colormap("viridis")

        self.server = viser.ViserServer(host=host, port=port, label="PRIOR viewer", verbose=verbose)
        self.port = self.server.get_port()
        self.server.scene.set_up_direction("+z")
        # the default HDRI washes light colours out; dimmed, the step edges and risers read clearly
        self.server.scene.configure_environment_map("warehouse", environment_intensity=0.4)
        self.server.scene.configure_default_lights(True, cast_shadow=shadows)  # shadow passes double the cost
        self.server.initial_camera.position = (-3.0, -2.5, 2.2)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.6)
        self.hub = StreamHub(session)

        # render state (viewer thread only)
        self._nodes: dict[str, Any] = {}
        self._server_id: str | None = None
        self._terrain_key: tuple | None = None
        self._terrain: dict = {}
        self._sensors = SensorParams.from_info(None)
        self._robot_count = 0
        self._robot_selected = -1
        self._frame_seq = 0
        self._frame: EpisodeFrame | None = None
        self._env_ids: list[int] = []
        self._selected_env: int | None = None  # the env the user picked (None: the server's choice)
        self._requested_select: tuple[str, int, int] | None = None  # (server, env, info generation) asked for
        self._select_sent_at = 0.0
        self._select_tries = 0
        self._membership_seq = -1
        self._status_seq = 0
        self._status: dict = {}
        self._estimate_seq = 0
        self._estimate: dict | None = None
        self._last_panel = 0.0
        self._last_overlay = 0.0
        self._last_frustum_image = 0.0
        self._last_labels = 0.0
        self._last_plot = 0.0
        self._last_status_panel = 0.0
        self._cam_target: np.ndarray | None = None
        self._cam_yaw = 0.0
        self._cam_clients: dict[int, tuple] = {}  # client id -> (server, env) the chase was set up for
        self._yaw_prev: tuple | None = None
        self._yaw_rate_ema: float | None = None
        self.hist_motion = History(12.0)
        self.hist_rewards = History(history_s)
        self.hist_return = History(history_s)
        self.hist_training = History(float("inf"))
        self._reward_names: list[str] = []
        self.stats = {"frames_rendered": 0, "frames_received": 0, "decode_errors": 0, "terrain_builds": 0,
                      "info_generation": 0, "ticks": 0, "last_render_s": 0.0}
        self._build_gui()

    # ---- lifetime ------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> ViewerApp:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="viewer-render", daemon=True)
            self._thread.start()
        return self

    def wait(self) -> None:
        """Block until stop() (or Ctrl-C)."""
        try:
            while not self._stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.hub.close()
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001
            pass
        if self.close_session:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> ViewerApp:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- introspection (tests, benches) ---------------------------------------------------------

    def scene_node_names(self) -> list[str]:
        """Names of the scene nodes this app has created and not removed."""
        with self._lock:
            return sorted(self._nodes)

    def set_paused(self, paused: bool) -> None:
        """Freeze (True) or resume the scene and panels; the latest frames keep being received."""
        self.g_pause.value = bool(paused)

    @property
    def paused(self) -> bool:
        return bool(self.g_pause.value)

    def snapshot(self) -> dict:
        with self._lock:
            return {
                **self.stats, "server_id": self._server_id, "env_ids": list(self._env_ids),
                "robots": self._robot_count, "paused": self.paused, "clients": len(self.server.get_clients()),
                "watching": self.hub.watching,
                "terrain_tiles": sum(n.startswith("/terrain/tiles/") for n in self._nodes),
                "selected_env": self._current_env(), "status": dict(self._status),
                "streamed_env": int(self._frame.selected) if self._frame is not None else None,
                "servers": self.hub.servers()[1], "errors": dict(self.hub.errors),
            }

    # ---- GUI ----------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(dark_mode=False, show_logo=False, control_width="large", brand_color=(40, 110, 200))
        self.g_header = gui.add_markdown("**PRIOR live** · waiting for sim servers …")
        self.g_server = gui.add_dropdown("Sim server", (NO_SERVER,), initial_value=NO_SERVER)
        self.g_env = gui.add_dropdown("Env", ("–",), initial_value="–")
        self.g_camera = gui.add_dropdown("Camera", CAMERA_MODES, initial_value="Follow")
        self.g_pause = gui.add_checkbox("Pause view", False, hint="freeze the scene and panels (streams keep arriving)")

        @self.g_server.on_update
        def _(_event) -> None:
            with self._lock:
                self._selected_env = None

        @self.g_env.on_update
        def _(_event) -> None:
            value = self.g_env.value
            with self._lock:
                self._selected_env = int(value) if value.lstrip("-").isdigit() else None
                self._cam_clients.clear()

        @self.g_camera.on_update
        def _(_event) -> None:
            with self._lock:
                self._cam_clients.clear()

        with gui.add_folder("Selected robot"):
            self.g_sensor_md = gui.add_markdown("depth · height scan")
            self.g_depth = gui.add_image(np.zeros((144, 256, 3), np.uint8), label="depth camera", format="png")
            self.g_scan = gui.add_image(np.zeros((170, 230, 3), np.uint8), label="height scan: true | m̂ (estimator)",
                                        format="png")
            self.g_vel_md = gui.add_markdown("velocity")
            self.g_phase = gui.add_progress_bar(0.0, color="teal")
            self.g_vel_plot = self._uplot(list(VELOCITY_SERIES), "base velocity (m/s)",
                                          dashes={"vx cmd", "vy cmd"}, height=170)
            self.g_phase_plot = self._uplot(["phase"], "reference gait phase φ", height=110)
        # a second panel, docked left: training status and the reward plots
        self.g_side = gui.add_panel()
        self.g_side_tab = self.g_side.add_tab("Training", viser.Icon.CHART_LINE)
        with self.g_side_tab:
            self.g_status_md = gui.add_markdown("no learner status yet")
            self.g_train_plot = self._uplot(["mean reward"], "mean reward per iteration", height=140,
                                            x_label="iteration")
            self.g_reward_plot = self._uplot(["(none)"], "reward terms (mean over envs, per step)", height=230)
            self.g_return_plot = self._uplot(["selected env", "mean of watched"], "episode return (running)",
                                             height=140)
        self.g_side.dock_left()
        self.g_side.set_width(360)

    def _uplot(self, names: list[str], title: str, *, dashes: set[str] = frozenset(), height: int = 160,
               x_label: str = "s", order: float | None = None, data: tuple[np.ndarray, ...] | None = None) -> Any:
        series = [viser.uplot.Series(label=x_label)]
        for i, n in enumerate(names):
            s = viser.uplot.Series(label=n, stroke=PALETTE[i % len(PALETTE)], width=1.5)
            if n in dashes:
                s["dash"] = [6, 4]
            series.append(s)
        if data is None:
            data = tuple(np.zeros(1) for _ in range(len(names) + 1))
        return self.server.gui.add_uplot(data, tuple(series), title=title, height=height, order=order,
                                         scales={"x": viser.uplot.Scale(time=False, auto=True)},
                                         legend=viser.uplot.Legend(show=True))

    # ---- scene node bookkeeping ---------------------------------------------------------------------

    def _add(self, name: str, handle: Any) -> Any:
        with self._lock:  # a node added again under the same name replaces the old one (viser does too)
            self._nodes[name] = handle
        return handle

    def _remove_prefix(self, prefix: str) -> None:
        with self._lock:
            names = [n for n in self._nodes if n.startswith(prefix)]
            handles = [self._nodes.pop(n) for n in names]
        for h in handles:
            try:
                h.remove()
            except Exception:  # noqa: BLE001
                pass

    # ---- the viewer thread --------------------------------------------------------------------------

    def _run(self) -> None:
        if self.nice:  # Linux: a thread has its own nice value; training threads win the CPU over this one
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + self.nice))
            except (AttributeError, OSError):
                pass
        period = 1.0 / self.max_fps
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                busy = self._tick()
            except Exception as err:  # noqa: BLE001 - a bad frame must not kill the viewer
                self.hub.errors["viewer"] = f"{type(err).__name__}: {err}"
                busy = True
            self.stats["ticks"] += 1
            wait = (period if busy else 0.1) - (time.monotonic() - t0)
            if wait > 0:
                self._stop.wait(wait)

    def _tick(self) -> bool:
        clients = self.server.get_clients()
        watching = bool(clients) or not self.idle_unsubscribe
        self.hub.set_watching(watching)
        self._update_servers()
        self._update_status(clients)
        if not watching:
            return False
        server_id = self._server_id
        if server_id is None:
            return True
        info = self.hub.info(server_id)
        if info is not None and info.terrain:
            key = (server_id, info.generation)
            if key != self._terrain_key:
                self._build_terrain(info)
                self._terrain_key = key
        latest = self.hub.frame(server_id)
        if self.paused:
            return False
        if latest is None or latest.seq == self._frame_seq:
            self._update_camera(clients)
            return True
        self._frame_seq = latest.seq
        try:
            frame = EpisodeFrame.from_wire(unpack(latest.payload))
        except (ProtocolError, ValueError, TypeError, KeyError) as err:
            self.stats["decode_errors"] += 1
            self.hub.errors[f"episodes/{server_id}"] = str(err)
            return True
        self.stats["frames_received"] += 1
        self.hub.note_step(server_id, frame.step)
        self._frame = frame
        t = time.monotonic()
        with self.server.atomic():  # one wake-up of viser's sender per tick, not one per update
            self._render_robots(frame)
            self._record(frame, t)
            if t - self._last_panel >= self.panel_period:
                self._last_panel = t
                self._update_panels(frame)
            if t - self._last_plot >= self.plot_period:
                self._last_plot = t
                self._update_plots(t)
        self._update_camera(clients)
        self.stats["frames_rendered"] += 1
        self.stats["last_render_s"] = time.monotonic() - t
        return True

    # ---- membership and selection ---------------------------------------------------------------

    def _update_servers(self) -> None:
        seq, known, alive = self.hub.servers()
        chosen = self.g_server.value
        switch_to = None
        if self._server_id is not None and self._server_id not in alive and alive:
            gone = self.hub.gone_since(self._server_id)
            if gone is not None and gone > SWITCH_AFTER_S:  # ours is gone for good: show a live one
                switch_to = sorted(alive)[0]
        if seq == self._membership_seq and chosen == (self._server_id or NO_SERVER) and switch_to is None:
            return
        self._membership_seq = seq
        options = tuple(known) if known else (NO_SERVER,)
        if tuple(self.g_server.options) != options:
            self.g_server.options = options
        if switch_to is not None:
            self.g_server.value = switch_to
        elif self.g_server.value not in options:
            live = [s for s in known if s in alive] or known
            self.g_server.value = live[0] if live else NO_SERVER
        chosen = self.g_server.value
        new = chosen if chosen != NO_SERVER else None
        if new != self._server_id:
            self._switch_server(new)
        self._servers_line = ", ".join(f"{s}{'' if s in alive else ' (gone)'}" for s in known) or "none"

    def _switch_server(self, server_id: str | None) -> None:
        with self._lock:
            self._server_id = server_id
            self._frame_seq = 0
            self._frame = None
            self._selected_env = None
        self._terrain_key = None
        self._remove_prefix("/robots/")
        self._robot_count = 0
        self._cam_clients.clear()
        self.hist_motion.clear()
        self.hist_rewards.clear()
        self.hist_return.clear()

    def _current_env(self) -> int | None:
        f = self._frame
        if f is None or f.env_ids.size == 0:
            return None
        ids = [int(i) for i in f.env_ids]
        if self._selected_env is not None and self._selected_env in ids:
            return self._selected_env
        return int(f.selected) if int(f.selected) in ids else ids[0]

    def _sync_env_dropdown(self, frame: EpisodeFrame) -> None:
        ids = [int(i) for i in frame.env_ids]
        if ids != self._env_ids:
            self._env_ids = ids
            options = tuple(str(i) for i in ids) or ("–",)
            self.g_env.options = options
            env = self._current_env()
            self.g_env.value = str(env) if env is not None else options[0]
        env = self._current_env()
        if env is not None and self.g_env.value != str(env) and self._selected_env is None:
            self.g_env.value = str(env)
        self._request_select(frame)

    def _request_select(self, frame: EpisodeFrame) -> None:
        """Ask the server to stream depth / height scan of the env the user picked: once per (server, env,
        server incarnation: a restarted server streams env 0 again), and again while the stream does not
        show it after SELECT_RETRY_S (a dropped put), SELECT_TRIES times at most."""
        want = self._selected_env
        if want is None or want == int(frame.selected) or self._server_id is None:
            return
        info = self.hub.info(self._server_id)
        key = (self._server_id, want, info.generation if info is not None else 0)
        now = time.monotonic()
        if key != self._requested_select:
            self._requested_select, self._select_tries = key, 0
        elif self._select_tries >= SELECT_TRIES or now - self._select_sent_at < SELECT_RETRY_S:
            return
        self._select_sent_at = now
        self._select_tries += 1
        try:
            self.session.put(keys.sim_select(self._server_id), pack(SelectRequest(want).to_wire()),
                             congestion_control=zenoh.CongestionControl.DROP)
        except Exception as err:  # noqa: BLE001
            self.hub.errors["select"] = str(err)

    # ---- terrain ----------------------------------------------------------------------------------

    def _build_terrain(self, info: ServerInfo) -> None:
        desc = info.terrain
        self._terrain = desc
        self._sensors = SensorParams.from_info(info)
        self._remove_prefix("/terrain/")
        scene = self.server.scene
        ts = float(desc.get("tile_size", 8.0))
        pos, colors = G.floor_instances(desc)
        if pos.shape[0]:
            v, f = G.quad_mesh(ts / 2, ts / 2)
            wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (pos.shape[0], 1))
            self._add("/terrain/floor", scene.add_batched_meshes_simple(
                "/terrain/floor", v, f, wxyz, pos, batched_colors=colors, lod="off", material="toon3",
                cast_shadow=False, receive_shadow=False))
        for tile in G.terrain_tiles(desc):
            name = f"/terrain/tiles/r{tile.row}_c{tile.col}"
            self._add(name, scene.add_mesh_simple(
                name, tile.vertices, tile.faces, color=tile.color, material="toon3",
                position=(tile.origin[0], tile.origin[1], 0.0), cast_shadow=False))
        # labels: terrain type per column (before row 0), level per row (beside col 0)
        kinds = desc.get("kinds") or []
        rows = int(desc.get("rows", 0))
        for col, kind in enumerate(kinds):
            if col > 0 and kinds[col - 1] == kind:
                continue
            name = f"/terrain/labels/kind_c{col}"
            self._add(name, scene.add_label(name, kind.replace("_", " "), position=(-ts * 0.6, col * ts, 0.3),
                                            anchor="center-center"))
        for row in range(rows):
            name = f"/terrain/labels/level_r{row}"
            self._add(name, scene.add_label(name, f"level {row}", position=(row * ts, -ts * 0.6, 0.3),
                                            anchor="center-center"))
        self.stats["terrain_builds"] += 1
        self.stats["info_generation"] = info.generation

    # ---- robots ----------------------------------------------------------------------------------------

    def _render_robots(self, frame: EpisodeFrame) -> None:
        self._sync_env_dropdown(frame)
        qpos = np.asarray(frame.qpos)
        n = qpos.shape[0]
        if n == 0:
            return
        poses = self.poser.poses(qpos)
        tiles = frame.tile if frame.tile is not None else np.zeros((n, 2), np.int32)
        offset = np.zeros((n, 3))
        offset[:, :2] = G.tile_origin(self._terrain, tiles)
        env = self._current_env()
        sel = [int(i) for i in frame.env_ids].index(env) if env is not None else -1
        scene = self.server.scene
        rebuild = n != self._robot_count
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
                self._add(name, scene.add_batched_meshes_simple(
                    name, b.vertices, b.faces, wxyz, pos, batched_scales=np.tile(b.scale, (n, 1)),
                    batched_colors=colors, lod="off", cast_shadow=False, receive_shadow=False))
            else:
                h = self._nodes[name]
                h.batched_positions = pos
                if b.kind != "sphere":  # a sphere looks the same in any orientation: skip the bytes
                    h.batched_wxyzs = wxyz
                if recolor:
                    h.batched_colors = colors
        self._robot_count, self._robot_selected = n, sel
        if sel >= 0:
            self._render_selected(frame, sel, offset[sel], poses)
        self._render_overview_labels(frame, offset)

    def _render_overview_labels(self, frame: EpisodeFrame, offset: np.ndarray) -> None:
        """In the overview the robots are specks: a label over each (at the panel rate)."""
        if self.g_camera.value != "Overview":
            if any(n.startswith("/overview/") for n in self._nodes):
                self._remove_prefix("/overview/")
            return
        if time.monotonic() - self._last_labels < self.panel_period:
            return
        self._last_labels = time.monotonic()
        ids = [int(i) for i in frame.env_ids]
        current = {f"/overview/env_{i}" for i in ids}
        for name in [n for n in self._nodes if n.startswith("/overview/") and n not in current]:
            self._remove_prefix(name)
        for k, env in enumerate(ids):
            pos = np.asarray(frame.qpos[k, :3], np.float64) + offset[k] + np.array([0.0, 0.0, 1.2])
            name = f"/overview/env_{env}"
            h = self._nodes.get(name)
            if h is None:
                self._add(name, self.server.scene.add_label(name, f"env {env}", position=pos, anchor="bottom-center"))
            else:
                h.position = pos

    def _render_selected(self, frame: EpisodeFrame, sel: int, offset: np.ndarray, poses: G.RobotPoses) -> None:
        scene = self.server.scene
        sp = self._sensors
        if poses.camera_pos is not None:
            depth = frame.depth
            aspect = depth.shape[1] / depth.shape[0] if depth is not None and depth.ndim == 2 else 64 / 36
            pos = poses.camera_pos[sel] + offset
            name = "/selected/depth_frustum"
            h = self._nodes.get(name)
            if h is None:
                h = self._add(name, scene.add_camera_frustum(
                    name, fov=math.radians(sp.fovy_deg), aspect=aspect, scale=0.22, color=(255, 120, 20),
                    thickness=0.008, wxyz=poses.camera_wxyz[sel], position=pos))
            else:
                h.position = pos
                h.wxyz = poses.camera_wxyz[sel]
        q = np.asarray(frame.qpos[sel], np.float64)
        base = q[:3] + offset
        yaw = float(G.yaw_of_wxyz(q[3:7]))
        c, s = math.cos(yaw), math.sin(yaw)
        self._cam_target = base.copy()
        self._cam_yaw = yaw
        if time.monotonic() - self._last_overlay < self.panel_period:
            return
        self._last_overlay = time.monotonic()
        # height scan points (true terrain height around the base), coloured like the panel
        if frame.height_scan is not None and int(frame.selected) == int(frame.env_ids[sel]):
            scan = np.asarray(frame.height_scan, np.float64).reshape(-1)
            pts = height_scan_points(sp.scan_shape, sp.scan_resolution)
            if pts.shape[0] == scan.size:
                world = np.empty((scan.size, 3))
                world[:, 0] = base[0] + c * pts[:, 0] - s * pts[:, 1]
                world[:, 1] = base[1] + s * pts[:, 0] + c * pts[:, 1]
                world[:, 2] = base[2] - sp.scan_offset - scan + 0.01
                colors = self.scan_lut[(_height_colour_index(-scan, -scan) * 255).astype(np.uint8)]
                name = "/selected/height_scan"
                h = self._nodes.get(name)
                if h is None or h.points.shape != world.shape:
                    self._add(name, scene.add_point_cloud(name, world.astype(np.float32), colors, point_size=0.022,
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
            h = self._nodes.get(name)
            if h is None or h.points.shape != pts.shape:
                self._add(name, scene.add_arrows(name, pts, np.asarray(colors, np.uint8), shaft_radius=0.015,
                                                 head_radius=0.04, head_length=0.08))
            else:
                h.points = pts

    # ---- camera --------------------------------------------------------------------------------------

    def _update_camera(self, clients: dict) -> None:
        mode = self.g_camera.value
        target = self._cam_target
        if target is None or mode == "Free":
            return
        now = time.monotonic()
        if now - self._last_camera < self.camera_period and all(
                self._cam_clients.get(cid) == (self._server_id, self._current_env(), mode) for cid in clients):
            return
        self._last_camera = now
        key = (self._server_id, self._current_env(), mode)
        for cid, client in list(clients.items()):
            try:
                cam = client.camera
                if self._cam_clients.get(cid) != key:
                    self._cam_clients[cid] = key
                    with client.atomic():
                        if mode == "Overview":
                            desc = self._terrain
                            ts = float(desc.get("tile_size", 8.0)) if desc else 8.0
                            rows, cols = int(desc.get("rows", 1)), int(desc.get("cols", 1))
                            centre = np.array([(rows - 1) * ts / 2, (cols - 1) * ts / 2, 0.0])
                            span = max(rows, cols) * ts
                            # from beyond level 0 (rows run along +x), high enough to see every column
                            cam.position = centre + np.array([-0.4 * span, 0.0, 0.75 * span])
                            cam.look_at = centre
                        else:
                            back = np.array([-math.cos(self._cam_yaw), -math.sin(self._cam_yaw), 0.0])
                            side = np.array([math.sin(self._cam_yaw), -math.cos(self._cam_yaw), 0.0])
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
                self._cam_clients.pop(cid, None)
        for cid in list(self._cam_clients):
            if cid not in clients:
                self._cam_clients.pop(cid, None)

    # ---- panels ---------------------------------------------------------------------------------------

    def _record(self, frame: EpisodeFrame, t: float) -> None:
        ids = [int(i) for i in frame.env_ids]
        env = self._current_env()
        sel = ids.index(env) if env is not None else 0
        values: dict[str, float] = {}
        if frame.command is not None:
            values["vx cmd"], values["vy cmd"] = float(frame.command[sel, 0]), float(frame.command[sel, 1])
        if frame.base_lin_vel is not None:
            values["vx true"], values["vy true"] = float(frame.base_lin_vel[sel, 0]), float(frame.base_lin_vel[sel, 1])
        est = self._estimated_velocity(env)
        if est is not None:
            values["vx est"] = float(est[0])
            if est.size > 1:
                values["vy est"] = float(est[1])
        if frame.phase is not None:
            values["phase"] = float(frame.phase[sel])
        self._yaw_rate(frame, sel)
        self.hist_motion.add(t, values)
        self.hist_rewards.add(t, dict(frame.reward_terms))
        if frame.episode_return is not None:
            self.hist_return.add(t, {"selected env": float(frame.episode_return[sel]),
                                     "mean of watched": float(np.mean(frame.episode_return))})

    def _latest_estimate(self) -> dict | None:
        if self._server_id is None:
            return None
        latest = self.hub.estimates(self._server_id)
        if latest is not None and latest.seq != self._estimate_seq:
            self._estimate_seq = latest.seq
            try:
                self._estimate = decode_arrays(unpack(latest.payload))
            except (ProtocolError, ValueError, TypeError):
                self._estimate = None
        return self._estimate

    def _estimate_row(self, env: int | None, key: str) -> np.ndarray | None:
        est = self._latest_estimate()
        if est is None or env is None or key not in est or "env_ids" not in est:
            return None
        ids = [int(i) for i in np.asarray(est["env_ids"]).reshape(-1)]
        if env not in ids:
            return None
        return np.asarray(est[key])[ids.index(env)]

    def _estimated_velocity(self, env: int | None) -> np.ndarray | None:
        for key in ("base_lin_vel_hat", "lin_vel_hat", "velocity_hat"):
            row = self._estimate_row(env, key)
            if row is not None:
                return np.asarray(row, float).reshape(-1)
        return None

    def _update_panels(self, frame: EpisodeFrame) -> None:
        env = self._current_env()
        ids = [int(i) for i in frame.env_ids]
        sel = ids.index(env) if env is not None else 0
        sp = self._sensors
        streamed = int(frame.selected)
        note = "" if streamed == env else f" (server streams env {streamed}; asked for {env})"
        if frame.depth is not None and frame.depth.ndim == 2 and frame.depth.size:
            metres = depth_from_mm(frame.depth)
            v = np.clip((metres - sp.near) / max(sp.far - sp.near, 1e-6), 0, 1)
            img = self.depth_lut[(v * 255).astype(np.uint8)]
            scale = max(1, int(round(192 / img.shape[1])))
            img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
            self.g_depth.image = img
            self.g_depth.label = (f"depth, env {streamed}: {frame.depth.shape[0]}×{frame.depth.shape[1]}, "
                                  f"{sp.near:.1f} m (red) → {sp.far:.1f} m (blue)")
            frustum = self._nodes.get("/selected/depth_frustum")
            if frustum is not None and time.monotonic() - self._last_frustum_image > 1.0:
                self._last_frustum_image = time.monotonic()
                frustum.image = img[::scale, ::scale]
        elif frame.depth is None and not self.g_depth.label.startswith("depth camera: off"):
            self.g_depth.image = np.full((36, 64, 3), 60, np.uint8)  # once: a blind preset streams no depth
            self.g_depth.label = "depth camera: off (this preset is blind, no depth is streamed)"
        scan = frame.height_scan
        hat = self._estimate_row(streamed, "height_scan_hat")
        if scan is not None:
            self.g_scan.image = self._scan_image(np.asarray(scan, np.float64), hat, sp.scan_shape)
            self.g_scan.label = ("height scan, forward ↑, left ←:  true | m̂ (estimator)" if hat is not None else
                                 "height scan, forward ↑, left ←:  true | m̂ (no estimate published)")
        # velocities and phase
        cmd = frame.command[sel] if frame.command is not None else None
        true = frame.base_lin_vel[sel] if frame.base_lin_vel is not None else None
        est = self._estimated_velocity(env)
        yaw_rate = self._yaw_rate_ema  # from every frame (see _record), not only those the panel shows

        def cell(a, i, fmt="{:+.2f}"):
            return fmt.format(float(a[i])) if a is not None and len(a) > i else "–"

        self.g_vel_md.content = (
            f"**env {env}** · tile {tuple(int(x) for x in frame.tile[sel]) if frame.tile is not None else '?'}"
            f" · return {float(frame.episode_return[sel]) if frame.episode_return is not None else 0:.2f}{note}\n\n"
            "| m/s, rad/s | vx | vy | ωz |\n|---|---|---|---|\n"
            f"| command | {cell(cmd, 0)} | {cell(cmd, 1)} | {cell(cmd, 2)} |\n"
            f"| estimated | {cell(est, 0)} | {cell(est, 1)} | – |\n"
            f"| true | {cell(true, 0)} | {cell(true, 1)} | "
            f"{'–' if yaw_rate is None else f'{yaw_rate:+.2f}'} |\n")
        phi_txt = "–"
        if frame.phase is not None:
            phi = float(frame.phase[sel])
            self.g_phase.value = float(np.clip(phi * 100, 0, 100))
            phi_txt = f"{phi:.2f}"
        self.g_sensor_md.content = (f"server **{self._server_id}** · step {frame.step} · sim {frame.sim_time:.1f} s · "
                                    f"{len(ids)} robots · φ = {phi_txt}")

    def _yaw_rate(self, frame: EpisodeFrame, sel: int) -> float | None:
        """True yaw rate from successive base orientations (ωz is not streamed), called on every
        rendered frame: frames come ≤ 30 times a second, so successive ones are close in sim time even
        when the sim runs many times faster than real time. None across a reset, an env switch or a
        gap, where a difference means nothing."""
        q = np.asarray(frame.qpos[sel], float)
        env = int(frame.env_ids[sel])
        yaw = float(G.yaw_of_wxyz(q[3:7]))
        prev, self._yaw_prev = self._yaw_prev, (frame.sim_time, yaw, env, q[:2].copy(), self._yaw_rate_ema)
        if prev is None or prev[2] != env:
            self._yaw_rate_ema = None
            return None
        dt = frame.sim_time - prev[0]
        if not (0 < dt < 0.5) or np.linalg.norm(q[:2] - prev[3]) > 2.0 * dt + 0.05:  # a respawn
            self._yaw_rate_ema = None
            return None
        rate = ((yaw - prev[1] + math.pi) % (2 * math.pi) - math.pi) / dt
        ema = prev[4]
        self._yaw_rate_ema = rate if ema is None else 0.5 * ema + 0.5 * rate
        return self._yaw_rate_ema

    def _scan_image(self, scan: np.ndarray, hat: np.ndarray | None, shape: tuple[int, int],
                    cell: int = 10) -> np.ndarray:
        rows, cols = shape
        scan = scan.reshape(rows, cols)
        maps = [scan] + ([np.asarray(hat, np.float64).reshape(rows, cols)] if hat is not None and
                         np.asarray(hat).size == rows * cols else [])
        height = [-m for m in maps]  # higher terrain reads lower in the scan
        tiles = []
        for h in height:
            v = _height_colour_index(h, height[0])[::-1, ::-1]  # forward up, left on the left
            img = self.scan_lut[(v * 255).astype(np.uint8)]
            img = np.repeat(np.repeat(img, cell, axis=0), cell, axis=1)
            r, c = rows // 2 * cell, cols // 2 * cell
            img[r + cell // 2 - 2:r + cell // 2 + 2, c + cell // 2 - 2:c + cell // 2 + 2] = (255, 60, 60)
            tiles.append(img)
        if len(tiles) == 1:
            blank = np.full_like(tiles[0], 235)
            blank[::cell * 2, :] = 215
            tiles.append(blank)
        gap = np.full((rows * cell, cell, 3), 255, np.uint8)
        return np.concatenate([tiles[0], gap, tiles[1]], axis=1)

    def _update_plots(self, now: float) -> None:
        h = self.hist_motion
        if h.t:
            self.g_vel_plot.data = h.arrays(list(VELOCITY_SERIES), now)
            self.g_phase_plot.data = h.arrays(["phase"], now)
        names = sorted(self.hist_rewards.values)
        if names and self.hist_rewards.t:
            data = self.hist_rewards.arrays(names, now)
            if names != self._reward_names:  # a new set of terms: a new plot in the old one's place
                self._reward_names = names
                old = self.g_reward_plot
                with self.g_side_tab:
                    self.g_reward_plot = self._uplot(names, "reward terms (mean over envs, per step)", height=230,
                                                     order=old.order, data=data)
                old.remove()
            else:
                self.g_reward_plot.data = data
        if self.hist_return.t:
            self.g_return_plot.data = self.hist_return.arrays(["selected env", "mean of watched"], now)

    def _update_status(self, clients: dict) -> None:
        latest = self.hub.status()
        t = time.monotonic()
        if latest is not None and latest.seq != self._status_seq:
            self._status_seq = latest.seq
            try:
                status = decode_arrays(unpack(latest.payload))
            except (ProtocolError, ValueError, TypeError):
                status = {}
            if status:
                self._status = status
                it = status.get("iteration")
                if isinstance(it, (int, float)) and isinstance(status.get("mean_reward"), (int, float)):
                    hist = self.hist_training
                    if not hist.t or it > hist.t[-1]:
                        hist.add(float(it), {"mean reward": float(status["mean_reward"])})
                    elif it < hist.t[-1]:  # a new run
                        hist.clear()
                        hist.add(float(it), {"mean reward": float(status["mean_reward"])})
        if not clients or t - self._last_status_panel < 0.5:
            return
        self._last_status_panel = t
        self.g_status_md.content = self._status_markdown()
        if len(self.hist_training.t) >= 1:
            self.g_train_plot.data = self.hist_training.arrays(["mean reward"])
        f = self._frame
        rate = "" if f is None else f" · step {f.step}"
        self.g_header.content = (f"**PRIOR live** · servers: {getattr(self, '_servers_line', 'none')}{rate}")

    def _status_markdown(self) -> str:
        s = self._status
        _, known, alive = self.hub.servers()
        if not s:
            return f"no learner status yet · sim servers alive: {len(alive)} ({', '.join(sorted(alive)) or '–'})"

        def num(key, fmt):
            v = s.get(key)
            return fmt.format(v) if isinstance(v, (int, float)) else "–"

        levels = s.get("terrain_levels") or s.get("terrain_level_per_type") or {}
        if not levels and isinstance(s.get("env_log"), dict):
            levels = {k.split("/", 2)[2]: v for k, v in s["env_log"].items() if k.startswith("terrain/level/")}
        servers = s.get("servers")
        if isinstance(servers, dict):  # {id: num_envs} or {id: {...}}
            servers = [{"server_id": k, **(v if isinstance(v, dict) else {"num_envs": v})} for k, v in servers.items()]

        def server_txt(x) -> str:
            if not isinstance(x, dict):
                return str(x)
            n = x.get("num_envs", x.get("envs"))
            return f"{x.get('server_id', x.get('id', '?'))}" + (f" ({n} envs)" if isinstance(n, int) else "")

        servers_txt = ", ".join(server_txt(x) for x in servers) if isinstance(servers, list) else "–"
        lines = ["| | |", "|---|---|",
                 f"| iteration | {num('iteration', '{:.0f}')}"
                 f"{' (playing, not training)' if s.get('mode') == 'play' else ''} |",
                 f"| steps/s | {num('steps_per_s', '{:,.0f}')} |",
                 f"| mean reward | {num('mean_reward', '{:.3f}')} |",
                 f"| mean episode length | {num('mean_episode_length', '{:.1f}')} |",
                 f"| envs | {num('num_envs', '{:d}')} |",
                 f"| terrain level (mean) | {num('terrain_level', '{:.2f}')} |"]
        for kind, level in sorted(levels.items()):
            if isinstance(level, (int, float)):
                lines.append(f"| level · {kind.replace('_', ' ')} | {level:.2f} |")
        lines.append(f"| servers (learner) | {servers_txt} |")
        lines.append(f"| servers (alive) | {', '.join(sorted(alive)) or '–'} |")
        return "\n".join(lines)
