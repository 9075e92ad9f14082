"""`prior eval`: scripted controllers' numbers, the success rule, the checkpoint path (InferencePolicy), the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from prior_cli.main import main
from prior_common.config import load_preset
from prior_common.robot.z1 import STANDING_BASE_HEIGHT
from services.learner import evaluation
from services.learner.evaluation.benchmark import EvalSettings, evaluate_checkpoint, evaluate_policy
from services.learner.evaluation.curves import training_mean_level
from services.learner.evaluation.report import jsonable, markdown_table
from services.learner.evaluation.rollout import evaluate, standing_policy
from services.learner.evaluation.success import success_rule
from services.learner.evaluation.tile_env import make_tile_env
from prior_common.env.terminations import TERMINATION_FUNCTIONS
from tests.evaluation.helpers import SMALL_ARGS, SMALL_BLIND, Teleport, blind_config, train_tiny

REQUIRED = {"training_mean_level", "curriculum_probe_level", "mean_reward", "fall_rate", "mean_vel_error"}


def test_standing_pose_on_the_plane_through_the_cli(capsys):
    """PD standing pose, zero command, randomisation and noise off: no walking success, no falls, tracking
    error near zero, no swings, no cost of transport (it does not move), constant actions."""
    rc = main(["eval", "--controller", "standing", "--preset", "flat-blind", *SMALL_ARGS, "--no-noise",
               "--command", "0,0,0", "--terrain", "plane", "--episodes", "2", "--seconds", "4",
               "--curriculum-episodes", "0.1", "--curriculum-envs", "4", "--json"])
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert REQUIRED <= set(result)
    assert "plane" in result and not {"pyramid_stairs", "inverted_stairs", "boxes", "gaps"} & set(result)
    plane = result["plane"]
    assert plane["success_rate"] == 0.0 and plane["success_rate_top"] == 0.0
    assert plane["fall_rate"] == 0.0 and result["fall_rate"] == 0.0
    assert plane["fall_reasons"] == {} and plane["stall_rate"] == 1.0  # stood: neither fell nor got there
    assert plane["episodes"] == 2 and plane["mean_episode_s"] == pytest.approx(4.0)
    assert result["mean_vel_error"] < 0.1
    assert plane["mean_progress"] < 0.2  # settles a few cm, then stands
    assert plane["action_smoothness"] == 0.0
    assert plane["foot_clearance"] is None and plane["cost_of_transport"] is None
    assert plane["height_scan_rmse"] is None  # a scripted controller reconstructs no height scan
    assert plane["joint_rmse"] < 0.1 and plane["foot_slip"] < 0.01
    assert np.isfinite(result["mean_reward"])
    assert 0.0 <= result["curriculum_probe_level"] <= 2.0  # 3-level grid
    assert result["curriculum_probe"]["envs"] == 4 and "mean_level" not in result
    assert result["training_mean_level"] is None  # a scripted controller has no training run


def test_impossible_tile_gives_zero_success():
    """A 1.2 m gap at the top level, walking commanded, PD standing pose, training noise on: success 0."""
    cfg = blind_config(terrain={"rows": 3, "gap_width": [0.1, 1.2]})
    s = EvalSettings(terrains=("gaps",), level=2, episodes=3, command=(0.5, 0.0, 0.0), seconds=3.0,
                     curriculum_episodes=0)
    result = evaluate_policy(cfg, lambda n: standing_policy, s)
    assert result["gaps"]["success_rate"] == 0.0 and result["gaps"]["success_rate_top"] == 0.0
    assert result["gaps"]["rule"]["distance"] == pytest.approx(1.5 + 1.2 + 0.3)
    assert "top" not in result["gaps"] and result["gaps"]["level"] == 2


@pytest.mark.parametrize("x, on_rim, expected", [(2.1, False, 0.0), (3.3, True, 1.0)])
def test_gap_success_needs_the_far_rim(x, on_rim, expected):
    """The detector itself: a robot put down inside the gap does not count, one on the far rim does."""
    cfg = blind_config(terrain={"rows": 3, "gap_width": [0.1, 1.2]})
    env, _, _ = make_tile_env(cfg, [("gaps", 2)], 2, command=(0, 0, 0), seconds=1.0, noise=False)
    z = (cfg.terrain.gap_depth if on_rim else 0.0) + STANDING_BASE_HEIGHT + 0.02
    rec = evaluate(env, Teleport(env, at=5, x=x, z=z))
    assert rec.summary()["success_rate"] == expected
    assert not rec.fell.any()


def test_plane_success_after_the_distance():
    cfg = blind_config()
    env, _, _ = make_tile_env(cfg, [("plane", 0), ("pyramid_stairs", 2)], 2, command=(0, 0, 0), seconds=1.0,
                              noise=False)
    rec = evaluate(env, Teleport(env, at=5, x=4.5, z=STANDING_BASE_HEIGHT + 0.02))
    # plane: 4.5 m from the start; pyramid: on the floor past the last riser (3.9 m)
    assert rec.success.all() and not rec.fell.any()
    assert rec.summary(rec.kinds == "plane")["mean_progress"] >= 4.4


def test_success_rules_of_the_default_terrain():
    t = load_preset("paper").terrain
    assert success_rule("pyramid_stairs", t, 1.0).distance == pytest.approx(3.9)
    assert success_rule("inverted_stairs", t, 0.0).distance == pytest.approx(3.9)
    assert success_rule("boxes", t, 0.5).distance == pytest.approx(17 * 0.45 / 2)
    gaps = success_rule("gaps", t, 1.0, min_base_height=0.3)
    assert gaps.distance == pytest.approx(1.5 + 0.6 + 0.3) and gaps.min_base_z == pytest.approx(0.8)
    plane = success_rule("plane", t, 0.0)
    assert plane.measure == "start" and plane.distance == pytest.approx(3.9)
    assert success_rule("plane", t, 0.0, plane_distance=2.0).distance == 2.0


def test_a_collapsing_controller_falls():
    cfg = blind_config()
    s = EvalSettings(terrains=("plane",), episodes=2, command=(0, 0, 0), seconds=2.0, noise=False,
                     curriculum_episodes=0, top_level=False)
    result = evaluate_policy(cfg, lambda n: (lambda obs: np.full((n, 12), 4.0, np.float32)), s)
    assert result["plane"]["fall_rate"] == 1.0 and result["fall_rate"] == 1.0
    assert result["plane"]["success_rate"] == 0.0
    assert result["plane"]["mean_episode_s"] < 1.0
    # every fall is put down to the terminations it met, and a fall is not a stall
    reasons = result["plane"]["fall_reasons"]
    assert reasons and set(reasons) <= set(TERMINATION_FUNCTIONS)
    assert max(reasons.values()) <= 1.0 and sum(reasons.values()) >= 1.0
    assert result["plane"]["stall_rate"] == 0.0


def test_checkpoint_through_inference_policy(tmp_path, capsys):
    run = train_tiny(tmp_path / "run", iterations=1, num_envs=4)
    s = EvalSettings(terrains=("plane", "pyramid_stairs"), episodes=2, seconds=0.5, curriculum_episodes=0.05,
                     curriculum_envs=4)
    result = evaluate_checkpoint(str(run), s)
    assert REQUIRED <= set(result) and {"plane", "pyramid_stairs"} <= set(result)
    assert result["checkpoint"]["iteration"] == 1 and result["checkpoint"]["preset"] == "flat-blind"
    assert result["plane"]["episodes"] == 2
    # the env came from the checkpoint's config: its 3-level grid, so the top level is 2
    assert result["plane"]["top_level"] == 2
    rc = main(["eval", "--checkpoint", str(run), "--terrain", "boxes", "--episodes", "1", "--seconds", "0.3",
               "--curriculum-episodes", "0"])
    out = capsys.readouterr().out
    assert rc == 0 and "Pyramid Stairs" in out and "Mean Reward" in out and "boxes" in out


def test_no_shipped_policy_is_a_clear_error(tmp_path, monkeypatch):
    import services.learner.serving.shipped as shipped

    monkeypatch.setattr(shipped, "POLICY_DIR", tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="no policy is shipped"):
        evaluate_checkpoint(None, EvalSettings(episodes=1))


class OffsetHeightEstimate:
    """The standing pose, with an m_hat `offset` m above the observed scan."""

    learns_height_scan = True

    def __init__(self, offset: float):
        self.offset, self.scan = offset, None

    def __call__(self, obs):
        self.scan = np.asarray(obs["height_scan"])
        return np.zeros((self.scan.shape[0], 12), np.float32)

    def height_scan_estimate(self):
        return self.scan + self.offset


def test_height_scan_rmse_is_the_reconstruction_error_against_the_observed_scan():
    cfg = blind_config()
    env, _, _ = make_tile_env(cfg, [("pyramid_stairs", 2)], 2, command=(0, 0, 0), seconds=0.5, noise=False)
    assert evaluate(env, OffsetHeightEstimate(0.1)).summary()["height_scan_rmse"] == pytest.approx(0.1, abs=1e-6)


def test_the_shipped_blind_estimator_reconstructs_the_plane():
    s = EvalSettings(terrains=("plane",), episodes=2, seconds=2.0, curriculum_episodes=0)
    result = evaluate_checkpoint("flat-blind", s, overrides=SMALL_BLIND)
    assert 0.0 < result["plane"]["height_scan_rmse"] < 0.02  # 0.003 m measured


def test_window_velocity_error_sees_the_mean_motion_not_the_instant():
    """A base slid forward along its heading at the commanded 0.5 m/s (qvel stays ~0): the per-step error is the
    whole command, the 1 s window error is ~0."""
    from prior_common.env import observations as O

    cfg = blind_config()
    env, _, _ = make_tile_env(cfg, [("plane", 0)], 2, command=(0.5, 0.0, 0.0), seconds=3.0, noise=False)

    def slide(obs):
        yaw = O.yaw_of(env.qpos[:, 3:7])
        qpos = env.qpos.copy()
        qpos[:, 0] += 0.5 * env.dt * np.cos(yaw)
        qpos[:, 1] += 0.5 * env.dt * np.sin(yaw)
        env.qpos[:] = qpos
        return np.zeros((env.num_envs, 12), np.float32)

    s = evaluate(env, slide).summary()
    assert s["mean_vel_error_1s"] < 0.05 and s["mean_vel_error"] > 0.3


def test_yaw_rate_bias_is_signed_and_bounded_by_the_error():
    """A robot that stands still under a left-turn command of 0.3 rad/s turns 0.3 rad/s too little: the
    bias reads −0.3 (signed), the unsigned error 0.3; a command of 0 reads no bias."""
    cfg = blind_config()
    stand = lambda obs: np.zeros((2, 12), np.float32)  # noqa: E731
    for wz in (0.3, -0.3, 0.0):
        env, _, _ = make_tile_env(cfg, [("plane", 0)], 2, command=(0.5, 0.0, wz), seconds=2.0, noise=False)
        s = evaluate(env, stand).summary()
        assert s["mean_yaw_rate_bias"] == pytest.approx(-wz, abs=0.03)
        assert s["mean_yaw_rate_error"] >= abs(s["mean_yaw_rate_bias"]) - 1e-9


def test_mean_level_comes_from_the_run_logs(curriculum_run, tmp_path, capsys):
    """`prior eval --run DIR`, --checkpoint DIR and a checkpoint file in DIR/checkpoints/ report Table IV's Mean Level
    from the run's logs (overall and per type); the probe is only under its own name; a shipped-style lone file
    has none."""
    import shutil

    run, _ = curriculum_run
    logged = training_mean_level(run)
    args = ["--terrain", "plane", "--episodes", "1", "--seconds", "0.3", "--no-top", "--json"]
    assert main(["eval", "--run", str(run), *args, "--curriculum-episodes", "0.02", "--curriculum-envs", "4"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["training_mean_level"] == pytest.approx(logged["mean_level"]) and logged["mean_level"] > 0
    assert result["training_level"]["iteration"] == 3 and result["training_level"]["window"] == 20
    assert result["plane"]["training_mean_level"] == pytest.approx(logged["per_type"]["plane"])
    assert result["training_level"]["per_type"] == pytest.approx(logged["per_type"])
    assert "curriculum_probe_level" in result["plane"] and "mean_level" not in result
    assert main(["eval", "--checkpoint", str(run / "checkpoints" / "model_000003.pt"), *args[:-1],
                 "--curriculum-episodes", "0"]) == 0
    out = capsys.readouterr().out
    assert f"Mean Level: {logged['mean_level']:.3f}, training logs of {run}" in out and "curriculum probe" not in out
    lone = tmp_path / "policy.pt"
    shutil.copy(run / "checkpoints" / "latest.pt", lone)
    assert main(["eval", "--checkpoint", str(lone), *args, "--curriculum-episodes", "0"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["training_mean_level"] is None and result["curriculum_probe_level"] is None


def test_report_is_strict_json_and_aligned_markdown():
    assert jsonable({"a": (np.float32(0.5), np.int64(2)), 3: [float("nan"), np.inf], "x": np.arange(2)}) == \
        {"a": [0.5, 2], "3": [None, None], "x": [0, 1]}
    table = markdown_table(["Terrain", "Success"], [["plane", 0.25], ["gaps", None]])
    assert table.splitlines() == ["| Terrain | Success |", "|---------|---------|", "| plane   | 0.250   |",
                                  "| gaps    | –       |"]


def test_the_package_names_resolve():
    for name in evaluation.__all__:
        getattr(evaluation, name)


def test_reward_by_outcome_splits_what_each_outcome_is_paid(capsys):
    """Half the envs stand, half collapse: the fallers' per-term pay carries the termination penalty, the
    standers' none, and each outcome's terms add up to its reward per step (only_positive is off)."""
    cfg = blind_config()
    s = EvalSettings(terrains=("plane",), episodes=4, command=(0.5, 0, 0), seconds=2.0, noise=False,
                     curriculum_episodes=0, top_level=False, by_outcome=True)

    def half_collapse(n):
        actions = np.zeros((n, 12), np.float32)
        actions[n // 2:] = 4.0
        return lambda obs: actions

    result = evaluate_policy(cfg, half_collapse, s)
    outcomes = result["plane"]["reward_by_outcome"]
    assert set(outcomes) == {"fell", "stalled"}  # nobody walked 3.9 m in 2 s
    assert outcomes["fell"]["episodes"] == 2 and outcomes["stalled"]["episodes"] == 2
    assert outcomes["fell"]["terms_per_step"]["termination"] < 0.0
    assert outcomes["stalled"]["terms_per_step"]["termination"] == 0.0
    for o in outcomes.values():
        assert sum(o["terms_per_step"].values()) == pytest.approx(o["reward_per_step"], rel=1e-5)  # the reward is float32
    assert outcomes["stalled"]["reward_per_step"] > outcomes["fell"]["reward_per_step"]

    rc = main(["eval", "--controller", "standing", "--preset", "flat-blind", *SMALL_ARGS, "--no-noise",
               "--terrain", "plane", "--episodes", "2", "--seconds", "1", "--curriculum-episodes", "0",
               "--no-top", "--by-outcome"])
    out = capsys.readouterr().out
    assert rc == 0 and "plane, level 1: reward per control step by outcome" in out
    assert "| stalled " in out and "track_lin_vel_xy" in out
