"""`prior bench learner --breakdown`: the update's time by part, on a real runner."""

import pytest

from services.learner.update_profile import update_breakdown
from tests.learner.helpers import small_config


@pytest.mark.parametrize("use_depth", [True, False])
def test_breakdown_parts_account_for_the_measured_update(use_depth):
    cfg = small_config(use_depth=use_depth, num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2,
                       symmetry_coef=0.5)
    result = update_breakdown(cfg, num_envs=8)
    parts = result["parts_ms"]
    expected = {"storage_gather", "proprio_encoder", "gru", "estimator_decoders", "actor_head", "critic", "optimizer",
                "symmetry_loss", "other"} | ({"depth_encoder"} if use_depth else set())
    assert set(parts) == expected
    assert all(v > 0 for k, v in parts.items() if k not in ("other", "symmetry_loss"))
    assert sum(parts.values()) == pytest.approx(result["update_ms"], abs=0.5)  # "other" closes the sum
    assert result["mini_batches_per_update"] == 4 and result["update_samples_per_s"] > 0
