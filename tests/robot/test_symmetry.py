"""The mirror maps are the robot's: a mirrored state stepped with mirrored actions observes the
mirrored proprio (plane, no randomisation, no noise)."""

import numpy as np

from prior_common.config import config_from_dict, load_preset
from prior_common.env import LocomotionEnv
from prior_common.robot import symmetry as S


def mirror_state(env, src: int, dst: int) -> None:
    qpos, qvel = env.qpos[src].copy(), env.qvel[src].copy()
    qpos[:3] *= S.LINEAR_SIGN
    w, x, y, z = qpos[3:7]
    qpos[3:7] = (w, -x, y, -z)  # M R M with M = diag(1, −1, 1)
    adr, dof = env.idx.joint_qpos_adr, env.idx.joint_dof_adr
    qpos[adr] = qpos[adr][S.JOINT_PERM] * S.JOINT_SIGN
    qvel[:3] *= S.LINEAR_SIGN
    qvel[3:6] *= S.ANGULAR_SIGN
    qvel[dof] = qvel[dof][S.JOINT_PERM] * S.JOINT_SIGN
    env.qpos[dst], env.qvel[dst] = qpos, qvel
    env.commands[dst] = env.commands[src] * S.COMMAND_SIGN
    env.batch.forward(np.array([dst]))


def mirrored_pair_config(depth: bool = False):
    """flat-blind on a plane with no randomisation and no noise (depth optional): two envs can mirror."""
    base = load_preset("flat-blind").model_dump(mode="json")
    over = {"randomization": {"enabled": False}, "sensors": {"noise": {"enabled": False}, "depth": {"enabled": depth}},
            "terrain": {"proportions": {"pyramid_stairs": 0, "inverted_stairs": 0, "boxes": 0, "plane": 1, "gaps": 0},
                        "cols": 1, "max_boxes": 1}, "env": {"curriculum": False}, "learner": {"use_depth": depth}}
    for key, value in over.items():
        base[key] = {**base[key], **value}
    return config_from_dict(base, "mirror test")


def test_maps_are_involutions():
    for perm, sign in ((S.LEG_PERM, S.LEG_SIGN), (S.JOINT_PERM, S.JOINT_SIGN), (S.PROPRIO_PERM, S.PROPRIO_SIGN)):
        x = np.random.default_rng(0).standard_normal(perm.size)
        np.testing.assert_array_equal((x[perm] * sign)[perm] * sign, x)
    assert S.mirror_phase(0.25) == 0.75 and S.mirror_phase(0.75) == 0.25


def test_mirrored_state_and_actions_give_mirrored_proprio():
    env = LocomotionEnv(mirrored_pair_config(), num_envs=2, num_threads=1, seed=0)
    env.reset()
    rng = np.random.default_rng(1)
    env.qvel[0, :6] = (0.3, 0.2, 0.0, 0.2, -0.1, 0.4)  # an asymmetric start, so the test can fail
    env.commands[0] = (0.4, 0.15, -0.3)
    env.batch.forward(np.array([0]))
    mirror_state(env, 0, 1)
    for _ in range(5):
        a = 0.3 * rng.standard_normal(12)
        obs, *_ = env.step(np.stack([a, a[S.LEG_PERM] * S.LEG_SIGN]))
        env.commands[1] = env.commands[0] * S.COMMAND_SIGN  # the env may resample: keep the pair mirrored
    p = obs["proprio_clean"]
    assert np.abs(p[0]).max() > 0.1
    np.testing.assert_allclose(p[1], p[0][S.PROPRIO_PERM] * S.PROPRIO_SIGN, atol=1e-4)


def test_reference_gait_is_mirror_symmetric_at_every_speed():
    """θ_d and the contact windows of the mirrored command half a cycle later are the mirror of today's,
    also in the stand-to-walk blend and with lateral and yaw commands."""
    from prior_common.gait.generator import GaitGenerator

    gen = GaitGenerator(None, None, num_envs=1, dt=0.02)
    phase = (np.arange(200) + 0.37) / 200  # off the windows' edges, where a tie could go either way
    for command in ((0.12, 0, 0), (0.2, 0, 0), (0.3, 0, 0), (0.5, 0, 0), (1.0, 0, 0), (0.4, 0.15, 0), (0.3, 0, 0.5)):
        c = np.tile(command, (phase.size, 1))
        ref = gen.evaluate(phase, c)
        mirrored = gen.evaluate(S.mirror_phase(phase), c * S.COMMAND_SIGN)
        np.testing.assert_allclose(mirrored["theta_d"], ref["theta_d"][:, S.LEG_PERM] * S.LEG_SIGN, atol=1e-12)
        np.testing.assert_array_equal(mirrored["contact_ref"], ref["contact_ref"][:, ::-1], err_msg=str(command))
