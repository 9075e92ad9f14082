"""`prior bench learner --envs N --json`: learner throughput on synthetic observations of the real shapes.

inference_steps_per_s   env steps per second through InferencePolicy.act (histories, estimator, GRU,
                        actor, Gaussian sample) for N envs at once
update_samples_per_s    rollout samples (N x num_steps_per_env) per second of PriorPPO.update, all
                        epochs and mini-batches included (i.e. samples / update wall time), at
                        update_threads torch threads (learner.update_threads; threads.py)
*_bf16                  the same under torch.autocast(bfloat16)
bytes_per_sample        host bytes the rollout storage holds per env step (depth fp16, frames once)
cpu_model, cpu_flags    the CPU and its flags that decide the speed (AVX2, AVX-512, AMX; precision.py)
precision_auto          what learner.precision "auto" resolves to here

`--baseline REV` times a commit against the working tree: REV is checked out into a temporary
`git worktree` (removed afterwards) and the same bench runs there and here, each in its own
subprocess (`PYTHONPATH=<tree> python -m prior_cli bench learner --json ...`, PYTHONPATH first since
the editable install points at this checkout), alternating baseline and current `--repeat` times.
Each side reports the best of its runs (noise on a shared machine only ever slows a run down), and
`ratio` is current / baseline per throughput. Flags that REV's bench does not know are left out of
its command line (listed in `dropped_args`); a `--set` key its config lacks is an error.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

from prior_common.config.learner import LearnerConfig

from services.learner.runner import LearnerRunner, resolve_device
from services.learner.envs.synthetic_env import SyntheticVecEnv
from services.learner.precision import SlowPrecisionWarning, cpu_info, resolve_precision
from services.learner.threads import update_threads

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the tree this bench runs from (prior_cli's parent)


def _measure(cfg: LearnerConfig, num_envs: int, inference_steps: int, seed: int) -> dict[str, float]:
    env = SyntheticVecEnv(num_envs, depth_shape=(36, 64) if cfg.use_depth else None, episode_length=200, seed=seed)
    runner = LearnerRunner(env, cfg, print_progress=False)
    obs = runner._obs
    policy = runner.policy
    policy.act(obs, stochastic=True)  # warm-up
    start = time.perf_counter()
    for _ in range(inference_steps):
        policy.act(obs, stochastic=True)
    inference = num_envs * inference_steps / (time.perf_counter() - start)
    runner.policy.reset()
    runner._iteration(obs)  # one full iteration first: warm-up of the update path
    obs, stats = runner._iteration(runner._obs)
    return {"inference_steps_per_s": inference,
            "update_samples_per_s": stats["samples"] / stats["update_s"],
            "bytes_per_sample": runner.alg.storage.bytes_per_sample()}


def bench_learner(num_envs: int = 1024, cfg: LearnerConfig | None = None, inference_steps: int = 10,
                  seed: int = 0) -> dict[str, Any]:
    """One JSON-able dict: fp32 and bf16 (suffix _bf16) throughputs and bytes per stored sample."""
    base = (cfg or LearnerConfig()).model_copy(update={"device": "cpu"} if not torch.cuda.is_available() else {})
    result: dict[str, Any] = {}
    for precision in ("fp32", "bf16"):
        with warnings.catch_warnings():  # bf16 is measured on purpose, emulated or not
            warnings.simplefilter("ignore", SlowPrecisionWarning)
            measured = _measure(base.model_copy(update={"precision": precision}), num_envs, inference_steps, seed)
        suffix = "" if precision == "fp32" else "_bf16"
        result[f"inference_steps_per_s{suffix}"] = round(measured["inference_steps_per_s"], 1)
        result[f"update_samples_per_s{suffix}"] = round(measured["update_samples_per_s"], 1)
        result["bytes_per_sample"] = round(measured["bytes_per_sample"], 1)
    device = "cuda" if base.device in ("auto", "cuda") and torch.cuda.is_available() else "cpu"
    result.update(envs=num_envs, num_steps_per_env=base.num_steps_per_env, num_learning_epochs=base.num_learning_epochs,
                  num_mini_batches=base.num_mini_batches, use_depth=base.use_depth, device=device,
                  torch_threads=torch.get_num_threads(),  # collection's: the runner set them
                  update_threads=update_threads(base) or torch.get_num_threads(),
                  **hardware(base.device))
    return result


def hardware(device: str = "auto") -> dict[str, Any]:
    """The CPU, its speed-relevant flags, and what precision "auto" picks on `device`."""
    info = cpu_info()
    return {"cpu_model": info.model, "cpu_flags": info.reported_flags,
            "precision_auto": resolve_precision("auto", resolve_device(device))}


# ---- --baseline REV ---------------------------------------------------------------------------------

def git(*args: str, cwd: Path = SOURCE_ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


@contextmanager
def worktree(rev: str) -> Iterator[Path]:
    """A detached checkout of `rev` in a temporary folder, removed on leaving (also on error)."""
    folder = Path(tempfile.mkdtemp(prefix="prior-bench-baseline-"))
    tree = folder / "tree"
    try:
        git("worktree", "add", "--detach", str(tree), rev)
        yield tree
    finally:
        if tree.exists():
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=SOURCE_ROOT, capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)


def bench_argv(envs: int, inference_steps: int, preset: str, overrides: Sequence[str]) -> list[str]:
    """The bench's own arguments, the same for both trees (a preset file made absolute: the cwd differs)."""
    preset = str(Path(preset).resolve()) if Path(preset).is_file() else preset
    argv = ["--envs", str(envs), "--inference-steps", str(inference_steps), "--preset", preset]
    for override in overrides:
        argv += ["--set", override]
    return argv


