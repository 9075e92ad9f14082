"""The mirror loss: M(π(M o)) against π(o) on rollout columns; it trains and shows in the update stats;
the learner's mirrored observations are what the mirrored robot observes."""

import pytest
import torch

from prior_common.robot import symmetry as S

from .helpers import collect, small_runner


def _batch(runner):
    collect(runner)
    runner.alg.compute_returns(runner._obs)
    return next(runner.alg.storage.recurrent_mini_batch_generator(1, 1))


def test_mirror_loss_falls_when_minimised_on_a_fixed_batch():
    torch.manual_seed(0)
    runner = small_runner(num_envs=6, depth=True, symmetry_coef=1.0)
    batch = _batch(runner)
    alg = runner.alg
    optimiser = torch.optim.Adam(runner.actor.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = alg._symmetry_loss(batch.observations, batch.dones)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[0] > 0 and losses[-1] < 0.3 * losses[0]


def _losses(alg, batch, merged: bool):
    """Log-probs, estimator terms and mirror loss of one mini-batch, by the update's one-pass path
    (merged) or the reference: the actor's own forward, then the mirrored pass on its own."""
    obs, hidden, dones = batch.observations, batch.hidden_states[0], batch.dones
    if merged:
        mirrored = alg._actor_pass(obs, hidden, dones)
    else:
        alg.actor(obs, hidden_state=hidden, stochastic_output=True, dones=dones)
    log_prob = alg.actor.get_output_log_prob(batch.actions)
    terms = alg.actor.estimator.losses(alg.actor.estimate, obs)
    mirror = alg._symmetry_loss(obs, dones, mirrored if merged else None)
    return log_prob, terms, mirror


@pytest.mark.parametrize("depth, actor, history", [(True, "estimator", 10), (False, "estimator", 10),
                                                   (False, "privileged", 1), (False, "privileged", 3)])
def test_the_one_pass_mirror_loss_gives_the_reference_losses_and_gradients(depth, actor, history):
    """Tolerance: fp32 summation order (1e-5 absolute on losses, 1e-4 relative on the gradient norm)."""
    extra = {"proprio_history_length": history}
    runner = small_runner(num_envs=8, depth=depth, symmetry_coef=0.5, symmetry_columns=0.5, actor=actor, **extra)
    batch = _batch(runner)
    alg = runner.alg
    results = {}
    for merged in (False, True):
        log_prob, terms, mirror = _losses(alg, batch, merged)
        loss = -log_prob.mean() + terms["total"] + mirror
        alg.actor.zero_grad()
        loss.backward()
        grads = torch.cat([p.grad.flatten() for p in alg.actor.parameters() if p.grad is not None])
        results[merged] = (log_prob.detach(), {k: v.item() for k, v in terms.items()}, mirror.item(), grads)
    (lp0, t0, m0, g0), (lp1, t1, m1, g1) = results[False], results[True]
    torch.testing.assert_close(lp1, lp0, atol=1e-5, rtol=0)
    assert t1 == pytest.approx(t0, abs=1e-5) and m1 == pytest.approx(m0, abs=1e-5) and m0 > 0
    assert ((g1 - g0).norm() / g0.norm()).item() < 1e-4


def test_update_reports_the_mirror_loss_only_when_on():
    for coef, expected in ((0.5, True), (0.0, False)):
        runner = small_runner(num_envs=4, depth=False, symmetry_coef=coef)
        collect(runner)
        runner.alg.compute_returns(runner._obs)
        stats = runner.alg.update()
        assert ("symmetry" in stats) is expected
        if expected:
            assert stats["symmetry"] > 0


def test_training_logs_the_mirror_loss(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runner = small_runner(num_envs=4, depth=False, symmetry_coef=0.5, save_interval=100)
    runner.out_dir, runner.print_progress = tmp_path, True
    runner.learn(2)
    runner.close()
    out = capsys.readouterr().out
    assert " sym " in out
    assert "it      2/2 |" in out  # the progress line counts to where this learn() stops, not max_iterations
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    assert len(events.Scalars("loss/symmetry")) == 2


def test_learner_mirrors_observations_as_the_mirrored_robot_sees_them():
    """Two envs in mirrored states (phase half a cycle apart, on a plane, no randomisation or noise):
    mirror_observations of env 0's actor input is env 1's, proprio history, phase and depth."""
    import numpy as np

    from prior_common.env import LocomotionEnv
    from services.learner.models.obs_layout import DEPTH_HISTORY, PHASE, PROPRIO_HISTORY
    from services.learner.serving.policy import InferencePolicy
    from tests.robot.test_symmetry import mirrored_pair_config, mirror_state

    env = LocomotionEnv(mirrored_pair_config(depth=True), num_envs=2, num_threads=1, seed=0)
    env.reset()
    env.qvel[0, :6] = (0.3, 0.2, 0.0, 0.2, -0.1, 0.4)
    roll = 0.2  # a rolled camera sees the plane tilted: the depth flip has something to get wrong
    env.qpos[0, 3:7] = (np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0)
    env.commands[0] = (0.4, 0.15, -0.3)
    env.batch.forward(np.array([0]))
    mirror_state(env, 0, 1)
    env.gait.reset(np.array([1]), phase=0.5, commands=env.commands[1:2])
    runner = small_runner(num_envs=2, depth=True, symmetry_coef=1.0)
    policy = InferencePolicy(runner.actor, 2)
    rng = np.random.default_rng(2)
    for _ in range(3):
        policy.inputs(env.get_observations())
        a = 0.3 * rng.standard_normal(12)
        env.step(np.stack([a, a[S.LEG_PERM] * S.LEG_SIGN]))
        env.commands[1] = env.commands[0] * S.COMMAND_SIGN
    inputs = policy.inputs(env.get_observations())
    mirrored = runner.alg.mirror_observations(inputs[0:1])
    # the newest 3 frames: older ones repeat the observation of the reset, taken before the states were set
    torch.testing.assert_close(mirrored[PROPRIO_HISTORY][0, -3:], inputs[PROPRIO_HISTORY][1, -3:], atol=1e-4, rtol=0)
    torch.testing.assert_close(mirrored[PHASE][0], inputs[PHASE][1], atol=1e-6, rtol=0)
    depth = inputs[DEPTH_HISTORY].float()
    assert (depth[0] - depth[0].flip(-1)).abs().max() > 0.05  # not left-right symmetric by itself
    torch.testing.assert_close(mirrored[DEPTH_HISTORY][0].float(), depth[1], atol=0.02, rtol=0)


def _mirror_obs(obs):
    import numpy as np

    return {"proprio": np.asarray(obs["proprio"])[..., S.PROPRIO_PERM] * S.PROPRIO_SIGN.astype(np.float32),
            "phase": S.mirror_phase(np.asarray(obs["phase"])),
            "depth": np.asarray(obs["depth"])[..., ::-1].copy()}


def test_symmetric_policy_is_exactly_mirror_equivariant():
    """SymmetricPolicy of an untrained (asymmetric) actor: the mirrored observation stream gets the
    mirrored actions at every step, histories and GRU state included; the plain policy does not."""
    import numpy as np

    from services.learner.serving.policy import InferencePolicy, SymmetricPolicy

    runner = small_runner(num_envs=3, depth=True)
    rng = np.random.default_rng(0)
    pairs = {cls: (cls(runner.actor, 3), cls(runner.actor, 3)) for cls in (SymmetricPolicy, InferencePolicy)}
    gaps = {cls: [] for cls in pairs}
    for step in range(6):
        obs = {"proprio": rng.standard_normal((3, 45)).astype(np.float32),
               "phase": rng.uniform(0, 1, (3, 1)).astype(np.float32),
               "depth": rng.uniform(0, 1, (3, 36, 64)).astype(np.float32)}
        for cls, (policy, mirrored) in pairs.items():
            a, b = policy.act(obs), mirrored.act(_mirror_obs(obs))
            gaps[cls].append((b - a[..., S.LEG_PERM] * torch.as_tensor(S.LEG_SIGN, dtype=torch.float32)).abs().max())
            if step == 3:  # an episode boundary in env 1 on both streams
                for p in (policy, mirrored):
                    p.mark_done(torch.tensor([False, True, False]))
    assert max(gaps[SymmetricPolicy]) < 1e-5
    assert min(gaps[InferencePolicy]) > 1e-3
    try:
        pairs[SymmetricPolicy][0].act(obs, stochastic=True)
    except ValueError as err:
        assert "deterministically" in str(err)
    else:
        raise AssertionError("a stochastic act of SymmetricPolicy must be refused")


def test_eval_and_the_policy_api_follow_symmetric_inference(tmp_path):
    """learner.symmetric_inference in a checkpoint's config makes eval and the policy service act
    mirror-averaged; --set turns it off again."""
    from prior_common.config import load_preset
    from services.learner.evaluation.benchmark import EvalSettings, evaluate_checkpoint
    from services.learner.serving.policy import SymmetricPolicy
    from services.learner.serving.policy_server import PolicyService
    from services.learner.runner import LearnerRunner
    from services.learner.envs.local_env import LocalVecEnv
    from prior_common.env import LocomotionEnv
    from tests.evaluation.helpers import TINY_LEARNER

    cfg = load_preset("flat-blind", {"env": {"num_envs": 4, "num_threads": 1}, "terrain": {"rows": 3},
                                     "learner": {**TINY_LEARNER, "symmetric_inference": True}})
    runner = LearnerRunner(LocalVecEnv(LocomotionEnv(cfg)), cfg.learner, out_dir=tmp_path / "run",
                           config_json=cfg.model_dump_json(), print_progress=False)
    runner.learn(1)
    assert not isinstance(runner.policy, SymmetricPolicy)  # training rollouts sample from the plain policy
    runner.play(seconds=0.3, speed=0)
    assert isinstance(runner.policy, SymmetricPolicy)
    runner.close()
    settings = EvalSettings(terrains=("plane",), episodes=1, seconds=0.5, top_level=False, curriculum_episodes=0,
                            num_threads=1)
    run = str(tmp_path / "run")
    assert evaluate_checkpoint(run, settings)["checkpoint"]["symmetric_inference"] is True
    off = evaluate_checkpoint(run, settings, overrides={"learner": {"symmetric_inference": False}})
    assert off["checkpoint"]["symmetric_inference"] is False
    service = PolicyService(run)
    assert isinstance(service._policy_for("client", 2), SymmetricPolicy)


def test_the_one_pass_mirror_loss_runs_under_bf16_autocast_with_depth():
    """The fp16-stored depth and the fp32 proprio are concatenated outside autocast (which refuses the mix)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bf16 on a CPU without bf16 instructions: slow, and said so
        runner = small_runner(num_envs=4, depth=True, symmetry_coef=0.5, precision="bf16")
        collect(runner)
        runner.alg.compute_returns(runner._obs)
        stats = runner.alg.update()
    assert stats["symmetry"] > 0
