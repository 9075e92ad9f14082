"""Evaluation: the benchmark behind `prior eval`, training curves (`prior curves`), the paper's
ablation table (`prior ablate`) and the depth-resolution study (`prior study depth-res`).

- benchmark.py   per-terrain traversal success, falls, tracking and gait quality of a policy, from:
  - tile_env.py  the policy's own env with every env pinned on one (terrain type, level) tile
  - success.py   the success rule: the far region of each tile
  - rollout.py   the episode loop and the metrics it sums
  - report.py    strict JSON and the markdown report
- curves.py      mean reward and terrain level against iteration, from TensorBoard event files
- ablation.py    the variants of Table IV (staged as the paper, or from full): configs, training, evaluation, table
- depth_study.py throughput, bytes, analytic r_v and height-map reconstruction error per depth size
- cli.py         the `eval`, `curves`, `ablate` and `study` commands

Nothing heavy is imported with the package (`prior --help` imports cli.py); the names below load
their module on first use.
"""

from __future__ import annotations

import importlib

_NAMES = {
    "EVAL_TERRAINS": "success", "PAPER_TERRAINS": "success", "success_rule": "success",
    "make_tile_env": "tile_env",
    "EpisodeRecords": "rollout", "evaluate": "rollout", "standing_policy": "rollout",
    "format_report": "report",
    "EvalSettings": "benchmark", "evaluate_checkpoint": "benchmark", "evaluate_policy": "benchmark",
}

__all__ = list(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(name)
