"""`prior ship`: put a trained run's policy into the package as a named policy
(services/learner/policies/NAME.pt + NAME.png curves + NAME.json record).

The shipped file keeps the actor and critic weights, the config and the iteration; the
optimiser state is dropped (a shipped policy is a starting point, not a run to resume)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("ship", help="ship a run's latest checkpoint as a named policy inside the package")
    p.add_argument("--run", required=True, help="the run folder (prior train/learner --out)")
    p.add_argument("--name", required=True, help="policy name, e.g. flat-blind")
    p.add_argument("--command", required=True, help="the exact command that trained it (recorded)")
    p.add_argument("--commit", default=None, help="the commit it was trained at (default: HEAD)")
    p.add_argument("--notes", default="", help="free text recorded with the policy")
    p.set_defaults(func=cmd_ship)


def cmd_ship(args) -> int:
    import torch

    from services.learner.checkpoint import atomic_save, find_checkpoint, load_checkpoint
    from services.learner.evaluation.curves import plot_curves
    from services.learner.shipped import POLICY_DIR

    source = find_checkpoint(args.run)
    if source is None:
        raise FileNotFoundError(f"no checkpoint in {args.run}")
    ckpt = load_checkpoint(source)
    ckpt.pop("optimizer_state_dict", None)
    POLICY_DIR.mkdir(parents=True, exist_ok=True)
    atomic_save(ckpt, POLICY_DIR / f"{args.name}.pt")
    plot_curves([args.run], POLICY_DIR / f"{args.name}.png", labels=[args.name])
    commit = args.commit or subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                           text=True).stdout.strip()
    record = {"name": args.name, "iteration": int(ckpt["iteration"]), "command": args.command, "commit": commit,
              "source": str(source.name), "shipped_at": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "notes": args.notes, "torch": torch.__version__}
    (POLICY_DIR / f"{args.name}.json").write_text(json.dumps(record, indent=2) + "\n")
    size = (POLICY_DIR / f"{args.name}.pt").stat().st_size / 1e6
    print(f"shipped {args.name}: iteration {record['iteration']}, {size:.1f} MB, curves {args.name}.png")
    return 0
