"""`prior config show`: the resolved preset, its difference from another, --set and the error path."""

import json

import yaml

from prior_cli.config_cmd import ABSENT, diff
from prior_cli.main import main
from prior_common.config import config_from_dict, load_preset


def run(capsys, *argv):
    rc = main(["config", "show", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_diff_names_what_flat_blind_changes_and_nothing_shared(capsys):
    rc, out, _ = run(capsys, "--preset", "flat-blind", "--diff", "paper")
    assert rc == 0
    lines = dict(line.split(": ", 1) for line in out.splitlines())
    assert lines["sensors.depth.enabled"] == "true -> false"
    assert lines["learner.use_depth"] == "true -> false"
    assert lines["rewards.terms.gait_pos.weight"] == "0.1 -> 1.0"  # nested dicts as dotted keys
    assert lines["learner.actor_hidden_dims"] == "[512, 256, 128] -> [256, 128, 128]"
    # fields both presets share are left out, lists and tuples included
    for shared in ("learner.gamma", "robot.action_scale", "sensors.depth.crop", "terrain.rows"):
        assert shared not in lines

    rc, out, _ = run(capsys, "--preset", "flat-blind", "--diff", "paper", "--json")
    changed = json.loads(out)
    assert rc == 0 and changed["sensors.depth.enabled"] == [True, False]
    assert set(changed) == set(lines)


def test_a_preset_against_itself_differs_nowhere(capsys):
    assert run(capsys, "--preset", "cpu-small", "--diff", "cpu-small") == (0, "", "")


def test_show_round_trips(capsys):
    rc, out, _ = run(capsys, "--preset", "paper")
    assert rc == 0 and config_from_dict(yaml.safe_load(out)) == load_preset("paper")
    rc, out, _ = run(capsys, "--preset", "flat-blind", "--json")
    assert rc == 0 and config_from_dict(json.loads(out)) == load_preset("flat-blind")


def test_set_is_applied(capsys):
    rc, out, _ = run(capsys, "--preset", "paper", "--set", "env.num_envs=7", "--set", "sensors.depth.enabled=false")
    data = yaml.safe_load(out)
    assert rc == 0 and data["env"]["num_envs"] == 7 and data["learner"]["use_depth"] is False  # it follows the sensor
    rc, out, _ = run(capsys, "--preset", "paper", "--diff", "paper", "--set", "env.num_envs=7")
    assert rc == 0 and out == "env.num_envs: 1024 -> 7\n"  # --set changes the preset, not the base


def test_unknown_preset_is_a_one_line_error(capsys):
    for argv in (["--preset", "no-such-preset"], ["--preset", "paper", "--diff", "no-such-preset"]):
        rc, out, err = run(capsys, *argv)
        assert rc != 0 and out == ""
        assert err.count("\n") == 1 and "unknown preset 'no-such-preset'" in err and "paper" in err


def test_diff_flattens_and_compares_by_value():
    base = {"a": {"b": [1, 2], "c": {"d": 1.0}}, "gains": {"knee": 200.0}}
    other = {"a": {"b": [1, 2], "c": {"d": 2.0}}, "gains": {"hip": 60.0}}
    assert diff(base, other) == {"a.c.d": (1.0, 2.0), "gains.hip": (ABSENT, 60.0), "gains.knee": (200.0, ABSENT)}
