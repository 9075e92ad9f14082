"""Training status and estimator outputs for viewers: `prior/learner/status` once per
iteration, `prior/learner/estimates/<server_id>` during collection (PROTOCOL.md §6). Both are
published with congestion control DROP at low priority, so a slow viewer never slows training.

Which env's estimates: the one each sim server streams in its episode frames (its `selected` env,
env 0 until a viewer selects another). The publisher follows the same select messages the servers
follow (`prior/sim/*/select`, validated the same way), and forgets a server's selection when that
server re-joins (a restarted server streams env 0 again; the viewer then asks again)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import Limits, ProtocolError, pack, unpack
from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, SelectRequest, ServerShare

SCAN_SHAPE = (17, 11)
SELECT_LIMITS = Limits(max_message_bytes=64 * 1024, max_array_bytes=64 * 1024)


def _publisher(session, key):
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                     priority=zenoh.Priority.BACKGROUND)


class EstimatesPublisher:
    """`on_estimates` for LearnerRunner over a RemoteVecEnv. The runner asks `env_ids()` which envs
    to estimate (learner-side indices) and calls the publisher with (env_ids, height_scan_hat or
    None, velocity_hat); it publishes one Estimates message per server."""

    def __init__(self, session: zenoh.Session, env: Any):
        self.session, self.env = session, env
        self._pubs: dict[str, Any] = {}
        self._lock = threading.Lock()
        # server id -> (the env it streams, the Member it was selected on; None before the server joined)
        self._selected: dict[str, tuple[int, Any]] = {}
        self._sub = session.declare_subscriber(keys.SIM_SELECT_ALL, self._on_select)

    def _member(self, server_id: str) -> Any:
        return next((m for m in list(getattr(self.env, "members", [])) if m.server_id == server_id and m.alive),
                    None)

    def _on_select(self, sample: zenoh.Sample) -> None:
        server_id = keys.server_id_from_select_key(str(sample.key_expr))
        if server_id is None:
            return
        member = self._member(server_id)
        try:
            payload = sample.payload.to_bytes() if sample.payload is not None else b""
            request = SelectRequest.from_wire(unpack(payload, limits=SELECT_LIMITS),
                                              num_envs=member.num_envs if member is not None else None)
        except ProtocolError:  # the server ignores it too (and logs why)
            return
        with self._lock:
            self._selected[server_id] = (request.selected, member)

    def selected(self, member: Any) -> int:
        """The server's env this member streams (server-side index)."""
        with self._lock:
            # a server that joined (or re-joined) since the last select streams what its info said at joining
            env, owner = self._selected.get(member.server_id, (member.info.selected, member))
            if owner is None:  # selected before it joined: it is this member's now
                self._selected[member.server_id] = (env, member)
            elif owner is not member:
                self._selected.pop(member.server_id, None)
                env = member.info.selected
        return env if 0 <= env < member.num_envs else 0

    def env_ids(self) -> list[int]:
        """Learner-side ids of the env each live server streams now."""
        return [m.start + self.selected(m) for m in list(getattr(self.env, "members", [])) if m.alive]

    def __call__(self, env_ids: np.ndarray, height_scan_hat: np.ndarray | None,
                 velocity_hat: np.ndarray | None = None) -> None:
        env_ids = np.asarray(env_ids)
        for member in list(getattr(self.env, "members", [])):
            cols = member.columns
            mine = (env_ids >= cols.start) & (env_ids < cols.stop)
            if not np.any(mine):
                continue
            pub = self._pubs.get(member.server_id)
            if pub is None:
                pub = self._pubs[member.server_id] = _publisher(self.session, keys.learner_estimates(member.server_id))
            message = LearnerEstimates(
                member.server_id, (env_ids[mine] - cols.start).astype(np.int32),
                height_scan_hat=None if height_scan_hat is None else np.asarray(height_scan_hat[mine],
                                                                                  np.float32).reshape(-1, *SCAN_SHAPE),
                base_lin_vel_hat=None if velocity_hat is None else np.asarray(velocity_hat[mine],
                                                                               np.float32).reshape(-1, 3))
            pub.put(pack(message.to_wire()))

    def close(self) -> None:
        for entity in [self._sub, *self._pubs.values()]:
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closed already
                pass
        self._pubs.clear()


def make_publishers(session, env):
    """(on_iteration, on_estimates) callbacks for LearnerRunner over a RemoteVecEnv."""
    status_pub = _publisher(session, keys.LEARNER_STATUS)

    def on_iteration(stats: dict) -> None:
        def finite(name: str) -> float:  # as the runner reports it (NaN before the first episode ends)
            return float(stats.get(name) or 0.0)

        message = LearnerStatus(
            iteration=int(stats["iteration"]), num_envs=int(stats["num_envs"]), steps_per_s=finite("steps_per_s"),
            mode=str(stats.get("mode", "train")), mean_reward=finite("mean_reward"),
            mean_episode_length=finite("mean_episode_length"), terrain_level=finite("terrain_level"),
            terrain_levels={k: float(v) for k, v in (stats.get("terrain_levels") or {}).items()},
            collection_s=finite("collection_s"), update_s=finite("update_s"),
            losses={k: float(v) for k, v in (stats.get("losses") or {}).items()},
            servers=[ServerShare(m.server_id, int(m.num_envs)) for m in getattr(env, "members", [])])
        status_pub.put(pack(message.to_wire()))

    return on_iteration, EstimatesPublisher(session, env)
