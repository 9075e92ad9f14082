"""A tiny real training run on the terrain curriculum, shared by the tests that read its logged levels."""

from __future__ import annotations

import pytest

from tests.evaluation.helpers import CURRICULUM, train_tiny


@pytest.fixture(scope="session")
def curriculum_run(tmp_path_factory):
    """(run folder, the env logs LearnerRunner reported per iteration) of 3 iterations × 8 envs."""
    logs = []
    run = train_tiny(tmp_path_factory.mktemp("curriculum") / "run", iterations=3, num_envs=8, overrides=CURRICULUM,
                     on_iteration=lambda stats: logs.append(dict(stats["env_log"])))
    return run, logs
