"""The privileged teacher and the student distilled from it: the teacher reads the true velocity and
height scan; DAgger on a fixed batch lowers the student's action error to the teacher; the student
acts from proprio, phase and depth only; the runner trains it like PPO (checkpoints, resume)."""

import pytest
import torch

from prior_common.config import load_preset
from services.learner.models.actor_critic import PriorActor, TeacherActor, first_layer_input_norms
from services.learner.algorithms.distillation import PriorDistillation
from services.learner.models.obs_layout import BASE_LIN_VEL, DEPTH, HEIGHT_SCAN, PHASE, PROPRIO
from services.learner.serving.policy import InferencePolicy
from tests.learner.helpers import collect, small_runner


def _teacher_checkpoint(tmp_path, **overrides):
    runner = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=1, **overrides)
    runner.learn(2)  # a little PPO: the teacher is not the initial network
    return runner.save(tmp_path / "teacher.pt"), runner


def _student(tmp_path, num_envs=6, **distillation):
    path, _ = _teacher_checkpoint(tmp_path)
    return small_runner(num_envs=num_envs, depth=True, algorithm="distillation",
                        distillation={"teacher": str(path), "learning_rate": 3e-3, **distillation})


def _action_errors_on_one_batch(runner, updates=15, compute_returns=False, check_labels=False):
    """Collect one rollout, then update on that same batch `updates` times: the action error after each."""
    collect(runner)
    alg = runner.alg
    if compute_returns:
        alg.compute_returns(runner._obs)
    storage = alg.storage
    if check_labels:
        assert storage.observations["teacher_actions"].abs().sum() > 0
    keys = ["rewards", "actions", "dones", "values", "returns", "proprio_frames"]
    keys += ["depth_frames"] if getattr(storage, "depth_frames", None) is not None else []
    frozen = {k: getattr(storage, k).clone() for k in keys}
    observations = storage.observations.clone()
    errors = []
    for _ in range(updates):
        for k, v in frozen.items():  # the same batch every time (update() clears the storage)
            setattr(storage, k, v.clone())
        storage.observations = observations.clone()
        storage.step = storage.num_transitions_per_env
        errors.append(alg.update()["action_error"])
    return errors


def test_the_teacher_reads_the_true_state_and_no_depth():
    runner = small_runner(num_envs=4, depth=False, actor="privileged", proprio_history_length=1)
    teacher = runner.actor
    assert isinstance(teacher, TeacherActor) and teacher.input_dim == 45 + 3 + 187 + 1
    obs = runner._obs
    inputs = runner.policy.inputs(obs)
    base = teacher(inputs).clone()
    changed = inputs.clone()
    changed[HEIGHT_SCAN] = changed[HEIGHT_SCAN] + 0.3
    assert not torch.allclose(teacher(changed), base)  # the height scan is an input
    changed = inputs.clone()
    changed[BASE_LIN_VEL] = changed[BASE_LIN_VEL] + 0.3
    assert not torch.allclose(teacher(changed), base)  # so is the true velocity
    with pytest.raises(ValueError, match="use_depth"):
        small_runner(num_envs=2, depth=True, actor="privileged", proprio_history_length=1)


def test_a_teacher_with_a_proprio_history_reads_every_frame_and_learns_from_an_o_t_teacher(tmp_path):
    """learner.proprio_history_length 3 on the privileged actor: [o_{t-2}, o_{t-1}, o_t, v_t, m_t, phase], and
    DAgger from a one-frame teacher on a fixed batch brings it towards the teacher's labels."""
    path, _ = _teacher_checkpoint(tmp_path)
    runner = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=3,
                          algorithm="distillation", distillation={"teacher": str(path), "learning_rate": 3e-3})
    student = runner.actor
    assert isinstance(student, TeacherActor) and student.input_dim == 3 * 45 + 3 + 187 + 1
    assert student.estimator.proprio_history_length == 3
    inputs = runner.policy.inputs(runner._obs)
    assert inputs["proprio_history"].shape[-2:] == (3, 45)
    base = student(inputs).clone()
    for frame in (0, 2):  # the oldest frame and o_t are both inputs
        changed = inputs.clone()
        changed["proprio_history"][..., frame, :] += 0.3
        assert not torch.allclose(student(changed), base), frame
    errors = _action_errors_on_one_batch(runner)
    assert errors[-1] < 0.6 * errors[0], errors


