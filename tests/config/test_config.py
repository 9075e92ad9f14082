"""The config tree: defaults, presets (YAML/JSON, `base:` inheritance) and field-naming errors."""

import json

import pytest

from prior_common.config import ConfigError, PriorConfig, config_from_dict, dotted_overrides, load_preset, preset_names
from prior_common.config.schema import GAIT_TERMS, LANDING_TERMS, default_reward_terms
from prior_common.env.rewards import REWARD_FUNCTIONS


def test_defaults_validate_and_round_trip():
    cfg = PriorConfig()
    again = config_from_dict(cfg.model_dump(mode="json"))
    assert again == cfg
    assert cfg.env.control_dt == pytest.approx(0.02) and cfg.env.decimation == 4
    assert cfg.sensors.depth.crop == (36, 64) and cfg.sensors.depth.full_resolution == (45, 80)
    assert cfg.sensors.height_scan.shape == (17, 11)
    assert set(cfg.rewards.terms) <= set(REWARD_FUNCTIONS)


def test_paper_landing_weights():
    t = default_reward_terms()
    expected = {"feet_air_time": 1.25, "feet_slide": -0.10, "double_air": -1.00, "swing_height": -20.0,
                "stumble": -30.0, "foot_edge": -2.00}
    assert {k: t[k].weight for k in LANDING_TERMS} == expected


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_validates(name):
    cfg = load_preset(name)
    assert isinstance(cfg, PriorConfig) and cfg.name == name


def test_paper_and_cpu_small_presets():
    names = preset_names()
    assert {"paper", "cpu-small"} <= set(names)
    paper, small = load_preset("paper"), load_preset("cpu-small")
    assert paper.env.num_envs == 1024
    assert {k: w for k, w in paper.terrain.proportions.items() if w > 0} == {
        "pyramid_stairs": 0.2, "inverted_stairs": 0.2, "boxes": 0.2, "plane": 0.1}
    assert small.env.num_envs < paper.env.num_envs
    assert small.terrain == paper.terrain  # inherited through `base: paper`


@pytest.mark.parametrize("preset, off", [("no-ref-gait", GAIT_TERMS), ("no-landing-reward", LANDING_TERMS)])
def test_ablation_presets_switch_off_only_their_terms(preset, off):
    """A preset's `rewards.terms` override the default terms one by one (schema.RewardsConfig), so an
    ablation that zeroes its terms keeps every other term as it was."""
    if preset not in preset_names():
        pytest.skip(f"no {preset} preset")
    on = lambda c: {k for k, t in c.rewards.terms.items() if t.weight != 0}  # noqa: E731
    assert on(load_preset(preset)) == on(load_preset("paper")) - set(off)


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        load_preset("nope")


def test_yaml_and_json_files_with_base_inheritance(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("terrain:\n  rows: 3\n  cols: 5\nenv:\n  num_envs: 8\n")
    child = tmp_path / "child.json"
    child.write_text(json.dumps({"base": str(base), "terrain": {"cols": 6}, "seed": 4}))
    cfg = load_preset(str(child))
    assert (cfg.terrain.rows, cfg.terrain.cols, cfg.env.num_envs, cfg.seed) == (3, 6, 8, 4)
    assert cfg.name == "child"
    over = load_preset(str(child), overrides=dotted_overrides(["env.num_envs=2", "terrain.rows=4"]))
    assert (over.env.num_envs, over.terrain.rows, over.terrain.cols) == (2, 4, 6)
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"base: {loop}\n")
    with pytest.raises(ConfigError, match="inherits from itself"):
        load_preset(str(loop))
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_preset(str(bad))
    with pytest.raises(ConfigError, match="does not exist"):
        load_preset(str(tmp_path / "missing.yaml"))


def test_dotted_overrides():
    assert dotted_overrides(["a.b.c=1", "a.d=[1, 2]", "e=x"]) == {"a": {"b": {"c": 1}, "d": [1, 2]}, "e": "x"}
    with pytest.raises(ConfigError, match="key=value"):
        dotted_overrides(["novalue"])


