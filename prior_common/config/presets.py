"""Named presets: YAML (or JSON) files that override PriorConfig's defaults.

A preset may name another with `base:`; its keys are merged over the base's, recursively.
Variants (the paper's ablations) are a few overridden keys on top of `paper`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from prior_common.config.schema import PriorConfig

PRESET_DIR = Path(__file__).parent / "presets"


class ConfigError(ValueError):
    """A preset or override that does not validate; the message names the field."""


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def deep_merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


MAX_CONFIG_BYTES = 1 << 20  # presets are a few kB


def _read(path: Path) -> dict:
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: larger than a config file may be ({MAX_CONFIG_BYTES >> 10} KiB)")
    text = path.read_text()
    data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path.name}: a preset must be a mapping, got {type(data).__name__}")
    return data


def _resolve(name_or_path: str, seen: tuple[str, ...] = ()) -> dict:
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESET_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(f"unknown preset {name_or_path!r}; known: {', '.join(preset_names())}")
    elif not path.exists():
        raise ConfigError(f"preset file {name_or_path} does not exist")
    if str(path) in seen:
        raise ConfigError(f"preset {name_or_path!r} inherits from itself")
    data = _read(path)
    base = data.pop("base", None)
    if base is not None:
        data = deep_merge(_resolve(str(base), seen + (str(path),)), data)
    return data


def _format(err: ValidationError, source: str) -> str:
    lines = [f"invalid configuration ({source}):"]
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "<root>"
        lines.append(f"  {field}: {e['msg']}")
    return "\n".join(lines)


def load_preset(name_or_path: str = "cpu-small", overrides: dict[str, Any] | None = None) -> PriorConfig:
    """A validated PriorConfig from a preset name (presets/NAME.yaml) or a YAML/JSON path."""
    data = _resolve(name_or_path)
    if overrides:
        data = deep_merge(data, overrides)
    data.setdefault("name", Path(name_or_path).stem)
    try:
        return PriorConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format(err, name_or_path)) from None


def config_from_dict(data: dict, source: str = "dict") -> PriorConfig:
    try:
        return PriorConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None


def dotted_overrides(items: list[str]) -> dict:
    """`a.b.c=value` strings (value parsed as YAML) to a nested dict, for --set on the CLI."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        node = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(raw)
    return out
