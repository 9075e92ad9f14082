"""ONNX export of the deployable policy: state estimator + actor in one graph, GRU state explicit.

Inputs  proprio_history (1, H1, 45)  depth_history (1, H2, H, W)  phase (1, 1)  h_in (1, 1, G)
Outputs actions (1, 12)  h_out (1, 1, G)  base_lin_vel_hat (1, 3)  height_scan_hat (1, 187)

(depth_history is absent for policies trained without depth, height_scan_hat for those trained
without height estimation.) Names, shapes and units: DEPLOY.md at the repository root.
The graph runs the same PriorActor.latent_and_estimate + MLP head as InferencePolicy.
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import torch
import torch.nn as nn

from services.learner.models.actor_critic import PriorActor
from services.learner.serving.checkpoint import actor_from_checkpoint, load_checkpoint

OPSET = 17


class OnnxPolicy(nn.Module):
    """Deterministic policy step with explicit recurrent state."""

    def __init__(self, actor: PriorActor) -> None:
        super().__init__()
        self.actor = copy.deepcopy(actor).cpu().eval()

    def forward(self, proprio_history: torch.Tensor, depth_history: torch.Tensor | None, phase: torch.Tensor,
                h_in: torch.Tensor) -> tuple[torch.Tensor, ...]:
        latent, estimate, h_out = self.actor.latent_and_estimate(proprio_history, depth_history, phase, h_in)
        actions = self.actor.mlp(latent)
        outputs = [actions, h_out, self.actor.estimator.split(estimate)[0]]
        height_scan_hat = self.actor.estimator.decode_height(estimate)
        if height_scan_hat is not None:
            outputs.append(height_scan_hat)
        return tuple(outputs)

    def io_names(self) -> tuple[list[str], list[str]]:
        depth = ["depth_history"] if self.actor.estimator.uses_depth else []
        inputs = ["proprio_history", *depth, "phase", "h_in"]
        outputs = ["actions", "h_out", "base_lin_vel_hat"]
        if self.actor.estimator.height_decoder is not None:
            outputs.append("height_scan_hat")
        return inputs, outputs

    def example_inputs(self) -> dict[str, torch.Tensor]:
        est, dims = self.actor.estimator, self.actor.dims
        inputs = {"proprio_history": torch.zeros(1, est.proprio_history_length, dims.proprio)}
        if est.uses_depth:
            assert dims.depth is not None
            inputs["depth_history"] = torch.full((1, est.depth_history_length, *dims.depth), 0.5)
        inputs["phase"] = torch.zeros(1, dims.phase)
        inputs["h_in"] = est.initial_hidden(1)
        return inputs


class _OnnxGraph(nn.Module):
    """Positional-argument adapter (torch.onnx needs a fixed argument list)."""

    def __init__(self, policy: OnnxPolicy) -> None:
        super().__init__()
        self.policy = policy
        self.uses_depth = policy.actor.estimator.uses_depth

    def forward(self, *args: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if self.uses_depth:
            proprio_history, depth_history, phase, h_in = args
        else:
            (proprio_history, phase, h_in), depth_history = args, None
        return self.policy(proprio_history, depth_history, phase, h_in)


def export_actor(actor: PriorActor, out: str | Path, metadata: dict[str, str] | None = None) -> Path:
    """Write the actor (estimator inside) as an ONNX graph; returns the path."""
    import onnx

    policy = OnnxPolicy(actor)
    input_names, output_names = policy.io_names()
    example = policy.example_inputs()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(_OnnxGraph(policy), tuple(example[name] for name in input_names), str(out),
                          input_names=input_names, output_names=output_names, opset_version=OPSET, dynamo=False)
    model = onnx.load(str(out))
    est, dims = policy.actor.estimator, policy.actor.dims
    info = {"prior.proprio_history_length": str(est.proprio_history_length),
            "prior.depth_history_length": str(est.depth_history_length if est.uses_depth else 0),
            "prior.depth_shape": json.dumps(list(dims.depth) if est.uses_depth and dims.depth else []),
            "prior.gru_dim": str(est.gru_dim), "prior.num_actions": str(dims.num_actions),
            "prior.history_order": "oldest frame first; a new episode repeats its first frame",
            **(metadata or {})}
    for key, value in info.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(out))
    return out


def export_onnx(checkpoint: str | Path, out: str | Path) -> Path:
    """`prior export --checkpoint C --out policy.onnx`."""
    from prior_common.robot import symmetry

    ckpt = load_checkpoint(checkpoint)
    actor, cfg, _ = actor_from_checkpoint(ckpt)
    metadata = {"prior.iteration": str(ckpt["iteration"]),
                "prior.symmetric_inference": json.dumps(cfg.symmetric_inference)}
    if cfg.symmetric_inference:  # the deployment runs the graph twice (DEPLOY.md): the maps it needs
        metadata.update({"prior.mirror.proprio_perm": json.dumps(symmetry.PROPRIO_PERM.tolist()),
                         "prior.mirror.proprio_sign": json.dumps(symmetry.PROPRIO_SIGN.tolist()),
                         "prior.mirror.action_perm": json.dumps(symmetry.LEG_PERM.tolist()),
                         "prior.mirror.action_sign": json.dumps(symmetry.LEG_SIGN.tolist())})
    return export_actor(actor, out, metadata)
