"""`prior policy-server --onnx policy.onnx`: the policy API on onnxruntime, without torch.

The same BatchingServer (batching.py) as the torch server, with the recurrent state kept in numpy
exactly as DEPLOY.md describes it and InferencePolicy does it: a proprio history (H1 x 45, float32,
oldest first), a depth stack of the H2 last *distinct* camera frames (stored as float16, the
training storage's dtype, so that a repeated frame is recognised bit for bit and the graph sees the
inputs the torch policy sees), the GRU state h (fed back from h_out); a new episode fills the
histories with its first frame and zeroes h. A mirror-averaged graph (`prior.symmetric_inference`)
acts with a = ½ (π(o) + M π(M o)): a second stream on the mirrored robot's inputs (metadata maps,
phase + ½, depth flipped left-right), both streams in one run.

`prior export` writes a batch-1 graph. When the `onnx` package is there, the batch dimension is
made symbolic and the result checked against batch-1 runs at load; a graph that does not pass (one
that baked the batch size into a reshape, e.g. with the depth CNN) is run row by row.
Nothing here imports torch (tests/serving/test_onnx_server.py checks the import set).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prior_common.client import ObsSpec, observation_spec
from prior_common.robot import constants as C

from services.learner.serving.batching import BatchingServer

DEPTH_STORAGE = np.float16  # services/learner/algorithms/storage.py DEPTH_STORAGE_DTYPE
DEFAULTS = {"action_scale": 0.25, "control_dt": 0.02, "depth_near": 0.0, "depth_far": 3.0, "clip_actions": 10.0}


@dataclass
class Stream:
    """One stream's recurrent state for n robots."""

    proprio: np.ndarray  # (n, H1, 45) float32
    depth: np.ndarray | None  # (n, H2, H, W) float16
    hidden: np.ndarray  # (1, n, G) float32
    new_episode: np.ndarray  # (n,) bool


@dataclass
class OnnxState:
    streams: list[Stream]

    @property
    def num_envs(self) -> int:
        return int(self.streams[0].new_episode.shape[0])


def _push(frames: np.ndarray, frame: np.ndarray, new_episode: np.ndarray, distinct: bool) -> np.ndarray:
    """FrameHistory.push in numpy (services/learner/models/history.py)."""
    frame = frame.astype(frames.dtype, copy=False)
    shifted = np.concatenate([frames[:, 1:], frame[:, None]], axis=1)
    if distinct:
        fresh = (frame != frames[:, -1]).reshape(frame.shape[0], -1).any(1)
        shifted = np.where(fresh.reshape(-1, *[1] * (shifted.ndim - 1)), shifted, frames)
    if new_episode.any():
        shifted[new_episode] = frame[new_episode][:, None]
    return shifted


def _batched_model(path: str) -> bytes | None:
    """The graph with a symbolic batch dimension, or None without the onnx package."""
    try:
        import onnx
    except ImportError:
        return None
    model = onnx.load(path)
    for value in list(model.graph.input) + list(model.graph.output):
        dims = value.type.tensor_type.shape.dim
        axis = 1 if value.name in ("h_in", "h_out") else 0
        if len(dims) > axis:
            dims[axis].ClearField("dim_value")
            dims[axis].dim_param = "batch"
    del model.graph.value_info[:]
    return model.SerializeToString()