INVALID = [
    ({"terrain": {"rows": 0}}, "terrain.rows"),
    ({"terrain": {"proportions": {"lava": 1.0}}}, "terrain.proportions"),
    ({"terrain": {"max_init_level": 12}}, "terrain"),
    ({"sensors": {"depth": {"crop": [50, 64]}}}, "sensors.depth"),
    ({"sensors": {"depth": {"crop": [36, 100]}}}, "sensors.depth"),
    ({"sensors": {"depth": {"fovy_deg": 200}}}, "sensors.depth.fovy_deg"),
    ({"sensors": {"depth": {"hole_prob": 1.5}}}, "sensors.depth.hole_prob"),
    ({"rewards": {"terms": {"fly_high": {"weight": 1.0}}}}, "rewards.terms"),
    ({"rewards": {"terms": {"alive": {"weight": "much"}}}}, "rewards.terms.alive.weight"),
    ({"robot": {"kp": -1}}, "robot.kp"),
    ({"robot": {"kp_overrides": {"left_tail": 10.0}}}, "robot.kp_overrides"),
    ({"commands": {"lin_vel_x": [1.0, -1.0]}}, "commands.lin_vel_x"),
    ({"randomization": {"friction": [1.5, 0.2]}}, "randomization.friction"),
    ({"env": {"num_envs": 0}}, "env.num_envs"),
    ({"env": {"decimation": 0}}, "env.decimation"),
    ({"sensors": {"depth": {"colour": True}}}, "sensors.depth.colour"),
    ({"bogus": 1}, "bogus"),
    # accepted once, then a crash deep in numpy / MuJoCo / torch or a silently wrong run
    ({"sensors": {"depth": {"bias": [0.04, -0.04]}}}, "sensors.depth.bias"),
    ({"sensors": {"noise": {"joint_vel": -1.0}}}, "sensors.noise.joint_vel"),
    ({"sensors": {"height_scan": {"size": [-1.6, 1.0]}}}, "sensors.height_scan.size"),
    ({"sensors": {"height_scan": {"resolution": 1e-4}}}, "sensors.height_scan"),
    ({"rewards": {"terms": {"track_ang_vel_z": {"params": {"sigma": 0.0}}}}}, "track_ang_vel_z.params: sigma"),
    ({"rewards": {"terms": {"stumble": {"params": {"ratio": ["a"]}}}}}, "stumble.params"),
    ({"rewards": {"terms": {"base_height": {"params": {"scan_weight": 5.0}}}}}, "scan_weight must be in [0, 1]"),
    ({"rewards": {"terms": {"alive": {"weight": float("inf")}}}}, "rewards.terms.alive.weight"),
    ({"randomization": {"link_mass": [-1.0, -0.5]}}, "randomization.link_mass"),
    ({"randomization": {"armature": [-0.01, 0.01]}}, "randomization.armature"),
    ({"robot": {"kp_overrides": {"left_knee": -50.0}}}, "robot.kp_overrides.left_knee"),
    ({"seed": -1}, "seed"),
    ({"commands": {"resample_s": 0.001}}, "commands.resample_s"),
    ({"env": {"episode_s": 0.001}}, "env.episode_s"),
    ({"randomization": {"push_interval_s": 0.001}}, "randomization.push_interval_s"),
    ({"commands": {"min_speed": 5.0}}, "commands.min_speed"),
    ({"learner": {"gamma": float("nan")}}, "learner.gamma"),
    ({"learner": {"lam": -1.0}}, "learner.lam"),
    ({"learner": {"actor_hidden_dims": []}}, "learner.actor_hidden_dims"),
    ({"learner": {"estimator": {"gru_dim": 0}}}, "learner.estimator.gru_dim"),
    ({"learner": {"estimator": {"depth_strides": [0, 2, 2]}}}, "learner.estimator.depth_strides"),
    ({"learner": {"estimator": {"depth_kernel_sizes": [5]}}}, "one entry per conv layer"),
    ({"gait": {"ankle_joints": ["nose"]}}, "gait.ankle_joints"),
    ({"gait": {"ankle_joints": []}}, "gait.ankle_joints"),
    ({"sensors": {"depth": {"delay_s": 100.0}}}, "sensors.depth.delay_s"),
    # a param at its neutral value on a term that does not read it is still a misspelling
    ({"rewards": {"terms": {"orientation": {"params": {"bearing_weight": 0.0}}}}}, "orientation takes no params"),
]


@pytest.mark.parametrize("data, field", INVALID, ids=[f for _, f in INVALID])
def test_invalid_value_names_the_field(data, field):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data, "test")
    msg = str(err.value)
    assert field in msg, msg
    assert "test" in msg  # the source is named too


def test_unknown_reward_term_message_names_the_term():
    with pytest.raises(ConfigError, match="fly_high"):
        config_from_dict({"rewards": {"terms": {"fly_high": {"weight": 1.0}}}})


def test_a_neutral_direction_weight_is_the_config_that_never_named_it():
    named = config_from_dict({"rewards": {"terms": {"track_lin_vel_xy": {"params": {"bearing_weight": 0.0}}}}})
    assert "bearing_weight" not in named.rewards.terms["track_lin_vel_xy"].params
    assert named == PriorConfig()


def test_validate_assignment():
    cfg = PriorConfig()
    with pytest.raises(ValueError, match="num_envs"):
        cfg.env.num_envs = 0


def test_use_depth_is_the_depth_sensor_unless_set_and_never_disagrees():
    from prior_common.config import ConfigError

    assert load_preset("paper", {"sensors": {"depth": {"enabled": False}}}).learner.use_depth is False
    assert load_preset("paper").learner.use_depth is True
    with pytest.raises(ConfigError, match="learner.use_depth is False but sensors.depth.enabled is True"):
        load_preset("paper", {"learner": {"use_depth": False}})
    with pytest.raises(ConfigError, match="use_depth is True but sensors.depth.enabled is False"):
        load_preset("flat-blind", {"learner": {"use_depth": True}})


def test_one_seed_drives_the_learner_and_the_terrain_unless_set():
    default = load_preset("paper")
    assert (default.seed, default.learner.seed, default.terrain.seed) == (0, 1, 0)  # the former separate defaults
    moved = load_preset("paper", {"seed": 7})
    assert (moved.learner.seed, moved.terrain.seed) == (8, 7)
    pinned = load_preset("paper", {"seed": 7, "learner": {"seed": 3}})
    assert pinned.learner.seed == 3


def test_gait_lambdas_are_term_params_and_old_records_migrate():
    cfg = load_preset("cpu-small")
    assert cfg.rewards.terms["gait_pos"].params["lambda"] == 2.0
    assert cfg.rewards.terms["gait_ankle"].params["lambda"] == 20.0
    old = load_preset("paper").model_dump(mode="json")
    for term in ("gait_pos", "gait_vel", "gait_delta", "gait_ankle", "gait_contact"):
        old["rewards"]["terms"][term]["params"] = {}
    old["gait"]["reward_lambdas"] = {"pos": 2.0, "vel": 4.0, "delta": 5.0, "ankle": 20.0, "contact": 3.0}
    migrated = config_from_dict(old)
    assert migrated.rewards.terms["gait_pos"].params == {"lambda": 2.0}
    with pytest.raises(ConfigError, match="lambda must be > 0"):
        load_preset("paper", {"rewards": {"terms": {"gait_vel": {"weight": 0.1, "params": {"lambda": -1}}}}})
