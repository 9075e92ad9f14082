"""Shared CLI helpers (the --preset/--set arguments live in prior_common.config.cli_args, beside the
config they build, so the services use them without importing prior_cli)."""

from prior_common.config.cli_args import DEFAULT_PRESET, add_preset_args, load_config  # noqa: F401
