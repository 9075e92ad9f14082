"""Every reward term on small hand-made arrays, against values computed by hand."""

import math

import numpy as np
import pytest

from prior_common.config.schema import RewardTerm, default_reward_terms
from prior_common.env.rewards import REWARD_FUNCTIONS, StepState, compute_rewards

DT = 0.02


def state(n=2, **kw) -> StepState:
    """A StepState of n envs, all zeros / False / no edges, with `kw` replacing fields."""
    z = lambda *s: np.zeros((n,) + s)  # noqa: E731
    base = dict(
        dt=DT, commands=z(3), base_lin_vel=z(3), base_ang_vel=z(3), projected_gravity=np.tile([0.0, 0.0, -1.0], (n, 1)),
        base_height=np.full(n, 0.64), q=z(12), qd=z(12), qd_prev=z(12), dq=z(12),
        q_limits=np.tile([-1.0, 1.0], (12, 1)), q_default=np.zeros(12), torques=z(12), action=z(12), prev_action=z(12),
        foot_pos=np.tile([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]], (n, 1, 1)), foot_vel=z(2, 3), foot_height=z(2),
        foot_contact=np.ones((n, 2), bool), foot_force=z(2, 3), first_contact=np.zeros((n, 2), bool),
        air_time_at_touchdown=z(2), foot_edge_distance=np.full((n, 2), np.inf), failed=np.zeros(n, bool),
        theta_d=z(12), dtheta_d=z(12), contact_ref=np.ones((n, 2)), standing=np.zeros(n, bool),
        ankle_idx=np.array([4, 10]),
    )
    base.update(kw)
    return StepState(**base)


def r(name, s, **params):
    out = REWARD_FUNCTIONS[name](s, params)
    assert out.shape == (s.base_height.shape[0],)
    return out


TESTED = set()


def covers(*names):
    def deco(fn):
        TESTED.update(names)
        return fn
    return deco


# ---- task tracking ------------------------------------------------------------------------

@covers("track_lin_vel_xy")
def test_track_lin_vel_xy():
    s = state(commands=np.array([[1.0, 0.0, 0.0], [0.5, -0.2, 0.3]]),
              base_lin_vel=np.array([[0.5, 0.5, 9.0], [0.5, -0.2, 0.0]]))  # z is ignored
    assert r("track_lin_vel_xy", s) == pytest.approx([math.exp(-0.5 / 0.25), 1.0])
    assert r("track_lin_vel_xy", s, sigma=0.5) == pytest.approx([math.exp(-1.0), 1.0])


def test_velocity_tracked_in_the_heading_frame_pays_nothing_for_walking_along_the_steps():
    """heading_weight 1 (the heading frame): env 0 faces its heading and walks the command; env 1 walks the same 0.5 m/s but 90° off its
    heading (along a pyramid's steps rather than down them); env 2 is not steered (error 0)."""
    s = state(n=3, commands=np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]),
              base_lin_vel=np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]),
              heading_error=np.array([0.0, math.pi / 2, 0.0]))
    assert r("track_lin_vel_xy", s) == pytest.approx([1.0, 1.0, 1.0])  # the base frame: walking anywhere pays
    # in the base frame the heading's command is (0, 0.5): the error is |(0.5, -0.5)|² = 0.5
    assert r("track_lin_vel_xy", s, heading_weight=1.0) == pytest.approx([1.0, math.exp(-0.5 / 0.25), 1.0])
    assert r("track_ang_vel_z", s, lin_gate_sigma=0.1, heading_weight=1.0) == pytest.approx([1.0, math.exp(-5.0), 1.0])
    # half way: the command turned 45° towards the heading, |(0.5, 0) - 0.5 (cos 45°, sin 45°)|² = 0.25 (2 - √2)
    half = r("track_lin_vel_xy", s, heading_weight=0.5)
    assert half == pytest.approx([1.0, math.exp(-0.25 * (2 - math.sqrt(2)) / 0.25), 1.0])
    s.heading_error = None  # not computed: the base frame
    assert r("track_lin_vel_xy", s, heading_weight=1.0) == pytest.approx([1.0, 1.0, 1.0])