def supported_argv(argv: Sequence[str], help_text: str) -> tuple[list[str], list[str]]:
    """(argv without the flags `help_text` does not list, the dropped flags). Every flag here takes one value."""
    known = set(re.findall(r"--[a-z][a-z0-9-]*", help_text))
    kept: list[str] = []
    dropped: list[str] = []
    for flag, value in zip(argv[::2], argv[1::2]):
        if flag in known:
            kept += [flag, value]
        else:
            dropped.append(flag)
    return kept, dropped


def run_tree(tree: Path, args: Sequence[str]) -> str:
    """stdout of `python -m prior_cli bench learner ARGS` with `tree`'s packages first on the path."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(tree), os.environ.get("PYTHONPATH")))))
    proc = subprocess.run([sys.executable, "-m", "prior_cli", "bench", "learner", *args], cwd=tree, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"bench learner in {tree} exited {proc.returncode}:\n{proc.stderr[-4000:]}")
    return proc.stdout


def last_json(stdout: str) -> dict[str, Any]:
    lines = [line for line in stdout.splitlines() if line.strip().startswith("{")]
    if not lines:
        raise RuntimeError(f"no JSON object in the bench's output:\n{stdout[-2000:]}")
    return json.loads(lines[-1])


def is_rate(key: str, value: Any) -> bool:
    return re.search(r"_per_s(_|$)", key) is not None and isinstance(value, (int, float)) and not isinstance(value, bool)


def rates_per_run(runs: Sequence[dict[str, Any]]) -> dict[str, list[float]]:
    return {k: [run.get(k) for run in runs] for k, v in runs[0].items() if is_rate(k, v)}


def best_of(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The first run's fields with every throughput replaced by its best over the runs."""
    best = dict(runs[0])
    for key, value in runs[0].items():
        if is_rate(key, value):
            best[key] = max(run[key] for run in runs if key in run)
    return best


def ratios(baseline: dict[str, Any], current: dict[str, Any]) -> dict[str, float]:
    """current / baseline of every throughput both report, and of bytes_per_sample."""
    keys = [k for k, v in current.items() if (is_rate(k, v) or k == "bytes_per_sample") and k in baseline]
    return {k: round(current[k] / baseline[k], 3) for k in keys if baseline[k]}


