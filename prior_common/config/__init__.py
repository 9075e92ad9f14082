from prior_common.config.presets import ConfigError, config_from_dict, dotted_overrides, load_preset, preset_names
from prior_common.config.schema import PriorConfig

__all__ = ["ConfigError", "PriorConfig", "config_from_dict", "dotted_overrides", "load_preset", "preset_names"]
