"""The `prior` command: one entry point that dispatches to the packages and services.

Each command module exposes `register(subparsers)`; heavy imports happen inside handlers so
`prior --help` stays fast and a sim server never imports torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prior", description="PRIOR: perceptive humanoid locomotion as a service")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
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
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as err:  # a clear one-line error for config and input problems
        from prior_common.config import ConfigError

        if isinstance(err, (ConfigError, FileNotFoundError, ValueError)):
            print(f"prior {args.command}: error: {err}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
