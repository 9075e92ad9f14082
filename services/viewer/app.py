"""The live viewer: viser app over the Zenoh streams of sim servers and the learner.

    app = ViewerApp(session, ViewerOptions(port=8080)).start()   # session: an open zenoh.Session (client)
    ...
    app.stop()

Threads: Zenoh callbacks store the newest payload per key (services/viewer/streams.py); one
viewer thread decodes and renders at most `max_fps` times a second, and only while a browser
is connected (with none, the episode subscription is undeclared and the thread idles, so a
viewer costs the training nothing). viser keeps the scene state, so a browser that reconnects
sees the live scene again at once.

The pieces: scene.py (terrain and robots), camera.py (follow camera, depth frustum), select.py
(asking a sim server to stream the picked env), panels.py (the GUI), plots.py (uplot series).
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from dataclasses import dataclass

import viser
import zenoh

from prior_common.protocol.codec import ProtocolError, unpack
from prior_common.protocol.messages import EpisodeFrame, LearnerStatus
from prior_common.supervision import PortInUseError, check_port_free, describe_port_holder

from .camera import DepthFrustum, FollowCamera
from .panels import NO_SERVER, Estimates, Panels, status_markdown
from .plots import Plots
from .scene import Scene
from .select import EnvSelection
from .streams import StreamHub

# A camera update racing a browser's disconnect lands on a closed connection; viser warns, nothing breaks.
warnings.filterwarnings("ignore", message=r"Queued a SetCamera\w+ on a closed connection", category=UserWarning)

SWITCH_AFTER_S = 15.0  # a watched server gone this long while others live: switch to a live one


@dataclass(frozen=True)
class ViewerOptions:
    """How a ViewerApp serves and renders; the defaults are `prior viewer`'s."""

    port: int = 8080
    host: str = "127.0.0.1"  # this machine only (SECURITY.md); "0.0.0.0" serves every interface
    max_fps: float = 30.0  # scene updates per second, at most 30
    panel_hz: float = 4.0  # the selected robot's panels and overlays
    plot_hz: float = 2.0
    camera_hz: float = 15.0
    history_s: float = 60.0  # of the reward and return plots
    idle_unsubscribe: bool = True  # drop the episode subscription while no browser is connected
    shadows: bool = False  # shadow passes double the browser's cost
    nice: int = 10  # added to the viewer thread's nice value (0: off)
    close_session: bool = False  # stop() closes the session
    verbose: bool = False  # viser's own log


