"""Policies by name: the checkpoints shipped in prior_common/policies/ (`flat-blind`,
`cpu-small`) or any checkpoint path, loaded safely (torch.load(weights_only=True))."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from prior_common.config import PriorConfig, config_from_dict
from prior_common.robot import constants as C

from services.learner.serving.checkpoint import actor_from_checkpoint, find_checkpoint, load_checkpoint

from prior_common.policies import DEFAULT_POLICY, POLICY_DIR, shipped_policies  # noqa: F401  (re-exported)


def resolve_checkpoint(name_or_path: str | None) -> Path:
    """A shipped policy name, a checkpoint file, or a run folder → the checkpoint file."""
    name_or_path = name_or_path or DEFAULT_POLICY
    shipped = POLICY_DIR / f"{name_or_path}.pt"
    if shipped.is_file():
        return shipped
    found = find_checkpoint(name_or_path)
    if found is None:
        raise FileNotFoundError(f"no checkpoint {name_or_path!r}: not a file, a run folder, nor a shipped policy "
                                f"({', '.join(shipped_policies()) or 'none shipped'})")
    return found


@dataclass
class LoadedPolicy:
    name: str
    iteration: int
    preset: str
    actor: object  # PriorActor in eval mode
    config: dict  # the run's PriorConfig as a dict ({} if the checkpoint has none)
    depth_range: tuple[float, float]
    action_scale: float
    control_dt: float
    joint_names: list[str]
    default_joint_pos: list[float]
    symmetric_inference: bool = False  # learner.symmetric_inference of its config

    def inference_policy(self, num_envs: int, device: str = "cpu"):
        """Its deterministic policy for num_envs envs (mirror-averaged if its config says so)."""
        from services.learner.serving.policy import make_inference_policy

        return make_inference_policy(self.actor, num_envs, device, symmetric=self.symmetric_inference)


def load_policy(name_or_path: str | None = None, device: str = "cpu") -> LoadedPolicy:
    path = resolve_checkpoint(name_or_path)
    ckpt = load_checkpoint(path, map_location=device)
    actor, _, _ = actor_from_checkpoint(ckpt)
    actor.to(device)
    config = json.loads(ckpt.get("config") or "{}")
    cfg = config_from_dict(config, f"the config of {path.name}") if config else PriorConfig()  # through the schema
    return LoadedPolicy(
        name=str(name_or_path or DEFAULT_POLICY), iteration=int(ckpt["iteration"]), preset=config.get("name", "?"),
        actor=actor, config=config, depth_range=(cfg.sensors.depth.near, cfg.sensors.depth.far),
        action_scale=cfg.robot.action_scale, control_dt=cfg.env.control_dt,
        joint_names=list(C.LEG_JOINT_NAMES), default_joint_pos=list(C.DEFAULT_JOINT_POS[: C.NUM_ACTIONS]),
        symmetric_inference=cfg.learner.symmetric_inference,
    )
