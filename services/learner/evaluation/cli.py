"""`prior eval`, `prior curves`, `prior ablate`, `prior study depth-res`. Heavy imports stay in the handlers."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .success import EVAL_TERRAINS as TERRAINS


def register(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a policy per terrain type: success, falls, tracking, gait quality")
    p.add_argument("--checkpoint", default=None,
                   help="shipped policy name, checkpoint file or run folder (default: --run, else the shipped "
                        "default policy)")
    p.add_argument("--run", default=None, metavar="DIR",
                   help="run folder whose TensorBoard logs give the Mean Level (training_mean_level; default: the "
                        "checkpoint's own run folder); also the checkpoint when --checkpoint is not given")
    p.add_argument("--controller", choices=("policy", "standing"), default="policy",
                   help="policy: the checkpoint through InferencePolicy; standing: the scripted PD standing pose")
    _add_config_args(p, preset_help="build the env from this preset instead of the checkpoint's own config "
                                    "(default for --controller standing: flat-blind)")
    _add_eval_args(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of the table")
    p.add_argument("--out", default=None, help="also write the JSON result to this file")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("curves", help="mean reward and terrain level (per type too) against iteration or "
                       "training time (Fig. 5) from TensorBoard logs")
    p.add_argument("--run", action="append", required=True, help="run folder (repeatable: several runs, one figure)")
    p.add_argument("--label", action="append", default=None, help="legend label per --run (default: folder name)")
    p.add_argument("--title", default=None)
    p.add_argument("--x", choices=("iteration", "hours"), default="iteration",
                   help="x axis: the iteration, or each run's training time (the sum of its iteration times)")
    p.add_argument("--tag", action="append", default=[], metavar="TAG",
                   help="another logged scalar, a panel of its own (repeatable), e.g. policy/kl, episode/return")
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_curves)

    p = sub.add_parser("ablate", help="train the paper's ablation variants on one budget, evaluate, write Table IV + "
                                      "curves")
    p.add_argument("--budget-iterations", type=int, required=True, help="PPO iterations per variant")
    p.add_argument("--out", required=True, help="folder: one run folder per variant, table.md, table.json, curves.png")
    p.add_argument("--envs", type=int, default=None, help="envs per variant (default: the preset's)")
    p.add_argument("--variants", default=None,
                   help="comma list (default: paper,no-ref-gait,no-height-est,no-depth,h2-1,h1-6,no-landing-reward)")
    layout = p.add_mutually_exclusive_group()
    layout.add_argument("--staged", dest="staged", action="store_true", default=True,
                        help="the paper's staged layout (default): every variant but no-ref-gait is built on "
                             "no-ref-gait and compared with it; no-ref-gait is compared with full PRIOR")
    layout.add_argument("--from-full", dest="staged", action="store_false",
                        help="every variant is full PRIOR with its own change, compared with full PRIOR")
    p.add_argument("--threads", type=int, default=None, help="MuJoCo threads (default: the preset's)")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")
    _add_config_args(p, preset_help="base preset the ablations are applied on (default: paper)", default="paper")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of every variant (env, terrain draw, torch) and of the evaluation (default: the preset's)")
    # the table's Mean Level comes from the training logs; the eval's curriculum probe is opt-in here
    _add_eval_args(p, prefix="eval-", skip=("seed",), probe_episodes=0.0)
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("study", help="studies: depth-res (the depth-resolution trade-off of §III-C)")
    study = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    q = study.add_parser("depth-res", help="throughput, bytes, r_v and height-map error per depth resolution")
    q.add_argument("--resolutions", default="23x40,36x64,45x80,72x128", help="comma list of ROWSxCOLS crops")
    q.add_argument("--out", required=True, help="folder for depth_res.json and pareto.png")
    q.add_argument("--samples", type=int, default=4000, help="recorded (depth, height scan) pairs per resolution")
    q.add_argument("--envs", type=int, default=64, help="envs of the throughput run and the recording")
    q.add_argument("--seconds", type=float, default=3.0, help="throughput measurement time per resolution")
    q.add_argument("--rounds", type=int, default=3, help="interleaved throughput slices (the best is kept)")
    q.add_argument("--train-steps", type=int, default=1500, help="Adam steps (batch 64) of the estimator")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--threads", type=int, default=None, help="MuJoCo threads (default: the preset's)")
    _add_config_args(q, preset_help="base config (default: cpu-small: depth on the paper's terrain curriculum)",
                     default="cpu-small")
    q.set_defaults(func=cmd_study_depth)


def _add_config_args(p, preset_help: str, default: str | None = None) -> None:
    from prior_common.config.cli_args import add_preset_args

    add_preset_args(p, default=default, help=preset_help)


def _add_eval_args(p, prefix: str = "", skip: tuple[str, ...] = (), probe_episodes: float = 3.0) -> None:
    def a(name, **kw):
        if name not in skip:
            p.add_argument(f"--{prefix}{name}", **kw)

    a("episodes", type=int, default=10, help="episodes per terrain type and level (default 10)")
    a("terrain", action="append", default=None, metavar="TYPE",
      help=f"terrain type(s) to evaluate, repeatable or comma list (default: all of {', '.join(TERRAINS)})")
    a("level", type=int, default=None, help="the fixed level (default: the middle row); the top level is added")
    a("no-top", action="store_true", help="skip the top-level episodes")
    # dest is not "command": prior_cli.main keeps the subcommand's name there
    a("command", dest=f"{prefix.replace('-', '_')}cmd_vel", default="0.5,0,0", metavar="VX,VY,WZ",
      help="fixed command, base frame (default 0.5,0,0)")
    a("seconds", type=float, default=20.0, help="episode length (default 20 s)")
    a("seed", type=int, default=None, help="env seed (default 0; for ablate: the variants' shared seed)")
    a("no-noise", action="store_true", help="domain randomisation and sensor noise off (default: on, as in training)")
    a("plane-distance", type=float, default=None, help="walking distance of a plane success (default: stairs extent)")
    a("curriculum-episodes", type=float, default=probe_episodes,
      help=f"episode lengths of the curriculum probe (curriculum_probe_level: envs from uniform start levels; "
           f"not the training's Mean Level), 0: skip (default {probe_episodes:g})")
    a("curriculum-envs", type=int, default=32, help="envs of the curriculum probe")
    a("by-outcome", action="store_true",
      help="also report, per terrain and level, each reward term per control step for the episodes that "
           "succeeded, fell and stalled (what each outcome pays)")


def _settings(args, prefix: str = ""):
    from .benchmark import EvalSettings

    g = lambda name: getattr(args, (prefix + name).replace("-", "_"), None)  # noqa: E731
    terrains = TERRAINS
    if g("terrain"):
        terrains = tuple(t.strip() for item in g("terrain") for t in item.split(",") if t.strip())
    try:
        command = tuple(float(v) for v in g("cmd_vel").split(","))
    except ValueError:
        raise ValueError(f"--{prefix.replace('_', '-')}command expects VX,VY,WZ, got {g('cmd_vel')!r}") from None
    seed = g("seed")
    return EvalSettings(terrains=terrains, level=g("level"), top_level=not g("no-top"), episodes=g("episodes"),
                        command=command, seconds=g("seconds"), seed=0 if seed is None else seed,
                        noise=not g("no-noise"), plane_distance=g("plane-distance"),
                        curriculum_episodes=g("curriculum-episodes"), curriculum_envs=g("curriculum-envs"),
                        num_threads=getattr(args, "threads", None), by_outcome=bool(g("by-outcome")))


def _overrides(args) -> dict:
    from prior_common.config import dotted_overrides

    return dotted_overrides(args.overrides)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def cmd_eval(args) -> int:
    from prior_common.config import load_preset

    from .benchmark import evaluate_checkpoint, evaluate_policy
    from .report import format_report
    from .rollout import standing_policy

    settings = _settings(args)
    overrides = _overrides(args)
    if args.controller == "standing":
        if args.checkpoint or args.run:
            raise ValueError("--controller standing takes no --checkpoint or --run")
        cfg = load_preset(args.preset or "flat-blind", overrides)
        result = evaluate_policy(cfg, lambda n: standing_policy, settings, log=_log)
        result["controller"] = "standing (PD standing pose, zero actions)"
    else:
        cfg = load_preset(args.preset, overrides) if args.preset else None
        result = evaluate_checkpoint(args.checkpoint or args.run, settings, cfg=cfg,
                                     overrides=None if cfg else overrides, run=args.run, log=_log)
        result["controller"] = ("policy (SymmetricPolicy: mirror-averaged, deterministic)"
                                if result["checkpoint"]["symmetric_inference"] else "policy (InferencePolicy, deterministic)")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 0


def cmd_curves(args) -> int:
    from .curves import plot_curves

    if args.label and len(args.label) != len(args.run):
        raise ValueError(f"{len(args.label)} --label for {len(args.run)} --run")
    out = plot_curves(args.run, args.out, labels=args.label, title=args.title, x=args.x, tags=args.tag)
    print(out)
    return 0


def cmd_ablate(args) -> int:
    from .ablation import VARIANTS, run_ablation

    variants = VARIANTS if not args.variants else tuple(v.strip() for v in args.variants.split(",") if v.strip())
    settings = _settings(args, prefix="eval_")
    table = run_ablation(args.out, args.budget_iterations, base=args.preset, variants=variants, staged=args.staged,
                         overrides=_overrides(args), num_envs=args.envs, seed=args.seed, eval_settings=settings,
                         num_threads=args.threads, log=_log, print_progress=not args.quiet)
    print((Path(args.out) / "table.md").read_text())
    return 0 if table else 1


def cmd_study_depth(args) -> int:
    from prior_common.config import load_preset

    from .depth_study import parse_resolutions, run_study

    cfg = load_preset(args.preset, _overrides(args))
    result = run_study(cfg, parse_resolutions(args.resolutions), args.out, samples=args.samples, num_envs=args.envs,
                       seconds=args.seconds, train_steps=args.train_steps, seed=args.seed, num_threads=args.threads,
                       rounds=args.rounds, log=_log)
    print(json.dumps(result, indent=2))
    return 0
