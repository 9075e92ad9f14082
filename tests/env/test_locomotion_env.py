"""LocomotionEnv: observation layout, seeding, divergence, partial resets, curriculum."""

import mujoco
import numpy as np
import pytest

from prior_common.env.commands import commanded_distance, heading_yaw_rate, integrate_commanded_pose
from prior_common.env import LocomotionEnv
from prior_common.env import observations as O
from prior_common.robot import constants as C
from tests.env.env_helpers import CLEAN, PLANE, make_config, quat_yaw_roll_pitch

N = 4


def _env(*overrides, n=N, seed=0, threads=1, **kw) -> LocomotionEnv:
    return LocomotionEnv(make_config(*overrides), num_envs=n, num_threads=threads, seed=seed, **kw)


def _actions(rng, n=N, scale=0.3):
    return (rng.standard_normal((n, 12)) * scale).astype(np.float32)


def _rot(quat):
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return R.reshape(3, 3)


def _leg_adr(model):
    ids = [model.joint(n).id for n in C.LEG_JOINT_NAMES]
    return model.jnt_qposadr[ids], model.jnt_dofadr[ids]


# ---- observations ---------------------------------------------------------------------------

def test_observation_spec_matches_observations():
    env = _env()
    obs = env.reset()
    spec = env.observation_spec
    assert set(obs) == set(spec)
    for key, (shape, dtype) in spec.items():
        assert obs[key].shape == (N,) + tuple(shape), key
        assert obs[key].dtype == np.dtype(dtype), key
        assert np.all(np.isfinite(obs[key])), key
    assert spec["proprio"][0] == (45,) and spec["height_scan"][0] == (187,) and spec["depth"][0] == (36, 64)
    assert "depth" not in _env({"sensors": {"depth": {"enabled": False}}}, n=1).reset()


def test_proprio_layout_is_45d_in_the_documented_order():
    assert [name for name, _ in O.PROPRIO_LAYOUT] == [
        "ang_vel", "projected_gravity", "command", "joint_pos", "joint_vel", "prev_action"]
    assert sum(k for _, k in O.PROPRIO_LAYOUT) == O.PROPRIO_DIM == 45
    env = _env(CLEAN)
    env.reset()
    actions = _actions(np.random.default_rng(0))
    actions[0, 0] = 25.0  # clipped to clip_actions
    obs, *_ = env.step(actions)
    p = obs["proprio"].astype(np.float64)
    assert np.array_equal(obs["proprio"], obs["proprio_clean"])  # noise off
    qadr, dadr = _leg_adr(env.model)
    qpos, qvel = env.qpos.copy(), env.qvel.copy()
    sl = {}
    start = 0
    for name, k in O.PROPRIO_LAYOUT:
        sl[name] = slice(start, start + k)
        start += k
    for i in range(N):
        R = _rot(qpos[i, 3:7])
        assert p[i, sl["ang_vel"]] == pytest.approx(qvel[i, 3:6] * 0.25, abs=1e-6)  # body-frame ω of the free joint
        assert p[i, sl["projected_gravity"]] == pytest.approx(R.T @ [0, 0, -1], abs=1e-6)
        assert p[i, sl["command"]] == pytest.approx(env.commands[i] * [2.0, 2.0, 0.25], abs=1e-6)
        assert p[i, sl["joint_pos"]] == pytest.approx(qpos[i, qadr] - C.DEFAULT_JOINT_POS[:12], abs=1e-6)
        assert p[i, sl["joint_vel"]] == pytest.approx(qvel[i, dadr] * 0.05, abs=1e-5)
        expected_a = np.clip(actions[i], -env.cfg.robot.clip_actions, env.cfg.robot.clip_actions)
        assert p[i, sl["prev_action"]] == pytest.approx(expected_a, abs=1e-6)
        assert obs["base_lin_vel"][i] == pytest.approx(R.T @ qvel[i, :3], abs=1e-5)
    assert p[0, sl["prev_action"]][0] == pytest.approx(env.cfg.robot.clip_actions)


