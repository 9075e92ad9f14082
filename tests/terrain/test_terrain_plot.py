import numpy as np

from prior_common.terrain.plot import height_image, plot_grid


def test_plot_grid_writes_a_png(small_grid, tmp_path):
    path = plot_grid(small_grid, tmp_path / "grid.png", pixels_per_tile=16)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_height_image_layout(small_grid):
    image = height_image(small_grid, pixels_per_tile=8)
    assert image.shape == (small_grid.rows * 8, small_grid.cols * 8)
    col = small_grid.columns_of["pyramid_stairs"][0]
    centre = image[3 * 8 + 4, col * 8 + 4]  # pixel next to the centre of tile (3, col)
    assert np.isclose(centre, small_grid.spawn_z[3, col])
