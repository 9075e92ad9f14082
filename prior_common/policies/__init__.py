"""The policies shipped with the package: <name>.pt (weights and config, loaded with
torch.load(weights_only=True)), <name>.png (training curves) and <name>.json (the command and
commit that trained it). Torch-free, so commands can name the default without importing torch."""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).parent
# What `prior eval`, `prior policy-server`, `prior up --play` and `prior viewer` use when none is named: the depth
# student, since it meets flat-blind's walking bar on the plane too (0 falls, 0.06-0.07 m/s at 0.5 m/s). Training
# defaults to the `flat-blind` preset (prior_common.config.cli_args.DEFAULT_PRESET): no camera, no teacher needed.
DEFAULT_POLICY = "perceptive"


def shipped_policies() -> list[str]:
    return sorted(p.stem for p in POLICY_DIR.glob("*.pt"))
