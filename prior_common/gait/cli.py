"""`prior gait …` subcommands: build, plot, sweep, stride. `register(subparsers)` adds them."""

from __future__ import annotations

import argparse
import json
import sys

from prior_common.gait.config import SHIPPED_SOURCE, GaitConfig


def _generator(args, dt: float):
    from prior_common.gait.generator import GaitGenerator

    return GaitGenerator(args.library, GaitConfig(), num_envs=1, dt=dt)


def cmd_build(args) -> int:
    from prior_common.gait.build import build_library

    lib = build_library(args.source, args.out, GaitConfig())
    for t in lib.walks:
        print(f"{t.name:>12}: {t.nominal_speed:.3f} m/s  T {t.period:.3f} s  ρ {t.stance_ratio:.3f}")
    print(f"wrote {args.out} ({len(lib.walks)} walking templates + stand)")
    return 0


def cmd_plot(args) -> int:
    from prior_common.gait.plot import plot_gait

    print(f"wrote {plot_gait(_generator(args, 1.0 / args.rate), args.out)}")
    return 0


def cmd_sweep(args) -> int:
    from prior_common.gait.sweep import sweep_report

    report = sweep_report(_generator(args, 1.0 / args.rate), args.max_speed, args.duration, args.rate)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k}: {v}")
    return 0 if report["max_step_jump_rad"] < 0.05 and report["standing_at_zero"] else 1


def cmd_stride(args) -> int:
    from prior_common.gait.calibration import plot_stride, stride_report

    report = stride_report(GaitConfig(calibration_bridge_speed=args.bridge_speed))
    if args.out:
        report["plot"] = plot_stride(report, args.out)
    print(json.dumps(report) if args.json else "\n".join(f"{k}: {v}" for k, v in report.items()))
    return 0


def register(subparsers) -> argparse.ArgumentParser:
    gait = subparsers.add_parser("gait", help="reference gait templates: build, plot, sweep, stride")
    sub = gait.add_subparsers(dest="gait_command", required=True)

    p = sub.add_parser("build", help="build a template library from motion data")
    p.add_argument("--source", action="append", required=True,
                   help=f"Schwartz json, GMR .pkl, .npz, or a folder of them (repeatable); shipped: {SHIPPED_SOURCE}")
    p.add_argument("--out", required=True, help="library file to write (.npz)")
    p.set_defaults(func=cmd_build)

    for name, func, help_ in (("plot", cmd_plot, "plot templates and a speed ramp"),
                              ("sweep", cmd_sweep, "ramp 0 → max → 0 and report smoothness")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--library", default=None, help="library .npz (default: the shipped one)")
        p.add_argument("--rate", type=float, default=50.0, help="control rate (Hz)")
        p.set_defaults(func=func)
    plot = sub.choices["plot"]
    plot.add_argument("--out", required=True, help="PNG file")
    sweep = sub.choices["sweep"]
    sweep.add_argument("--json", action="store_true", help="print one JSON object")
    sweep.add_argument("--max-speed", type=float, default=None, help="m/s (default: fastest template)")
    sweep.add_argument("--duration", type=float, default=10.0, help="s")
    p = sub.add_parser("stride", help="stride speed of the reference on the Z1, raw and calibrated")
    p.add_argument("--bridge-speed", type=float, default=GaitConfig().calibration_bridge_speed,
                   help="gait.calibration_bridge_speed (m/s)")
    p.add_argument("--out", default=None, help="PNG file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_stride)
    return gait


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="prior")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["gait", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)
