"""Small configs and a tiny real training run for the evaluation tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prior_common.config import load_preset

# flat-blind (no depth: cheap) on a 3-level grid, one MuJoCo thread
SMALL_BLIND = {"terrain": {"rows": 3}, "env": {"num_threads": 1}}
SMALL_ARGS = ["--set", "terrain.rows=3", "--set", "env.num_threads=1"]
TINY_LEARNER = {"num_steps_per_env": 8, "num_learning_epochs": 1, "num_mini_batches": 2, "device": "cpu",
                "num_threads": 1}


def blind_config(**extra):
    over = dict(SMALL_BLIND)
    over.update(extra)
    return load_preset("flat-blind", over)


# flat-blind on the paper's terrain curriculum, one column per type, envs starting at levels 0-2 (so the
# logged levels are not all 0); no depth, so a step stays cheap
CURRICULUM = {"env": {"curriculum": True},
              "terrain": {"rows": 3, "cols": 4, "max_init_level": 2, "max_boxes": 48,
                          "proportions": {"pyramid_stairs": 0.2, "inverted_stairs": 0.2, "boxes": 0.2, "plane": 0.1}}}


def train_tiny(out: Path, iterations: int = 2, num_envs: int = 8, overrides: dict | None = None,
               on_iteration=None) -> Path:
    """`iterations` PPO iterations of flat-blind (with `overrides`) with `num_envs` envs through LearnerRunner +
    LocalVecEnv; on_iteration(stats) as LearnerRunner's."""
    from prior_common.config.presets import deep_merge
    from prior_common.env import LocomotionEnv
    from services.learner.runner import LearnerRunner
    from services.learner.envs.local_env import LocalVecEnv

    cfg = load_preset("flat-blind", deep_merge({"env": {"num_envs": num_envs, "num_threads": 1}, "terrain": {"rows": 3},
                                                "learner": TINY_LEARNER}, overrides or {}))
    env = LocalVecEnv(LocomotionEnv(cfg))
    runner = LearnerRunner(env, cfg.learner, out_dir=out, config_json=cfg.model_dump_json(), print_progress=False,
                           on_iteration=on_iteration)
    runner.learn(iterations)
    runner.close()
    return out


class Teleport:
    """A scripted controller: the PD standing pose, and at control step `at` every base is moved to (x, 0, z)
    (z above the world floor) at rest."""

    def __init__(self, env, at: int, x: float, z: float):
        self.env, self.at, self.x, self.z, self.calls = env, at, x, z, 0

    def __call__(self, obs):
        env = self.env
        if self.calls == self.at:
            env.qpos[:, 0] = self.x
            env.qpos[:, 1] = 0.0
            env.qpos[:, 2] = self.z
            env.qpos[:, 3:7] = (1.0, 0.0, 0.0, 0.0)
            env.qvel[:] = 0.0
            env.batch.forward()
            env.prev_foot_pos[:] = env._foot_positions()
        self.calls += 1
        return np.zeros((env.num_envs, 12), dtype=np.float32)