def compare_with_baseline(rev: str, argv: Sequence[str], repeat: int = 1,
                          log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The bench at `rev` and in this tree, interleaved `repeat` times; best of each side and their ratios."""
    commit = git("rev-parse", "--verify", f"{rev}^{{commit}}")
    head = git("rev-parse", "HEAD")
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    with worktree(commit) as tree:
        baseline_argv, dropped = supported_argv(argv, run_tree(tree, ["--help"]))
        runs: dict[str, list[dict[str, Any]]] = {"baseline": [], "current": []}
        for i in range(repeat):
            for side, root, side_argv in (("baseline", tree, baseline_argv), ("current", SOURCE_ROOT, argv)):
                if log:
                    log(f"[bench learner] {side} {rev if side == 'baseline' else 'working tree'}: run {i + 1}/{repeat}")
                runs[side].append(last_json(run_tree(root, ["--json", *side_argv])))
    baseline, current = best_of(runs["baseline"]), best_of(runs["current"])
    return {"baseline": {"rev": rev, "commit": commit, "argv": baseline_argv, "results": baseline,
                         "runs": rates_per_run(runs["baseline"])},
            "current": {"rev": "working tree", "commit": head, "dirty": dirty, "argv": list(argv), "results": current,
                        "runs": rates_per_run(runs["current"])},
            "ratio": ratios(baseline, current), "repeat": repeat, "dropped_args": dropped,
            **{k: current[k] for k in ("cpu_model", "cpu_flags", "precision_auto") if k in current}}


def register_bench(bench_subparsers) -> None:
    """`prior bench learner --envs N [--json] [--preset P] [--set k=v] [--baseline REV [--repeat N]] [--breakdown]`
    (prior_cli/bench.py calls this)."""
    from prior_common.config.cli_args import add_preset_args

    p = bench_subparsers.add_parser("learner",
                                   help="learner inference/update throughput (synthetic obs), fp32 and bf16")
    p.add_argument("--envs", type=int, default=1024, help="envs per batch (default 1024, the paper's)")
    p.add_argument("--inference-steps", type=int, default=10, help="timed InferencePolicy.act calls")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    p.add_argument("--baseline", default=None, metavar="REV",
                   help="also run this bench at git revision REV (a temporary worktree) and print both and their "
                        "ratios, current / baseline")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="with --baseline: alternate the two N times and keep each side's best (default 1)")
    p.add_argument("--breakdown", action="store_true",
                   help="where the PPO update's time goes: ms per update by part (services/learner/update_profile.py)")
    add_preset_args(p)
    p.set_defaults(func=cmd_bench_learner)


def comparison_overrides(args) -> list[str]:
    """--baseline's --set list: a distillation preset is timed as PPO on both sides (as without --baseline;
    a commit from before the teacher was shipped could not load it)."""
    from prior_common.config.cli_args import load_config

    overrides = list(args.overrides)
    if load_config(args).learner.algorithm != "ppo":
        overrides.append("learner.algorithm=ppo")
    return overrides


def cmd_bench_learner(args) -> int:
    from prior_common.config.cli_args import load_config

    if args.baseline:
        log = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
        argv = bench_argv(args.envs, args.inference_steps, args.preset, comparison_overrides(args))
        result = compare_with_baseline(args.baseline, argv, max(1, args.repeat), log=log)
        print(json.dumps(result) if args.json else json.dumps(result, indent=2))
        return 0
    cfg = load_config(args).learner
    timed_as = {}
    if cfg.algorithm != "ppo":  # a distillation needs its teacher's checkpoint; the model's update is timed
        print(f"[bench learner] times PPO's update: learner.algorithm {cfg.algorithm} -> ppo (the same model)",
              file=sys.stderr)
        timed_as = {"algorithm": "ppo", "preset_algorithm": cfg.algorithm}
        cfg = cfg.model_copy(update={"algorithm": "ppo"})
    if args.breakdown:
        from services.learner.update_profile import update_breakdown

        print(json.dumps({"preset": args.preset, **update_breakdown(cfg, args.envs), **timed_as}))
        return 0
    result = {**bench_learner(args.envs, cfg, args.inference_steps), **timed_as}
    if not args.json:
        print(f"[bench learner] preset {args.preset}: {args.envs} envs, {cfg.num_steps_per_env} steps, "
              f"{cfg.num_learning_epochs} epochs x {cfg.num_mini_batches} mini-batches")
    print(json.dumps(result))
    return 0
