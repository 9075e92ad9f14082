"""learner.update_threads: collection keeps num_threads, the update in turn takes update_threads
(default: num_threads), and with overlap the update keeps num_threads."""

from __future__ import annotations

import pytest
import torch

from services.learner.threads import torch_threads, update_threads
from tests.learner.helpers import small_config, small_runner


def test_the_update_runs_at_update_threads_and_collection_at_num_threads():
    before = torch.get_num_threads()
    runner = small_runner(num_envs=4, depth=False, num_threads=1, update_threads=2)
    seen = {"collect": set(), "update": set()}
    step, update = runner.env.step, runner.alg.update

    def recording_step(actions):
        seen["collect"].add(torch.get_num_threads())
        return step(actions)

    def recording_update():
        seen["update"].add(torch.get_num_threads())
        return update()

    runner.env.step, runner.alg.update = recording_step, recording_update
    try:
        runner.learn(2)
        assert seen == {"collect": {1}, "update": {2}}
        assert runner.iteration == 2 and torch.get_num_threads() == 1  # restored after every update
    finally:
        torch.set_num_threads(before)


def test_update_threads_default_to_num_threads_and_overlap_keeps_them():
    assert update_threads(small_config(update_threads=None)) is None  # unchanged: num_threads
    assert update_threads(small_config(update_threads=2)) == 2
    assert update_threads(small_config(update_threads=2, overlap=True)) is None  # the update runs beside collection


def test_torch_threads_restores_the_count_when_the_body_raises():
    before = torch.get_num_threads()
    target = 1 if before != 1 else 2
    with pytest.raises(RuntimeError, match="inside"):
        with torch_threads(target):
            assert torch.get_num_threads() == target
            raise RuntimeError("inside")
    assert torch.get_num_threads() == before
    with torch_threads(None):
        assert torch.get_num_threads() == before
