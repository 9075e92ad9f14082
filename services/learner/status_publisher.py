"""Training status and estimator outputs for viewers: `prior/learner/status` once per
iteration, `prior/learner/estimates/<server_id>` during collection (PROTOCOL.md §6). Both are
published with congestion control DROP at low priority, so a slow viewer never slows training."""

from __future__ import annotations

import numpy as np
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import pack

SCAN_SHAPE = (17, 11)


def _publisher(session, key):
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                     priority=zenoh.Priority.BACKGROUND)


def make_publishers(session, env):
    """(on_iteration, on_estimates) callbacks for LearnerRunner over a RemoteVecEnv."""
    status_pub = _publisher(session, keys.LEARNER_STATUS)
    estimate_pubs: dict[str, object] = {}

    def on_iteration(stats: dict) -> None:
        losses = stats.get("losses", {})
        message = {
            "type": "learner_status", "iteration": int(stats["iteration"]), "num_envs": int(stats["num_envs"]),
            "steps_per_s": float(stats["steps_per_s"]), "mean_reward": float(stats.get("mean_reward") or 0.0),
            "mean_episode_length": float(stats.get("mean_episode_length") or 0.0),
            "terrain_level": float(stats.get("terrain_level") or 0.0),
            "terrain_levels": {k: float(v) for k, v in (stats.get("terrain_levels") or {}).items()},
            "collection_s": float(stats.get("collection_s", 0.0)), "update_s": float(stats.get("update_s", 0.0)),
            "losses": {k: float(v) for k, v in losses.items()},
            "servers": [{"id": m.server_id, "envs": int(m.num_envs)} for m in getattr(env, "members", [])],
        }
        status_pub.put(pack(message))

    def on_estimates(env_ids: np.ndarray, height_scan_hat: np.ndarray) -> None:
        for member in getattr(env, "members", []):
            cols = member.columns
            mine = (env_ids >= cols.start) & (env_ids < cols.stop)
            if not np.any(mine):
                continue
            pub = estimate_pubs.get(member.server_id)
            if pub is None:
                pub = estimate_pubs[member.server_id] = _publisher(session, keys.learner_estimates(member.server_id))
            scans = np.asarray(height_scan_hat[mine], dtype=np.float32).reshape(-1, *SCAN_SHAPE)
            pub.put(pack({"type": "learner_estimates", "server_id": member.server_id,
                          "env_ids": (env_ids[mine] - cols.start).astype(np.int32), "height_scan_hat": scans}))

    return on_iteration, on_estimates
