"""`prior curves`: Fig. 5 from TensorBoard event files — of a tiny real training run (LearnerRunner), and
of events with the tag spellings without the leading slash; Table IV's Mean Level from a run's logs."""

from __future__ import annotations

import pytest

from prior_cli.main import main
from services.learner.evaluation.curves import plot_curves, run_curves, training_mean_level
from tests.evaluation.helpers import train_tiny


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("curves")
    return [train_tiny(base / name, iterations=2, num_envs=8) for name in ("a", "b")]


def test_curves_of_a_real_training_run(tiny_runs, tmp_path, capsys):
    c = run_curves(tiny_runs[0])
    assert c["level"] is not None and c["level"][0] == [1, 2]
    assert c["reward"] is not None and c["reward"][0][-1] == 2  # mean return, or per step before any episode ended
    assert c["tracking"] is not None and c["tracking"][0] == [1, 2] and min(c["tracking"][1]) >= 0.0
    out = tmp_path / "fig5.png"
    assert main(["curves", "--run", str(tiny_runs[0]), "--run", str(tiny_runs[1]), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000


def test_curves_read_both_tag_spellings(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "synthetic"
    w = SummaryWriter(log_dir=str(run / "tensorboard"))
    for it in range(1, 6):
        w.add_scalar("train/mean_reward", 2.0 * it, it)
        w.add_scalar("terrain/level", 0.5 * it, it)
    w.close()
    c = run_curves(run)
    assert c["reward_tag"] == "train/mean_reward" and c["reward"][1] == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert c["level_tag"] == "terrain/level" and c["level"][1][-1] == 2.5
    assert c["tracking"] is None  # not logged: the figure has no tracking panel
    assert plot_curves([run], tmp_path / "c.png").stat().st_size > 10_000


def test_missing_events_are_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no TensorBoard event files"):
        run_curves(tmp_path)


def test_training_mean_level_is_the_logged_level(curriculum_run):
    """Table IV's Mean Level from a real run's logs: the mean of what the runner logged for the last K iterations
    (all 3 here, K = 20), overall and per type; `last` and `until` move the window."""
    run, logs = curriculum_run
    mean = lambda key, its: sum(logs[i - 1][key] for i in its) / len(its)  # noqa: E731
    level = training_mean_level(run)
    assert (level["window"], level["iterations"], level["first_iteration"], level["iteration"]) == (20, 3, 1, 3)
    assert level["mean_level"] == pytest.approx(mean("terrain/level", [1, 2, 3]), rel=1e-6)
    assert level["mean_level"] > 0  # the envs started at levels 0-2
    assert set(level["per_type"]) == {"pyramid_stairs", "inverted_stairs", "boxes", "plane"}
    for kind, value in level["per_type"].items():
        assert value == pytest.approx(mean(f"terrain/level/{kind}", [1, 2, 3]), rel=1e-6)
    last = training_mean_level(run, last=2)
    assert last["first_iteration"] == 2 and last["mean_level"] == pytest.approx(mean("terrain/level", [2, 3]), rel=1e-6)
    early = training_mean_level(run, until=1)
    assert early["iteration"] == 1 and early["mean_level"] == pytest.approx(logs[0]["terrain/level"], rel=1e-6)


def test_curves_against_training_time_with_the_level_per_type(tmp_path):
    """--x hours: each point at the run's summed iteration times (perf/iteration_s), so a stop between two
    resumptions does not count; the per-type levels get their own panel."""
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "teacher"
    w = SummaryWriter(log_dir=str(run / "tensorboard"))
    for it in range(1, 6):
        w.add_scalar("perf/iteration_s", 36.0 * it, it)  # 0.01 h, 0.02 h, ...
        w.add_scalar("terrain/level", 0.5 * it, it)
        w.add_scalar("terrain/level/inverted_stairs", 0.1 * it, it)
        w.add_scalar("terrain/level/plane", 1.0 * it, it)
        w.add_scalar("train/mean_reward", float(it), it)
    w.close()
    c = run_curves(run)
    assert c["training_hours"] == pytest.approx({1: 0.01, 2: 0.03, 3: 0.06, 4: 0.10, 5: 0.15})
    assert set(c["levels_per_type"]) == {"inverted_stairs", "plane"}
    assert c["levels_per_type"]["plane"][1] == [1.0, 2.0, 3.0, 4.0, 5.0]
    out = tmp_path / "hours.png"
    assert main(["curves", "--run", str(run), "--x", "hours", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    untimed = tmp_path / "untimed"  # logs without iteration times cannot be drawn against time
    w = SummaryWriter(log_dir=str(untimed / "tensorboard"))
    w.add_scalar("terrain/level", 1.0, 1)
    w.close()
    with pytest.raises(ValueError, match="perf/iteration_s"):
        plot_curves([untimed], tmp_path / "u.png", x="hours")


def test_curves_with_more_tags_and_a_clear_error_for_an_unlogged_one(tmp_path):
    """--tag policy/kl: a panel of a logged scalar (here only one run logged it, the other has none there);
    a tag that no run logged names itself and what was logged."""
    from torch.utils.tensorboard import SummaryWriter

    runs = []
    for name, with_kl in (("a", True), ("b", False)):
        run = tmp_path / name
        w = SummaryWriter(log_dir=str(run / "tensorboard"))
        for it in range(1, 6):
            w.add_scalar("train/mean_reward", float(it), it)
            w.add_scalar("terrain/level", 0.0, it)
            if with_kl:
                w.add_scalar("policy/kl", 0.01 * it, it)
        w.close()
        runs.append(run)
    plain = plot_curves(runs, tmp_path / "plain.png")
    with_kl = plot_curves(runs, tmp_path / "kl.png", tags=["policy/kl"])
    from PIL import Image

    assert Image.open(with_kl).size[1] > Image.open(plain).size[1]  # one more panel
    with pytest.raises(ValueError, match=r"no run logged the tag\(s\) \['policy/entropy'\].*policy/kl"):
        plot_curves(runs, tmp_path / "x.png", tags=["policy/entropy"])
    assert main(["curves", "--run", str(runs[0]), "--tag", "policy/kl", "--out", str(tmp_path / "cli.png")]) == 0
