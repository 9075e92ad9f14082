"""`prior sim2sim`: a short episode of the plain-MuJoCo Z1 (export-mjcf model, mj_step, its own
observation code) against a policy server started here, on real Zenoh; the shipped flat-blind policy
walks there, and the loop never imports the training env's code."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from services.learner.serving.policy_server import PolicyService
from services.learner.serving.shipped import POLICY_DIR
from tests.serving.helpers import serving
from tests.sim_server.processes import REPO

RUN = textwrap.dedent("""
    import contextlib, io, json, sys
    from prior_cli.main import main
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        main(["sim2sim", *sys.argv[1:]])
    training_env = sorted(m for m in sys.modules if m.startswith("prior_common.env"))
    print("RESULT " + json.dumps({"report": json.loads(out.getvalue()), "modules": training_env}))
""")

SHIPPED_ITERATION = json.loads((POLICY_DIR / "flat-blind.json").read_text())["iteration"]  # the one served


def sim2sim(endpoint: str, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", RUN, "--connect", endpoint, "--json", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=180, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stdout + proc.stderr
    return json.loads(lines[0][len("RESULT "):])


def test_shipped_flat_blind_walks_in_the_plain_mujoco_loop():
    with serving(PolicyService("flat-blind")) as endpoint:
        out = sim2sim(endpoint, "--seconds", "3", "--command", "0.5,0,0", "--no-realtime")
    report = out["report"]
    assert out["modules"] == []  # nothing of prior_common.env (the training env's observations, scene, sensors)
    assert report["steps"] == 150 and report["physics_substeps"] == 4
    assert report["policy"]["iteration"] == [SHIPPED_ITERATION]
    assert report["falls"] == 0 and report["episodes"] == 1
    assert report["distance_m"] > 0.8  # 0.5 m/s for 3 s, with the start-up
    assert report["mean_vel_error"] < 0.2 and abs(report["mean_yaw_rate"]) < 0.2
    assert report["latency_ms"]["p50"] > 0 and report["batch_mean"] == 1.0


def test_a_depth_policy_runs_with_our_own_depth_rendering():
    with serving(PolicyService("perceptive")) as endpoint:
        out = sim2sim(endpoint, "--seconds", "1", "--no-realtime")
    report = out["report"]
    assert out["modules"] == [] and report["steps"] == 50 and report["policy"]["checkpoint"] == "perceptive"
    assert report["episodes"] >= 1 and report["latency_ms"]["max"] > 0


@pytest.mark.slow  # export-mjcf builds the whole terrain grid to take one tile (≈ 5 s, more on a busy CPU)
def test_a_depth_policy_on_a_tile():
    with serving(PolicyService("perceptive")) as endpoint:
        out = sim2sim(endpoint, "--seconds", "1", "--terrain", "pyramid_stairs", "--level", "2", "--no-realtime")
    report = out["report"]
    assert report["terrain"] == "pyramid_stairs" and report["level"] == 2 and report["steps"] == 50
    assert "--terrain pyramid_stairs --level 2" in report["mjcf"] and report["episodes"] >= 1


def test_our_depth_rendering_equals_the_training_camera():
    """sim2sim's camera (rays cast from DEPLOY.md's description) against the training scene's rangefinder,
    the robot standing on the plane: the same normalised planar depth."""
    import mujoco
    import numpy as np

    from prior_cli.sim2sim import Robot, export_model
    from prior_common.config.presets import load_preset
    from prior_common.env.observations import normalise_depth
    from prior_common.env.scene import build_scene
    from prior_common.robot import constants as C

    cfg = load_preset("cpu-small")
    d = cfg.sensors.depth
    _, model, idx = build_scene(cfg)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "stand"))
    data.qpos[2] += 0.02
    mujoco.mj_forward(model, data)
    rows, cols = d.crop
    training = normalise_depth(data.sensordata[idx.depth_adr:idx.depth_adr + rows * cols].reshape(1, rows, cols),
                               d.near, d.far)[0]
    with tempfile.TemporaryDirectory() as tmp:
        exported = mujoco.MjModel.from_xml_path(str(export_model(Path(tmp) / "z1.xml", "cpu-small", None, 0)))
    robot = Robot(exported, list(C.LEG_JOINT_NAMES), list(C.DEFAULT_JOINT_POS[:12]), (rows, cols), d.model_dump())
    ours = robot.depth()
    assert 0.2 < training.min() < training.max() < 0.9  # the floor ahead, nothing missed
    np.testing.assert_allclose(ours, training, atol=1e-5)
