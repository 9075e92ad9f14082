"""Training curves like the paper's Fig. 5: mean reward (top) and mean terrain level against
iteration or training time, the level per terrain type and the velocity-tracking error below when the
runs logged them; several runs on one figure, read from the TensorBoard event files LearnerRunner writes
(<run>/tensorboard/events.out.tfevents.*, one scalar per iteration, step = iteration).

Tags (LearnerRunner._report): `train/mean_reward` (mean return of the last 100 finished episodes;
absent until an episode has finished), `train/mean_step_reward` (mean reward per step of the
rollout, the fallback), and the env log's `terrain/level` and `tracking/lin_vel_error`. Runs
written before the runner stripped the leading slash that LocalVecEnv/RemoteVecEnv's log_scalars
add carry `/terrain/level`; both spellings are read.

`training_mean_level(run)` is Table IV's Mean Level: the curriculum level the run reached in
training, the mean of `terrain/level` (and of each `terrain/level/<type>`) over its last logged
iterations.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

REWARD_TAGS = ("train/mean_reward", "/train/mean_reward")
STEP_REWARD_TAGS = ("train/mean_step_reward", "/train/mean_step_reward")
LEVEL_TAGS = ("terrain/level", "/terrain/level")
TRACKING_TAGS = ("tracking/lin_vel_error", "/tracking/lin_vel_error")
TIME_TAGS = ("perf/iteration_s", "/perf/iteration_s")
LEVEL_WINDOW = 20  # iterations averaged for the training-end mean level


def event_dir(run: str | Path) -> Path:
    run = Path(run)
    for candidate in (run / "tensorboard", run):
        if candidate.is_dir() and any(candidate.glob("events.out.tfevents.*")):
            return candidate
    raise FileNotFoundError(f"no TensorBoard event files in {run} or {run / 'tensorboard'}")


def read_scalars(run: str | Path) -> dict[str, tuple[list[int], list[float]]]:
    """Every scalar tag of a run: tag -> (steps, values), sorted by step, the last value per step kept
    (a resumed run rewrites the iterations after its checkpoint)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(event_dir(run)), size_guidance={"scalars": 0})
    acc.Reload()
    out = {}
    for tag in acc.Tags().get("scalars", []):
        by_step = {e.step: e.value for e in acc.Scalars(tag)}
        steps = sorted(by_step)
        out[tag] = (steps, [float(by_step[s]) for s in steps])
    return out


def _first(scalars: dict, tags: Sequence[str]):
    for tag in tags:
        if tag in scalars and scalars[tag][0]:
            return tag, scalars[tag]
    return None, None


def levels_per_type(scalars: dict) -> dict[str, tuple[list[int], list[float]]]:
    """The `terrain/level/<type>` series of read_scalars' result, by type (either tag spelling)."""
    return {tag.lstrip("/").removeprefix("terrain/level/"): series for tag, series in sorted(scalars.items())
            if tag.lstrip("/").startswith("terrain/level/")}


def run_curves(run: str | Path, scalars: dict | None = None) -> dict:
    """{"reward": (steps, values), "reward_tag": tag, "level": (steps, values), "level_tag": tag,
    "tracking": (steps, values) or None, "levels_per_type": {type: (steps, values)},
    "training_hours": {step: hours} or None} of a run. training_hours is the run's own training time at the
    end of each iteration, the running sum of its logged `perf/iteration_s` (stops between resumptions do
    not count; an iteration that spans a SIGSTOP pause does). `scalars`: read_scalars(run), when already read."""
    scalars = read_scalars(run) if scalars is None else scalars
    reward_tag, reward = _first(scalars, REWARD_TAGS)
    if reward is None:
        reward_tag, reward = _first(scalars, STEP_REWARD_TAGS)
    level_tag, level = _first(scalars, LEVEL_TAGS)
    _, tracking = _first(scalars, TRACKING_TAGS)
    hours = None
    _, iteration_s = _first(scalars, TIME_TAGS)
    if iteration_s is not None:
        total, hours = 0.0, {}
        for step, seconds in zip(*iteration_s):
            total += seconds / 3600.0
            hours[step] = total
    return {"reward": reward, "reward_tag": reward_tag, "level": level, "level_tag": level_tag, "tracking": tracking,
            "levels_per_type": levels_per_type(scalars), "training_hours": hours}


def _along(series, curves: dict, x: str):
    """(x values, values) of a (steps, values) series: x = the iteration, or the run's training hours."""
    steps, values = series
    if x == "iteration":
        return steps, values
    hours = curves["training_hours"]
    if hours is None:
        raise ValueError("--x hours needs perf/iteration_s in the run's logs (runs before it was logged: use iteration)")
    kept = [(hours[s], v) for s, v in zip(steps, values) if s in hours]
    return [h for h, _ in kept], [v for _, v in kept]


