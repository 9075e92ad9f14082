"""`prior config show`: a resolved preset (every field, its bases and defaults filled in), or only
the fields where it differs from another preset, so a reader sees what `cpu-small` or `flat-blind`
changes against `paper`."""

from __future__ import annotations

import json

from prior_cli.common import add_preset_args, load_config

ABSENT = object()  # a key one side's dict does not have (a reward term, a per-joint gain)


def register(sub) -> None:
    p = sub.add_parser("config", help="inspect the resolved configuration of a preset")
    csub = p.add_subparsers(dest="config_command", required=True, metavar="COMMAND")
    s = csub.add_parser("show", help="print a resolved preset (YAML), or with --diff BASE only what differs from BASE")
    add_preset_args(s)
    s.add_argument("--diff", metavar="BASE", default=None,
                   help="print only the dotted keys whose value differs from preset BASE (resolved without --set), "
                        "as `key: base -> preset`")
    s.add_argument("--json", action="store_true", help="JSON instead of YAML (with --diff: {key: [base, preset]}, "
                                                       "null where a side lacks the key)")
    s.set_defaults(func=cmd_show)


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested dicts to {dotted.key: leaf}; lists stay leaves (compared by value)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def diff(base: dict, other: dict) -> dict:
    """{dotted key: (base value, other value)} where they differ (ABSENT where a side lacks it), in schema order."""
    a, b = flatten(base), flatten(other)
    keys = list(b) + [k for k in a if k not in b]
    pairs = {k: (a.get(k, ABSENT), b.get(k, ABSENT)) for k in keys}
    return {k: pair for k, pair in pairs.items() if pair[0] != pair[1]}


def _text(value) -> str:
    return "(absent)" if value is ABSENT else json.dumps(value, ensure_ascii=False)


def cmd_show(args) -> int:
    from prior_common.config import load_preset

    # mode="json": tuples become lists and paths strings, so YAML and JSON write them plainly
    # and a value compares equal whichever way a preset spelled it.
    data = load_config(args).model_dump(mode="json")
    if args.diff is None:
        if args.json:
            print(json.dumps(data, indent=2, ensure_ascii=False))
        else:
            import yaml

            print(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), end="")
        return 0
    changed = diff(load_preset(args.diff).model_dump(mode="json"), data)
    if args.json:
        print(json.dumps({k: [None if v is ABSENT else v for v in pair] for k, pair in changed.items()},
                         indent=2, ensure_ascii=False))
    else:
        for key, (was, now) in changed.items():
            print(f"{key}: {_text(was)} -> {_text(now)}")
    return 0