class ViewerApp:
    """Live browser viewer of PRIOR training (see the module docstring)."""

    def __init__(self, session: zenoh.Session, options: ViewerOptions = ViewerOptions()):
        self.session = session
        self.options = options
        self.host = options.host
        self.max_fps = min(float(options.max_fps), 30.0)
        self.panel_period = 1.0 / options.panel_hz
        self.plot_period = 1.0 / options.plot_hz
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()  # guards the state read by other threads

        # viser would quietly move to the next free port: a taken one is an error naming its holder instead
        host = options.host or "0.0.0.0"
        endpoint = f"tcp/{f'[{host}]' if ':' in host else host}:{options.port}"
        check_port_free(endpoint, hint="stop that process or pass another --port")
        self.server = viser.ViserServer(host=options.host, port=options.port, label="PRIOR viewer",
                                        verbose=options.verbose)
        self.port = self.server.get_port()
        if options.port and self.port != options.port:  # taken between the check and viser's bind
            self.server.stop()
            raise PortInUseError(endpoint, describe_port_holder(options.port),
                                 "stop that process or pass another --port")
        self.server.scene.set_up_direction("+z")
        # the default HDRI washes light colours out; dimmed, the step edges and risers read clearly
        self.server.scene.configure_environment_map("warehouse", environment_intensity=0.4)
        self.server.scene.configure_default_lights(True, cast_shadow=options.shadows)
        self.server.initial_camera.position = (-3.0, -2.5, 2.2)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.6)
        self.hub = StreamHub(session)
        self.scene = Scene(self.server, overlay_period=self.panel_period)
        self.camera = FollowCamera(1.0 / options.camera_hz)
        self.frustum = DepthFrustum(self.scene)
        self.selection = EnvSelection(session, self.hub)
        self.estimates = Estimates(self.hub)
        self.plots = Plots(self.server.gui, options.history_s)
        self.panels = Panels(self.server.gui, self.plots)
        self._connect_controls()

        # render state (viewer thread only)
        self._server_id: str | None = None
        self._servers_line = "none"
        self._terrain_key: tuple | None = None
        self._frame_seq = 0
        self._frame: EpisodeFrame | None = None
        self._membership_seq = -1
        self._status_seq = 0
        self._status: LearnerStatus | None = None
        self._last_panel = 0.0
        self._last_plot = 0.0
        self._last_status_panel = 0.0
        self.stats = {"frames_rendered": 0, "frames_received": 0, "decode_errors": 0, "terrain_builds": 0,
                      "info_generation": 0, "ticks": 0, "last_render_s": 0.0}

    def _connect_controls(self) -> None:
        p = self.panels

        @p.server.on_update
        def _(_event) -> None:
            with self._lock:
                self.selection.picked = None

        @p.env.on_update
        def _(_event) -> None:
            with self._lock:
                self.selection.pick(p.env.value)
                self.camera.reset()

        @p.camera.on_update
        def _(_event) -> None:
            with self._lock:
                self.camera.reset()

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
        if self.options.close_session:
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
        return self.scene.names()

    def set_paused(self, paused: bool) -> None:
        """Freeze (True) or resume the scene and panels; the latest frames keep being received."""
        self.panels.pause.value = bool(paused)

    @property
    def paused(self) -> bool:
        return bool(self.panels.pause.value)

    def snapshot(self) -> dict:
        nodes = self.scene.names()
        with self._lock:
            return {
                **self.stats, "server_id": self._server_id, "env_ids": list(self.selection.env_ids),
                "robots": self.scene.robot_count, "paused": self.paused, "clients": len(self.server.get_clients()),
                "watching": self.hub.watching,
                "terrain_tiles": sum(n.startswith("/terrain/tiles/") for n in nodes),
                "selected_env": self._current_env(), "status": self._status.to_wire() if self._status else {},
                "streamed_env": int(self._frame.selected) if self._frame is not None else None,
                "servers": self.hub.servers()[1], "errors": dict(self.hub.errors),
            }

    def _current_env(self) -> int | None:
        return self.selection.current(self._frame)

    # ---- the viewer thread --------------------------------------------------------------------------

    def _run(self) -> None:
        nice = self.options.nice
        if nice:  # Linux: a thread has its own nice value; training threads win the CPU over this one
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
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
        watching = bool(clients) or not self.options.idle_unsubscribe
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
                self.scene.build_terrain(info)
                self.stats["terrain_builds"] += 1
                self.stats["info_generation"] = info.generation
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
            self._render(frame)
            self._record(frame, t)
            if t - self._last_panel >= self.panel_period:
                self._last_panel = t
                self._update_panels(frame)
            if t - self._last_plot >= self.plot_period:
                self._last_plot = t
                self.plots.update(t)
        self._update_camera(clients)
        self.stats["frames_rendered"] += 1
        self.stats["last_render_s"] = time.monotonic() - t
        return True

    def _render(self, frame: EpisodeFrame) -> None:
        self.selection.sync(frame, self.panels.env, self._server_id)
        env = self._current_env()
        sel = [int(i) for i in frame.env_ids].index(env) if env is not None else -1
        placed = self.scene.render_robots(frame, sel)
        if placed is None:
            return
        poses, offset = placed
        if sel >= 0:
            self.frustum.place(frame, sel, offset[sel], poses)
            self.camera.follow(frame.qpos[sel], offset[sel])
            self.scene.render_selected(frame, sel, offset[sel])
        self.scene.render_overview_labels(frame, offset, self.panels.camera.value == "Overview")

    def _record(self, frame: EpisodeFrame, t: float) -> None:
        """Every frame into the plots' series and the yaw rate (the panels show them at their own rate)."""
        ids = [int(i) for i in frame.env_ids]
        env = self._current_env()
        sel = ids.index(env) if env is not None else 0
        self.plots.record(frame, sel, self.estimates.velocity(self._server_id, env), t)
        self.panels.yaw.update(frame, sel)

    def _update_panels(self, frame: EpisodeFrame) -> None:
        self.panels.show_selected(frame, self._current_env(), self._server_id, self.scene.sensors, self.estimates,
                                  self.frustum)

    def _update_camera(self, clients: dict) -> None:
        self.camera.update(clients, self.panels.camera.value, (self._server_id, self._current_env()),
                           self.scene.terrain)

    # ---- membership -----------------------------------------------------------------------------

    def _update_servers(self) -> None:
        seq, known, alive = self.hub.servers()
        dropdown = self.panels.server
        chosen = dropdown.value
        switch_to = None
        if self._server_id is not None and self._server_id not in alive and alive:
            gone = self.hub.gone_since(self._server_id)
            if gone is not None and gone > SWITCH_AFTER_S:  # ours is gone for good: show a live one
                switch_to = sorted(alive)[0]
        if seq == self._membership_seq and chosen == (self._server_id or NO_SERVER) and switch_to is None:
            return
        self._membership_seq = seq
        options = tuple(known) if known else (NO_SERVER,)
        if tuple(dropdown.options) != options:
            dropdown.options = options
        if switch_to is not None:
            dropdown.value = switch_to
        elif dropdown.value not in options:
            live = [s for s in known if s in alive] or known
            dropdown.value = live[0] if live else NO_SERVER
        chosen = dropdown.value
        new = chosen if chosen != NO_SERVER else None
        if new != self._server_id:
            self._switch_server(new)
        self._servers_line = ", ".join(f"{s}{'' if s in alive else ' (gone)'}" for s in known) or "none"

    def _switch_server(self, server_id: str | None) -> None:
        with self._lock:
            self._server_id = server_id
            self._frame_seq = 0
            self._frame = None
            self.selection.picked = None
        self._terrain_key = None
        self.scene.clear_robots()
        self.camera.reset()
        self.plots.clear_episodes()

    # ---- learner status -------------------------------------------------------------------------

    def _update_status(self, clients: dict) -> None:
        latest = self.hub.status()
        t = time.monotonic()
        if latest is not None and latest.seq != self._status_seq:
            self._status_seq = latest.seq
            try:
                status = LearnerStatus.from_wire(unpack(latest.payload))
            except (ProtocolError, ValueError, TypeError):
                status = None  # a malformed message: the panel keeps the last good status
            if status is not None:
                self._status = status
                self.plots.add_iteration(status.iteration, status.mean_reward)
        if not clients or t - self._last_status_panel < 0.5:
            return
        self._last_status_panel = t
        self.panels.status_md.content = status_markdown(self._status, self.hub.servers()[2])
        self.plots.update_training()
        f = self._frame
        rate = "" if f is None else f" · step {f.step}"
        self.panels.header.content = f"**PRIOR live** · servers: {self._servers_line}{rate}"