def test_a_teacher_loaded_at_another_height_scan_scale_is_the_same_function_and_reads_the_scan_scaled(tmp_path):
    path, trained = _teacher_checkpoint(tmp_path)  # learner.height_scan_scale 1
    inputs = trained.policy.inputs(trained._obs)
    critic_obs = trained._obs.clone()
    scaled = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=1,
                          height_scan_scale=5.0)
    scaled.load_weights(path)
    with torch.no_grad():
        assert torch.allclose(scaled.actor(inputs), trained.actor(inputs), atol=1e-5)
        assert torch.allclose(scaled.critic(critic_obs), trained.critic(critic_obs), atol=1e-5)
        latent = scaled.actor.get_latent(inputs)
    assert torch.allclose(latent[..., scaled.actor.height_scan_columns], 5.0 * inputs[HEIGHT_SCAN])
    scaled.save(tmp_path / "scaled.pt")  # and back: a run at scale 1 resumed from it acts the same
    resumed = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=1)
    resumed.load(tmp_path / "scaled.pt")
    with torch.no_grad():
        assert torch.allclose(resumed.actor(inputs), trained.actor(inputs), atol=1e-5)


def test_first_layer_input_norms_follow_each_input_group_and_reach_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runner = small_runner(num_envs=4, depth=False, actor="privileged", proprio_history_length=1)
    teacher = runner.actor
    before = first_layer_input_norms(teacher)
    assert set(before) == {PROPRIO, BASE_LIN_VEL, HEIGHT_SCAN, PHASE}
    with torch.no_grad():
        teacher.mlp[0].weight[:, teacher.input_groups[HEIGHT_SCAN]] *= 3.0
    after = first_layer_input_norms(teacher)
    assert after[HEIGHT_SCAN] == pytest.approx(3.0 * before[HEIGHT_SCAN], rel=1e-5)
    assert all(after[k] == pytest.approx(before[k]) for k in (PROPRIO, BASE_LIN_VEL, PHASE))
    assert set(first_layer_input_norms(runner.critic)) == {PROPRIO, BASE_LIN_VEL, HEIGHT_SCAN, PHASE}
    runner.out_dir = tmp_path
    runner.learn(1)
    runner.close()
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {f"weights/actor/{HEIGHT_SCAN}", f"weights/critic/{HEIGHT_SCAN}", f"weights/actor/{PROPRIO}"} <= tags


def test_distillation_on_a_fixed_batch_lowers_the_action_error(tmp_path):
    runner = _student(tmp_path)
    alg = runner.alg
    assert isinstance(alg, PriorDistillation) and isinstance(runner.actor, PriorActor)
    errors = _action_errors_on_one_batch(runner, compute_returns=True)
    assert errors[-1] < 0.5 * errors[0], errors


def test_the_student_acts_from_proprio_phase_and_depth_only(tmp_path):
    runner = _student(tmp_path, num_envs=4)
    policy = InferencePolicy(runner.actor.eval(), 4)
    obs = runner._obs
    plain = {k: obs[k] for k in (PROPRIO, PHASE, DEPTH)}
    actions = policy.act(plain)  # no privileged key needed
    assert set(policy.last_inputs.keys()) == {"proprio_history", "depth_history", PHASE}
    again = InferencePolicy(runner.actor, 4)
    poisoned = dict(plain, **{HEIGHT_SCAN: torch.full_like(obs[HEIGHT_SCAN], 9.0),
                              BASE_LIN_VEL: torch.full_like(obs[BASE_LIN_VEL], 9.0)})
    torch.testing.assert_close(again.act(poisoned), actions)  # privileged keys, if sent, are not read


def test_the_runner_distills_checkpoints_and_resumes(tmp_path):
    runner = _student(tmp_path, teacher_action_iterations=1)
    runner.out_dir = tmp_path / "run"
    runner.learn(2)
    path = runner.save()
    resumed = _student(tmp_path / "again", teacher_action_iterations=1)
    assert resumed.load(path) == 2
    for key, value in runner.actor.state_dict().items():
        torch.testing.assert_close(resumed.actor.state_dict()[key], value)
    # the teacher's exploration noise, not the init std, for a PPO fine-tune from the student
    torch.testing.assert_close(runner.actor.distribution.std_param, runner.alg.teacher.distribution.std_param)