class OnnxBackend:
    name = "onnxruntime"

    def __init__(self, path: str | Path, threads: int = 1):
        import onnxruntime as ort

        self.path = str(path)
        options = ort.SessionOptions()
        options.intra_op_num_threads = max(1, int(threads))
        options.inter_op_num_threads = 1
        self._options = options
        self.session = ort.InferenceSession(self.path, options, providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        self.meta = meta
        self.inputs = [i.name for i in self.session.get_inputs()]
        self.outputs = [o.name for o in self.session.get_outputs()]
        self.h1 = int(meta["prior.proprio_history_length"])
        self.gru = int(meta["prior.gru_dim"])
        self.uses_depth = "depth_history" in self.inputs
        self.h2 = int(meta.get("prior.depth_history_length", 0) or 0)
        shape = json.loads(meta.get("prior.depth_shape", "[]") or "[]")
        self.depth_shape = tuple(int(d) for d in shape) if self.uses_depth else None
        self.iteration = int(meta.get("prior.iteration", 0))
        self.symmetric = json.loads(meta.get("prior.symmetric_inference", "false"))
        if self.symmetric:
            m = {k: np.asarray(json.loads(meta[f"prior.mirror.{k}"]))
                 for k in ("proprio_perm", "proprio_sign", "action_perm", "action_sign")}
            self.proprio_perm, self.proprio_sign = m["proprio_perm"].astype(np.int64), m["proprio_sign"].astype(np.float32)
            self.action_perm, self.action_sign = m["action_perm"].astype(np.int64), m["action_sign"].astype(np.float32)
        self.batched = self._load_batched()
        self._spec = observation_spec(self.depth_shape)

    # ---- the graph ---------------------------------------------------------------------------------
    def _example(self, n: int, seed: int = 0) -> dict[str, np.ndarray]:
        rng = np.random.default_rng(seed)
        feeds = {"proprio_history": rng.standard_normal((n, self.h1, 45)).astype(np.float32),
                 "phase": rng.random((n, 1)).astype(np.float32),
                 "h_in": (0.1 * rng.standard_normal((1, n, self.gru))).astype(np.float32)}
        if self.uses_depth:
            feeds["depth_history"] = rng.random((n, self.h2, *self.depth_shape)).astype(np.float32)
        return feeds

    def _load_batched(self):
        """An InferenceSession that takes any batch, if the graph allows it (checked), else None."""
        import onnxruntime as ort

        data = _batched_model(self.path)
        if data is None:
            return None
        probe = ort.SessionOptions()
        probe.intra_op_num_threads, probe.inter_op_num_threads = self._options.intra_op_num_threads, 1
        probe.log_severity_level = 4  # a failing probe is expected for some graphs: no error log
        try:
            session = ort.InferenceSession(data, probe, providers=["CPUExecutionProvider"])
            feeds = self._example(3)
            together = session.run(["actions", "h_out"], feeds)
            apart = self._rows(self.session, feeds)
            if all(np.allclose(a, b, atol=1e-5, rtol=0) for a, b in zip(together, apart)):
                return session
        except Exception:  # noqa: BLE001 - a graph with the batch baked in: row by row
            pass
        return None

    @staticmethod
    def _rows(session, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        n = feeds["proprio_history"].shape[0]
        outs = [session.run(["actions", "h_out"], {k: (v[:, i:i + 1] if k == "h_in" else v[i:i + 1])
                                                   for k, v in feeds.items()}) for i in range(n)]
        return [np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs], axis=1)]

    def run(self, feeds: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(actions (n, 12), h_out (1, n, G)) for a batch of inputs."""
        if self.batched is not None:
            actions, h = self.batched.run(["actions", "h_out"], feeds)
        else:
            actions, h = self._rows(self.session, feeds)
        return actions, h

    # ---- Backend ------------------------------------------------------------------------------------
    def observation_spec(self) -> dict[str, ObsSpec]:
        return self._spec

    def depth_range(self) -> tuple[float, float]:
        return (float(self.meta.get("prior.depth_near_m", DEFAULTS["depth_near"])),
                float(self.meta.get("prior.depth_far_m", DEFAULTS["depth_far"])))

    def info_fields(self) -> dict[str, Any]:
        return {"checkpoint": Path(self.path).name, "iteration": self.iteration,
                "preset": self.meta.get("prior.preset", ""), "depth_range_m": self.depth_range(),
                "num_actions": C.NUM_ACTIONS,
                "action_scale": float(self.meta.get("prior.action_scale", DEFAULTS["action_scale"])),
                "clip_actions": float(self.meta.get("prior.clip_actions", DEFAULTS["clip_actions"])),
                "joint_names": list(C.LEG_JOINT_NAMES), "default_joint_pos": list(C.DEFAULT_JOINT_POS[: C.NUM_ACTIONS]),
                "control_dt": float(self.meta.get("prior.control_dt", DEFAULTS["control_dt"])),
                "symmetric_inference": bool(self.symmetric), "config": {}}

    def _stream(self, n: int) -> Stream:
        depth = np.zeros((n, self.h2, *self.depth_shape), DEPTH_STORAGE) if self.uses_depth else None
        return Stream(np.zeros((n, self.h1, 45), np.float32), depth, np.zeros((1, n, self.gru), np.float32),
                      np.ones(n, dtype=bool))

    def new_state(self, num_robots: int) -> OnnxState:
        return OnnxState([self._stream(num_robots) for _ in range(2 if self.symmetric else 1)])

    def _mirror(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {"proprio": obs["proprio"][:, self.proprio_perm] * self.proprio_sign,
               "phase": ((obs["phase"] + np.float32(0.5)) % np.float32(1.0)).astype(np.float32)}
        if "depth" in obs:
            out["depth"] = obs["depth"][..., ::-1]
        return out

    def act(self, states: list[OnnxState], obs: list[dict[str, np.ndarray]],
            resets: list[np.ndarray | None]) -> list[np.ndarray]:
        sizes = [s.num_envs for s in states]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()
        frames = {k: np.concatenate([o[k] for o in obs]) for k in obs[0]}
        reset = np.concatenate([r if r is not None else np.zeros(n, bool) for r, n in zip(resets, sizes)])
        views = [frames, self._mirror(frames)] if self.symmetric else [frames]
        feeds: dict[str, list[np.ndarray]] = {name: [] for name in self.inputs}
        merged = []
        for k, view in enumerate(views):
            stream = Stream(np.concatenate([s.streams[k].proprio for s in states]),
                            np.concatenate([s.streams[k].depth for s in states]) if self.uses_depth else None,
                            np.concatenate([s.streams[k].hidden for s in states], axis=1),
                            np.concatenate([s.streams[k].new_episode for s in states]) | reset)
            stream.hidden[:, reset] = 0.0
            stream.proprio = _push(stream.proprio, view["proprio"], stream.new_episode, distinct=False)
            feeds["proprio_history"].append(stream.proprio)
            if self.uses_depth:
                stream.depth = _push(stream.depth, view["depth"], stream.new_episode, distinct=True)
                feeds["depth_history"].append(stream.depth.astype(np.float32))
            feeds["phase"].append(view["phase"].reshape(-1, 1).astype(np.float32))
            feeds["h_in"].append(stream.hidden)
            stream.new_episode = np.zeros_like(stream.new_episode)
            merged.append(stream)
        n = offsets[-1]
        actions, h_out = self.run({name: np.concatenate(v, axis=1 if name == "h_in" else 0)
                                   for name, v in feeds.items()})
        if self.symmetric:
            mirrored = actions[n:]
            actions = 0.5 * (actions[:n] + mirrored[:, self.action_perm] * self.action_sign)
        for k, stream in enumerate(merged):
            h = h_out[:, k * n:(k + 1) * n]
            for s, a, b in zip(states, offsets[:-1], offsets[1:]):
                s.streams[k] = Stream(stream.proprio[a:b].copy(),
                                      stream.depth[a:b].copy() if stream.depth is not None else None,
                                      h[:, a:b].copy(), stream.new_episode[a:b].copy())
        actions = actions.astype(np.float32)
        return [actions[a:b] for a, b in zip(offsets[:-1], offsets[1:])]


class OnnxPolicyService(BatchingServer):
    """An exported graph served with onnxruntime (the same API and batching as PolicyService)."""

    def __init__(self, path: str | Path, threads: int = 1, **server_kwargs):
        if not Path(path).is_file():
            raise FileNotFoundError(f"no ONNX graph {path}")
        super().__init__(OnnxBackend(path, threads), **server_kwargs)
