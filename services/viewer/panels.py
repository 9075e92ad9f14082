"""The viewer's GUI: the controls, the selected robot's panels (depth image, true height scan beside
the estimator's m̂, velocities, gait phase) and the training status panel docked on the left."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from prior_common.protocol.codec import ProtocolError, depth_from_mm, unpack
from prior_common.protocol.messages import EpisodeFrame, LearnerEstimates, LearnerStatus

from . import geometry as G
from .camera import CAMERA_MODES, DepthFrustum
from .plots import Plots
from .scene import SensorParams
from .streams import StreamHub

NO_SERVER = "(no sim server)"


class Estimates:
    """The learner's estimates (m̂, v̂) of the env a server streams, decoded once per message."""

    def __init__(self, hub: StreamHub):
        self.hub = hub
        self._seq = 0
        self._decoded: LearnerEstimates | None = None

    def _latest(self, server_id: str | None) -> LearnerEstimates | None:
        if server_id is None:
            return None
        latest = self.hub.estimates(server_id)
        if latest is not None and latest.seq != self._seq:
            self._seq = latest.seq
            try:
                self._decoded = LearnerEstimates.from_wire(unpack(latest.payload))
            except (ProtocolError, ValueError, TypeError):
                self._decoded = None
        return self._decoded

    def row(self, server_id: str | None, env: int | None, key: str) -> np.ndarray | None:
        est = self._latest(server_id)
        return None if est is None or env is None else est.row(env, key)

    def velocity(self, server_id: str | None, env: int | None) -> np.ndarray | None:
        row = self.row(server_id, env, "base_lin_vel_hat")
        return None if row is None else np.asarray(row, float).reshape(-1)


class YawRate:
    """True yaw rate from successive base orientations (ωz is not streamed), fed every rendered frame:
    frames come ≤ 30 times a second, so successive ones are close in sim time even when the sim runs
    many times faster than real time. None across a reset, an env switch or a gap, where a difference
    means nothing."""

    def __init__(self):
        self.rate: float | None = None  # smoothed
        self._prev: tuple | None = None

    def update(self, frame: EpisodeFrame, sel: int) -> float | None:
        q = np.asarray(frame.qpos[sel], float)
        env = int(frame.env_ids[sel])
        yaw = float(G.yaw_of_wxyz(q[3:7]))
        prev, self._prev = self._prev, (frame.sim_time, yaw, env, q[:2].copy(), self.rate)
        if prev is None or prev[2] != env:
            self.rate = None
            return None
        dt = frame.sim_time - prev[0]
        if not (0 < dt < 0.5) or np.linalg.norm(q[:2] - prev[3]) > 2.0 * dt + 0.05:  # a respawn
            self.rate = None
            return None
        rate = ((yaw - prev[1] + math.pi) % (2 * math.pi) - math.pi) / dt
        ema = prev[4]
        self.rate = rate if ema is None else 0.5 * ema + 0.5 * rate
        return self.rate


def scan_image(scan: np.ndarray, hat: np.ndarray | None, shape: tuple[int, int], lut: np.ndarray,
               cell: int = 10) -> np.ndarray:
    """The true height scan and m̂ side by side (a blank where there is no m̂), forward up."""
    rows, cols = shape
    scan = scan.reshape(rows, cols)
    maps = [scan] + ([np.asarray(hat, np.float64).reshape(rows, cols)] if hat is not None and
                     np.asarray(hat).size == rows * cols else [])
    height = [-m for m in maps]  # higher terrain reads lower in the scan
    tiles = []
    for h in height:
        v = G.height_colour_index(h, height[0])[::-1, ::-1]  # forward up, left on the left
        img = lut[(v * 255).astype(np.uint8)]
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


def status_markdown(s: LearnerStatus | None, alive: set[str]) -> str:
    """The training status table from the learner's status message (`s`) and the live servers."""
    if s is None:
        return f"no learner status yet · sim servers alive: {len(alive)} ({', '.join(sorted(alive)) or '–'})"
    servers_txt = ", ".join(f"{x.server_id} ({x.num_envs} envs)" for x in s.servers) or "–"
    lines = ["| | |", "|---|---|",
             f"| iteration | {s.iteration}{' (playing, not training)' if s.mode == 'play' else ''} |",
             f"| steps/s | {s.steps_per_s:,.0f} |",
             f"| mean reward | {s.mean_reward:.3f} |",
             f"| mean episode length | {s.mean_episode_length:.1f} |",
             f"| envs | {s.num_envs} |",
             f"| terrain level (mean) | {s.terrain_level:.2f} |"]
    for kind, level in sorted(s.terrain_levels.items()):
        lines.append(f"| level · {kind.replace('_', ' ')} | {level:.2f} |")
    lines.append(f"| servers (learner) | {servers_txt} |")
    lines.append(f"| servers (alive) | {', '.join(sorted(alive)) or '–'} |")
    return "\n".join(lines)


