"""`prior study depth-res`: the analytic r_v, the camera at the nominal FOV, and a tiny end-to-end run."""

from __future__ import annotations

import json

import pytest

from prior_cli.main import main
from prior_common.config import load_preset
from prior_common.env.scene import crop_fovy_deg
from services.learner.evaluation.depth_study import (
    pareto_front,
    parse_resolutions,
    resolution_config,
    vertical_resolution,
)


def test_paper_vertical_resolution():
    assert vertical_resolution(36) == pytest.approx(0.0463, abs=5e-5)  # §III-C: 0.0463 m/pix at h = 36
    assert vertical_resolution(72) < vertical_resolution(45) < vertical_resolution(36) < vertical_resolution(23)


@pytest.mark.parametrize("rows, cols", [(12, 20), (23, 40), (36, 64), (72, 128)])
def test_resolutions_keep_the_crop_field_of_view(rows, cols):
    base = load_preset("cpu-small")
    d0 = base.sensors.depth
    nominal = crop_fovy_deg(d0.fovy_deg, d0.full_resolution[0], d0.crop[0])
    d = resolution_config(base, rows, cols).sensors.depth
    assert tuple(d.crop) == (rows, cols)
    assert crop_fovy_deg(d.fovy_deg, d.full_resolution[0], rows) == pytest.approx(nominal)
    if (rows, cols) == (36, 64):
        assert tuple(d.full_resolution) == (45, 80) and d.fovy_deg == pytest.approx(58.0)


def test_pareto_front_and_parsing():
    assert pareto_front([(100, 0.1), (200, 0.2), (50, 0.3), (200, 0.1)]) == [False, False, False, True]
    assert parse_resolutions("23x40, 36x64") == [(23, 40), (36, 64)]
    with pytest.raises(ValueError):
        parse_resolutions("36-64")


def test_study_end_to_end_on_two_small_resolutions(tmp_path, capsys):
    out = tmp_path / "study"
    rc = main(["study", "depth-res", "--resolutions", "12x20,18x32", "--out", str(out), "--samples", "96",
               "--envs", "16", "--seconds", "0.4", "--rounds", "2", "--train-steps", "40", "--set", "terrain.rows=3",
               "--set", "terrain.cols=5", "--set", "env.num_threads=1"])
    assert rc == 0
    capsys.readouterr()
    result = json.loads((out / "depth_res.json").read_text())
    rows = result["resolutions"]
    assert [r["resolution"] for r in rows] == ["12x20", "18x32"]
    for r in rows:
        assert r["depth_bytes"] == r["rows"] * r["cols"] * 2
        assert r["bytes_per_step"] == r["depth_bytes"] + r["rest_bytes"]
        assert r["steps_per_s"] == max(r["steps_per_s_rounds"]) > 0 and len(r["steps_per_s_rounds"]) == 2
        assert r["samples"] == 96 and r["test_samples"] == 19
        assert 0 <= r["test_mse"] < 1 and 0 < r["baseline_mse"] < 1
        assert r["r_v_paper_m"] == pytest.approx(vertical_resolution(r["rows"]))
    assert rows[0]["r_v_paper_m"] > rows[1]["r_v_paper_m"]
    assert any(r["pareto"] for r in rows)
    assert result["no_depth_steps_per_s"] > 0
    assert result["nominal_camera"]["r_v_36_m"] == pytest.approx(0.0463, abs=5e-5)
    assert (out / "pareto.png").stat().st_size > 10_000
