"""PNGs a person can look at: a depth frame (full footprint with the kept window marked, and
the crop), a height scan, and a top view of the terrain grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prior_common.config.schema import PriorConfig


def env_on_tile(cfg: PriorConfig, terrain: str, level: int, full_footprint: bool = True, num_envs: int = 1,
                x: float = 0.0):
    """A LocomotionEnv whose envs all stand on one tile at (x, 0), facing +x, noise off."""
    from prior_common.env import LocomotionEnv

    cfg = cfg.model_copy(deep=True)
    cfg.randomization.enabled = False
    cfg.sensors.noise.enabled = False
    cfg.sensors.depth.enabled = True
    if cfg.terrain.proportions.get(terrain, 0.0) <= 0:
        props = dict(cfg.terrain.proportions)
        props[terrain] = max(props.values())
        cfg.terrain = cfg.terrain.model_copy(update={"proportions": props})
    env = LocomotionEnv(cfg, num_envs=num_envs, num_threads=1, full_footprint=full_footprint)
    env.reset()
    env.curriculum.levels[:] = min(level, env.grid.rows - 1)
    env.curriculum.cols[:] = env.grid.columns_of[terrain][0]
    env._first_reset = True  # place without a curriculum move
    env.reset_ids(np.arange(num_envs))
    env._first_reset = False
    if x:
        env.qpos[:, 0] = x
        env.start_xy[:, 0] = x
        env.batch.forward()
    for _ in range(3):  # let the 30 Hz depth refresh at least once
        env.step(np.zeros((num_envs, 12)))
    return env


def write_snapshot(cfg: PriorConfig, out: Path, terrain: str = "pyramid_stairs", level: int = 6) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from prior_common.terrain.plot import plot_grid

    out.mkdir(parents=True, exist_ok=True)
    env = env_on_tile(cfg, terrain, level, x=cfg.terrain.stairs_platform / 2 - 0.5)
    d = env.cfg.sensors.depth
    full = env.full_depth()[0] * (d.far - d.near) + d.near
    crop = env.raw_depth()[0]
    crop = np.where(crop < 0, d.far, crop)
    (fr, fc), (cr, cc) = d.full_resolution, d.crop
    r0, c0 = (fr - cr) / 2, (fc - cc) / 2

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [fc, cc]})
    im = axes[0].imshow(full, cmap="viridis", vmin=d.near, vmax=d.far, extent=(0, fc, fr, 0))
    axes[0].add_patch(Rectangle((c0, r0), cc, cr, fill=False, ec="red", lw=2))
    axes[0].set_title(f"full footprint {fr}×{fc} (red: kept {cr}×{cc}, the only rays cast)")
    axes[1].imshow(crop, cmap="viridis", vmin=d.near, vmax=d.far)
    axes[1].set_title(f"policy input {cr}×{cc}, {d.rate_hz:.0f} Hz")
    fig.colorbar(im, ax=axes, label="depth to camera plane (m)", shrink=0.9)
    fig.suptitle(f"Z1 depth camera on {terrain} level {level}")
    depth_png = out / "depth.png"
    fig.savefig(depth_png, dpi=110)
    plt.close(fig)

    scan = env.get_observations()["height_scan"][0].reshape(env.scan_shape)
    fig, ax = plt.subplots(figsize=(5, 6))
    hs = env.cfg.sensors.height_scan
    ext = (-hs.size[1] / 2, hs.size[1] / 2, -hs.size[0] / 2, hs.size[0] / 2)
    im = ax.imshow(scan[::-1, ::-1], cmap="terrain_r", extent=ext, vmin=-1, vmax=1)
    ax.set_xlabel("y, left ← → right (m)")
    ax.set_ylabel("x, behind ← → ahead (m)")
    ax.set_title(f"height scan {scan.shape[0]}×{scan.shape[1]}: clip(base_z − {hs.offset} − h, −1, 1)")
    fig.colorbar(im, ax=ax)
    scan_png = out / "height_scan.png"
    fig.savefig(scan_png, dpi=110)
    plt.close(fig)

    grid_png = out / "terrain.png"
    plot_grid(env.grid, grid_png)
    return [depth_png, scan_png, grid_png]
