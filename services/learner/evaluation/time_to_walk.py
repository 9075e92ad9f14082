"""`prior bench time-to-walk`: training minutes from scratch until a preset's policy (flat-blind) walks.

    prior bench time-to-walk [--minutes M] [--eval-every-min E] [--preset flat-blind] [--envs N]
                             [--set K=V ...] [--eval-episodes K] [--keep-going] [--out DIR] [--json]

Training is a subprocess, `prior train --preset P --out DIR [--set ...]` (its output in DIR/train.log),
so the throughput being timed is exactly that of the command users run, and `--set` times a changed
config (`--envs N` is `--set env.num_envs=N`).

The walking bar is the issue's check of the shipped flat-blind (README, "Shipped policies"):
`prior eval --terrain plane --command 0.5,0,0 --seconds 20`, i.e. benchmark.evaluate_checkpoint on
the checkpoint's own config, the plane, a fixed 0.5 m/s forward command, 20 s episodes, randomisation
and sensor noise on as in training, deterministic actions (mirror-averaged where the config says
so); it holds when fall_rate <= 5 % and mean_vel_error <= 0.1 m/s.

How training and evaluation share the CPU: every E minutes of training the training's process group
is paused (SIGSTOP), the latest checkpoint is evaluated with the CPU to itself, and the training
resumes (SIGCONT). The clock counts training only: the minutes budget, `wall_min` and
`time_to_walk_min` exclude the evaluations (their total is `paused_min`); process start-up, env
construction and checkpoint writing count, as they do for a user.

`time_to_walk_min` is the training minute at which the first checkpoint that held was written (its
file time on the training clock), `iteration_at_walk` its iteration; null when none held within the
budget. Only the latest checkpoint is evaluated each time, so the figure is resolved to one
evaluation interval (and to learner.save_interval iterations). By default the run stops at the first
checkpoint that holds; `--keep-going` trains on to the budget (does it keep walking?).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MAX_FALL_RATE = 0.05
MAX_VEL_ERROR = 0.1  # m/s
COMMAND = (0.5, 0.0, 0.0)
EPISODE_S = 20.0
CPU_SHARING = ("training paused (SIGSTOP of its process group) during each evaluation; the evaluation time is "
               "excluded from the training clock (paused_min)")


@dataclass
class TrainingClock:
    """Seconds of training: wall time since the start less the pauses (time.time, to compare with file times)."""

    start: float = field(default_factory=time.time)
    pauses: list[tuple[float, float]] = field(default_factory=list)

    def at(self, t: float) -> float:
        paused = sum(min(t, end) - begin for begin, end in self.pauses if begin < t)
        return t - self.start - paused

    def now(self) -> float:
        return self.at(time.time())

    @property
    def paused_s(self) -> float:
        return sum(end - begin for begin, end in self.pauses)


def held(fall_rate: float | None, vel_error: float | None) -> bool:
    return (fall_rate is not None and vel_error is not None
            and fall_rate <= MAX_FALL_RATE and vel_error <= MAX_VEL_ERROR)


def train_argv(preset: str, out: Path, overrides: Sequence[str]) -> list[str]:
    argv = [sys.executable, "-m", "prior_cli", "train", "--preset", preset, "--out", str(out)]
    for override in overrides:
        argv += ["--set", override]
    return argv


def signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def stop_training(proc: subprocess.Popen, grace_s: float = 15.0) -> int | None:
    """SIGCONT (a stopped group ignores SIGTERM until continued), SIGTERM, then SIGKILL after `grace_s`."""
    if proc.poll() is None:
        signal_group(proc, signal.SIGCONT)
        signal_group(proc, signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            signal_group(proc, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def eval_settings(episodes: int):
    from .benchmark import EvalSettings

    return EvalSettings(terrains=("plane",), top_level=False, episodes=episodes, command=COMMAND, seconds=EPISODE_S,
                        seed=0, curriculum_episodes=0.0)


def evaluate_latest(checkpoint: Path, episodes: int) -> dict[str, Any]:
    """The walking bar's figures of `checkpoint` (benchmark.evaluate_checkpoint, the `prior eval` path)."""
    from .benchmark import evaluate_checkpoint

    result = evaluate_checkpoint(str(checkpoint), eval_settings(episodes))
    plane = result["plane"]
    return {"iteration": result["checkpoint"]["iteration"], "fall_rate": plane["fall_rate"],
            "vel_error": plane["mean_vel_error"], "episodes": plane["episodes"]}


