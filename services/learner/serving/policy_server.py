"""The remote policy query API: a trained policy served over Zenoh (`prior/policy/act`,
`prior/policy/info`), through the same InferencePolicy that acts during training.

A client sends observations for n robots; the server keeps each client's estimator state
(proprio and depth histories, GRU hidden state) between calls, keyed by `client_id`, so a
robot or a sim2sim loop only ever sends the current frame. `reset` (n,) bool starts new
episodes. See PROTOCOL.md, "Policy API".
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np

from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, decode_array, pack, unpack

MAX_CLIENTS = 64
MAX_ROBOTS_PER_CALL = 4096


class PolicyService:
    """Serves one checkpoint. `handle_act` / `handle_info` map request bytes to reply bytes."""

    def __init__(self, checkpoint: str, device: str = "cpu"):
        from services.learner.serving.shipped import load_policy

        self.loaded = load_policy(checkpoint, device=device)
        self.device = device
        self.clients: OrderedDict[str, object] = OrderedDict()
        self.lock = threading.Lock()
        self.calls = 0

    def info(self) -> dict:
        lp = self.loaded
        obs = {"proprio": [45], "phase": [1]}
        if lp.actor.estimator.uses_depth:
            obs["depth"] = list(lp.actor.dims.depth)
        return {"type": "policy_info", "checkpoint": lp.name, "iteration": lp.iteration, "preset": lp.preset,
                "observations": obs, "depth_encoding": "float32 normalised [0, 1] or uint16 mm",
                "depth_range_m": list(lp.depth_range), "num_actions": 12, "action_scale": lp.action_scale,
                "joint_names": lp.joint_names, "default_joint_pos": lp.default_joint_pos,
                "control_dt": lp.control_dt, "max_robots": MAX_ROBOTS_PER_CALL}

    def handle_info(self, payload: bytes | None) -> bytes:
        return pack(self.info())

    def handle_act(self, payload: bytes | None) -> bytes:
        try:
            return pack(self._act(unpack(payload)))
        except ProtocolError as err:
            return pack({"type": "error", "error": {"code": err.code, "message": str(err), "field": err.field}})

    def _act(self, msg: dict) -> dict:
        client = msg.get("client_id", "default")
        if not isinstance(client, str) or not 0 < len(client) <= 64:
            raise ProtocolError("client_id must be a string of 1-64 characters", field="client_id", code="field")
        obs_wire = msg.get("obs")
        if not isinstance(obs_wire, dict):
            raise ProtocolError("obs must be a map of arrays", field="obs", code="field")
        proprio = decode_array(obs_wire.get("proprio"), "obs.proprio")
        if proprio.ndim != 2 or proprio.shape[1] != 45 or not 0 < proprio.shape[0] <= MAX_ROBOTS_PER_CALL:
            raise ProtocolError(f"obs.proprio must be (n, 45) with 1 <= n <= {MAX_ROBOTS_PER_CALL}, "
                                f"got {proprio.shape}", field="obs.proprio", code="shape")
        n = proprio.shape[0]
        phase = decode_array(obs_wire.get("phase"), "obs.phase").reshape(-1, 1)
        if phase.shape[0] != n:
            raise ProtocolError(f"obs.phase must be (n, 1) with n = {n}", field="obs.phase", code="shape")
        obs = {"proprio": proprio.astype(np.float32), "phase": phase.astype(np.float32)}
        if self.loaded.actor.estimator.uses_depth:
            if "depth" not in obs_wire:
                raise ProtocolError("this policy needs obs.depth", field="obs.depth", code="field")
            depth = decode_array(obs_wire["depth"], "obs.depth")
            want = (n, *self.loaded.actor.dims.depth)
            if depth.shape != want:
                raise ProtocolError(f"obs.depth must be {want}, got {depth.shape}", field="obs.depth", code="shape")
            if depth.dtype == np.uint16:
                near, far = self.loaded.depth_range
                depth = np.clip((depth.astype(np.float32) / 1000.0 - near) / (far - near), 0, 1)
            obs["depth"] = depth.astype(np.float32)
        for name, arr in obs.items():
            if not np.all(np.isfinite(arr)):
                raise ProtocolError(f"obs.{name} contains NaN or Inf", field=f"obs.{name}", code="value")
        reset = msg.get("reset")
        with self.lock:
            policy = self._policy_for(client, n)
            if reset is not None:
                mask = decode_array(reset, "reset").reshape(-1).astype(bool)
                if mask.shape[0] != n:
                    raise ProtocolError(f"reset must be (n,) with n = {n}", field="reset", code="shape")
                if mask.any():
                    policy.reset(np.flatnonzero(mask))
            actions = policy(obs)
            self.calls += 1
        return {"type": "policy_act", "actions": actions.astype(np.float32)}

    def _policy_for(self, client: str, n: int):
        policy = self.clients.get(client)
        if policy is None or policy.num_envs != n:
            policy = self.loaded.inference_policy(n, device=self.device)
            self.clients[client] = policy
            while len(self.clients) > MAX_CLIENTS:
                self.clients.popitem(last=False)
        self.clients.move_to_end(client)
        return policy


def serve(session, service: PolicyService, stop: threading.Event | None = None) -> None:
    """Declare the queryables and serve until `stop` is set (or forever)."""

    def reply(handler):
        def on_query(query):
            payload = query.payload.to_bytes() if query.payload is not None else None
            query.reply(query.key_expr, handler(payload))
        return on_query

    q_act = session.declare_queryable(keys.POLICY_ACT, reply(service.handle_act))
    q_info = session.declare_queryable(keys.POLICY_INFO, reply(service.handle_info))
    try:
        while stop is None or not stop.is_set():
            time.sleep(0.2)
    finally:
        q_act.undeclare()
        q_info.undeclare()
