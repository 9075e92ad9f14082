"""ONNX export: one graph (estimator + actor, explicit GRU state) equal to torch within 1e-4, the
`prior export` command, and the `bench learner` JSON."""

import argparse
import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from services.learner.bench import bench_learner
from services.learner.serving.export import OnnxPolicy, export_onnx
from services.learner.serving.policy import InferencePolicy
from tests.learner.helpers import small_config, small_runner

PARITY_ATOL = 1e-4


def rollout_inputs(actor, steps: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    est, dims = actor.estimator, actor.dims
    for _ in range(steps):
        step = {"proprio": torch.randn(1, 45, generator=g), "phase": torch.rand(1, 1, generator=g)}
        if est.uses_depth:
            step["depth"] = torch.rand(1, *dims.depth, generator=g)
        yield step


@pytest.mark.parametrize("depth", [True, False])
def test_onnx_matches_torch_over_a_recurrent_rollout(tmp_path, depth):
    runner = small_runner(num_envs=4, depth=depth, use_height_estimation=depth)
    runner.learn(1)
    checkpoint = runner.save(tmp_path / "model.pt")
    path = export_onnx(checkpoint, tmp_path / "policy.onnx")
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["prior.proprio_history_length"] == "10" and meta["prior.iteration"] == "1"

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs = {i.name: i.shape for i in session.get_inputs()}
    outputs = [o.name for o in session.get_outputs()]
    gru = runner.cfg.estimator.gru_dim
    expected_inputs = {"proprio_history": [1, 10, 45], "phase": [1, 1], "h_in": [1, 1, gru]}
    if depth:
        expected_inputs["depth_history"] = [1, 2, 36, 64]
    assert inputs == expected_inputs
    assert outputs == ["actions", "h_out", "base_lin_vel_hat"] + (["height_scan_hat"] if depth else [])

    # Torch reference: the training-time InferencePolicy (deterministic) keeps the histories and state;
    # ONNX is fed the same histories and its own h_out back.
    actor = runner.actor.eval()
    policy = InferencePolicy(actor, 1)
    h = np.zeros((1, 1, gru), np.float32)
    for obs in rollout_inputs(actor, 6):
        torch_actions = policy.act(obs)
        feed = {"proprio_history": policy.last_inputs["proprio_history"].numpy(),
                "phase": policy.last_inputs["phase"].numpy(), "h_in": h}
        if depth:
            feed["depth_history"] = policy.last_inputs["depth_history"].numpy()
        result = dict(zip(outputs, session.run(None, feed)))
        h = result["h_out"]
        assert np.abs(result["actions"] - torch_actions.numpy()).max() < PARITY_ATOL
        assert np.abs(h - policy.hidden.numpy()).max() < PARITY_ATOL
        assert np.abs(result["base_lin_vel_hat"] - policy.velocity_estimate().numpy()).max() < PARITY_ATOL
        if depth:
            assert np.abs(result["height_scan_hat"] - policy.height_scan_estimate().numpy()).max() < PARITY_ATOL


def test_onnx_policy_module_is_the_inference_path():
    runner = small_runner(num_envs=2)
    wrapped = OnnxPolicy(runner.actor)
    example = wrapped.example_inputs()
    with torch.no_grad():
        actions, h_out, v_hat, m_hat = wrapped(example["proprio_history"], example["depth_history"], example["phase"],
                                               example["h_in"])
    assert actions.shape == (1, 12) and h_out.shape == (1, 1, 32) and v_hat.shape == (1, 3) and m_hat.shape == (1, 187)


def test_export_and_bench_commands(tmp_path, capsys):
    from services.learner.bench import register_bench
    from services.learner.cli import register

    runner = small_runner(num_envs=2)
    checkpoint = runner.save(tmp_path / "c.pt")
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    register(sub)
    bench = sub.add_parser("bench").add_subparsers(dest="bench_command")
    register_bench(bench)
    args = parser.parse_args(["export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "p.onnx")])
    assert args.func(args) == 0 and (tmp_path / "p.onnx").exists()
    args = parser.parse_args(["learner", "--listen", "tcp/127.0.0.1:7999", "--iterations", "3", "--resume"])
    assert args.iterations == 3 and args.resume and args.listen == "tcp/127.0.0.1:7999"
    args = parser.parse_args(["bench", "learner", "--envs", "4", "--json", "--preset", "cpu-small"])
    assert args.envs == 4 and args.json


def test_bench_learner_json_keys():
    cfg = small_config(num_steps_per_env=4, num_learning_epochs=1)
    result = bench_learner(4, cfg, inference_steps=2)
    json.dumps(result)
    for key in ("inference_steps_per_s", "update_samples_per_s", "inference_steps_per_s_bf16",
                "update_samples_per_s_bf16", "bytes_per_sample"):
        assert result[key] > 0, key


def test_onnx_mirror_averaged_as_deploy_md_says_equals_symmetric_policy(tmp_path):
    """A symmetric_inference checkpoint exports the mirror maps; DEPLOY.md's two-stream recipe on the
    ONNX graph gives SymmetricPolicy's actions."""
    from services.learner.serving.policy import SymmetricPolicy

    runner = small_runner(num_envs=2, depth=False, symmetric_inference=True)
    checkpoint = runner.save(tmp_path / "model.pt")
    path = export_onnx(checkpoint, tmp_path / "policy.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["prior.symmetric_inference"] == "true"
    m = {k: np.array(json.loads(meta[f"prior.mirror.{k}"]))
         for k in ("proprio_perm", "proprio_sign", "action_perm", "action_sign")}
    H1, G = int(meta["prior.proprio_history_length"]), int(meta["prior.gru_dim"])
    policy = SymmetricPolicy(runner.actor.eval(), 1)
    hist = hist_m = None
    h = h_m = np.zeros((1, 1, G), np.float32)
    for obs in rollout_inputs(runner.actor, 5, seed=3):
        expected = policy.act(obs).numpy()[0]
        o, phase = obs["proprio"].numpy()[0], float(obs["phase"][0, 0])
        om = (o[m["proprio_perm"]] * m["proprio_sign"]).astype(np.float32)
        push = lambda hs, x: (np.repeat(x[None, None], H1, 1) if hs is None  # noqa: E731
                              else np.concatenate([hs[:, 1:], x[None, None]], 1))
        hist, hist_m = push(hist, o), push(hist_m, om)
        a, h, *_ = session.run(None, {"proprio_history": hist, "phase": [[phase]], "h_in": h})
        a_m, h_m, *_ = session.run(None, {"proprio_history": hist_m, "phase": [[(phase + 0.5) % 1]], "h_in": h_m})
        actions = 0.5 * (a[0] + a_m[0][m["action_perm"]] * m["action_sign"])
        assert np.abs(actions - expected).max() < PARITY_ATOL
        assert np.abs(actions - a[0]).max() > 1e-4  # an untrained actor is not symmetric: the average matters


def test_deploy_md_depth_recipe_with_a_slower_camera_equals_inference_policy(tmp_path):
    """DEPLOY.md: the depth stack moves only when the camera delivers a new frame (30 Hz camera, 50 Hz
    control: frames repeat). Its recipe on the ONNX graph gives InferencePolicy's actions."""
    runner = small_runner(num_envs=1, depth=True)
    path = export_onnx(runner.save(tmp_path / "model.pt"), tmp_path / "policy.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    H1, G = int(meta["prior.proprio_history_length"]), int(meta["prior.gru_dim"])
    H2 = 2
    policy = InferencePolicy(runner.actor.eval(), 1)
    g = torch.Generator().manual_seed(5)
    frames = [torch.rand(1, 36, 64, generator=g).half().float() for _ in range(4)]
    camera = [0, 0, 1, 2, 2, 3, 3]  # which camera frame each control step sees
    hist = depth = None
    h = np.zeros((1, 1, G), np.float32)
    for step, k in enumerate(camera):
        obs = {"proprio": torch.randn(1, 45, generator=g), "phase": torch.rand(1, 1, generator=g), "depth": frames[k]}
        expected = policy.act(obs).numpy()[0]
        o, d = obs["proprio"].numpy()[0], frames[k].numpy()[0]
        new_frame = step == 0 or k != camera[step - 1]
        hist = (np.repeat(o[None, None], H1, 1) if hist is None else np.concatenate([hist[:, 1:], o[None, None]], 1))
        if depth is None:
            depth = np.repeat(d[None, None], H2, 1)
        elif new_frame:
            depth = np.concatenate([depth[:, 1:], d[None, None]], 1)
        a, h, *_ = session.run(None, {"proprio_history": hist, "depth_history": depth,
                                      "phase": obs["phase"].numpy(), "h_in": h})
        assert np.abs(a[0] - expected).max() < PARITY_ATOL, step
    assert not np.array_equal(depth[0, 0], depth[0, 1])  # the stack ends on two distinct frames
