"""The policies shipped with the package: <name>.pt (weights and config, loaded with
torch.load(weights_only=True)), <name>.png (training curves) and <name>.json (the command and
commit that trained it). Torch-free, so commands can name the default without importing torch."""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).parent
DEFAULT_POLICY = "flat-blind"  # = prior_common.config.cli_args.DEFAULT_PRESET; what `prior up`, `prior viewer` and `prior eval` use when none is named


def shipped_policies() -> list[str]:
    return sorted(p.stem for p in POLICY_DIR.glob("*.pt"))
