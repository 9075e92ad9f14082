"""A resumed in-process run continues its terrain curriculum: the checkpoint keeps each type's env levels."""

from __future__ import annotations

import numpy as np
import pytest

from prior_common.config import load_preset
from prior_common.config.presets import deep_merge
from tests.evaluation.helpers import CURRICULUM, TINY_LEARNER


def _runner(out, seed=0, stagger=False):
    from prior_common.env import LocomotionEnv
    from services.learner.envs.local_env import LocalVecEnv
    from services.learner.runner import LearnerRunner

    cfg = load_preset("flat-blind", deep_merge(CURRICULUM, {
        "env": {"num_envs": 8, "num_threads": 1}, "terrain": {"max_init_level": 0},
        "learner": dict(TINY_LEARNER, stagger_episodes=stagger), "seed": seed}))
    env = LocalVecEnv(LocomotionEnv(cfg))
    return LearnerRunner(env, cfg.learner, out_dir=out, config_json=cfg.model_dump_json(), print_progress=False)


@pytest.mark.parametrize("stagger", [False, True])
def test_a_resumed_run_puts_its_envs_back_at_their_saved_levels(tmp_path, stagger):
    first = _runner(tmp_path / "a")
    curriculum = first.env.env.curriculum
    curriculum.levels[:] = [2, 1, 2, 0, 1, 2, 2, 1]
    saved = curriculum.levels.copy()
    path = first.save(tmp_path / "ckpt.pt")
    first.close()

    resumed = _runner(tmp_path / "b", seed=1, stagger=stagger)  # max_init_level 0: every env would start at level 0
    env = resumed.env.env
    assert not env.curriculum.levels.any()
    resumed.load(path)
    assert env.curriculum.levels.tolist() == saved.tolist()
    assert env.terrain_levels() == first.env.terrain_levels()
    resumed.learn(1)  # the first rollout starts on the saved tiles
    resumed.close()
    if stagger:  # the curriculum judges none of the first episodes: an env whose first episode ended within the
        # rollout began its next one on the saved level too
        assert env.tile[:, 0].tolist() == saved.tolist()
        assert len(set(env.episode_length.tolist())) > 1
    else:
        unfinished = env.episode_length == resumed.cfg.num_steps_per_env  # no episode ended: never moved
        assert unfinished.any()
        assert env.tile[unfinished, 0].tolist() == saved[unfinished].tolist()


def test_saved_levels_of_another_env_count_are_drawn_per_type_and_bad_ones_refused(tmp_path):
    runner = _runner(tmp_path / "c")
    curriculum = runner.env.env.curriculum
    kinds = np.asarray(curriculum.grid.kinds)[curriculum.cols]
    assert curriculum.restore_levels({"boxes": [2, 2, 2, 2, 2], "gaps": [1]}) == int((kinds == "boxes").sum())
    assert set(curriculum.levels[kinds == "boxes"]) == {2} and not curriculum.levels[kinds != "boxes"].any()
    curriculum.restore_levels({"plane": [9]})  # past this 3-row grid's top: its top level
    assert set(curriculum.levels[kinds == "plane"]) == {2}
    for bad in ({"boxes": [-1]}, {"boxes": []}, {"boxes": [0.5]}, [1, 2]):
        with pytest.raises(ValueError, match="terrain levels"):
            curriculum.restore_levels(bad)
    runner.close()
