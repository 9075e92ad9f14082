"""`prior bench soak`, a one-minute smoke run: two tiny sim servers, one killed every 20 s and restarted,
the standalone router restarted once; the JSON object says what training lost."""

from __future__ import annotations

import pytest

from prior_cli.soak import run_soak

pytestmark = pytest.mark.slow  # a learner, a router, sim servers and a viewer for a minute and more


@pytest.fixture(scope="module")
def result():
    return run_soak(minutes=1.0, kill_every_s=20.0, workers=2, envs=4, save_interval=2,
                    learner_overrides=["learner.num_steps_per_env=8"], viewer=True)


def test_training_went_on_through_the_kills(result):
    assert "error" not in result, result
    assert result["iterations_completed"] > 0
    servers = result["servers"]
    assert servers["killed"] >= 2
    for event in servers["events"]:
        assert event["server"] in ("sim0", "sim1")
    assert servers["dropped_by_learner"] >= 1  # the learner noticed (its log says "dropping sim server ...")


def test_the_report_has_every_figure(result):
    steps = result["env_steps"]
    assert steps["attempted"] > 0
    if steps["collected"] is not None:  # from the learner's TensorBoard scalars
        assert 0 < steps["collected"] <= steps["attempted"] and steps["lost"] == steps["attempted"] - steps["collected"]
    assert result["checkpoints_written"] >= 1
    assert set(result["peak_rss_mb"]) == {"router", "learner", "sim0", "sim1", "viewer"}
    assert all(p["peak"] > 10 for p in result["peak_rss_mb"].values())
    assert result["peak_rss_mb"]["sim0"]["incarnations"] >= 2
    assert result["router_restart"] is not None and "training_resumed" in result["router_restart"]
    for name, e in result["exits"].items():  # every process was stopped at the end, none left behind
        assert e["exit_code"] is not None, name
