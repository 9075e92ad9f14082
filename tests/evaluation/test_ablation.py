"""`prior ablate`: each variant differs from the one it is built on (staged: no-ref-gait; from full: PRIOR)
exactly in what its name says; a tiny end-to-end run writes the table, takes the Mean Level from each run's
logs and resumes per variant."""

from __future__ import annotations

import json

import pytest

from prior_cli.main import main
from prior_common.config import load_preset
from prior_common.config.schema import GAIT_TERMS, LANDING_TERMS
from services.learner.evaluation.ablation import VARIANTS, built_on, variant_config, variant_overrides
from services.learner.evaluation.curves import training_mean_level

EXPECTED = {
    "no-ref-gait": {f"rewards.terms.{t}.weight" for t in GAIT_TERMS},
    "no-landing-reward": {f"rewards.terms.{t}.weight" for t in LANDING_TERMS},
    "no-height-est": {"learner.use_height_estimation"},
    "no-depth": {"learner.use_depth", "sensors.depth.enabled"},
    "h2-1": {"learner.depth_history_length"},
    "h1-6": {"learner.proprio_history_length"},
}
CHANGED = {"learner.proprio_history_length": (10, 6), "learner.depth_history_length": (2, 1)}


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def differing(a, b) -> dict:
    fa, fb = flatten(a.model_dump(mode="json")), flatten(b.model_dump(mode="json"))
    return {k: (fa.get(k), fb.get(k)) for k in set(fa) | set(fb) if fa.get(k) != fb.get(k) and k != "name"}


@pytest.mark.parametrize("staged", [True, False])
@pytest.mark.parametrize("base", ["paper", "cpu-small"])
def test_variants_differ_only_in_their_names(base, staged):
    full = variant_config("paper", base, staged=staged)
    assert not differing(full, load_preset(base))
    assert set(VARIANTS) == {"paper", *EXPECTED}
    for variant, keys in EXPECTED.items():
        on = built_on(variant, staged)
        assert on == ("no-ref-gait" if staged and variant != "no-ref-gait" else "paper")
        diff = differing(variant_config(on, base, staged=staged), variant_config(variant, base, staged=staged))
        assert set(diff) == keys, variant
        for key, (was, now) in diff.items():
            if key.endswith(".weight"):
                assert was != 0 and now == 0.0
            elif key in CHANGED:
                assert (was, now) == CHANGED[key]
            else:
                assert was is True and now is False
        if staged and variant != "no-ref-gait":  # composed: no-ref-gait's keys and its own, over PRIOR
            assert set(differing(full, variant_config(variant, base))) == keys | EXPECTED["no-ref-gait"]


def test_paper_variants_are_the_presets():
    """From full, a variant on `paper` is its preset; staged, it is that preset with no-ref-gait's own keys."""
    for variant in VARIANTS:
        assert not differing(variant_config(variant, "paper", staged=False), load_preset(variant)), variant
    assert not differing(variant_config("h2-1", "paper"), load_preset("h2-1", variant_overrides("no-ref-gait")))
    assert variant_config("h2-1", "paper").name == "no-ref-gait+h2-1"
    assert variant_config("h2-1", "cpu-small", staged=False).name == "cpu-small+h2-1"


def test_base_overrides_stay_under_the_variant():
    cfg = variant_config("no-depth", "cpu-small", {"env": {"num_envs": 8}, "sensors": {"depth": {"enabled": True}}})
    assert cfg.env.num_envs == 8 and cfg.sensors.depth.enabled is False and cfg.name == "cpu-small+no-ref-gait+no-depth"


TINY = ["--preset", "cpu-small", "--envs", "4", "--quiet", "--set", "terrain.rows=2", "--set", "terrain.cols=4",
        "--set", "env.num_threads=1", "--set", "learner.num_steps_per_env=4", "--set", "learner.num_learning_epochs=1",
        "--set", "learner.num_mini_batches=1", "--set", "learner.device=cpu", "--set", "learner.num_threads=1",
        "--eval-episodes", "1", "--eval-seconds", "0.4", "--eval-terrain", "plane,pyramid_stairs"]


@pytest.fixture(scope="module")
def ablated(tmp_path_factory):
    """`prior ablate` with its defaults (staged, every variant), 1 iteration each."""
    out = tmp_path_factory.mktemp("ablate") / "staged"
    assert main(["ablate", "--budget-iterations", "1", "--out", str(out), *TINY]) == 0
    return out


def test_ablate_end_to_end(ablated):
    table = json.loads((ablated / "table.json").read_text())
    assert table["layout"] == "staged" and list(table["variants"]) == list(VARIANTS)
    for variant, row in table["variants"].items():
        assert row["iterations"] == 1 and (ablated / variant / "checkpoints" / "latest.pt").is_file()
        assert row["built_on"] == built_on(variant) and row["config"] == variant_config(variant, "cpu-small").name
        logged = training_mean_level(ablated / variant)
        assert row["mean_level"] == pytest.approx(logged["mean_level"]) and logged["iteration"] == 1
        assert row["mean_level_per_type"] == pytest.approx(logged["per_type"])
        assert {"pyramid_stairs", "plane", "mean_reward"} <= set(row) and row["curriculum_probe_level"] is None
    trained = json.loads((ablated / "h2-1" / "config.json").read_text())["config"]
    assert trained["learner"]["depth_history_length"] == 1 and trained["rewards"]["terms"]["gait_pos"]["weight"] == 0
    md = (ablated / "table.md").read_text()
    assert "Mean Level" in md and "Compared with" in md and "PRIOR with H2 = 1" in md and "staged" in md
    assert (ablated / "curves.png").stat().st_size > 10_000


def test_ablate_resumes_and_keeps_layouts_apart(ablated, tmp_path, capsys):
    assert main(["ablate", "--budget-iterations", "1", "--out", str(ablated), *TINY]) == 0
    log = capsys.readouterr().err
    assert log.count("skipped") == len(VARIANTS) and log.count("reused") == len(VARIANTS)
    # the other layout's h2-1 is another config: not resumed over the staged one
    assert main(["ablate", "--budget-iterations", "1", "--from-full", "--variants", "h2-1", "--out", str(ablated),
                 *TINY]) == 2
    assert "was trained as 'cpu-small+no-ref-gait+h2-1'" in capsys.readouterr().err
    out = tmp_path / "from-full"
    assert main(["ablate", "--budget-iterations", "1", "--from-full", "--variants", "h2-1", "--out", str(out),
                 *TINY]) == 0
    row = json.loads((out / "table.json").read_text())["variants"]["h2-1"]
    assert row["built_on"] == "paper" and row["config"] == "cpu-small+h2-1"
    assert main(["ablate", "--budget-iterations", "2", "--from-full", "--variants", "h2-1", "--out", str(out),
                 *TINY]) == 0
    assert "h2-1: resuming at iteration 1" in capsys.readouterr().err
    row = json.loads((out / "table.json").read_text())["variants"]["h2-1"]
    assert row["iterations"] == 2 and json.loads((out / "h2-1" / "eval.json").read_text())["checkpoint"]["iteration"] == 2
    assert row["mean_level"] == pytest.approx(training_mean_level(out / "h2-1")["mean_level"])
