import argparse
import json

from prior_common.gait.cli import register
from prior_common.gait.config import SHIPPED_LIBRARY, SHIPPED_SOURCE
from prior_common.gait.templates import GaitLibrary, libraries_equal


def _parse(argv):
    parser = argparse.ArgumentParser(prog="prior")
    register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_sweep_json(capsys):
    args = _parse(["gait", "sweep", "--json"])
    assert args.func(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["max_step_jump_rad"] < 0.05 and report["standing_at_zero"] is True
    assert set(report["stance_ratio"]) == {f"{s:.3f}" for s in GaitLibrary.load(SHIPPED_LIBRARY).nominal_speeds}


def test_build_and_plot(tmp_path, capsys):
    out = tmp_path / "lib.npz"
    args = _parse(["gait", "build", "--source", str(SHIPPED_SOURCE), "--out", str(out)])
    assert args.func(args) == 0
    assert libraries_equal(GaitLibrary.load(out), GaitLibrary.load(SHIPPED_LIBRARY))
    png = tmp_path / "gait.png"
    args = _parse(["gait", "plot", "--out", str(png), "--library", str(out)])
    assert args.func(args) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