def test_a_resumption_with_another_learning_rate_in_its_config_uses_it(tmp_path, capsys):
    """DAgger's rate is constant: a user who resumes with --set learner.distillation.learning_rate=... gets that
    rate; resumed with the same config, the saved one (PPO's adaptive schedule state, tests/learner/test_runner.py)."""
    runner = _student(tmp_path)
    runner.learn(1)
    path = runner.save(tmp_path / "student.pt")
    same = _student(tmp_path / "same")
    same.load(path)
    assert same.alg.learning_rate == pytest.approx(3e-3)
    lowered = _student(tmp_path / "lowered", learning_rate=2e-4)
    lowered.load(path)
    assert lowered.alg.learning_rate == pytest.approx(2e-4)
    assert all(group["lr"] == pytest.approx(2e-4) for group in lowered.alg.optimizer.param_groups)
    assert "learning rate 0.0002 from the config (the checkpoint ran at 0.003)" in capsys.readouterr().out


def test_a_recurrent_blind_teacher_warm_starts_a_privileged_student(tmp_path):
    """flat-blind -> terrain-teacher: the labels come from the teacher's own policy at act time (its
    histories and GRU state), and a few updates on a fixed batch bring the MLP student towards them."""
    blind = small_runner(num_envs=6, depth=False)
    blind.learn(1)
    path = blind.save(tmp_path / "blind.pt")
    runner = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=1,
                          algorithm="distillation", distillation={"teacher": str(path), "learning_rate": 3e-3})
    assert isinstance(runner.actor, TeacherActor) and isinstance(runner.alg.teacher, PriorActor)
    errors = _action_errors_on_one_batch(runner, check_labels=True)
    assert errors[-1] < 0.6 * errors[0], errors


def test_a_teacher_of_other_observations_is_refused(tmp_path):
    depth_teacher = small_runner(num_envs=4, depth=True).save(tmp_path / "depth.pt")
    with pytest.raises(ValueError, match="depth"):
        small_runner(num_envs=4, depth=False, algorithm="distillation", distillation={"teacher": str(depth_teacher)})


def test_the_presets_differ_from_their_base_in_what_their_names_say():
    from prior_cli.config_cmd import diff

    def changed(preset, base):
        return set(diff(load_preset(base).model_dump(mode="json"), load_preset(preset).model_dump(mode="json")))

    # the teacher: flat-blind's walking recipe on the terrain curriculum, with the privileged actor
    assert changed("terrain-teacher", "flat-blind") == {
        "name", "terrain.cols", "terrain.max_boxes", "env.curriculum", "learner.actor",
        "learner.proprio_history_length", "learner.height_scan_scale", "rewards.terms.swing_height.params.lookahead",
        "commands.lin_vel_x", "commands.lin_vel_y", "commands.heading_fraction", "rewards.terms.track_ang_vel_z.weight",
        "rewards.terms.track_lin_vel_xy.weight", "rewards.terms.lin_vel_z.weight",
        "rewards.terms.foot_edge.weight", "learner.learning_rate", "learner.entropy_coef", "terrain.stairs_platform",
        "rewards.terms.gait_pos.weight", "rewards.terms.gait_pos.params.lambda", *(f"rewards.terms.gait_{k}.weight" for k in
                                                                                   ("vel", "delta", "ankle", "contact")),
        *(f"terrain.proportions.{k}" for k in
                                            ("pyramid_stairs", "inverted_stairs", "boxes", "plane")),
        "learner.max_action_std", "rewards.terms.track_ang_vel_z.params.bearing_weight",
        "rewards.terms.track_lin_vel_xy.params.bearing_weight"}
    # the student: the teacher's env with the camera on, PRIOR's actor, distilled from the teacher (on more
    # pyramid tiles: where the labels are drawn is a distillation setting, as the env count)
    assert changed("perceptive", "terrain-teacher") == {
        "name", "sensors.depth.enabled", "env.num_envs", "terrain.proportions.pyramid_stairs", "learner.algorithm",
        "learner.distillation.teacher",
        "learner.distillation.teacher_action_iterations", "learner.symmetry_coef", "learner.actor",
        "learner.proprio_history_length", "learner.use_depth", "learner.num_threads"}
    student = load_preset("perceptive")
    assert student.learner.actor == "estimator" and student.learner.distillation.teacher == "terrain-teacher"