class Panels:
    """The GUI handles (the plots' included, through `plots`) and what fills the selected robot's panels."""

    def __init__(self, gui: Any, plots: Plots):
        gui.configure_theme(dark_mode=False, show_logo=False, control_width="large", brand_color=(40, 110, 200))
        self.header = gui.add_markdown("**PRIOR live** · waiting for sim servers …")
        self.server = gui.add_dropdown("Sim server", (NO_SERVER,), initial_value=NO_SERVER)
        self.env = gui.add_dropdown("Env", ("–",), initial_value="–")
        self.camera = gui.add_dropdown("Camera", CAMERA_MODES, initial_value="Follow")
        self.pause = gui.add_checkbox("Pause view", False, hint="freeze the scene and panels (streams keep arriving)")
        with gui.add_folder("Selected robot"):
            self.sensor_md = gui.add_markdown("depth · height scan")
            self.depth = gui.add_image(np.zeros((144, 256, 3), np.uint8), label="depth camera", format="png")
            self.scan = gui.add_image(np.zeros((170, 230, 3), np.uint8), label="height scan: true | m̂ (estimator)",
                                      format="png")
            self.vel_md = gui.add_markdown("velocity")
            self.phase = gui.add_progress_bar(0.0, color="teal")
            plots.add_robot_plots()
        # a second panel, docked left: training status and the reward plots
        self.side = gui.add_panel()
        side_tab = self.side.add_tab("Training", viser.Icon.CHART_LINE)
        with side_tab:
            self.status_md = gui.add_markdown("no learner status yet")
            plots.add_training_plots(side_tab)
        self.side.dock_left()
        self.side.set_width(360)
        self.depth_lut = G.colormap("turbo_r")
        self.scan_lut = G.colormap("viridis")
        self.yaw = YawRate()

    def show_selected(self, frame: EpisodeFrame, env: int | None, server_id: str | None, sensors: SensorParams,
                      estimates: Estimates, frustum: DepthFrustum) -> None:
        """Fill the selected robot's panels from a frame (`env`: the env shown)."""
        ids = [int(i) for i in frame.env_ids]
        sel = ids.index(env) if env is not None else 0
        sp = sensors
        streamed = int(frame.selected)
        note = "" if streamed == env else f" (server streams env {streamed}; asked for {env})"
        if frame.depth is not None and frame.depth.ndim == 2 and frame.depth.size:
            metres = depth_from_mm(frame.depth)
            v = np.clip((metres - sp.near) / max(sp.far - sp.near, 1e-6), 0, 1)
            img = self.depth_lut[(v * 255).astype(np.uint8)]
            scale = max(1, int(round(192 / img.shape[1])))
            img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
            self.depth.image = img
            self.depth.label = (f"depth, env {streamed}: {frame.depth.shape[0]}×{frame.depth.shape[1]}, "
                                f"{sp.near:.1f} m (red) → {sp.far:.1f} m (blue)")
            frustum.show(img[::scale, ::scale])
        elif frame.depth is None and not self.depth.label.startswith("depth camera: off"):
            self.depth.image = np.full((36, 64, 3), 60, np.uint8)  # once: a blind preset streams no depth
            self.depth.label = "depth camera: off (this preset is blind, no depth is streamed)"
        scan = frame.height_scan
        hat = estimates.row(server_id, streamed, "height_scan_hat")
        if scan is not None:
            self.scan.image = scan_image(np.asarray(scan, np.float64), hat, sp.scan_shape, self.scan_lut)
            self.scan.label = ("height scan, forward ↑, left ←:  true | m̂ (estimator)" if hat is not None else
                               "height scan, forward ↑, left ←:  true | m̂ (no estimate published)")
        # velocities and phase
        cmd = frame.command[sel] if frame.command is not None else None
        true = frame.base_lin_vel[sel] if frame.base_lin_vel is not None else None
        est = estimates.velocity(server_id, env)
        yaw_rate = self.yaw.rate  # from every frame (see ViewerApp._record), not only those the panel shows

        def cell(a, i, fmt="{:+.2f}"):
            return fmt.format(float(a[i])) if a is not None and len(a) > i else "–"

        self.vel_md.content = (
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
            self.phase.value = float(np.clip(phi * 100, 0, 100))
            phi_txt = f"{phi:.2f}"
        self.sensor_md.content = (f"server **{server_id}** · step {frame.step} · sim {frame.sim_time:.1f} s · "
                                  f"{len(ids)} robots · φ = {phi_txt}")
