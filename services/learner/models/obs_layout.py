"""Observation sizes the learner's networks are built for, read from the env's first observation."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from tensordict import TensorDict

# Keys of the env's observation dict the learner reads (see ARCHITECTURE.md, env contract).
PROPRIO = "proprio"              # o_t (45): noisy proprioception, actor and critic input
PROPRIO_CLEAN = "proprio_clean"  # o_t without noise: target of o_hat_{t+1}
PHASE = "phase"                  # gait phase (1)
DEPTH = "depth"                  # normalised depth frame (H, W) in [0, 1]
HEIGHT_SCAN = "height_scan"      # m_t (187): critic input and target of m_hat
BASE_LIN_VEL = "base_lin_vel"    # v_t (3): critic input and target of v_hat

# Keys of the estimator/actor input built from the per-env histories.
PROPRIO_HISTORY = "proprio_history"  # (H1, 45), oldest frame first, newest = o_t
DEPTH_HISTORY = "depth_history"      # (H2, H, W), oldest frame first


@dataclass(frozen=True)
class ObsDims:
    """Per-env sizes of the observations the learner uses."""

    proprio: int = 45
    phase: int = 1
    height_scan: int = 187
    base_lin_vel: int = 3
    depth: tuple[int, int] | None = (36, 64)  # None: no depth input (ablation w/o d^{H2} or a blind env)
    num_actions: int = 12

    @classmethod
    def from_observations(cls, obs: TensorDict, use_depth: bool, num_actions: int = 12) -> ObsDims:
        missing = [k for k in (PROPRIO, PROPRIO_CLEAN, PHASE, HEIGHT_SCAN, BASE_LIN_VEL) if k not in obs.keys()]
        if use_depth and DEPTH not in obs.keys():
            missing.append(DEPTH + " (learner.use_depth is true: turn depth on in the env or set use_depth false)")
        if missing:
            raise KeyError(f"observations lack {missing}; got {sorted(obs.keys())}")
        depth = tuple(int(s) for s in obs[DEPTH].shape[-2:]) if use_depth else None
        return cls(
            proprio=int(obs[PROPRIO].shape[-1]),
            phase=int(obs[PHASE].shape[-1]),
            height_scan=int(obs[HEIGHT_SCAN].shape[-1]),
            base_lin_vel=int(obs[BASE_LIN_VEL].shape[-1]),
            depth=depth,  # type: ignore[arg-type]
            num_actions=num_actions,
        )

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> ObsDims:
        d = json.loads(text)
        if d.get("depth") is not None:
            d["depth"] = tuple(d["depth"])
        return cls(**d)