@covers("track_ang_vel_z")
def test_track_ang_vel_z():
    s = state(commands=np.array([[0.0, 0.0, 0.5], [1.0, 1.0, -0.5]]),
              base_ang_vel=np.array([[3.0, 3.0, 0.0], [0.0, 0.0, -0.5]]))
    assert r("track_ang_vel_z", s) == pytest.approx([math.exp(-0.25 / 0.25), 1.0])


def test_gated_yaw_tracking_pays_nothing_for_standing_when_asked_to_walk():
    """lin_gate_sigma: the yaw term scaled by the planar-velocity tracking; env 0 stands under a 0.5 m/s
    command with its yaw rate exact, env 1 walks at the command, env 2 stands under a standing command."""
    s = state(n=3, commands=np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]),
              base_lin_vel=np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert r("track_ang_vel_z", s) == pytest.approx([1.0, 1.0, 1.0])
    gated = r("track_ang_vel_z", s, lin_gate_sigma=0.1)
    assert gated == pytest.approx([math.exp(-0.25 / 0.1), 1.0, 1.0])
    assert r("track_ang_vel_z", s, lin_gate_sigma=0.0) == pytest.approx([1.0, 1.0, 1.0])  # 0: off


def test_a_negative_yaw_gate_is_refused():
    from prior_common.config import load_preset

    with pytest.raises(ValueError, match="lin_gate_sigma must be >= 0"):
        load_preset("flat-blind", {"rewards": {"terms": {"track_ang_vel_z": {"params": {"lin_gate_sigma": -1}}}}})
    with pytest.raises(ValueError, match=r"heading_weight must be in \[0, 1\], got 1.5"):
        load_preset("flat-blind", {"rewards": {"terms": {"track_lin_vel_xy": {"params": {"heading_weight": 1.5}}}}})


# ---- stability ----------------------------------------------------------------------------

@covers("lin_vel_z")
def test_lin_vel_z():
    s = state(base_lin_vel=np.array([[1.0, 2.0, 0.5], [0.0, 0.0, -2.0]]))
    assert r("lin_vel_z", s) == pytest.approx([0.25, 4.0])


@covers("ang_vel_xy")
def test_ang_vel_xy():
    s = state(base_ang_vel=np.array([[1.0, 2.0, 5.0], [0.0, -0.5, 0.0]]))
    assert r("ang_vel_xy", s) == pytest.approx([5.0, 0.25])


@covers("orientation")
def test_orientation():
    s = state(projected_gravity=np.array([[0.0, 0.0, -1.0], [0.3, -0.4, -0.866]]))
    assert r("orientation", s) == pytest.approx([0.0, 0.25])


@covers("base_height")
def test_base_height():
    s = state(base_height=np.array([0.64, 0.54]))
    assert r("base_height", s) == pytest.approx([0.0, 0.01])
    assert r("base_height", s, target=0.54) == pytest.approx([0.01, 0.0])
    # passing a stair's nosing the point under the base drops by the riser (0.15 here): the scan's mean barely moves
    s = state(base_height=np.array([0.79, 0.79]), base_height_scan=np.array([0.66, 0.64]))
    assert r("base_height", s) == pytest.approx([0.0225, 0.0225])
    assert r("base_height", s, scan_weight=1.0) == pytest.approx([0.0004, 0.0])
    assert r("base_height", s, scan_weight=0.5) == pytest.approx([(0.725 - 0.64) ** 2, (0.715 - 0.64) ** 2])


@covers("termination")
def test_termination():
    s = state(failed=np.array([False, True]))
    out = r("termination", s)
    assert out.dtype == np.float64 and list(out) == [0.0, 1.0]


@covers("alive")
def test_alive():
    assert list(r("alive", state(n=3))) == [1.0, 1.0, 1.0]


# ---- smoothness ---------------------------------------------------------------------------

