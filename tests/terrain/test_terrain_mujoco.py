"""The boxes of a tile, put into a MuJoCo model the way an env does it, give the heights height_at says."""

import mujoco
import numpy as np
import pytest

from prior_common.terrain import UNUSED_SLOT_POS


def model_with_slots(k: int) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    for _ in range(k):  # compile needs positive sizes; the tile's sizes are written afterwards
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=UNUSED_SLOT_POS, size=[0.01, 0.01, 0.01])
    model = spec.compile()
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("kind", ["pyramid_stairs", "inverted_stairs", "boxes", "gaps", "plane"])
def test_ray_down_equals_height_at(small_grid, kind):
    g = small_grid
    col = g.columns_of[kind][0]
    tile = g.tile(g.rows - 1, col)
    model, data = model_with_slots(g.cfg.max_boxes)
    model.geom_pos[1:] = tile.box_pos
    model.geom_size[1:] = tile.box_size
    mujoco.mj_setConst(model, data)  # recomputes geom_rbound / geom_aabb, which ray culling reads
    mujoco.mj_forward(model, data)

    points = np.random.default_rng(0).uniform(-5.0, 5.0, size=(40, 2))
    points[0] = [0.0, 0.0]
    expected = g.height_at(g.rows - 1, col, points)
    geom = np.zeros(1, np.int32)
    start_z = 10.0
    for (x, y), h in zip(points, expected):
        distance = mujoco.mj_ray(model, data, np.array([x, y, start_z]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
        assert start_z - distance == pytest.approx(h, abs=1e-6)
    assert tile.spawn_z == pytest.approx(expected[0], abs=1e-12)
