"""Stride-speed calibration: the calibrated reference strides at the commanded speed on the Z1."""

import numpy as np
import pytest

from prior_common.config import load_preset
from prior_common.env import LocomotionEnv
from prior_common.gait.calibration import speed_map, stride_speed
from prior_common.gait.config import GaitConfig
from prior_common.gait.generator import GaitGenerator


@pytest.fixture(scope="module")
def robot():
    """The model the env steps (the robot on a plane tile): calibration reads the robot's parts from it."""
    return LocomotionEnv(load_preset("flat-blind"), num_envs=2, num_threads=1, seed=0).model


def _generator(model, calibrate: bool, bridge: float = 0.2) -> GaitGenerator:
    gen = GaitGenerator(None, GaitConfig(), num_envs=3, dt=0.02)
    if calibrate:
        gen.set_speed_map(*speed_map(gen, model, bridge))
    return gen


def _implied(gen, model, speeds):
    return stride_speed(gen, model, speeds)


def test_uncalibrated_reference_strides_slower_than_commanded(robot):
    """The finding the calibration fixes: Froude-scaled templates are short strides on the Z1."""
    implied = _implied(_generator(robot, False), robot, [0.3, 0.5, 1.0])
    assert np.all(implied < 0.93 * np.array([0.3, 0.5, 1.0]))


def test_calibrated_reference_strides_at_the_command(robot):
    speeds = np.array([0.2, 0.3, 0.5, 0.8, 1.0])
    implied = _implied(_generator(robot, True), robot, speeds)
    np.testing.assert_allclose(implied, speeds, rtol=0.02)


def test_map_keeps_standing_and_is_continuous_and_monotone(robot):
    gen = _generator(robot, True)
    v_th = gen.cfg.v_th
    s = np.linspace(0.0, 1.2, 601)
    warped = gen.warp(s)
    np.testing.assert_array_equal(warped[s <= v_th], s[s <= v_th])  # standing and below: unchanged
    assert np.all(np.diff(warped) >= 0)
    assert np.max(np.abs(np.diff(warped))) < 0.02  # no jump anywhere on a 2 mm/s grid
    commands = np.zeros((1, 3))
    gen.reset(commands=commands)
    np.testing.assert_array_equal(gen.theta_d[0], gen.theta_stand)


def test_env_applies_the_preset_flag(robot):
    cfg = load_preset("flat-blind")
    assert cfg.gait.stride_speed_calibration
    env = LocomotionEnv(cfg, num_envs=2, num_threads=1, seed=0)
    command = np.array([[0.5, 0.0, 0.0]])
    assert env.gait.blend(command)[3][0] > 0.5  # a faster template blend than the raw s = 0.5
    assert GaitGenerator(None, cfg.gait, 1, 0.02).blend(command)[3][0] == pytest.approx(0.5)


def test_bad_speed_maps_and_bridges_are_rejected(robot):
    gen = GaitGenerator(None, GaitConfig(), num_envs=1, dt=0.02)
    with pytest.raises(ValueError, match="bridge_speed"):
        speed_map(gen, robot, bridge_speed=0.05)
    with pytest.raises(ValueError, match="already has a speed map"):
        speed_map(_generator(robot, True), robot, bridge_speed=0.2)
    with pytest.raises(ValueError, match="increasing"):
        gen.set_speed_map(np.array([0.1, 0.1]), np.array([0.1, 0.2]))


def test_stride_command_prints_json_and_writes_a_plot(tmp_path, capsys):
    import argparse
    import json

    from prior_common.gait.cli import register

    parser = argparse.ArgumentParser(prog="prior")
    register(parser.add_subparsers(dest="command", required=True))
    png = tmp_path / "stride.png"
    args = parser.parse_args(["gait", "stride", "--json", "--out", str(png)])
    assert args.func(args) == 0
    report = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(report["stride_calibrated_mps"], report["command_mps"], rtol=0.02)
    assert report["stride_raw_mps"][report["command_mps"].index(0.5)] < 0.47
    assert png.stat().st_size > 10_000


def _stepped_stride(gen, model, command, seconds=3.0):
    """Base speed the stance feet push at while the generator is stepped in time under `command`
    (forward kinematics of the robot's legs, pelvis held): independent of the phase-rate bookkeeping."""
    import mujoco

    from prior_common.gait.calibration import _robot_parts

    legs, feet, base = _robot_parts(model)
    data = mujoco.MjData(model)
    gen.reset(commands=np.tile(command, (gen.num_envs, 1)))
    previous, pushed, steps = None, 0.0, int(seconds / gen.dt)
    for _ in range(steps):
        gen.step(np.tile(command, (gen.num_envs, 1)))
        data.qpos[:] = model.qpos0
        data.qpos[legs] = gen.theta_d[0]
        mujoco.mj_kinematics(model, data)
        x = data.geom_xpos[feet, 0] - data.xpos[base, 0]
        if previous is not None:
            stance = gen.contact_ref[0] > 0.5
            pushed += -(x - previous)[stance].mean() if stance.any() else 0.0
        previous = x
    return pushed / (steps * gen.dt)


@pytest.mark.parametrize("calibrate", [False, True])
def test_the_reference_strides_in_the_commanded_direction(robot, calibrate):
    """Backward commands play the templates backward: the stride moves the base backward."""
    gen = _generator(robot, calibrate)
    forward = _stepped_stride(gen, robot, [0.3, 0.0, 0.0])
    backward = _stepped_stride(gen, robot, [-0.3, 0.0, 0.0])
    assert forward > 0.1 and backward < -0.1
    assert backward == pytest.approx(-forward, rel=0.15)
    # the signed proxy that `prior gait stride` reports agrees
    signed = stride_speed(gen, robot, [-0.3, 0.3])
    assert signed[0] < 0 < signed[1]
    np.testing.assert_allclose(signed, [backward, forward], rtol=0.15)


def test_backward_reference_keeps_its_contact_windows_and_derivative(robot):
    gen = GaitGenerator(None, GaitConfig(), num_envs=2, dt=0.02)
    phase = np.array([0.1, 0.6])
    fwd = gen.evaluate(phase, np.array([[0.4, 0.1, 0.3]] * 2))
    back = gen.evaluate(phase, np.array([[-0.4, 0.1, 0.3]] * 2))
    np.testing.assert_array_equal(fwd["contact_ref"], back["contact_ref"])
    np.testing.assert_allclose(back["phase_rate"], -fwd["phase_rate"])
    # theta_dot_d is the time derivative of theta_d along the backward-running phase (the templates'
    # periodic derivative, so close to, not equal to, the difference of the interpolated samples)
    h = 1e-4
    ahead = gen.evaluate(phase + h * back["phase_rate"], np.array([[-0.4, 0.1, 0.3]] * 2))
    difference = ((ahead["theta_d"] - back["theta_d"]) / h).ravel()
    assert np.corrcoef(difference, back["theta_dot_d"].ravel())[0, 1] > 0.95