@covers("action_rate")
def test_action_rate():
    a, p = np.zeros((2, 12)), np.zeros((2, 12))
    a[0, 0], p[0, 0], a[1, :] = 1.0, -1.0, 0.5
    assert r("action_rate", state(action=a, prev_action=p)) == pytest.approx([4.0, 3.0])


@covers("joint_acc")
def test_joint_acc():
    qd, prev = np.zeros((2, 12)), np.zeros((2, 12))
    qd[0, 3], prev[1, 0], prev[1, 1] = 0.2, 0.02, -0.04  # Δq̇ / dt = 10; 1 and −2
    assert r("joint_acc", state(qd=qd, qd_prev=prev)) == pytest.approx([100.0, 5.0])


@covers("joint_torque")
def test_joint_torque():
    t = np.zeros((2, 12))
    t[0, :2] = (3.0, -4.0)
    assert r("joint_torque", state(torques=t)) == pytest.approx([25.0, 0.0])


# ---- safety -------------------------------------------------------------------------------

@covers("joint_limits")
def test_joint_limits():
    q = np.zeros((2, 12))
    q[0, 0], q[0, 5] = 1.3, -1.1  # 0.3 above, 0.1 below the (−1, 1) soft limits
    q[1, :] = 0.99  # inside: no penalty
    assert r("joint_limits", state(q=q)) == pytest.approx([0.4, 0.0])


@covers("feet_distance")
def test_feet_distance():
    fp = np.array([[[0.0, 0.04, 0.0], [0.0, -0.04, 0.5]],  # 0.08 apart in xy (z ignored): 0.04 short
                   [[0.0, 0.10, 0.0], [0.0, -0.10, 0.0]]])  # 0.20 apart: fine
    assert r("feet_distance", state(foot_pos=fp)) == pytest.approx([0.04, 0.0])
    assert r("feet_distance", state(foot_pos=fp), min=0.3) == pytest.approx([0.22, 0.10])


# ---- landing state ------------------------------------------------------------------------

@covers("feet_air_time")
def test_feet_air_time():
    walk = np.array([[0.8, 0.0, 0.0]] * 4)
    first = np.array([[True, False], [True, False], [True, True], [False, False]])
    air = np.array([[0.5, 0.0], [0.1, 0.0], [1.0, 0.9], [0.0, 0.0]])
    s = state(n=4, commands=walk, first_contact=first, air_time_at_touchdown=air)
    # 0.5 − 0.3; 0.1 − 0.3 (short swings cost); (0.7 + 0.6) capped at 0.4; no touchdown
    assert r("feet_air_time", s) == pytest.approx([0.2, -0.2, 0.4, 0.0])
    assert r("feet_air_time", s, threshold=0.5, max=10.0) == pytest.approx([0.0, -0.4, 0.9, 0.0])
    # air time at a foot that did not touch down this step is not counted
    s2 = state(n=1, commands=walk[:1], first_contact=np.array([[False, True]]),
               air_time_at_touchdown=np.array([[2.0, 0.4]]))
    assert r("feet_air_time", s2) == pytest.approx([0.1])


@covers("feet_air_time")
def test_feet_air_time_is_zero_for_standing_commands():
    first = np.array([[True, True], [True, False]])
    air = np.array([[0.8, 0.8], [0.1, 0.0]])
    s = state(commands=np.zeros((2, 3)), first_contact=first, air_time_at_touchdown=air)
    assert list(r("feet_air_time", s)) == [0.0, 0.0]
    # a command below the 0.05 norm threshold counts as standing; a pure turn counts as moving
    s = state(commands=np.array([[0.03, 0.03, 0.0], [0.0, 0.0, 0.5]]), first_contact=first, air_time_at_touchdown=air)
    assert r("feet_air_time", s) == pytest.approx([0.0, -0.2])


