"""Top view of the terrain grid as a PNG (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import PowerNorm  # noqa: E402
import numpy as np  # noqa: E402

from prior_common.terrain.grid import TerrainGrid  # noqa: E402

SHORT_NAMES = {
    "pyramid_stairs": "stairs",
    "inverted_stairs": "inv. stairs",
    "boxes": "boxes",
    "gaps": "gaps",
    "plane": "plane",
}


def height_image(grid: TerrainGrid, pixels_per_tile: int = 64) -> np.ndarray:
    """Heights (rows * p, cols * p): image row i runs along grid x (level), image column j along grid y."""
    p = pixels_per_tile
    centres = (np.arange(p) + 0.5) / p * grid.tile_size - grid.tile_size / 2
    x, y = np.meshgrid(centres, centres, indexing="ij")
    xy = np.stack([x, y], axis=-1)
    image = np.zeros((grid.rows * p, grid.cols * p))
    for row in range(grid.rows):
        for col in range(grid.cols):
            image[row * p : (row + 1) * p, col * p : (col + 1) * p] = grid.height_at(row, col, xy)
    return image


def plot_grid(grid: TerrainGrid, path: str | Path, pixels_per_tile: int = 64) -> Path:
    """Write a top view of the whole grid: height as colour, each tile labelled with its level and type.
    Grid y (columns, types) runs to the right and grid x (rows, levels) upward."""
    path = Path(path)
    image = height_image(grid, pixels_per_tile)
    size = grid.tile_size
    extent = (-size / 2, (grid.cols - 0.5) * size, -size / 2, (grid.rows - 0.5) * size)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * grid.cols), max(4.0, 0.9 * grid.rows) + 1.0))
    # A square-root colour scale, so 5 cm boxes still show next to 2 m stairs.
    norm = PowerNorm(gamma=0.5, vmin=0.0, vmax=max(float(image.max()), 1e-3))
    shown = ax.imshow(image, origin="lower", extent=extent, cmap="terrain", norm=norm, interpolation="nearest")
    fig.colorbar(shown, ax=ax, label="height (m)", fraction=0.03, pad=0.01)
    for row in range(grid.rows):
        for col in range(grid.cols):
            x, y = grid.origin(row, col)
            ax.text(y, x, f"L{row}\n{SHORT_NAMES.get(grid.kinds[col], grid.kinds[col])}", ha="center",
                    va="center", fontsize=6, color="black",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.6))
    ax.set_xticks(np.arange(grid.cols) * size, [str(c) for c in range(grid.cols)], fontsize=7)
    ax.set_yticks(np.arange(grid.rows) * size, [str(r) for r in range(grid.rows)], fontsize=7)
    ax.set_xticks((np.arange(grid.cols + 1) - 0.5) * size, minor=True)
    ax.set_yticks((np.arange(grid.rows + 1) - 0.5) * size, minor=True)
    ax.grid(which="minor", color="black", linewidth=0.5)
    ax.tick_params(which="minor", length=0)
    ax.set_xlabel("column (grid y = col * tile_size)")
    ax.set_ylabel("level (grid x = row * tile_size)")
    ax.set_title(f"terrain grid: {grid.rows} levels x {grid.cols} columns, {size:g} m tiles, seed {grid.cfg.seed}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