def test_known_pose_gives_known_gravity_and_height_scan():
    env = _env(CLEAN, PLANE, n=2)
    env.reset()
    q = env.qpos[1].copy()
    q[:3], q[3:7] = (0.2, 0.1, 0.9), quat_yaw_roll_pitch(yaw=1.0, roll=0.3)
    env.qpos[1] = q
    env.batch.forward()
    obs = env._observe()
    g = obs["proprio"][1, 3:6]
    assert g == pytest.approx([0.0, -np.sin(0.3), -np.cos(0.3)], abs=1e-6)  # yaw does not enter
    assert np.allclose(obs["height_scan"][1], 0.9 - 0.5, atol=1e-6)  # flat floor under a 0.9 m base
    assert obs["privileged"][1, 5] == pytest.approx(0.9, abs=1e-6)  # base height above terrain


def test_proprio_noise_only_on_noisy_entries():
    env = _env()  # noise on
    obs = env.reset()
    for _ in range(2):
        obs, *_ = env.step(np.zeros((N, 12), np.float32))
    diff = obs["proprio"] - obs["proprio_clean"]
    scale = O.proprio_noise_scale(env.cfg.sensors.noise)
    assert np.all(np.abs(diff) <= scale + 1e-6)
    assert np.all(diff[:, 6:9] == 0) and np.all(diff[:, 33:45] == 0)  # command and previous action
    assert np.all(np.abs(diff[:, :6]).max(axis=0) > 0) and np.abs(diff[:, 9:33]).max() > 0


# ---- seeding --------------------------------------------------------------------------------

def _rollout(env, steps=20, seed=0):
    rng = np.random.default_rng(seed)
    out = [env.reset()]
    rewards, dones = [], []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(_actions(rng))
        out.append(obs)
        rewards.append(r)
        dones.append(term | trunc)
    return out, np.array(rewards), np.array(dones)


def test_same_seed_gives_identical_observations():
    a, ra, da = _rollout(_env(seed=7))
    b, rb, db = _rollout(_env(seed=7, threads=2))  # and the thread count does not matter
    for oa, ob in zip(a, b):
        assert oa.keys() == ob.keys()
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
    assert np.array_equal(ra, rb) and np.array_equal(da, db)
    c, rc, _ = _rollout(_env(seed=8))
    assert not np.array_equal(a[-1]["proprio"], c[-1]["proprio"])


# ---- divergence and partial resets ------------------------------------------------------------

def _twins(seed=3, *overrides):
    a, b = _env(*overrides, seed=seed), _env(*overrides, seed=seed)
    a.reset(), b.reset()
    for _ in range(2):
        zeros = np.zeros((N, 12), np.float32)
        a.step(zeros), b.step(zeros)
    return a, b


