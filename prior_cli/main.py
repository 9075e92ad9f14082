"""The `prior` command: one entry point that dispatches to the packages and services.

Each command module exposes `register(subparsers)`; heavy imports happen inside handlers so
`prior --help` stays fast and a sim server never imports torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

# Idle OpenMP threads of torch must sleep, not spin: on a few cores they would take the CPU
# from the sim servers and the env's own thread pool. Set before torch is first imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

COMMAND_MODULES = (
    "prior_cli.sim",  # sim export-mjcf | snapshot
    "prior_common.gait.cli",  # gait build | plot | sweep
    "prior_cli.bench",  # bench sim | e2e | learner | viewer
    "services.sim_server.cli",  # sim-server
    "prior_common.protocol.router",  # router
    "services.learner.cli",  # learner | export
    "services.learner.evaluation.cli",  # eval | curves | ablate | study
    "services.viewer.cli",  # viewer
    "prior_cli.train",  # train (in-process)
    "prior_cli.policy",  # policy-server
    "prior_cli.sim2sim",  # sim2sim
    "prior_cli.ship",  # ship
    "prior_cli.up",  # up
    "prior_cli.config_cmd",  # config show
)


# The module that registers each command: `prior CMD ...` imports only that one, so `prior sim-server`,
# `prior router` and `prior viewer` (what `prior up` starts) never import torch through another command's module
# (tests/security/test_ports.py checks this map against COMMAND_MODULES).
MODULE_OF_COMMAND = {
    "sim": "prior_cli.sim", "gait": "prior_common.gait.cli", "bench": "prior_cli.bench",
    "sim-server": "services.sim_server.cli", "router": "prior_common.protocol.router",
    "learner": "services.learner.cli", "export": "services.learner.cli",
    **dict.fromkeys(("eval", "curves", "ablate", "study"), "services.learner.evaluation.cli"),
    "viewer": "services.viewer.cli", "train": "prior_cli.train", "policy-server": "prior_cli.policy",
    "sim2sim": "prior_cli.sim2sim", "ship": "prior_cli.ship", "up": "prior_cli.up", "config": "prior_cli.config_cmd",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `prior` parser with every command, or (command given and known) with that command's module only."""
    parser = argparse.ArgumentParser(prog="prior", description="PRIOR: perceptive humanoid locomotion as a service")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    modules = (MODULE_OF_COMMAND[command],) if command in MODULE_OF_COMMAND else COMMAND_MODULES
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name and name.startswith(err.name):
                continue  # an optional part that is not installed (e.g. the viewer without viser)
            raise
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from prior_common.supervision import watch_supervisor

    watch_supervisor()  # started by `prior up` (or another supervisor): stop when it is gone
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as err:  # a clear one-line error for config and input problems
        from prior_common.config import ConfigError
        from prior_common.supervision import PortInUseError, port_in_use_from_zenoh

        in_use = err if isinstance(err, PortInUseError) else port_in_use_from_zenoh(
            err, hint="stop that process or choose another --listen endpoint")
        if in_use is not None:  # a second router / viewer / `prior up` on a taken port
            print(f"prior {args.command}: error: {in_use}", file=sys.stderr)
            return 2
        if isinstance(err, (ConfigError, FileNotFoundError, ValueError)):
            print(f"prior {args.command}: error: {err}", file=sys.stderr)
            return 2
        if type(err).__name__ == "ZError":  # e.g. no router at --connect, a refused login or certificate
            text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", " ".join(str(err).split()))
            print(f"prior {args.command}: error: zenoh: {text}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
