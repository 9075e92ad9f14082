"""Checkpoints: written atomically (temp file, then os.replace), read with torch.load(weights_only=True).

Contents (only tensors, numbers and strings, so no arbitrary object is ever unpickled):
    format                 "prior-learner/1"
    iteration              completed PPO iterations; a resumed run continues from here
    actor_state_dict       PriorActor (state estimator inside)
    critic_state_dict      PriorCritic
    optimizer_state_dict   the single Adam of PPO (estimator included)
    learning_rate          current (KL-adaptive) learning rate
    learner_config         LearnerConfig as a JSON string
    config                 the full run config (root PriorConfig) as a JSON string, or "{}"
    obs_dims               ObsDims as a JSON string (network input sizes)
    torch_rng_state        torch CPU RNG state (uint8 tensor)
    averaged_from          (average_checkpoints only) the iterations averaged, e.g. "1600,1625,1650"
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from prior_common.config.learner import LearnerConfig

from services.learner.models.actor_critic import PriorActor, build_actor
from services.learner.models.obs_layout import ObsDims

CHECKPOINT_FORMAT = "prior-learner/1"
LATEST = "latest.pt"


def atomic_save(obj: Any, path: str | Path) -> Path:
    """torch.save to a temp file in the same folder, then rename over `path` (never a torn file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    ckpt = torch.load(Path(path), map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a PRIOR learner checkpoint ({CHECKPOINT_FORMAT})")
    return ckpt


def average_checkpoints(ckpts: list[dict[str, Any]]) -> dict[str, Any]:
    """The mean of checkpoints of one run (weight averaging, as in SWA): float tensors of the actor and
    critic (observation normalisers included) are averaged, everything else is the last one's. PPO's
    adaptive step leaves consecutive checkpoints scattered around the same solution; their mean is a
    steadier policy than any one of them. The optimiser state is dropped."""
    if not ckpts:
        raise ValueError("average_checkpoints: no checkpoints given")
    for key in ("learner_config", "obs_dims"):
        if any(c[key] != ckpts[0][key] for c in ckpts):
            raise ValueError(f"average_checkpoints: the checkpoints differ in {key} (not one run's)")
    out = {k: v for k, v in ckpts[-1].items() if k != "optimizer_state_dict"}
    for part in ("actor_state_dict", "critic_state_dict"):
        states = [c[part] for c in ckpts]
        if any(s.keys() != states[0].keys() for s in states):
            raise ValueError(f"average_checkpoints: the checkpoints' {part} hold different tensors")
        out[part] = {name: (torch.stack([s[name] for s in states]).mean(0) if value.is_floating_point()
                            else value) for name, value in states[-1].items()}
    out["averaged_from"] = ",".join(str(int(c["iteration"])) for c in ckpts)
    return out


def find_checkpoint(path: str | Path) -> Path | None:
    """A checkpoint file as given, or <dir>/checkpoints/latest.pt, or <dir>/latest.pt; None if absent."""
    path = Path(path)
    if path.is_file():
        return path
    for candidate in (path / "checkpoints" / LATEST, path / LATEST):
        if candidate.is_file():
            return candidate
    return None


def actor_from_checkpoint(ckpt: dict[str, Any]) -> tuple[PriorActor, LearnerConfig, ObsDims]:
    """Rebuild the actor (estimator included) with the checkpoint's weights, in eval mode on the CPU."""
    cfg = LearnerConfig.model_validate_json(ckpt["learner_config"])
    dims = ObsDims.from_json(ckpt["obs_dims"])
    actor = build_actor(dims, cfg)
    actor.load_state_dict(ckpt["actor_state_dict"])
    actor.eval()
    return actor, cfg, dims