NOISE_FREE_KEYS = ("proprio_clean", "base_lin_vel", "height_scan", "privileged")


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e6])
def test_injected_divergence_terminates_and_resets_that_env_only(value, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the cwd
    a, b = _twins()
    k = 2
    qv = a.qvel[k].copy()
    qv[8] = value
    a.qvel[k] = qv
    zeros = np.zeros((N, 12), np.float32)
    obs_a, r_a, term_a, trunc_a, info_a = a.step(zeros)
    obs_b, r_b, term_b, trunc_b, _ = b.step(zeros)
    assert not term_b.any() and not trunc_b.any()
    assert term_a[k] and not trunc_a[k]
    others = np.arange(N) != k
    assert not term_a[others].any() and not trunc_a[others].any()
    assert info_a["log"]["termination/diverged"] == 1.0
    # env k starts a fresh, finite episode; the others go on exactly as in the untouched twin
    assert a.episode_length[k] == 0 and np.array_equal(a.episode_length[others], b.episode_length[others])
    assert np.all(a.episode_length[others] == 3)
    for key, v in obs_a.items():
        assert np.all(np.isfinite(v)), key
    assert np.all(np.isfinite(a.qpos)) and np.all(np.isfinite(a.qvel)) and np.abs(a.qvel[k]).max() < 10
    assert np.array_equal(a.qpos[others], b.qpos[others]) and np.array_equal(a.qvel[others], b.qvel[others])
    for key in NOISE_FREE_KEYS:
        assert np.array_equal(obs_a[key][others], obs_b[key][others]), key
    assert np.array_equal(r_a[others], r_b[others])
    # and it keeps running
    obs, r, term, trunc, _ = a.step(zeros)
    assert np.all(np.isfinite(obs["proprio"])) and not term[k]


@pytest.mark.parametrize("value", [np.nan, 1e20])
def test_reward_and_log_are_finite_when_an_env_diverges(value, tmp_path, monkeypatch):
    """BUG (locomotion_env.py): after a NaN the reward of the diverged env is NaN, because
    `torques`, `foot_pos`, `foot_force` and `foot_edge_distance` of the StepState are not sanitised
    (joint_torque and feet_distance come out NaN); a huge finite qvel overflows the squared terms to
    inf. `info["log"]["tracking/lin_vel_error"]` is NaN too (_log averages over every env's qvel).
    A non-finite reward poisons the learner's returns and `episode/return`."""
    monkeypatch.chdir(tmp_path)
    a, _ = _twins()
    qv = a.qvel[1].copy()
    qv[8] = value
    a.qvel[1] = qv
    _, reward, term, _, info = a.step(np.zeros((N, 12), np.float32))
    assert term[1]
    assert np.all(np.isfinite(reward)), reward
    bad_log = {k: v for k, v in info["log"].items() if not np.isfinite(v)}
    assert not bad_log, bad_log


def test_timeout_resets_only_that_env_and_is_not_a_failure():
    a, b = _twins()
    k = 1
    a.episode_length[k] = a.max_episode_length - 1
    b.episode_length[k] = a.max_episode_length - 1 - 10  # the twin goes on
    ret_before = a.episode_return[k]
    zeros = np.zeros((N, 12), np.float32)
    obs_a, r_a, term_a, trunc_a, info_a = a.step(zeros)
    a2, _, _, _, _ = b.step(zeros)
    assert list(trunc_a) == [i == k for i in range(N)] and not term_a.any()
    assert info_a["time_outs"][k] and info_a["log"]["episode/length"] == pytest.approx(a.cfg.env.episode_s)
    assert info_a["log"]["episode/return"] == pytest.approx(ret_before + r_a[k], rel=1e-5)
    others = np.arange(N) != k
    assert a.episode_length[k] == 0 and np.all(a.episode_length[others] == 3)
    assert np.array_equal(a.qpos[others], b.qpos[others])
    assert not np.array_equal(a.qpos[k], b.qpos[k]) and b.episode_length[k] == a.max_episode_length - 10
    # the observation of the reset env describes its new episode
    assert obs_a["proprio_clean"][k, 6:9] == pytest.approx(a.commands[k] * [2.0, 2.0, 0.25], abs=1e-6)
    assert np.all(obs_a["proprio_clean"][k, 33:45] == 0)  # no previous action in a new episode


def test_episode_return_done_reports_the_finished_episode():
    """BUG (locomotion_env.py, step): info["episode_return_done"] is read after reset_ids() has zeroed
    episode_return of the done envs, so it is always 0. Read it before the reset (as _log does)."""
    env = _env(seed=3)
    env.reset()
    total = np.zeros(N)
    for _ in range(5):
        _, r, *_ = env.step(np.zeros((N, 12), np.float32))
        total += r
    env.episode_length[0] = env.max_episode_length - 1
    _, r, _, trunc, info = env.step(np.zeros((N, 12), np.float32))
    assert trunc[0]
    assert info["episode_return_done"] == pytest.approx([total[0] + r[0]], rel=1e-6)


def test_reset_ids_leaves_other_envs_alone():
    a, b = _twins()
    a.reset_ids(np.array([0, 3]))
    assert np.array_equal(a.qpos[1:3], b.qpos[1:3]) and np.array_equal(a.qvel[1:3], b.qvel[1:3])
    assert list(a.episode_length) == [0, 2, 2, 0]
    assert np.array_equal(a.commands[1:3], b.commands[1:3])
    a.reset_ids(np.array([], dtype=np.int64))  # nothing to do
    assert list(a.episode_length) == [0, 2, 2, 0]


# ---- the terrain curriculum as the env drives it ------------------------------------------------

def _curriculum_env(**env_cfg):
    """Env 0 on a plane column, env 1 on a boxes column, both starting at level 0 of 4."""
    cfg = {"terrain": {"rows": 4, "cols": 2, "proportions": {"plane": 1.0, "boxes": 1.0}}, "env": env_cfg}
    env = _env(cfg, n=2)
    env.reset()
    assert np.all(env.curriculum.levels == 0)
    assert [env.grid.kinds[c] for c in env.tile[:, 1]] == ["plane", "boxes"]
    return env


def _walk(env, i, dx):
    q = env.qpos[i].copy()
    q[0] += dx
    env.qpos[i] = q


def test_teleported_robot_is_promoted_at_reset():
    env = _curriculum_env()
    col = env.tile[1, 1]
    _walk(env, 1, 5.0)  # more than half an 8 m tile
    env.reset_ids(np.array([1]))
    assert list(env.curriculum.levels) == [0, 1]
    assert tuple(env.tile[1]) == (1, col) and tuple(env.tile[0]) == (0, env.tile[0, 1])
    # the env now simulates the boxes of its new tile
    g = env.idx.box_geoms
    used = env.grid.box_size[1, col, :, 2] > 0
    assert used.sum() == env.cfg.terrain.box_count
    assert np.allclose(env.geom_size[1, g][used], env.grid.box_size[1, col][used])
    assert np.allclose(env.geom_pos[1, g][used], env.grid.box_pos[1, col][used])
    assert not np.allclose(env.grid.box_size[0, col], env.grid.box_size[1, col])


def test_promotion_through_a_time_out_in_step():
    env = _curriculum_env()
    _walk(env, 0, 4.5)  # env 0 is on flat ground: the jump does not make it fall
    env.episode_length[0] = env.max_episode_length - 1
    _, _, term, trunc, info = env.step(np.zeros((2, 12), np.float32))
    assert trunc[0] and not term[0]
    assert env.curriculum.levels[0] == 1 and env.tile[0, 0] == 1
    # the log of a step is taken before that step's resets: the new level shows from the next step on
    _, _, _, _, info = env.step(np.zeros((2, 12), np.float32))
    assert info["log"]["terrain/level"] == pytest.approx(env.curriculum.levels.mean())
    assert info["log"]["terrain/level/plane"] == 1.0


def test_demotion_below_half_the_commanded_distance():
    env = _curriculum_env()
    env.curriculum.levels[:] = 2
    env.reset()  # a restart: placed at level 2, not judged
    assert list(env.curriculum.levels) == [2, 2] and list(env.tile[:, 0]) == [2, 2]
    # 0.3 m/s over the 20 s episode length: 6 m commanded, demoted below 3 m
    env.commands[:] = (0.3, 0.0, 0.0)
    env.episode_length[:] = 125  # both fell after 2.5 s
    _walk(env, 0, 0.75)  # env 0 tracked the command perfectly, then fell early: demoted
    _walk(env, 1, 3.5)  # env 1 covered more than half of the episode's commanded distance: kept
    env.reset_ids(np.array([0, 1]))
    assert list(env.curriculum.levels) == [1, 2]
    assert env.tile[0, 0] == 1


def test_commanded_pose_of_a_turning_command_curls():
    """0.5 m/s with 0.5 rad/s for 20 s is a 1 m circle: its displacement is a chord, not 10 m of path."""
    xy, yaw = np.zeros((1, 2)), np.zeros(1)
    cmd = np.array([[0.5, 0.0, 0.5]])
    for _ in range(1000):
        xy, yaw = integrate_commanded_pose(xy, yaw, cmd, 0.02)
    assert np.linalg.norm(xy) == pytest.approx(2 * abs(np.sin(5.0)), abs=0.01)
    assert commanded_distance(np.zeros((1, 2)), xy, cmd, np.zeros(1))[0] == pytest.approx(np.linalg.norm(xy))


def test_heading_yaw_rate_turns_the_short_way_within_the_range():
    cfg = make_config({"commands": {"ang_vel_z": [-0.5, 0.5], "heading_stiffness": 0.5}}).commands
    heading = np.array([0.2, 3.0, -3.0, 0.0])
    yaw = np.array([0.0, -3.0, 3.0, 0.0])
    rate = heading_yaw_rate(cfg, heading, yaw)
    # 0.2 rad to the left; 3 - (-3) = 6 rad is 0.28 rad clockwise the short way; the reverse; on heading
    assert rate == pytest.approx([0.1, -0.5 * (2 * np.pi - 6.0), 0.5 * (2 * np.pi - 6.0), 0.0])
    assert np.all(heading_yaw_rate(cfg, np.array([2.0, -2.0]), np.zeros(2)) == [0.5, -0.5])  # clipped


def test_steered_commands_follow_the_heading_error_every_step():
    """heading_fraction 1: every walking command's ω_z is the heading error's, recomputed as the base turns."""
    cfg = make_config(PLANE, CLEAN, {"commands": {"heading_fraction": 1.0, "standing_fraction": 0.0, "min_speed": 0.0,
                                                  "lin_vel_x": [0.5, 0.5], "ang_vel_z": [-1.0, 1.0]}})
    env = LocomotionEnv(cfg, num_envs=4, seed=3)
    obs = env.reset()
    assert env.steered.all()
    for _ in range(3):
        yaw = O.yaw_of(env.qpos[:, 3:7])
        assert env.commands[:, 2] == pytest.approx(heading_yaw_rate(cfg.commands, env.heading, yaw))
        assert obs["proprio"][:, 8] == pytest.approx(env.commands[:, 2] * O.COMMAND_SCALE[2], abs=1e-6)  # what the policy reads
        obs = env.step(np.zeros((4, 12)))[0]
    assert np.ptp(env.commands[:, 2]) > 0  # each env steers to its own heading
    assert env._evaluate()[0].heading_error is None  # no term tracks in the heading frame
    env.terms["track_lin_vel_xy"].params["heading_weight"] = 1.0
    env.steered[0] = False
    error = env._evaluate()[0].heading_error
    yaw = O.yaw_of(env.qpos[:, 3:7])
    assert error[0] == 0.0 and error[1:] == pytest.approx(np.angle(np.exp(1j * (env.heading - yaw)))[1:])
    assert env._evaluate()[0].bearing_error is None
    env.terms["track_lin_vel_xy"].params["bearing_weight"] = 1.0
    env.start_xy[:] = env.qpos[:, :2]
    env.start_xy[:2, 0] -= 1.0  # envs 0, 1 came 1 m along +x; 2, 3 are at their start
    env.steered[:2] = False
    env.commands[:2, 2] = [0.0, 0.3]  # env 0: straight ahead; env 1: told to turn, not judged
    bearing = env._evaluate()[0].bearing_error
    assert bearing[0] == pytest.approx(np.angle(np.exp(-1j * yaw[0]))) and bearing[1:].tolist() == [0.0, 0.0, 0.0]
    off = LocomotionEnv(make_config(PLANE, CLEAN), num_envs=4, seed=3)
    off.reset()
    assert not off.steered.any()  # the default: fixed yaw-rate commands


def test_a_robot_that_followed_a_turning_command_is_not_demoted():
    env = _curriculum_env()
    env.curriculum.levels[:] = 2
    env.reset()
    env.commands[:] = (0.6, 0.0, 0.4)
    for _ in range(env.max_episode_length):  # the commanded pose over the whole episode, as step() integrates it
        env.episode_length += 1
        env.commanded_xy, env.commanded_yaw = integrate_commanded_pose(
            env.commanded_xy, env.commanded_yaw, env.commands, env.dt)
    chord = np.linalg.norm(env.commanded_xy - env.start_xy, axis=1)
    assert np.all(chord < 0.5 * 0.6 * env.max_episode_length * env.dt)  # speed × time would demote both
    _walk(env, 0, float(chord[0]))  # env 0 ended where the command led: kept
    _walk(env, 1, 0.1 * float(chord[1]))  # env 1 stayed near its start: demoted
    env.reset_ids(np.array([0, 1]))
    assert list(env.curriculum.levels) == [2, 1]


def test_a_restart_is_not_judged_by_the_curriculum():
    env = _curriculum_env()
    env.curriculum.levels[:] = 2
    env.reset()
    env.commands[:] = (1.0, 0.0, 0.0)
    env.episode_length[:] = 50
    env.reset()  # the learner restarts every env (membership change): no episode was judged
    assert list(env.curriculum.levels) == [2, 2]
    env.commands[:] = (1.0, 0.0, 0.0)
    env.episode_length[:] = 50
    env.reset_ids(np.array([0]))  # the same state at the end of an episode is judged: demoted
    assert list(env.curriculum.levels) == [1, 2]


def test_a_staggered_restart_spreads_the_episode_clocks_and_leaves_its_first_episodes_unjudged():
    cfg = {"terrain": {"rows": 4, "cols": 2, "proportions": {"plane": 1.0, "boxes": 1.0}}, "env": {"episode_s": 0.4}}
    env = _env(cfg, n=16)
    env.reset(stagger=True)
    T = env.max_episode_length  # 20 control steps
    clocks = env.episode_length.copy()
    assert np.all((clocks >= 0) & (clocks < T)) and len(set(clocks.tolist())) > 4
    env.curriculum.levels[:] = 2
    first_timeout = np.full(16, -1)
    for t in range(2 * T):
        _, _, term, trunc, info = env.step(np.zeros((16, 12), np.float32))
        assert not term.any()  # standing on a plane or low boxes: every episode times out
        if t < T:  # only shortened first episodes end: none is logged as an episode
            assert "episode/length" not in info["log"] and "episode/return" not in info["log"]
        elif trunc.any():  # a whole second episode
            assert info["log"]["episode/length"] == pytest.approx(T * env.dt)
        first_timeout[(first_timeout < 0) & trunc] = t
        if t == T - 1:  # every first episode has timed out, each after its own remaining steps, none judged
            assert np.array_equal(first_timeout, T - 1 - clocks)
            assert np.all(env.curriculum.levels == 2)
    # the second episodes ran the full length and stood still: those asked to walk are judged, and demoted
    assert np.any(env.curriculum.levels < 2)


def test_past_the_top_level_goes_to_a_valid_level():
    env = _curriculum_env()
    env.curriculum.levels[0] = env.grid.rows - 1
    _walk(env, 0, 5.0)
    env.reset_ids(np.array([0]))
    assert 0 <= env.curriculum.levels[0] < env.grid.rows and env.tile[0, 0] == env.curriculum.levels[0]


def test_no_curriculum_keeps_levels():
    env = _curriculum_env(curriculum=False)
    _walk(env, 0, 5.0)
    env.reset_ids(np.array([0]))
    assert list(env.curriculum.levels) == [0, 0]


def test_swing_clearance_ahead_is_over_the_step_the_foot_moves_towards():
    """swing_height's lookahead: a swing foot 10 cm before an inverted-stairs riser, moving towards it, is
    measured against the step above; moving away, or with lookahead 0, against the floor under it."""
    stairs = {"terrain": {"proportions": {"inverted_stairs": 1.0}, "rows": 2, "cols": 1},
              "rewards": {"terms": {"swing_height": {"weight": -20.0, "params": {"lookahead": 0.15}}}}}
    env = _env(CLEAN, stairs, n=2)
    env.curriculum.levels[:] = 1
    env.reset()
    riser_x = env.cfg.terrain.stairs_platform / 2  # the pit's edge, tile frame (the tile's centre is 0)
    tile = env.tile[:, 0] * env.grid.cols + env.tile[:, 1]
    riser = env.heights(tile, np.array([[[riser_x + 0.01, 0.0]]] * 2))[:, 0]
    assert np.all(riser > 0.04)
    feet = np.array([[[riser_x - 0.10, 0.1, 0.05], [riser_x - 0.10, -0.1, 0.05]]] * 2)
    vel = np.zeros((2, 2, 3))
    vel[0, :, 0], vel[1, :, 0] = 0.5, -0.5  # env 0 towards the riser, env 1 away from it
    env.qpos[:, 3:7] = quat_yaw_roll_pitch(yaw=np.pi)  # facing away: a slow foot would look backwards
    ahead = env._foot_height_ahead(feet, vel, np.zeros((2, 2)))
    assert ahead[0] == pytest.approx(0.05 - riser[0], abs=1e-9)
    assert ahead[1] == pytest.approx([0.05, 0.05], abs=1e-9)
    still = env._foot_height_ahead(feet, np.zeros((2, 2, 3)), np.zeros((2, 2)))  # heading decides: -x, the pit
    assert still == pytest.approx(np.full((2, 2), 0.05), abs=1e-9)
    env.terms["swing_height"].params["lookahead"] = 0.0
    assert env._foot_height_ahead(feet, vel, np.zeros((2, 2))) is None


def test_base_height_over_the_scan_mean_moves_smoothly_past_a_nosing():
    """base_height's scan_weight reference: 5 cm either side of a pyramid's first nosing, the terrain under the
    base drops by the riser while the mean of the height scan moves by a fraction of it; the step state carries
    the base's height above that mean where scan_weight > 0, and nothing at the default 0."""
    pyramid = {"terrain": {"proportions": {"pyramid_stairs": 1.0}, "rows": 2, "cols": 1},
               "rewards": {"terms": {"base_height": {"weight": -10.0, "params": {"target": 0.64, "scan_weight": 1.0}}}}}
    env = _env(CLEAN, pyramid, n=2)
    env.curriculum.levels[:] = 1
    env.reset()
    nosing = env.cfg.terrain.stairs_platform / 2  # the top platform's edge, tile frame
    z = env.qpos[:, 2].copy()
    env.qpos[:, 0] = [nosing - 0.05, nosing + 0.05]
    env.qpos[:, 1] = 0.0
    base_h, _, scan_h = env._terrain_heights()
    riser = base_h[0] - base_h[1]
    assert riser > 0.04
    assert abs(scan_h[0].mean() - scan_h[1].mean()) < 0.3 * riser
    state, *_ = env._evaluate()
    assert state.base_height_scan == pytest.approx(z - scan_h.mean(axis=1))
    assert state.base_height == pytest.approx(z - base_h)
    env.terms["base_height"].params["scan_weight"] = 0.0  # the default: not computed
    assert env._evaluate()[0].base_height_scan is None


def test_a_push_sets_the_base_planar_velocity_every_interval_after_the_step():
    """randomization.push_interval_s 0.1 s: every 5 control steps of an episode the base's planar velocity is set to
    U(±push_vel) per axis, drawn from the env's RNG; the steps between are the unpushed env's."""
    import copy

    quiet = {"sensors": {"noise": {"enabled": False}}}
    pushed = _env(PLANE, quiet, {"randomization": {"push_interval_s": 0.1, "push_vel": 1.0}})
    calm = _env(PLANE, quiet)
    rng = np.random.default_rng(0)
    for step in range(1, 11):
        a = _actions(rng, scale=0.1)
        draw = copy.deepcopy(pushed.rng).uniform(-1.0, 1.0, (N, 2))
        pushed.step(a)
        calm.step(a)
        if step < 5:
            np.testing.assert_array_equal(pushed.qvel[:, :2], calm.qvel[:, :2])
        if step in (5, 10):
            np.testing.assert_array_equal(pushed.qvel[:, :2], draw)
            obs = pushed.get_observations()  # what the learner sees: the velocity it was pushed to
            np.testing.assert_allclose(obs["base_lin_vel"][:, :2], pushed._kinematics()[1][:, :2], rtol=1e-6)
    assert not np.allclose(pushed.qvel[:, :2], calm.qvel[:, :2], atol=0.05)
    assert np.all(pushed.episode_length == 10)  # nobody fell or was reset: every env was pushed twice
