"""`prior bench time-to-walk`: the training clock, the walking bar, and a short real run."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from services.learner.bench import SOURCE_ROOT
from services.learner.evaluation.time_to_walk import TrainingClock, held


def test_the_clock_leaves_the_pauses_out():
    clock = TrainingClock(start=100.0, pauses=[(110.0, 130.0), (150.0, 155.0)])
    assert clock.at(105.0) == 5.0
    assert clock.at(120.0) == 10.0  # inside the first pause: stands at its start
    assert clock.at(140.0) == 20.0
    assert clock.at(200.0) == 75.0
    assert clock.paused_s == 25.0


def test_the_walking_bar():
    assert held(0.05, 0.1) and held(0.0, 0.07)
    assert not held(0.06, 0.05) and not held(0.0, 0.11) and not held(0.0, None)


@pytest.mark.slow  # a real `prior train` for a minute of training, plus two or three evaluations
def test_a_short_run_evaluates_and_reports(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "prior_cli", "bench", "time-to-walk", "--json", "--minutes", "1",
                           "--eval-every-min", "0.25", "--envs", "4", "--eval-episodes", "2",
                           "--set", "learner.save_interval=1", "--set", "learner.num_steps_per_env=4",
                           "--out", str(out)], cwd=SOURCE_ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("minutes_budget", "time_to_walk_min", "iteration_at_walk", "evaluations", "cpu_model", "envs",
                "preset", "cpu_sharing", "paused_min", "training_min"):
        assert key in result, key
    assert result["preset"] == "flat-blind" and result["envs"] == 4 and result["minutes_budget"] == 1.0
    assert result["evaluations"], proc.stderr[-3000:]
    for entry in result["evaluations"]:
        assert set(entry) >= {"wall_min", "iteration", "fall_rate", "vel_error", "held", "checkpoint_min"}
        assert entry["iteration"] >= 1 and entry["checkpoint_min"] <= entry["wall_min"] <= 1.0 + 0.1
    assert result["paused_min"] > 0 and result["training_min"] >= 0.99
    assert result["time_to_walk_min"] is None or result["iteration_at_walk"] >= 1
    assert "[time-to-walk]" in proc.stderr
    assert (out / "train.log").read_text().count("[learner] it") >= 1
