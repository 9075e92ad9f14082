"""Arguments several commands share."""

from __future__ import annotations


def add_preset_args(p, default: str = "cpu-small") -> None:
    p.add_argument("--preset", default=default, help="preset name (prior_common/config/presets) or a YAML/JSON path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set env.num_envs=128 (repeatable)")


def load_config(args):
    from prior_common.config import dotted_overrides, load_preset

    return load_preset(args.preset, dotted_overrides(args.overrides))
