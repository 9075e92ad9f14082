"""`prior ablate`: the variants differ from the full config exactly in what their names say; a tiny
end-to-end run writes the table and curves and resumes per variant."""

from __future__ import annotations

import json

import pytest

from prior_cli.main import main
from prior_common.config import load_preset
from prior_common.config.schema import GAIT_TERMS, LANDING_TERMS
from services.learner.evaluation.ablation import VARIANTS, variant_config

EXPECTED = {
    "no-ref-gait": {f"rewards.terms.{t}.weight" for t in GAIT_TERMS},
    "no-landing-reward": {f"rewards.terms.{t}.weight" for t in LANDING_TERMS},
    "no-height-est": {"learner.use_height_estimation"},
    "no-depth": {"learner.use_depth", "sensors.depth.enabled"},
    "h1-6": {"learner.proprio_history_length"},
}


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


@pytest.mark.parametrize("base", ["paper", "cpu-small"])
def test_variants_differ_only_in_their_names(base):
    full = variant_config("paper", base)
    assert not differing(full, load_preset(base))
    assert set(VARIANTS) == {"paper", *EXPECTED}
    for variant, keys in EXPECTED.items():
        diff = differing(full, variant_config(variant, base))
        assert set(diff) == keys, variant
        for key, (was, now) in diff.items():
            if key.endswith(".weight"):
                assert was != 0 and now == 0.0
            elif key == "learner.proprio_history_length":
                assert (was, now) == (10, 6)
            else:
                assert was is True and now is False


def test_paper_variants_are_the_presets():
    for variant in VARIANTS:
        assert not differing(variant_config(variant, "paper"), load_preset(variant)), variant


def test_base_overrides_stay_under_the_variant():
    cfg = variant_config("no-depth", "cpu-small", {"env": {"num_envs": 8}, "sensors": {"depth": {"enabled": True}}})
    assert cfg.env.num_envs == 8 and cfg.sensors.depth.enabled is False and cfg.name == "cpu-small+no-depth"


TINY = ["--preset", "cpu-small", "--envs", "4", "--quiet", "--set", "terrain.rows=2", "--set", "terrain.cols=4",
        "--set", "env.num_threads=1", "--set", "learner.num_steps_per_env=4", "--set", "learner.num_learning_epochs=1",
        "--set", "learner.num_mini_batches=1", "--set", "learner.device=cpu", "--set", "learner.num_threads=1",
        "--eval-episodes", "1", "--eval-seconds", "0.4", "--eval-terrain", "plane,pyramid_stairs",
        "--eval-curriculum-episodes", "0.04", "--eval-curriculum-envs", "4"]


def test_ablate_end_to_end_and_resume(tmp_path, capsys):
    out = tmp_path / "ablate"
    assert main(["ablate", "--budget-iterations", "1", "--out", str(out), *TINY]) == 0
    table = json.loads((out / "table.json").read_text())
    assert list(table["variants"]) == list(VARIANTS)
    for variant, row in table["variants"].items():
        assert row["iterations"] == 1 and (out / variant / "checkpoints" / "latest.pt").is_file()
        assert {"mean_level", "pyramid_stairs", "plane", "mean_reward"} <= set(row)
    md = (out / "table.md").read_text()
    assert "Mean Level" in md and "PRIOR w/o landing state reward" in md
    assert (out / "curves.png").stat().st_size > 10_000
    capsys.readouterr()

    # finished variants are skipped (and their evaluations reused); a larger budget resumes from latest.pt
    assert main(["ablate", "--budget-iterations", "1", "--out", str(out), *TINY]) == 0
    log = capsys.readouterr().err
    assert log.count("skipped") == 6 and log.count("reused") == 6
    assert main(["ablate", "--budget-iterations", "2", "--variants", "h1-6", "--out", str(out), *TINY]) == 0
    log = capsys.readouterr().err
    assert "h1-6: resuming at iteration 1" in log
    assert json.loads((out / "h1-6" / "eval.json").read_text())["checkpoint"]["iteration"] == 2
