"""`--preset` / `--set` for every command that builds a config (the learner, sim servers, `prior up`, ...),
with one default preset: the one that walks out of the box, so a learner and sim servers started by
hand build the same system as `prior up`."""

from __future__ import annotations

import argparse

DEFAULT_PRESET = "flat-blind"  # its shipped policy walks (prior_common/policies)


def add_preset_args(p: argparse.ArgumentParser, default: str | None = DEFAULT_PRESET, help: str | None = None) -> None:
    p.add_argument("--preset", default=default,
                   help=help or f"preset name (prior_common/config/presets) or a YAML/JSON path (default: {default})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set env.num_envs=128 (repeatable)")


def load_config(args: argparse.Namespace):
    """The PriorConfig of `args.preset` with `args.overrides` (--set) applied."""
    from prior_common.config.presets import dotted_overrides, load_preset

    return load_preset(args.preset, dotted_overrides(args.overrides) if args.overrides else None)