@covers("feet_slide")
def test_feet_slide():
    fv = np.array([[[0.3, 0.4, 5.0], [1.0, 0.0, 0.0]], [[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    contact = np.array([[True, False], [False, True]])  # only feet on the ground count; z ignored
    assert r("feet_slide", state(foot_vel=fv, foot_contact=contact)) == pytest.approx([0.5, 0.0])


@covers("double_air")
def test_double_air():
    contact = np.array([[False, False], [True, False], [True, True]])
    assert list(r("double_air", state(n=3, foot_contact=contact))) == [1.0, 0.0, 0.0]


@covers("swing_height")
def test_swing_height():
    contact = np.array([[True, False], [False, False], [False, True]])
    fh = np.array([[0.5, 0.05], [0.10, 0.0], [0.0, 0.3]])
    walk = np.array([[0.5, 0.0, 0.0]] * 3)
    s = state(n=3, commands=walk, foot_contact=contact, foot_height=fh)
    # (0.05 − 0.08)²; (0.02)² + (0.08)²; swing foot at the target height
    assert r("swing_height", s) == pytest.approx([0.0009, 0.0004 + 0.0064, 0.0064])
    assert r("swing_height", s, target=0.0) == pytest.approx([0.0025, 0.01, 0.0])
    s_stand = state(n=3, commands=np.zeros((3, 3)), foot_contact=contact, foot_height=fh)
    assert list(r("swing_height", s_stand)) == [0.0, 0.0, 0.0]
    # lookahead: the clearance over the terrain ahead (foot_height_ahead) replaces the one under the foot
    s_ahead = state(n=3, commands=walk, foot_contact=contact, foot_height=fh, foot_height_ahead=fh - 0.1)
    assert r("swing_height", s_ahead, lookahead=0.15) == pytest.approx([0.0169, 0.0064 + 0.0324, 0.0324])
    assert r("swing_height", s_ahead) == pytest.approx(r("swing_height", s))  # lookahead 0: under the foot


@covers("stumble")
def test_stumble():
    f = np.array([
        [[10.0, 0.0, -100.0], [0.0, 0.0, -100.0]],  # normal stance
        [[30.0, 40.0, -20.0], [0.0, 0.0, -100.0]],  # |F_xy| = 50 > 2·20: hit a riser
        [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],  # in the air: no force, no stumble
        [[39.0, 0.0, 20.0], [0.0, 0.0, 0.0]],  # just under 2× (sign of F_z does not matter)
    ])
    assert list(r("stumble", state(n=4, foot_force=f))) == [0.0, 1.0, 0.0, 0.0]
    assert list(r("stumble", state(n=4, foot_force=f), ratio=0.05)) == [1.0, 1.0, 0.0, 1.0]


@covers("foot_edge")
def test_foot_edge():
    dist = np.array([[0.01, 0.05], [0.01, 0.5], [np.inf, np.inf], [0.07, 0.02]])
    contact = np.array([[True, True], [False, True], [True, True], [True, True]])
    s = state(n=4, foot_edge_distance=dist, foot_contact=contact)
    # both feet near an edge; the near foot is in the air; plane tile (no edges); one near
    assert list(r("foot_edge", s)) == [2.0, 0.0, 0.0, 1.0]
    assert list(r("foot_edge", s, margin=0.1)) == [2.0, 0.0, 0.0, 2.0]


# ---- gait-aware ---------------------------------------------------------------------------

@covers("gait_pos")
def test_gait_pos():
    q, th = np.zeros((2, 12)), np.zeros((2, 12))
    q[0, 0], th[0, 1] = 0.1, 0.2  # e = 0.01 + 0.04
    assert r("gait_pos", state(q=q, theta_d=th)) == pytest.approx([math.exp(-5.0 * 0.05), 1.0])


@covers("gait_vel")
def test_gait_vel():
    s = state(commands=np.array([[1.0, 0.0, 0.5], [0.0, 0.0, 0.0]]),
              base_lin_vel=np.array([[0.5, 0.0, 7.0], [0.0, 0.0, 0.0]]),  # vz ignored
              base_ang_vel=np.array([[9.0, 9.0, 0.0], [0.0, 0.0, 0.0]]))  # wx, wy ignored
    assert r("gait_vel", s) == pytest.approx([math.exp(-4.0 * (0.25 + 0.25)), 1.0])


@covers("gait_delta")
def test_gait_delta():
    dq, dth = np.zeros((2, 12)), np.zeros((2, 12))
    dq[0, 0], dth[0, 0], dq[0, 1] = 0.01, 0.03, -0.01  # L1: 0.02 + 0.01
    assert r("gait_delta", state(dq=dq, dtheta_d=dth)) == pytest.approx([math.exp(-5.0 * 0.03), 1.0])


@covers("gait_ankle")
def test_gait_ankle():
    q, th = np.zeros((2, 12)), np.zeros((2, 12))
    q[0, 4], q[0, 10], q[0, 0] = 0.1, -0.1, 5.0  # only the ankles (4, 10) count
    th[1, 10] = 0.05
    assert r("gait_ankle", state(q=q, theta_d=th)) == pytest.approx([math.exp(-20 * 0.02), math.exp(-20 * 0.0025)])
    s = state(q=q, theta_d=th, ankle_idx=np.array([0]))
    assert r("gait_ankle", s) == pytest.approx([math.exp(-20 * 25.0), 1.0])


@covers("gait_contact")
def test_gait_contact():
    contact = np.array([[True, False], [True, True]])
    ref = np.array([[1.0, 1.0], [0.5, 0.5]])  # mean |c − ref|: 0.5, 0.5
    s = state(foot_contact=contact, contact_ref=ref)
    assert r("gait_contact", s) == pytest.approx([math.exp(-1.5), math.exp(-1.5)])
    s = state(foot_contact=contact, contact_ref=contact.astype(float))
    assert r("gait_contact", s) == pytest.approx([1.0, 1.0])


def test_the_gait_kernels_lambda_comes_from_the_terms_params():
    q, th = np.zeros((1, 12)), np.zeros((1, 12))
    q[0, 0] = 0.1
    s = state(n=1, q=q, theta_d=th)
    assert r("gait_pos", s, **{"lambda": 100.0}) == pytest.approx([math.exp(-1.0)])
    assert r("gait_pos", s) == pytest.approx([math.exp(-0.05)])  # the default λ 5


@covers("joint_deviation")
def test_joint_deviation_counts_only_the_named_joints():
    q = np.zeros((2, 12))
    q[0, 1], q[0, 7] = 0.3, -0.2  # left and right hip roll
    q[1, 3] = 0.5  # a knee: not a named joint
    r = REWARD_FUNCTIONS["joint_deviation"](state(q=q), {"joints": ["hip_roll", "hip_yaw"]})
    np.testing.assert_allclose(r, [0.5, 0.0])
    r = REWARD_FUNCTIONS["joint_deviation"](state(q=q, q_default=np.full(12, 0.1)), {"joints": ["knee"]})
    np.testing.assert_allclose(r, [0.2, 0.5])  # |0 − 0.1| · 2 and |0.5 − 0.1| + |0 − 0.1|


def test_joint_deviation_names_an_unknown_joint_when_the_config_loads():
    with pytest.raises(ValueError, match="hip_wobble"):
        REWARD_FUNCTIONS["joint_deviation"](state(), {"joints": ["hip_wobble"]})
    from prior_common.config import load_preset

    with pytest.raises(ValueError, match=r"rewards.terms.joint_deviation.params.*hip_wobble"):
        load_preset("cpu-small", {"rewards": {"terms": {"joint_deviation": {"weight": -0.5,
                                                                             "params": {"joints": ["hip_wobble"]}}}}})


class _ReadParams(dict):
    """Params that record every name a term reads; each at its default but the ones given (to switch on what
    reads more)."""

    def __init__(self, **given):
        super().__init__()
        self.given, self.read = given, set()

    def get(self, key, default=None):
        self.read.add(key)
        return self.given.get(key, default)


def test_every_param_a_term_reads_is_the_one_the_config_accepts():
    """TERM_PARAMS (what the config lets through) is exactly what each reward function reads."""
    from prior_common.config.schema import TERM_PARAMS

    s = state(foot_height_ahead=np.zeros((2, 2)), base_height_scan=np.full(2, 0.64),
              heading_error=np.zeros(2), bearing_error=np.zeros(2))
    for name, fn in REWARD_FUNCTIONS.items():
        params = _ReadParams(lin_gate_sigma=0.25, lookahead=0.1, scan_weight=0.5)
        fn(s, params)
        assert params.read == set(TERM_PARAMS.get(name, ())), name


def test_a_misspelt_param_is_refused_when_the_config_loads():
    from prior_common.config import load_preset

    with pytest.raises(ValueError, match=r"rewards.terms.base_height.params: unknown \['tagret'\]; "
                                         r"base_height takes \['scan_weight', 'target'\]"):
        load_preset("flat-blind", {"rewards": {"terms": {"base_height": {"params": {"tagret": 0.6}}}}})
    with pytest.raises(ValueError, match="orientation takes no params"):
        load_preset("flat-blind", {"rewards": {"terms": {"orientation": {"params": {"sigma": 0.5}}}}})


def test_every_registered_term_is_tested():
    assert set(REWARD_FUNCTIONS) == TESTED


def test_every_default_term_is_registered():
    assert set(default_reward_terms()) <= set(REWARD_FUNCTIONS)


# ---- the sum ------------------------------------------------------------------------------

def test_compute_rewards_weights_times_dt():
    s = state(base_lin_vel=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]), failed=np.array([False, True]))
    terms = {"lin_vel_z": RewardTerm(weight=-2.0), "termination": RewardTerm(weight=-100.0),
             "alive": RewardTerm(weight=0.0), "base_height": RewardTerm(weight=1.0, params={"target": 0.54})}
    total, parts = compute_rewards(s, terms)
    assert set(parts) == {"lin_vel_z", "termination", "base_height"}  # weight 0: off, not logged
    assert parts["lin_vel_z"] == pytest.approx([-2.0 * 1 * DT, -2.0 * 4 * DT])
    assert parts["termination"] == pytest.approx([0.0, -100.0 * DT])
    assert parts["base_height"] == pytest.approx([0.01 * DT, 0.01 * DT])
    assert total == pytest.approx(sum(parts.values()))
    clipped, _ = compute_rewards(s, terms, only_positive=True)
    assert clipped == pytest.approx(np.clip(total, 0, None)) and clipped[1] == 0.0


def test_velocity_tracked_away_from_the_start_pays_nothing_for_circling():
    """bearing_weight 1: env 0 walks the command straight away from its start (bearing error 0); env 1 walks it
    at 90° to the way it came (circling in a pit, along a pyramid's steps); env 2 is near its start (error 0)."""
    s = state(n=3, commands=np.array([[0.5, 0.0, 0.0]] * 3), base_lin_vel=np.array([[0.5, 0.0, 0.0]] * 3),
              bearing_error=np.array([0.0, -math.pi / 2, 0.0]))
    assert r("track_lin_vel_xy", s) == pytest.approx([1.0, 1.0, 1.0])
    assert r("track_lin_vel_xy", s, bearing_weight=1.0) == pytest.approx([1.0, math.exp(-0.5 / 0.25), 1.0])
    s.heading_error = np.array([0.0, math.pi / 2, 0.0])  # the two turns add
    assert r("track_lin_vel_xy", s, bearing_weight=1.0, heading_weight=1.0) == pytest.approx([1.0, 1.0, 1.0])


def test_a_direction_weight_of_zero_is_the_config_that_never_named_it():
    from prior_common.config import load_preset

    pinned = load_preset("flat-blind", {"rewards": {"terms": {"track_lin_vel_xy": {"params": {"bearing_weight": 0.0}}}}})
    assert pinned.model_dump() == load_preset("flat-blind").model_dump()
    on = load_preset("flat-blind", {"rewards": {"terms": {"track_lin_vel_xy": {"params": {"bearing_weight": 0.5}}}}})
    assert on.rewards.terms["track_lin_vel_xy"].params["bearing_weight"] == 0.5
