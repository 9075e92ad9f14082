"""The remote policy query API with torch: a trained policy served over Zenoh (`prior/policy/act`,
`prior/policy/info`), through the same InferencePolicy that acts during training.

A client sends the current frame of its n robots; the server keeps each client's estimator state
(proprio and depth histories, GRU hidden state; the mirrored stream's too for a mirror-averaged
policy) between calls, keyed by `client_id`, so a robot or a sim2sim loop only ever sends the current
frame. `reset` (n,) bool starts new episodes. Calls of many clients that arrive within the batching
window share one forward pass (batching.py: the client table, TTL, expiry, isolation).

`TorchBackend` holds one InferencePolicy (or SymmetricPolicy) per client as that client's state; a
batch concatenates the states' tensors (a mirror-averaged policy's mirrored streams as further rows)
into one plain InferencePolicy of the batch's size, acts once, and splits the new state back (the rows
are independent, so every client gets the actions its own policy would give, to float rounding:
tests/learner/test_policy_server.py). `LivePolicy` (`prior learner --serve-policy`)
serves a training run's actor: its weights are copied in after every iteration, under the lock the
forward pass holds, and every reply carries the iteration they come from. See PROTOCOL.md, "Policy API".
"""

from __future__ import annotations

import copy
import threading
from collections import OrderedDict
from typing import Any

import numpy as np
import torch

from prior_common.client import ObsSpec, observation_spec
from prior_common.robot import constants as C

from services.learner.models.obs_layout import BASE_LIN_VEL, HEIGHT_SCAN
from services.learner.serving.batching import BatchingServer
from services.learner.serving.policy import InferencePolicy, SymmetricPolicy

MAX_CLIENTS = 256
MAX_ROBOTS_PER_CALL = 1024
_PRIVILEGED_DIMS = {BASE_LIN_VEL: 3, HEIGHT_SCAN: 187}


def _gather(into: InferencePolicy, parts: list[InferencePolicy]) -> None:
    """Concatenate the per-robot state of `parts` into `into` (batch = the sum of theirs)."""
    into.proprio_history.frames = torch.cat([p.proprio_history.frames for p in parts])
    if into.depth_history is not None:
        into.depth_history.frames = torch.cat([p.depth_history.frames for p in parts])
    into.hidden = torch.cat([p.hidden for p in parts], dim=1)
    into.new_episode = torch.cat([p.new_episode for p in parts])


def _scatter(source: InferencePolicy, parts: list[InferencePolicy], offsets: list[int]) -> None:
    """Each part's rows of `source` back into it, as views: nothing changes a state tensor in place
    except by its own rows (reset: new_episode, hidden), and acting replaces the tensors."""
    for p, a, b in zip(parts, offsets[:-1], offsets[1:]):
        p.proprio_history.frames = source.proprio_history.frames[a:b]
        if p.depth_history is not None:
            p.depth_history.frames = source.depth_history.frames[a:b]
        p.hidden = source.hidden[:, a:b]
        p.new_episode = source.new_episode[a:b]


class TorchBackend:
    """The torch engine of BatchingServer for one actor (a LoadedPolicy's, or the learner's copy)."""

    name = "torch"

    def __init__(self, loaded, device: str = "cpu"):
        self.loaded = loaded
        self.device = device
        self.iteration = int(loaded.iteration)
        actor = loaded.actor
        depth = tuple(actor.dims.depth) if actor.estimator.uses_depth else None
        self._spec = observation_spec(depth, {k: _PRIVILEGED_DIMS[k] for k in actor.privileged_keys})
        self._scratch: OrderedDict[int, InferencePolicy] = OrderedDict()  # one policy per batch size

    def observation_spec(self) -> dict[str, ObsSpec]:
        return self._spec

    def depth_range(self) -> tuple[float, float]:
        return tuple(self.loaded.depth_range)

    def info_fields(self) -> dict[str, Any]:
        lp = self.loaded
        return {"checkpoint": lp.name, "iteration": self.iteration, "preset": lp.preset,
                "depth_range_m": tuple(lp.depth_range), "num_actions": C.NUM_ACTIONS, "action_scale": lp.action_scale,
                "clip_actions": float((lp.config.get("robot") or {}).get("clip_actions", 10.0)),
                "joint_names": lp.joint_names, "default_joint_pos": lp.default_joint_pos,
                "control_dt": lp.control_dt, "symmetric_inference": bool(lp.symmetric_inference),
                "config": lp.config}

    def new_state(self, num_robots: int) -> InferencePolicy:
        return self.loaded.inference_policy(num_robots, device=self.device)

    def _policy_of_size(self, n: int) -> InferencePolicy:
        """A plain InferencePolicy of n rows that the batch's state is gathered into (kept per size)."""
        policy = self._scratch.pop(n, None) or InferencePolicy(self.loaded.actor, n, self.device)
        self._scratch[n] = policy
        while len(self._scratch) > 16:
            self._scratch.popitem(last=False)
        return policy

    @torch.no_grad()
    def act(self, states: list[InferencePolicy], obs: list[dict[str, np.ndarray]],
            resets: list[np.ndarray | None]) -> list[np.ndarray]:
        symmetric = isinstance(states[0], SymmetricPolicy)
        if len(states) == 1 and not symmetric:  # one client: its own policy acts
            policy, = states
            if resets[0] is not None and resets[0].any():
                policy.reset(np.flatnonzero(resets[0]))
            return [policy(obs[0])]
        # Every stream of every client in one forward pass: the clients' rows, then (mirror-averaged
        # policies) the mirrored robots' rows, as SymmetricPolicy.act computes them in two passes.
        parts = [s for s in states] + ([s.mirrored for s in states] if symmetric else [])
        sizes = [p.num_envs for p in parts]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()
        n = offsets[len(states)]
        batch = self._policy_of_size(offsets[-1])
        _gather(batch, parts)
        flagged = [np.flatnonzero(r) + a for r, a in zip(resets, offsets) if r is not None and r.any()]
        if flagged:
            rows = np.concatenate(flagged)
            batch.reset(np.concatenate([rows, rows + n]) if symmetric else rows)
        frames = {k: torch.as_tensor(np.concatenate([o[k] for o in obs])) for k in obs[0]}
        if symmetric:
            mirrored = states[0].mirrored_observation(frames)
            frames = {k: torch.cat([v, mirrored[k]]) for k, v in frames.items() if k in mirrored}
        actions = batch.act(frames)
        _scatter(batch, parts, offsets)
        if symmetric:
            actions = 0.5 * (actions[:n] + states[0].mirror.actions(actions[n:]))
        actions = actions.cpu().numpy().astype(np.float32)
        return [actions[a:b] for a, b in zip(offsets[:-1], offsets[1:len(states) + 1])]


