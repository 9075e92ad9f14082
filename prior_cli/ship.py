"""`prior ship`: put a trained run's policy into the package as a named policy
(prior_common/policies/NAME.pt + NAME.png curves + NAME.json record).

The shipped file keeps the actor and critic weights, the config and the iteration; the
optimiser state is dropped (a shipped policy is a starting point, not a run to resume). Given
several checkpoints of the run, it ships their weight average (checkpoint.average_checkpoints)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("ship", help="ship a run's latest checkpoint as a named policy inside the package")
    p.add_argument("--run", required=True, help="the run folder (prior train/learner --out)")
    p.add_argument("--checkpoint", nargs="+", default=None,
                   help="a checkpoint of that run to ship (default: its latest), e.g. RUN/checkpoints/model_002000.pt; "
                        "several: ship their weight average (recorded as averaged_from)")
    p.add_argument("--name", required=True, help="policy name, e.g. flat-blind")
    p.add_argument("--command", dest="train_command", required=True, help="the exact command that trained it (recorded)")
    p.add_argument("--commit", default=None, help="the commit it was trained at (default: HEAD)")
    p.add_argument("--notes", default="", help="free text recorded with the policy")
    p.add_argument("--mark", action="append", default=[], metavar="ITERATION=TEXT",
                   help="a labelled line on the curves (e.g. where a resumed stage changed the preset); repeatable")
    p.add_argument("--symmetric-inference", action="store_true",
                   help="ship with learner.symmetric_inference on: eval, play and the policy API act mirror-averaged "
                        "(an inference setting; the weights are the run's)")
    p.add_argument("--into", default=None, help="folder to write to (default: the package's policies folder)")
    p.set_defaults(func=cmd_ship)


def cmd_ship(args) -> int:
    import torch

    from services.learner.serving.checkpoint import atomic_save, average_checkpoints, find_checkpoint, load_checkpoint
    from services.learner.evaluation.curves import plot_curves
    from services.learner.serving.shipped import POLICY_DIR

    marks = {}
    for mark in args.mark:
        iteration, sep, text = mark.partition("=")
        if not sep or not iteration.strip().isdigit():
            raise ValueError(f"--mark expects ITERATION=TEXT, got {mark!r}")
        marks[int(iteration)] = text
    sources = []
    for given in args.checkpoint or [args.run]:
        source = find_checkpoint(given)
        if source is None:
            raise FileNotFoundError(f"no checkpoint {given if args.checkpoint else 'in ' + given}")
        sources.append(source)
    ckpt = average_checkpoints([load_checkpoint(s) for s in sources])
    if args.symmetric_inference:
        for key in ("learner_config", "config"):
            config = json.loads(ckpt[key] or "{}")
            learner = config if key == "learner_config" else config.setdefault("learner", {})
            learner["symmetric_inference"] = True
            ckpt[key] = json.dumps(config)
    into = Path(args.into) if args.into else POLICY_DIR
    into.mkdir(parents=True, exist_ok=True)
    atomic_save(ckpt, into / f"{args.name}.pt")
    averaged = ckpt["averaged_from"].split(",")
    marks[int(ckpt["iteration"])] = (f"shipped: {averaged[0]}" if len(averaged) == 1
                                     else f"shipped: mean of {averaged[0]}–{averaged[-1]} ({len(averaged)})")
    plot_curves([args.run], into / f"{args.name}.png", labels=[args.name], marks=marks)
    commit = args.commit or subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                           text=True).stdout.strip()
    record = {"name": args.name, "iteration": int(ckpt["iteration"]), "command": args.train_command, "commit": commit,
              "source": ",".join(s.name for s in sources), "shipped_at": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "notes": args.notes, "torch": torch.__version__}
    if args.symmetric_inference:
        record["symmetric_inference"] = True
    if len(averaged) > 1:
        record["averaged_from"] = [int(i) for i in averaged]
    (into / f"{args.name}.json").write_text(json.dumps(record, indent=2) + "\n")
    size = (into / f"{args.name}.pt").stat().st_size / 1e6
    print(f"shipped {args.name}: iteration {record['iteration']}, {size:.1f} MB, curves {args.name}.png")
    return 0
