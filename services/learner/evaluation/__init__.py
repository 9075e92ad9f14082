"""Evaluation: the benchmark behind `prior eval`, training curves (`prior curves`), the paper's
ablation table (`prior ablate`) and the depth-resolution study (`prior study depth-res`).

- benchmark.py   per-terrain traversal success, falls, tracking and gait quality of a policy
- curves.py      mean reward and terrain level against iteration, from TensorBoard event files
- ablation.py    the variants of Table IV (staged as the paper, or from full): configs, training, evaluation, table
- depth_study.py throughput, bytes, analytic r_v and height-map reconstruction error per depth size
- cli.py         the `eval`, `curves`, `ablate` and `study` commands

Nothing heavy is imported with the package (`prior --help` imports cli.py); the names below load
benchmark.py on first use.
"""

from __future__ import annotations

_BENCHMARK_NAMES = ("EVAL_TERRAINS", "PAPER_TERRAINS", "EvalSettings", "EpisodeRecords", "evaluate",
                    "evaluate_checkpoint", "evaluate_policy", "make_tile_env", "standing_policy", "success_rule",
                    "format_report")

__all__ = list(_BENCHMARK_NAMES)


def __getattr__(name: str):
    if name in _BENCHMARK_NAMES:
        from . import benchmark

        return getattr(benchmark, name)
    raise AttributeError(name)
