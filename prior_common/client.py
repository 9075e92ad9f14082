"""PolicyClient: ask a remote PRIOR policy for actions over Zenoh (no torch needed).

    client = PolicyClient(connect="tcp/127.0.0.1:7447")
    info = client.info()                       # observation layout, joint names, scales
    actions = client.act({"proprio": o, "phase": phi}, reset=first_step)   # (n, 12)
"""

from __future__ import annotations

import uuid

import numpy as np

from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, decode_array, pack, unpack
from prior_common.protocol.session import open_session


class PolicyClient:
    def __init__(self, session=None, connect: str | None = None, timeout_s: float = 5.0, client_id: str | None = None):
        self._own = session is None
        self.session = session or open_session("client", connect=connect)
        self.timeout_s = timeout_s
        self.client_id = client_id or uuid.uuid4().hex[:16]

    def _query(self, key: str, message: dict) -> dict:
        replies = list(self.session.get(key, payload=pack(message), timeout=self.timeout_s))
        for r in replies:
            if r.ok is not None:
                reply = unpack(r.ok.payload.to_bytes())
                if reply.get("type") == "error":
                    e = reply["error"]
                    raise ProtocolError(e.get("message", "error"), field=e.get("field"), code=e.get("code", "error"))
                return reply
        raise TimeoutError(f"no policy server answered {key} within {self.timeout_s} s")

    def info(self) -> dict:
        return self._query(keys.POLICY_INFO, {"type": "policy_info"})

    def act(self, obs: dict[str, np.ndarray], reset: np.ndarray | None = None) -> np.ndarray:
        msg = {"type": "policy_act", "client_id": self.client_id,
               "obs": {k: np.ascontiguousarray(v) for k, v in obs.items()}}
        if reset is not None:
            msg["reset"] = np.asarray(reset, dtype=bool).reshape(-1)
        return decode_array(self._query(keys.POLICY_ACT, msg)["actions"], "actions")

    def close(self) -> None:
        if self._own:
            self.session.close()
