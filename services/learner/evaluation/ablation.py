"""The paper's ablation study (Table IV, Fig. 5): the variants trained with one seed and one budget.

Variants are built from the ablation presets' own overrides — each presets/<variant>.yaml minus its
`base:` (and `name:`) — merged over the chosen base preset, so `--preset cpu-small` gives the same
ablations on cpu-small. The full variant ("paper", PRIOR (ours)) is the base preset itself.

Staged layout (the paper's, the default): the architecture variants (no-height-est, no-depth, h2-1,
h1-6, no-landing-reward) are "PRIOR w/o reference gait" with their own change, compared with it;
no-ref-gait is compared with full PRIOR. `staged=False` (`--from-full`): every variant is full PRIOR
with its own change. h2-1 (one depth frame instead of two) is not in the paper; it sits beside no-depth.

Mean Level: each run's training-end level from its TensorBoard logs (curves.training_mean_level), as
the paper's column is the level reached in training.

Layout of the output folder:
    <out>/<variant>/          a run folder (checkpoints/, tensorboard/, config.json) per variant
    <out>/<variant>/eval.json the benchmark of its final checkpoint (reused when its iteration matches)
    <out>/table.md, table.json, curves.png

Resumable per variant: a variant whose checkpoints/latest.pt is at the budget is not trained again; one
with a partial checkpoint continues from it (LearnerRunner.load). A folder trained as another config
(the other layout, another base) is an error rather than resumed.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from prior_common.config import config_from_dict, load_preset
from prior_common.config.presets import PRESET_DIR, deep_merge
from prior_common.config.schema import PriorConfig

from .benchmark import EvalSettings, add_training_level, evaluate_checkpoint
from .report import jsonable, markdown_table
from .success import PAPER_TERRAINS

FULL = "paper"
NO_GAIT = "no-ref-gait"
VARIANTS = ("paper", "no-ref-gait", "no-height-est", "no-depth", "h2-1", "h1-6", "no-landing-reward")
LABELS = {
    "paper": "PRIOR (ours)",
    "no-ref-gait": "PRIOR w/o reference gait",
    "no-height-est": "PRIOR w/o m̂_t",
    "no-depth": "PRIOR w/o d_t^H2",
    "h2-1": "PRIOR with H2 = 1",
    "h1-6": "PRIOR with H1 = 6",
    "no-landing-reward": "PRIOR w/o landing state reward",
}


def built_on(variant: str, staged: bool = True) -> str | None:
    """The variant this one is built on and compared with; None for full PRIOR."""
    if variant == FULL:
        return None
    return NO_GAIT if staged and variant != NO_GAIT else FULL


def variant_overrides(variant: str) -> dict:
    """The keys an ablation preset sets itself (its YAML without `base` and `name`); {} for the full one."""
    if variant == FULL:
        return {}
    path = PRESET_DIR / f"{variant}.yaml"
    if not path.exists():
        raise ValueError(f"unknown variant {variant!r}; known: {', '.join(VARIANTS)}")
    data = yaml.safe_load(path.read_text()) or {}
    data.pop("base", None)
    data.pop("name", None)
    return data


def variant_config(variant: str, base: str = "paper", overrides: dict | None = None,
                   staged: bool = True) -> PriorConfig:
    """The base preset (plus `overrides`, e.g. env.num_envs or a smaller grid) with the own keys of the
    variants it is built on, then its own (staged: no-ref-gait's, then the variant's)."""
    chain = []
    v = variant
    while v != FULL:
        chain.insert(0, v)
        v = built_on(v, staged)
    data = load_preset(base, overrides).model_dump(mode="json")
    for v in chain:
        data = deep_merge(data, variant_overrides(v))
    data["name"] = "+".join(([] if base == FULL else [Path(base).stem]) + (chain or [FULL]))
    return config_from_dict(data, f"variant {variant} on {base}")


def _latest_iteration(run: Path) -> int:
    from services.learner.serving.checkpoint import LATEST, load_checkpoint

    path = run / "checkpoints" / LATEST
    if not path.is_file():
        return 0
    return int(load_checkpoint(path)["iteration"])


def train_variant(cfg: PriorConfig, run: Path, iterations: int, log: Callable[[str], None] = print,
                  num_threads: int | None = None, print_progress: bool = True) -> int:
    """Train in-process (LearnerRunner + LocalVecEnv, as `prior train`) up to `iterations` in total;
    resumes from run/checkpoints/latest.pt. Returns the final iteration."""
    from prior_common.env import LocomotionEnv
    from services.learner.serving.checkpoint import LATEST
    from services.learner.runner import LearnerRunner
    from services.learner.envs.local_env import LocalVecEnv

    trained_as = run / "config.json"
    if trained_as.is_file():
        name = json.loads(trained_as.read_text()).get("config", {}).get("name")
        if name != cfg.name:
            raise ValueError(f"{run} was trained as {name!r}, not {cfg.name!r} (another layout or base?): "
                             "use another --out")
    done = _latest_iteration(run)
    if done >= iterations:
        log(f"[ablate] {run.name}: finished ({done} iterations), skipped")
        return done
    env = LocalVecEnv(LocomotionEnv(cfg, num_threads=num_threads))
    runner = LearnerRunner(env, cfg.learner, out_dir=run, config_json=cfg.model_dump_json(),
                           print_progress=print_progress)
    try:
        if done:
            runner.load(run / "checkpoints" / LATEST)
            log(f"[ablate] {run.name}: resuming at iteration {runner.iteration}")
        else:
            log(f"[ablate] {run.name}: training {iterations} iterations")
        runner.learn(max(0, iterations - runner.iteration))
        return runner.iteration
    finally:
        runner.close()


def _last(curve):
    return None if curve is None else curve[1][-1]


def run_ablation(out: str | Path, budget_iterations: int, base: str = "paper", variants=VARIANTS,
                 staged: bool = True, overrides: dict | None = None, num_envs: int | None = None,
                 seed: int | None = None, eval_settings: EvalSettings | None = None, num_threads: int | None = None,
                 log: Callable[[str], None] = print, print_progress: bool = True) -> dict[str, Any]:
    """Train (or resume, or skip) every variant, evaluate each, write table.md, table.json, curves.png."""
    from .curves import LEVEL_WINDOW, plot_curves, run_curves

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    over = dict(overrides or {})
    if num_envs is not None:
        over = deep_merge(over, {"env": {"num_envs": int(num_envs)}})
    if seed is not None:
        over = deep_merge(over, {"seed": int(seed), "learner": {"seed": int(seed)}})
    settings = eval_settings or EvalSettings()
    if seed is not None:
        settings = replace(settings, seed=int(seed))
    rows: dict[str, Any] = {}
    for variant in variants:
        cfg = variant_config(variant, base, over, staged)
        run = out / variant
        iteration = train_variant(cfg, run, budget_iterations, log, num_threads, print_progress)
        eval_file = run / "eval.json"
        result = None
        if eval_file.is_file():
            cached = json.loads(eval_file.read_text())
            if cached.get("checkpoint", {}).get("iteration") == iteration and cached.get("eval_settings") == \
                    jsonable(vars(settings)):
                result = cached
                log(f"[ablate] {variant}: evaluation of iteration {iteration} reused")
        if result is None:
            log(f"[ablate] {variant}: evaluating iteration {iteration}")
            result = evaluate_checkpoint(str(run), settings, log=log)
            result["eval_settings"] = jsonable(vars(settings))
            eval_file.write_text(json.dumps(result, indent=2))
        add_training_level(result, run, until=iteration)  # from the logs as they are now, not the cached eval's
        curves = run_curves(run)
        rows[variant] = {
            "label": LABELS.get(variant, variant), "built_on": built_on(variant, staged), "iterations": iteration,
            "config": cfg.name,
            "mean_level": result["training_mean_level"],
            "mean_level_per_type": (result["training_level"] or {}).get("per_type"),
            **{k: result[k]["success_rate"] for k in PAPER_TERRAINS if k in result},
            "mean_reward": result["mean_reward"],
            "fall_rate": result["fall_rate"], "mean_vel_error": result["mean_vel_error"],
            "train_mean_reward": _last(curves["reward"]), "train_reward_tag": curves["reward_tag"],
            "curriculum_probe_level": result.get("curriculum_probe_level"),
            "eval": {k: result[k] for k in result if k not in ("settings",)},
        }
    table = {"base_preset": base, "layout": "staged" if staged else "from-full", "budget_iterations": budget_iterations,
             "level_window": LEVEL_WINDOW, "variants": rows, "eval_settings": jsonable(vars(settings))}
    (out / "table.json").write_text(json.dumps(jsonable(table), indent=2))
    (out / "table.md").write_text(format_table(table))
    plot_curves([out / v for v in variants], out / "curves.png", labels=[LABELS.get(v, v) for v in variants],
                title=f"ablation on {base} ({table['layout']}), {budget_iterations} iterations")
    return table


def format_table(table: dict) -> str:
    s = table["eval_settings"]
    header = ["Method", "Compared with", "Mean Level", "Pyramid Stairs", "Inverted Stairs", "Boxes", "Plane",
              "Mean Reward", "Fall rate", "Vel err (m/s)", "Train reward (last)"]
    compared = lambda r: LABELS.get(r["built_on"], r["built_on"]) if r["built_on"] else "–"  # noqa: E731
    rows = [[r["label"], compared(r), r["mean_level"], *(r.get(k) for k in PAPER_TERRAINS), r["mean_reward"],
             r["fall_rate"], r["mean_vel_error"], r["train_mean_reward"]] for r in table["variants"].values()]
    first = next(iter(table["variants"].values()))["eval"]
    level = next((first[k]["level"] for k in PAPER_TERRAINS if k in first), "?")
    layout = ("staged, as the paper: the architecture variants are PRIOR w/o reference gait with their own change"
              if table.get("layout") == "staged" else "from full: every variant is PRIOR with its own change")
    notes = (f"\n\nBase preset `{table['base_preset']}`, {table['budget_iterations']} iterations per variant, same seed; "
             f"{layout}. Mean Level: the curriculum level reached in training, mean of `terrain/level` over the last "
             f"(up to) {table.get('level_window')} logged iterations of each run. "
             f"Terrain columns: traversal success rate at level {level} (`prior eval` definition), "
             f"{s['episodes']} episodes per tile, command {tuple(s['command'])}, {s['seconds']} s, noise "
             f"{'on' if s['noise'] else 'off'}. Mean Reward: eval reward per "
             f"control step. Train reward: last TensorBoard value (mean episode return, or per step "
             f"when no episode had finished).\n")
    return "# Ablation (Table IV)\n\n" + markdown_table(header, rows) + notes
