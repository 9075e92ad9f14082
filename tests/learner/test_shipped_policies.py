"""The policies shipped inside the package: they load safely by name, their config is the preset
they claim, and they run an evaluation episode."""

from __future__ import annotations

import json

import pytest

from prior_common.config import config_from_dict, load_preset
from services.learner.serving.checkpoint import load_checkpoint
from services.learner.evaluation.benchmark import EvalSettings, evaluate_checkpoint
from services.learner.serving.shipped import POLICY_DIR, load_policy, resolve_checkpoint, shipped_policies

SHIPPED = shipped_policies()


def test_flat_blind_is_shipped_with_its_training_record():
    assert "flat-blind" in SHIPPED
    assert (POLICY_DIR / "flat-blind.json").is_file() and (POLICY_DIR / "flat-blind.png").is_file()
    record = json.loads((POLICY_DIR / "flat-blind.json").read_text())
    assert record["command"].startswith("prior train") and len(record["commit"]) >= 7


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_config_matches_its_preset(name):
    """Loaded through today's schema, the config it was trained with is its preset's. (A field added
    after shipping takes its default, which must be the behaviour the policy was trained with.)"""
    ckpt = load_checkpoint(resolve_checkpoint(name))  # weights_only=True inside
    config = config_from_dict(json.loads(ckpt["config"]), f"shipped {name}").model_dump()
    preset = load_preset(name).model_dump()
    # precision is the hardware's choice (auto), not the preset's: a run records what it resolved to, or auto
    assert config["learner"].pop("precision") in ("fp32", "bf16", "auto") and preset["learner"].pop("precision") == "auto"
    assert config == preset


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_runs_an_eval_episode(name):
    policy = load_policy(name)
    assert policy.iteration > 0
    result = evaluate_checkpoint(name, EvalSettings(terrains=("plane",), episodes=1, seconds=1.0, top_level=False,
                                                    curriculum_episodes=0, num_threads=1))
    assert 0.0 <= result["plane"]["success_rate"] <= 1.0
    assert result["mean_vel_error"] >= 0.0


def test_training_from_a_shipped_policy_keeps_it_walking_through_the_first_update():
    """`prior learner --checkpoint flat-blind` / `prior train --init`: the fresh optimiser starts at the
    checkpoint's learning rate, not the config's 1e-3 (which moved the policy by a KL of 11.8 in one update)."""
    from prior_common.config import load_preset
    from prior_common.env import LocomotionEnv
    from services.learner.envs.local_env import LocalVecEnv
    from services.learner.runner import LearnerRunner

    cfg = load_preset("flat-blind", {"env": {"num_envs": 16}, "learner": {"num_threads": 1}})
    runner = LearnerRunner(LocalVecEnv(LocomotionEnv(cfg, num_envs=16, num_threads=1)), cfg.learner,
                           print_progress=False)
    ckpt = load_checkpoint(resolve_checkpoint("flat-blind"))
    runner.load_weights("flat-blind", ckpt=ckpt)
    assert runner.alg.learning_rate == pytest.approx(min(cfg.learner.learning_rate, ckpt["learning_rate"]))
    _, stats = runner._iteration(runner._obs)
    # the first update of a fresh Adam at the checkpoint's rate: KL 0.13-0.14 for the shipped flat-blind (16 or 64
    # envs); at the config's 1e-3 it was 1.5 (this policy) and 11.8 (the one shipped before)
    assert stats["losses"]["kl"] < 0.3
    runner.close()
