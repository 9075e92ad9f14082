"""`prior ship`: a run's checkpoint becomes a named policy (weights without the optimiser, the
curves PNG with the shipped iteration marked, the record) that loads by path like a shipped one."""

from __future__ import annotations

import json

import pytest
import torch

from prior_cli.main import main
from prior_common.config import load_preset
from services.learner.serving.shipped import load_policy
from tests.evaluation.helpers import TINY_LEARNER


@pytest.fixture(scope="module")
def run_with_two_checkpoints(tmp_path_factory):
    from prior_common.env import LocomotionEnv
    from services.learner.runner import LearnerRunner
    from services.learner.envs.local_env import LocalVecEnv

    out = tmp_path_factory.mktemp("ship") / "run"
    cfg = load_preset("flat-blind", {"env": {"num_envs": 8, "num_threads": 1}, "terrain": {"rows": 3},
                                     "learner": {**TINY_LEARNER, "symmetric_inference": False}})
    runner = LearnerRunner(LocalVecEnv(LocomotionEnv(cfg)), cfg.learner, out_dir=out,
                           config_json=cfg.model_dump_json(), print_progress=False)
    runner.learn(1)  # a run saves at its last iteration: model_000001.pt, then model_000002.pt = latest
    runner.learn(1)
    runner.close()
    return out


def test_ship_an_earlier_checkpoint_of_a_run(run_with_two_checkpoints, tmp_path):
    run = run_with_two_checkpoints
    into = tmp_path / "policies"
    assert main(["ship", "--run", str(run), "--checkpoint", str(run / "checkpoints" / "model_000001.pt"),
                 "--name", "tiny", "--command", "prior train --preset flat-blind --out run", "--commit", "abc1234",
                 "--mark", "1=a stage", "--into", str(into)]) == 0
    ckpt = torch.load(into / "tiny.pt", weights_only=True)
    assert ckpt["iteration"] == 1 and "optimizer_state_dict" not in ckpt
    record = json.loads((into / "tiny.json").read_text())
    assert record["iteration"] == 1 and record["source"] == "model_000001.pt" and record["commit"] == "abc1234"
    assert (into / "tiny.png").stat().st_size > 10_000
    assert load_policy(str(into / "tiny.pt")).iteration == 1


def test_ship_defaults_to_the_latest_and_names_a_missing_checkpoint(run_with_two_checkpoints, tmp_path, capsys):
    run = run_with_two_checkpoints
    assert main(["ship", "--run", str(run), "--name", "tiny", "--command", "c", "--into", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "tiny.json").read_text())["iteration"] == 2
    assert main(["ship", "--run", str(run), "--checkpoint", str(run / "checkpoints" / "model_009999.pt"),
                 "--name", "other", "--command", "c", "--into", str(tmp_path)]) == 2
    assert "prior ship: error: no checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "other.pt").exists()
    assert main(["ship", "--run", str(run), "--name", "other", "--command", "c", "--mark", "x=1",
                 "--into", str(tmp_path)]) == 2
    assert "--mark expects ITERATION=TEXT" in capsys.readouterr().err
    assert not (tmp_path / "other.pt").exists()


def test_ship_the_weight_average_of_checkpoints(run_with_two_checkpoints, tmp_path, capsys):
    run = run_with_two_checkpoints
    first, second = (torch.load(run / "checkpoints" / f"model_00000{i}.pt", weights_only=True) for i in (1, 2))
    assert main(["ship", "--run", str(run), "--checkpoint", str(run / "checkpoints" / "model_000001.pt"),
                 str(run / "checkpoints" / "model_000002.pt"), "--name", "mean", "--command", "c",
                 "--into", str(tmp_path)]) == 0
    shipped = torch.load(tmp_path / "mean.pt", weights_only=True)
    assert shipped["iteration"] == 2 and shipped["averaged_from"] == "1,2" and "optimizer_state_dict" not in shipped
    moved = 0
    for part in ("actor_state_dict", "critic_state_dict"):
        for name, value in shipped[part].items():
            a, b = first[part][name], second[part][name]
            if value.is_floating_point():
                torch.testing.assert_close(value, (a + b) / 2)
                moved += int(not torch.equal(a, b))
    assert moved > 0  # one PPO iteration apart, the weights differ: the mean is neither checkpoint
    assert not load_policy(str(tmp_path / "mean.pt")).symmetric_inference
    assert main(["ship", "--run", str(run), "--name", "sym", "--command", "c", "--symmetric-inference",
                 "--into", str(tmp_path)]) == 0
    sym = torch.load(tmp_path / "sym.pt", weights_only=True)
    assert json.loads(sym["config"])["learner"]["symmetric_inference"] is True
    assert json.loads(sym["learner_config"])["symmetric_inference"] is True
    assert load_policy(str(tmp_path / "sym.pt")).symmetric_inference
    assert json.loads((tmp_path / "sym.json").read_text())["symmetric_inference"] is True
    record = json.loads((tmp_path / "mean.json").read_text())
    assert record["averaged_from"] == [1, 2] and record["source"] == "model_000001.pt,model_000002.pt"
    assert load_policy(str(tmp_path / "mean.pt")).iteration == 2

    other = tmp_path / "other_run.pt"  # a checkpoint of a differently shaped learner is refused by name
    changed = dict(first, learner_config=first["learner_config"].replace("}", ', "x": 1}', 1))
    torch.save(changed, other)
    assert main(["ship", "--run", str(run), "--checkpoint", str(run / "checkpoints" / "model_000001.pt"), str(other),
                 "--name", "bad", "--command", "c", "--into", str(tmp_path)]) == 2
    assert "differ in learner_config" in capsys.readouterr().err
    assert not (tmp_path / "bad.pt").exists()