class PolicyService(BatchingServer):
    """`prior policy-server`: one checkpoint (a shipped name, a file or a run folder) served with torch."""

    def __init__(self, checkpoint: str | None, device: str = "cpu", **server_kwargs):
        from services.learner.serving.shipped import load_policy

        server_kwargs.setdefault("max_clients", MAX_CLIENTS)
        server_kwargs.setdefault("max_robots", MAX_ROBOTS_PER_CALL)
        self.loaded = load_policy(checkpoint, device=device)
        self.device = device
        super().__init__(TorchBackend(self.loaded, device), **server_kwargs)

    def _policy_for(self, client: str, n: int) -> InferencePolicy:
        """The state (policy) this server keeps for `client` with n robots (created if new)."""
        entry = self.table.get(client)
        if entry is None or entry.num_robots != n:
            entry = self.table.admit(client, n, self.backend.new_state(n))
        return entry.state


class LivePolicy(BatchingServer):
    """The learner's live policy (`prior learner --serve-policy`): a copy of the training actor,
    refreshed with `update(actor, iteration)` after every iteration. The copy (not the actor PPO
    updates in place) is what acts, so a reply never sees weights half-way through an update."""

    def __init__(self, actor, iteration: int, config: dict, **server_kwargs):
        from prior_common.config import config_from_dict
        from services.learner.serving.shipped import LoadedPolicy

        server_kwargs.setdefault("max_clients", MAX_CLIENTS)
        server_kwargs.setdefault("max_robots", MAX_ROBOTS_PER_CALL)
        served = copy.deepcopy(actor).cpu().eval()
        cfg = config_from_dict(config, "the run's config")
        self.loaded = LoadedPolicy(
            name="live", iteration=int(iteration), preset=cfg.name, actor=served, config=config,
            depth_range=(cfg.sensors.depth.near, cfg.sensors.depth.far), action_scale=cfg.robot.action_scale,
            control_dt=cfg.env.control_dt, joint_names=list(C.LEG_JOINT_NAMES),
            default_joint_pos=list(C.DEFAULT_JOINT_POS[: C.NUM_ACTIONS]),
            symmetric_inference=cfg.learner.symmetric_inference)
        super().__init__(TorchBackend(self.loaded, "cpu"), **server_kwargs)

    thread: threading.Thread | None = None  # start_live_policy's serving thread

    def shutdown(self) -> None:
        """Stop serving (the queryables are undeclared before this returns)."""
        self.close()
        if self.thread is not None:
            self.thread.join(5)

    @torch.no_grad()
    def update(self, actor, iteration: int) -> None:
        state = {k: v.detach().to("cpu", copy=True) for k, v in actor.state_dict().items()}
        with self.lock:
            self.loaded.actor.load_state_dict(state)
            self.loaded.iteration = self.backend.iteration = int(iteration)


def serve(session, service: BatchingServer, stop: threading.Event | None = None) -> None:
    """Declare the queryables and serve until `stop` is set (or forever)."""
    service.serve(session, stop)


def start_live_policy(session, runner, config: dict, **server_kwargs) -> LivePolicy:
    """`prior learner --serve-policy`: serve `runner`'s actor on `session` from a background thread,
    refreshed after every iteration (chained before the runner's own on_iteration). Call
    `live.update(runner.actor, runner.iteration)` once initial weights are loaded, `live.shutdown()` at exit."""
    live = LivePolicy(runner.actor, runner.iteration, config, **server_kwargs)
    previous = runner.on_iteration

    def on_iteration(stats: dict) -> None:
        live.update(runner.actor, int(stats["iteration"]))
        if previous is not None:
            previous(stats)

    runner.on_iteration = on_iteration
    live.thread = threading.Thread(target=live.serve, args=(session,), name="live-policy", daemon=True)
    live.thread.start()
    return live
