"""The benchmark's output: strict JSON values, and the plain report (Table IV's columns plus the extra
ones, then a per-terrain, per-level table) as markdown."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .success import EVAL_TERRAINS, PAPER_TERRAINS


def jsonable(value):
    """NaN/inf → None, numpy scalars → Python, tuples → lists (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    return value


def _f(value, digits=3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [list(header)] + [[_f(c) if not isinstance(c, str) else c for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in cells[1:]])


PAPER_HEADER = ["Mean Level", "Pyramid Stairs", "Inverted Stairs", "Boxes", "Plane", "Mean Reward"]
EXTRA_HEADER = ["Gaps", "Fall rate", "Vel err (m/s)", "Joint RMSE (rad)", "Slip (m/s)", "Clearance (m)", "CoT",
                "Action rate", "Curriculum probe level"]


def paper_row(result: dict) -> list:
    """Table IV's columns (Mean Level from the training logs, success rates at the fixed level) and the extra
    ones, for one result."""
    o = result.get("overall", {})
    succ = lambda k: result[k]["success_rate"] if k in result else None  # noqa: E731
    return [result.get("training_mean_level"), *(succ(k) for k in PAPER_TERRAINS), result.get("mean_reward"),
            succ("gaps"), result.get("fall_rate"), result.get("mean_vel_error"), o.get("joint_rmse"), o.get("foot_slip"),
            o.get("foot_clearance"), o.get("cost_of_transport"), o.get("action_smoothness"),
            result.get("curriculum_probe_level")]


def _levels(entry: dict) -> list[tuple[int, dict]]:
    """(level, summary) of one terrain type's entry: the fixed level, and the top level when evaluated."""
    return [(entry["level"], entry)] + ([(entry["top_level"], entry["top"])] if "top" in entry else [])


def outcome_table(by_outcome: dict, terms: int = 8) -> str:
    """Outcomes as rows; the `terms` reward terms whose per-step values differ most between them as columns."""
    names = sorted({t for o in by_outcome.values() for t in o["terms_per_step"]})
    value = lambda o, t: by_outcome[o]["terms_per_step"].get(t, 0.0)  # noqa: E731
    spread = {t: max(value(o, t) for o in by_outcome) - min(value(o, t) for o in by_outcome) for t in names}
    if len(by_outcome) == 1:
        spread = {t: abs(value(next(iter(by_outcome)), t)) for t in names}
    shown = sorted(names, key=lambda t: -spread[t])[:terms]
    rows = [[o, str(v["episodes"]), f"{v['reward_per_step']:+.4f}", *(f"{value(o, t):+.4f}" for t in shown)]
            for o, v in by_outcome.items()]
    return markdown_table(["Outcome", "Episodes", "Reward/step", *shown], rows)


def format_report(result: dict) -> str:
    s = result.get("settings", {})
    lines = []
    ck = result.get("checkpoint")
    if ck:
        lines.append(f"checkpoint {ck['path']} (iteration {ck['iteration']}, preset {ck['preset']})")
    lines.append(f"command {tuple(s.get('command', ()))}, {s.get('seconds')} s episodes, {s.get('episodes')} per tile, "
                 f"levels {s.get('levels')}, noise {'on' if s.get('noise') else 'off'}, seed {s.get('seed')}")
    lines.append("")
    lines.append(markdown_table(PAPER_HEADER + EXTRA_HEADER, [paper_row(result)]))
    lines.append("")
    header = ["Terrain", "Level", "Success", "Falls", "Fall reasons", "Stalls", "Reward/step", "Vel err", "Vel err 1 s",
              "Progress (m)", "Joint RMSE", "Slip", "Clearance", "CoT", "Action rate", "Training level", "Probe level"]
    rows = []
    for k in EVAL_TERRAINS:
        if k not in result:
            continue
        e = result[k]
        for lv, g in _levels(e):
            reasons = ", ".join(f"{name} {share:.2f}" for name, share in g.get("fall_reasons", {}).items()) or "–"
            rows.append([k, str(lv), g["success_rate"], g["fall_rate"], reasons, g.get("stall_rate"), g["mean_reward"],
                         g["mean_vel_error"], g.get("mean_vel_error_1s"), g["mean_progress"], g["joint_rmse"], g["foot_slip"], g["foot_clearance"],
                         g["cost_of_transport"], g["action_smoothness"], e.get("training_mean_level"),
                         e.get("curriculum_probe_level")])
    lines.append(markdown_table(header, rows))
    lines.append("")
    for k in EVAL_TERRAINS:
        e = result.get(k)
        if not isinstance(e, dict):
            continue
        for lv, g in _levels(e):
            if g.get("reward_by_outcome"):
                lines += [f"{k}, level {lv}: reward per control step by outcome", outcome_table(g["reward_by_outcome"]), ""]
    tl = result.get("training_level")
    if tl:
        lines.append(f"Mean Level: {tl['mean_level']:.3f}, training logs of {tl['run']}, mean of iterations "
                     f"{tl['first_iteration']}–{tl['iteration']} ({tl['iterations']} logged, window {tl['window']})")
    else:
        lines.append("Mean Level: – (no run logs: pass --checkpoint RUN_DIR or --run RUN_DIR)")
    cur = result.get("curriculum_probe")
    if cur:
        lines.append(f"curriculum probe (not the Mean Level): mean level {cur['mean_level']:.3f} after {cur['steps']} "
                     f"steps from uniform start levels ({cur['envs']} envs, {cur['episodes_ended']} episodes ended)")
    return "\n".join(lines)