def last_progress_line(log_file: Path) -> str | None:
    try:
        lines = log_file.read_text(errors="replace").splitlines()
    except OSError:
        return None
    return next((line for line in reversed(lines) if line.startswith("[learner] it")), None)


def time_to_walk(out: str | Path, preset: str = "flat-blind", minutes: float = 120.0, eval_every_min: float = 5.0,
                 overrides: Sequence[str] = (), eval_episodes: int = 20, keep_going: bool = False,
                 poll_s: float = 1.0, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train `preset` from scratch into `out` and evaluate its latest checkpoint every `eval_every_min`
    training minutes, until it holds the walking bar (or, with keep_going, the budget ends)."""
    from prior_common.config import dotted_overrides, load_preset
    from services.learner.precision import cpu_info
    from services.learner.serving.checkpoint import LATEST

    out = Path(out)
    cfg = load_preset(preset, dotted_overrides(list(overrides)) if overrides else None)  # a bad --set fails here
    latest = out / "checkpoints" / LATEST
    if latest.exists():
        raise ValueError(f"{out} already holds a run ({latest}): time-to-walk trains from scratch, pass a new --out")
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda line: None)
    say(f"[time-to-walk] training {cfg.name} ({cfg.env.num_envs} envs) into {out} for {minutes:g} min, evaluating "
        f"every {eval_every_min:g} min ({eval_episodes} episodes of {EPISODE_S:g} s at {COMMAND[0]} m/s, training "
        f"paused meanwhile); training output in {out / 'train.log'}")
    evaluations: list[dict[str, Any]] = []
    walked: dict[str, Any] | None = None
    clock = TrainingClock()
    with open(out / "train.log", "ab") as train_log:
        proc = subprocess.Popen(train_argv(preset, out, overrides), stdout=train_log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    interval, budget = eval_every_min * 60.0, minutes * 60.0
    next_eval, stopped = interval, "budget"
    try:
        while True:
            time.sleep(poll_s)
            now, exited = clock.now(), proc.poll() is not None
            if now < next_eval and now < budget and not exited:
                continue
            next_eval = (now // interval + 1) * interval
            if latest.exists() and (not evaluations or evaluations[-1]["checkpoint_mtime"] != latest.stat().st_mtime):
                entry = pause_and_evaluate(proc, clock, latest, eval_episodes)
                evaluations.append(entry)
                say(progress_line(entry))
                walked = walked or (entry if entry["held"] else None)
            else:
                training = last_progress_line(out / "train.log")
                say(f"[time-to-walk] {now / 60:6.1f} min | no new checkpoint" + (f" | {training}" if training else ""))
            if walked is not None and not keep_going:
                stopped = "walked"
            elif exited:
                stopped = "training exited"
            elif now < budget:
                continue
            break
    finally:
        training_s = clock.now()
        exit_code = stop_training(proc)
    if stopped == "training exited":
        say(f"[time-to-walk] training exited with code {exit_code}: see {out / 'train.log'}")
    info = cpu_info()
    return {"preset": cfg.name, "envs": cfg.env.num_envs, "overrides": list(overrides), "minutes_budget": minutes,
            "eval_every_min": eval_every_min,
            "time_to_walk_min": None if walked is None else walked["checkpoint_min"],
            "iteration_at_walk": None if walked is None else walked["iteration"],
            "evaluations": [{k: v for k, v in e.items() if k != "checkpoint_mtime"} for e in evaluations],
            "stopped": stopped, "training_min": round(training_s / 60.0, 2),
            "paused_min": round(clock.paused_s / 60.0, 2), "training_exit_code": exit_code,
            "bar": {"max_fall_rate": MAX_FALL_RATE, "max_vel_error": MAX_VEL_ERROR, "command": list(COMMAND),
                    "episode_s": EPISODE_S, "episodes": eval_episodes, "terrain": "plane"},
            "cpu_sharing": CPU_SHARING, "cpu_model": info.model, "cpu_flags": info.reported_flags, "out": str(out)}


def progress_line(entry: dict[str, Any]) -> str:
    vel = "n/a" if entry["vel_error"] is None else f"{entry['vel_error']:.3f} m/s"
    return (f"[time-to-walk] {entry['wall_min']:6.1f} min | it {entry['iteration']} (written at "
            f"{entry['checkpoint_min']:.1f} min) | falls {100 * entry['fall_rate']:.1f} % | vel err {vel} | "
            f"{'WALKS' if entry['held'] else 'not yet'} (eval {entry['eval_s']:.0f} s, training paused)")


def pause_and_evaluate(proc: subprocess.Popen, clock: TrainingClock, checkpoint: Path, episodes: int) -> dict[str, Any]:
    """Evaluate `checkpoint` with the training stopped; the pause goes onto the clock's record."""
    running = proc.poll() is None
    begin = time.time()
    if running:
        signal_group(proc, signal.SIGSTOP)
    try:
        mtime = checkpoint.stat().st_mtime
        figures = evaluate_latest(checkpoint, episodes)
    finally:
        if running:
            signal_group(proc, signal.SIGCONT)
        end = time.time()
        clock.pauses.append((begin, end))
    return {"wall_min": round(clock.at(begin) / 60.0, 2), "checkpoint_min": round(clock.at(mtime) / 60.0, 2),
            **figures, "held": held(figures["fall_rate"], figures["vel_error"]), "eval_s": round(end - begin, 1),
            "checkpoint_mtime": mtime}


def register_bench(bench_subparsers) -> None:
    """`prior bench time-to-walk` (prior_cli/bench.py calls this)."""
    from prior_common.config.cli_args import DEFAULT_PRESET

    p = bench_subparsers.add_parser(
        "time-to-walk", help="train a preset from scratch and time it until the policy walks (<= 5 %% falls, "
        "<= 0.1 m/s velocity error at 0.5 m/s on the plane)",
        description="Trains `prior train --preset P` in a subprocess and evaluates its latest checkpoint every E "
        "training minutes. The training is paused (SIGSTOP) during each evaluation, which gets the CPU to itself; "
        "that time is excluded from the minutes. Progress on stderr, one JSON object on stdout.")
    p.add_argument("--minutes", type=float, default=120.0, help="training budget in minutes (default 120)")
    p.add_argument("--eval-every-min", type=float, default=5.0, metavar="E",
                   help="evaluate the latest checkpoint every E training minutes (default 5)")
    p.add_argument("--preset", default=DEFAULT_PRESET, help=f"the preset to train (default {DEFAULT_PRESET})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="passed on to `prior train` (repeatable), e.g. to time an optimised config")
    p.add_argument("--envs", type=int, default=None, help="training envs (--set env.num_envs=N; default: the preset's)")
    p.add_argument("--eval-episodes", type=int, default=20,
                   help="evaluation episodes (= envs) per check (default 20, the issue's 10 + 10)")
    p.add_argument("--keep-going", action="store_true", help="train on to the budget after the policy first walks")
    p.add_argument("--out", default=None, help="run folder (default runs/time-to-walk-<date>-<time>)")
    p.add_argument("--json", action="store_true", help="print the JSON object in one line")
    p.set_defaults(func=cmd_time_to_walk)


def cmd_time_to_walk(args) -> int:
    overrides = list(args.overrides) + ([f"env.num_envs={args.envs}"] if args.envs else [])
    out = args.out or time.strftime("runs/time-to-walk-%Y%m%d-%H%M%S")
    result = time_to_walk(out, args.preset, args.minutes, args.eval_every_min, overrides, args.eval_episodes,
                          args.keep_going, log=lambda line: print(line, file=sys.stderr, flush=True))
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0