def training_mean_level(run: str | Path, last: int = LEVEL_WINDOW, until: int | None = None) -> dict | None:
    """The training-end mean terrain level of a run: the mean over the last `last` logged iterations (up to
    iteration `until`) of `terrain/level` and of each `terrain/level/<type>`. None when no level was logged.

    {"mean_level", "per_type": {type: level}, "iteration" (the last one read), "first_iteration",
    "iterations" (how many were averaged), "window" (= last)}"""
    scalars = {tag.lstrip("/"): series for tag, series in read_scalars(run).items()}

    def window(series):
        steps, values = series
        return [(s, v) for s, v in zip(steps, values) if until is None or s <= until][-last:]

    overall = window(scalars["terrain/level"]) if "terrain/level" in scalars else []
    if not overall:
        return None
    mean = lambda points: sum(v for _, v in points) / len(points)  # noqa: E731
    per_type = {kind: window(series) for kind, series in levels_per_type(scalars).items()}
    return {"mean_level": mean(overall), "per_type": {k: mean(p) for k, p in per_type.items() if p},
            "iteration": overall[-1][0], "first_iteration": overall[0][0], "iterations": len(overall), "window": last}


def plot_curves(runs: Sequence[str | Path], out: str | Path, labels: Sequence[str] | None = None,
                title: str | None = None, marks: dict[int, str] | None = None, x: str = "iteration",
                tags: Sequence[str] = ()) -> Path:
    """Mean reward, mean terrain level, the level per terrain type (when runs logged more than one type) and
    (when logged) the velocity-tracking error for each run, one figure (PNG), against the iteration or
    (x="hours") each run's training time; marks: {iteration: label} lines (a shipped checkpoint, a resume);
    tags: more scalar tags (e.g. policy/kl, episode/return), a panel each, below the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    if x not in ("iteration", "hours"):
        raise ValueError(f"x must be 'iteration' or 'hours', got {x!r}")
    labels = list(labels) if labels else [Path(r).name or str(r) for r in runs]
    scalars = [read_scalars(run) for run in runs]
    curves = [run_curves(run, s) for run, s in zip(runs, scalars)]
    tags = [t.lstrip("/") for t in tags]
    if tags:
        logged = [{tag.lstrip("/"): series for tag, series in s.items()} for s in scalars]
        missing = [t for t in tags if not any(t in scalars for scalars in logged)]
        if missing:
            raise ValueError(f"no run logged the tag(s) {missing}; logged: {sorted(set().union(*logged))}")
    with_tracking = any(c["tracking"] is not None for c in curves)
    types = sorted({k for c in curves for k in c["levels_per_type"]})
    with_types = len(types) > 1
    rows = 2 + with_types + with_tracking + len(tags)
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.25 + 2.25 * rows), sharex=True)
    ax_r, ax_l = axes[0], axes[1]
    ax_t = axes[2] if with_types else None
    ax_v = axes[2 + with_types] if with_tracking else None
    ax_tags = list(axes[rows - len(tags):]) if tags else []
    reward_tags = set()
    styles = ["-", "--", ":", "-."]
    for i, (c, label) in enumerate(zip(curves, labels)):
        panels = [(ax_r, c["reward"]), (ax_l, c["level"])] + ([(ax_v, c["tracking"])] if with_tracking else [])
        panels += [(ax, logged[i].get(tag)) for ax, tag in zip(ax_tags, tags)]
        if c["reward"] is not None:
            reward_tags.add(c["reward_tag"].lstrip("/"))
        for ax, series in panels:
            if series is not None:
                xs, values = _along(series, c, x)
                ax.plot(xs, values, marker="." if len(xs) < 30 else None, label=label)
        if with_types:
            for j, kind in enumerate(types):
                if kind in c["levels_per_type"]:
                    xs, values = _along(c["levels_per_type"][kind], c, x)
                    ax_t.plot(xs, values, color=f"C{j}", linestyle=styles[i % len(styles)],
                              label=kind if i == 0 else None)
    which = " / ".join(sorted(reward_tags)) or "no reward logged"
    ax_r.set_ylabel("mean reward" + (" per step" if reward_tags == {"train/mean_step_reward"} else ""))
    ax_r.set_title(title or "training curves", fontsize=11)
    ax_r.text(0.01, 0.97, which, transform=ax_r.transAxes, va="top", fontsize=8, color="0.4")
    ax_l.set_ylabel("mean terrain level")
    if with_types:
        ax_t.set_ylabel("terrain level per type")
        ax_t.legend(fontsize=7, loc="upper left", ncol=len(types), framealpha=0.6)
        if len(curves) > 1:
            ax_t.text(0.99, 0.03, "   ".join(f"{styles[i % len(styles)]} {label}" for i, label in enumerate(labels)),
                      transform=ax_t.transAxes, ha="right", va="bottom", fontsize=7, color="0.3")
    if with_tracking:
        ax_v.set_ylabel("mean |v − v_cmd| (m/s)")
    for ax, tag in zip(ax_tags, tags):
        ax.set_ylabel(tag)
    if x == "iteration":
        axes[-1].set_xlabel("iteration")
        axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    else:
        axes[-1].set_xlabel("training time (h: the sum of the run's iteration times)")
    marks = marks if x == "iteration" else None  # marks are iterations
    for ax in axes:
        ax.grid(alpha=0.3)
        for iteration in marks or {}:
            ax.axvline(iteration, color="0.3", linestyle="--", linewidth=1)
    for i, (iteration, text) in enumerate(sorted((marks or {}).items())):  # staggered: neighbours may be close
        ax_r.text(iteration, 0.97 - 0.07 * (i % 2), f" {text}", transform=ax_r.get_xaxis_transform(), va="top",
                  fontsize=8, color="0.3")
    handles, names = ax_r.get_legend_handles_labels()
    if not handles:
        handles, names = ax_l.get_legend_handles_labels()
    if handles:
        ax_r.legend(handles, names, fontsize=8, loc="lower right")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
