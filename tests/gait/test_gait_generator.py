import numpy as np
import pytest

from prior_common.gait.config import GaitConfig
from prior_common.gait.generator import GaitGenerator
from prior_common.gait.sweep import sweep_report
from prior_common.robot.constants import DEFAULT_POSE, LEG_JOINT_NAMES

DT = 0.02


@pytest.fixture()
def gen(shipped_library):
    return GaitGenerator(shipped_library, GaitConfig(), num_envs=4, dt=DT)


def test_templates_reproduced_at_nominal_speeds(gen, shipped_library):
    p = shipped_library.stand.num_phase_samples
    k = np.arange(0, p, 7)
    for t in shipped_library.walks:
        cmd = np.tile([t.nominal_speed, 0.0, 0.0], (k.size, 1))
        out = gen.evaluate(k / p, cmd)
        np.testing.assert_allclose(out["theta_d"], t.theta[k], atol=1e-12, rtol=0)
        np.testing.assert_allclose(out["period"], t.period, rtol=0, atol=0)
        np.testing.assert_allclose(out["stance_ratio"], t.stance_ratio, atol=1e-12)
        out = gen.evaluate(np.array([0.0]), cmd[:1])
        assert np.array_equal(out["theta_d"][0], t.theta[0])
    # backwards commands use the same template (|u|), as in the paper
    t = shipped_library.walks[2]
    assert np.array_equal(gen.evaluate(np.array([0.0]), np.array([[-t.nominal_speed, 0, 0]]))["theta_d"][0], t.theta[0])


def test_standing_threshold(gen):
    cfg = gen.cfg
    stand = np.array([DEFAULT_POSE.get(j, 0.0) for j in LEG_JOINT_NAMES])
    phases = np.array([0.0, 0.2, 0.55, 0.9])
    still = np.array([[0, 0, 0], [cfg.v_th, 0, 0], [0, -cfg.v_th, 0], [0.05, 0.05, 0.1]])
    out = gen.evaluate(phases, still)
    assert out["standing"].all()
    assert np.array_equal(out["theta_d"], np.tile(stand, (4, 1)))
    assert np.all(out["contact_ref"] == 1) and np.allclose(out["stance_ratio"], 1.0)
    moving = np.array([[cfg.v_th + 1e-3, 0, 0]] * 4)
    out = gen.evaluate(phases, moving)
    assert not out["standing"].any()
    assert 0 < np.abs(out["theta_d"] - stand).max() < 0.01  # leaves the pose smoothly, no jump


def test_contact_indicators_match_stance_ratio(gen, shipped_library):
    phases = (np.arange(20000) + 0.5) / 20000
    speeds = list(shipped_library.nominal_speeds) + [0.2, 0.55, 1.2, 1.6]
    for s in speeds:
        cmd = np.tile([s, 0.0, 0.0], (phases.size, 1))
        out = gen.evaluate(phases, cmd)
        rho = out["stance_ratio"][0]
        assert 0.5 < rho < 1.0
        np.testing.assert_allclose(out["contact_ref"].mean(axis=0), rho, atol=1e-3)
        np.testing.assert_allclose(out["contact_ref_soft"].mean(axis=0), rho, atol=5e-3)
        assert out["contact_ref"][0, 0] == 1 and out["contact_ref"][phases.size // 2 + 10, 1] == 1
        # double support: both feet down for (2ρ − 1) of the cycle
        both = out["contact_ref"].all(axis=1).mean()
        assert np.isclose(both, 2 * rho - 1, atol=2e-3)
    rhos = [gen.evaluate(np.zeros(1), np.array([[s, 0, 0]]))["stance_ratio"][0] for s in shipped_library.nominal_speeds]
    assert np.all(np.diff(rhos) < 0)  # the stance fraction shrinks as speed rises


def test_sweep_is_smooth(shipped_library):
    report = sweep_report(GaitGenerator(shipped_library, GaitConfig(), 1, DT))
    assert report["max_step_jump_rad"] < 0.05
    assert report["standing_at_zero"] is True
    assert len(report["stance_ratio"]) == len(shipped_library.walks)


def test_vectorised_step_matches_single_env(shipped_library):
    rng = np.random.default_rng(0)
    n = 32
    many = GaitGenerator(shipped_library, GaitConfig(), n, DT)
    phase0 = rng.random(n)
    many.reset(phase=phase0)
    cmds = [rng.uniform([-1.5, -0.5, -1.0], [1.8, 0.5, 1.0], (n, 3)) for _ in range(5)]
    for c in cmds:
        many.step(c)
    for i in (0, 7, 31):
        one = GaitGenerator(shipped_library, GaitConfig(), 1, DT)
        one.reset(phase=phase0[i])
        for c in cmds:
            one.step(c[i:i + 1])
        for key in ("phase", "theta_d", "dtheta_d", "contact_ref", "stance_ratio", "standing"):
            np.testing.assert_allclose(getattr(many, key)[i], getattr(one, key)[0], atol=1e-12)
    assert many.theta_d.shape == (n, 12) and many.contact_ref.shape == (n, 2) and many.phase.shape == (n,)
    many.reset(ids=[3, 5], phase=0.25, commands=np.zeros((2, 3)))
    assert np.all(many.phase[[3, 5]] == 0.25) and many.standing[[3, 5]].all()


def test_phase_advances_with_period(gen, shipped_library):
    t = shipped_library.walks[1]
    gen.reset(phase=0.0)
    steps = int(round(t.period / DT))
    for _ in range(steps):
        gen.step(np.tile([t.nominal_speed, 0, 0], (4, 1)))
    assert np.allclose(np.minimum(gen.phase, 1 - gen.phase), abs(steps * DT / t.period - 1), atol=1e-9)
    np.testing.assert_allclose(gen.dtheta_d, gen.theta_d - gen.evaluate(
        gen.phase - DT / t.period, gen.commands)["theta_d"], atol=1e-12)


def test_lateral_and_yaw_offsets(gen):
    phases = np.linspace(0, 1, 400, endpoint=False)
    base = gen.evaluate(phases, np.tile([0.8, 0.0, 0.0], (400, 1)))["theta_d"]
    side = gen.evaluate(phases, np.tile([0.8, 0.0, 0.0], (400, 1)) + [0, 0.3, 0.0])["theta_d"]
    turn = gen.evaluate(phases, np.tile([0.8, 0.0, 0.5], (400, 1)))["theta_d"]
    j = {n: i for i, n in enumerate(LEG_JOINT_NAMES)}
    d_side = side - gen.evaluate(phases, np.tile([np.hypot(0.8, 0.3), 0, 0], (400, 1)))["theta_d"]
    for leg in ("left", "right"):
        roll, aroll = d_side[:, j[f"{leg}_hip_roll"]], d_side[:, j[f"{leg}_ankle_roll"]]
        assert np.abs(roll).max() > 0.01 and abs(roll.mean()) < 1e-9 and np.allclose(aroll, -roll)
    assert d_side[0, j["left_hip_roll"]] > 0  # left heel strike: left foot placed toward +y
    s_turn = np.hypot(0.8, gen.cfg.yaw_speed_scale_m * 0.5)
    d_turn = turn - gen.evaluate(phases, np.tile([s_turn, 0, 0], (400, 1)))["theta_d"]
    assert d_turn[0, j["left_hip_yaw"]] > 0 and abs(d_turn[:, j["left_hip_yaw"]].mean()) < 1e-9
    assert np.abs(base[:, [j["left_hip_yaw"]]]).max() < 0.05
