"""The sim commands as a user runs them: `prior sim snapshot`, `prior sim export-mjcf`, `prior bench sim`."""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from PIL import Image

from tests.sim_server.processes import REPO


def prior(*args: str) -> str:
    done = subprocess.run([sys.executable, "-m", "prior_cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_snapshot_writes_pictures_with_content(tmp_path):
    prior("sim", "snapshot", "--out", str(tmp_path), "--terrain", "pyramid_stairs", "--level", "6")
    for name in ("depth.png", "height_scan.png", "terrain.png"):
        pixels = np.asarray(Image.open(tmp_path / name).convert("L"), dtype=float)
        assert pixels.std() > 10, f"{name} looks blank"


def test_export_mjcf_with_a_terrain_tile_loads_in_stock_mujoco(tmp_path):
    out = tmp_path / "z1.xml"
    prior("sim", "export-mjcf", "--out", str(out), "--terrain", "inverted_stairs", "--level", "3")
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nu == 23
    assert sum(model.geom(i).name.startswith("terrain_box_") for i in range(model.ngeom)) > 0


def test_bench_sim_prints_one_json_object():
    line = prior("bench", "sim", "--envs", "4", "--seconds", "0.3", "--threads", "1", "--rounds", "2",
                 "--json").strip().splitlines()[-1]
    result = json.loads(line)
    for key in ("ceiling", "env", "naive", "env_over_ceiling", "env_over_naive", "ceiling_over_naive"):
        assert result[key] > 0
    assert result["rounds"] == 2 and result["action_noise"] == 0.2
    for key, ratios in result["round_ratios"].items():  # each ratio: the median of the rounds' own ratios
        assert len(ratios) == 2 and result[key] == pytest.approx(float(np.median(ratios)), abs=2e-3)
    for low, high in result["spread"].values():
        assert 0 < low <= high


def test_bench_sim_without_depth_casts_no_camera_and_says_so():
    line = prior("bench", "sim", "--envs", "4", "--seconds", "0.3", "--threads", "1", "--rounds", "1", "--no-depth",
                 "--preset", "terrain-teacher", "--json").strip().splitlines()[-1]
    result = json.loads(line)
    assert result["depth"] is None and result["height_scan"] == [17, 11]
    for key in ("ceiling", "env", "naive"):
        assert result[key] > 0
