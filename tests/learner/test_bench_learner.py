"""`prior bench learner`: the hardware fields, and `--baseline REV` (a worktree of REV against this tree)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from services.learner import bench
from services.learner import precision as P
from services.learner.bench import SOURCE_ROOT, best_of, bench_learner, ratios, supported_argv

from .helpers import small_config


def test_bench_reports_the_cpu_and_what_auto_picks(monkeypatch):
    monkeypatch.setattr(P, "read_cpuinfo", lambda: "model name\t: AMD EPYC\nflags\t\t: sse2 avx avx2 fma\n\n")
    result = bench_learner(2, small_config(use_depth=False, num_steps_per_env=2, num_learning_epochs=1),
                           inference_steps=1)
    assert result["cpu_model"] == "AMD EPYC"
    assert result["cpu_flags"] == ["avx", "avx2", "fma"]
    assert result["precision_auto"] == "fp32"
    assert result["update_samples_per_s"] > 0 and result["update_samples_per_s_bf16"] > 0


def test_flags_the_baseline_lacks_are_dropped():
    argv = ["--envs", "8", "--inference-steps", "3", "--preset", "flat-blind", "--set", "a.b=1"]
    kept, dropped = supported_argv(argv, "usage: ... [--envs ENVS] [--preset PRESET] [--set KEY=VALUE]")
    assert kept == ["--envs", "8", "--preset", "flat-blind", "--set", "a.b=1"]
    assert dropped == ["--inference-steps"]


def test_best_of_keeps_the_fastest_run_and_ratios_are_current_over_baseline():
    runs = [{"update_samples_per_s": 90.0, "inference_steps_per_s_bf16": 5.0, "bytes_per_sample": 100.0, "envs": 8},
            {"update_samples_per_s": 100.0, "inference_steps_per_s_bf16": 4.0, "bytes_per_sample": 100.0, "envs": 8}]
    best = best_of(runs)
    assert best == {"update_samples_per_s": 100.0, "inference_steps_per_s_bf16": 5.0, "bytes_per_sample": 100.0,
                    "envs": 8}
    current = dict(best, update_samples_per_s=150.0, bytes_per_sample=50.0)
    assert ratios(best, current) == {"update_samples_per_s": 1.5, "inference_steps_per_s_bf16": 1.0,
                                     "bytes_per_sample": 0.5}


def test_the_worktree_is_removed_also_on_error():
    with pytest.raises(RuntimeError):
        with bench.worktree("HEAD") as tree:
            assert (tree / "services" / "learner").is_dir()
            raise RuntimeError("the bench failed")
    assert not tree.exists() and not tree.parent.exists()
    assert str(tree) not in bench.git("worktree", "list")


@pytest.mark.slow  # two benches in subprocesses, ≈ 25 s on 2 busy cores
def test_baseline_head_prints_both_sides_and_ratios():
    out = subprocess.run([sys.executable, "-m", "prior_cli", "bench", "learner", "--json", "--baseline", "HEAD",
                          "--envs", "4", "--inference-steps", "2", "--set", "learner.num_steps_per_env=2",
                          "--set", "learner.num_learning_epochs=1"],
                         cwd=SOURCE_ROOT, capture_output=True, text=True, check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert result["baseline"]["rev"] == "HEAD" and len(result["baseline"]["commit"]) == 40
    assert result["current"]["rev"] == "working tree"
    for side in ("baseline", "current"):
        assert result[side]["results"]["update_samples_per_s"] > 0
        assert result[side]["results"]["envs"] == 4
    for key in ("update_samples_per_s", "inference_steps_per_s", "update_samples_per_s_bf16",
                "inference_steps_per_s_bf16"):
        assert result["ratio"][key] > 0
    assert result["current"]["results"]["precision_auto"] in ("fp32", "bf16")


def test_a_distillation_preset_is_timed_as_ppo_and_says_so(capsys):
    """`perceptive` distils from a teacher checkpoint the bench does not need: its model's update is timed."""
    from prior_cli.main import main

    rc = main(["bench", "learner", "--preset", "perceptive", "--json", "--envs", "2", "--inference-steps", "1",
               "--set", "learner.num_steps_per_env=2", "--set", "learner.num_learning_epochs=1"])
    out, err = capsys.readouterr()
    result = json.loads(out.strip().splitlines()[-1])
    assert rc == 0 and result["algorithm"] == "ppo" and result["preset_algorithm"] == "distillation"
    assert result["use_depth"] is True and result["update_samples_per_s"] > 0
    assert "distillation -> ppo" in err


def test_a_baseline_comparison_of_a_distillation_preset_times_both_sides_as_ppo():
    from argparse import Namespace

    perceptive = Namespace(preset="perceptive", overrides=["learner.num_steps_per_env=2"])
    assert bench.comparison_overrides(perceptive) == ["learner.num_steps_per_env=2", "learner.algorithm=ppo"]
    assert bench.comparison_overrides(Namespace(preset="flat-blind", overrides=[])) == []
