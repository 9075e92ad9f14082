"""RemoteVecEnv: every live sim server, stepped concurrently over Zenoh, as one rsl-rl VecEnv.

Membership comes from liveliness tokens ``prior/sim/<id>``. It changes only in
`sync_membership()`, which the training loop calls at each iteration boundary: servers that
appeared are asked for info and reset and join; servers that died are removed. A server that
dies during a rollout (liveliness DELETE, step timeout, error or bad reply) is dropped at once
with a log line: its columns read zero observations, zero reward and no done, and
`valid_mask` is False for them until the next sync, so none of its rollout enters an update.

A server restarted with the same id is a new server: every reply names the answering process
(`instance`), and a member whose liveliness token went since it joined (even if it is back) is dropped
and joined again, reset, at the next sync. Replies are checked before they reach the learner: a reply
with NaN/Inf or a value beyond `obs_limit` in its observations or rewards leaves that server's columns
out of the rollout (valid_mask False, zeros handed on, `bad_replies[id]` counts it); after
`max_bad_replies` such replies in a row the server is dropped and refused until it restarts. Actions
that are not finite are refused before they are sent (NonFiniteActions, naming the server and env).

Observations are a TensorDict with the env's keys, float32, batch [num_envs] (depth decoded
from uint16 mm back to the env's [0, 1]), exactly like LocalVecEnv.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import zenoh
from tensordict import TensorDict

from prior_common.protocol import keys
from prior_common.protocol.codec import Limits, ProtocolError, pack, unpack
from prior_common.protocol.membership import LiveServers
from prior_common.protocol.messages import (
    NUM_ACTIONS,
    ErrorReply,
    InfoReply,
    InfoRequest,
    ResetReply,
    ResetRequest,
    StepReply,
    StepRequest,
)
from services.learner.envs.base import ElasticVecEnv
from services.learner.envs.local_env import log_scalars, obs_to_tensordict

log = logging.getLogger("prior.learner.remote_env")

REPLY_LIMITS = Limits(max_message_bytes=512 * 1024 * 1024, max_array_bytes=512 * 1024 * 1024)
# |value| above this in a reply's observations or rewards marks the reply bad. The env's observations are
# normalised or physical (joint speeds below the divergence threshold env.termination.max_qvel, 1e3; a diverged
# env is reset by its server before it is observed): anything larger is a blown-up sim that slipped through.
OBS_LIMIT = 1e4
MAX_BAD_REPLIES = 3  # bad replies in a row after which a server is dropped and refused until it restarts


class ServerFailure(Exception):
    """A server that did not answer a request properly (timeout, error reply, bad reply)."""


class NonFiniteActions(ValueError):
    """The learner's actions hold NaN or Inf: refused before they are sent (every server would refuse them)."""


@dataclass(eq=False)
class Member:
    """One sim server in the current membership and its columns [start, start + num_envs)."""

    server_id: str
    info: InfoReply
    start: int = 0
    next_step: int = 0
    alive: bool = True
    obs: dict[str, np.ndarray] = field(default_factory=dict)  # latest observations
    departures: int = 0  # LiveServers.departures(server_id) when it joined: a larger count means it left since
    bad_streak: int = 0  # replies in a row with non-finite or out-of-range values

    @property
    def instance(self) -> str:
        return self.info.instance

    @property
    def num_envs(self) -> int:
        return self.info.num_envs

    @property
    def columns(self) -> slice:
        return slice(self.start, self.start + self.num_envs)


@dataclass
class TransportStats:
    """Time and bytes spent in step(), accumulated since the last reset_stats()."""

    steps: int = 0
    wall_s: float = 0.0  # total time inside step()
    encode_send_s: float = 0.0  # packing requests and handing them to Zenoh
    wait_s: float = 0.0  # waiting for replies (includes the servers' simulation time)
    decode_s: float = 0.0  # unpacking replies, building the TensorDict
    server_sim_s: float = 0.0  # per step, the slowest server's env.step time, summed
    bytes_sent: int = 0
    bytes_received: int = 0
    env_steps: int = 0  # sum over steps of the live envs
    bad_replies: int = 0  # step replies left out for non-finite or out-of-range values

    def transport_s(self) -> float:
        """Time spent in serialisation and transport: step() time not covered by simulation."""
        return max(self.wall_s - self.server_sim_s, 0.0)


class RemoteVecEnv(ElasticVecEnv):
    def __init__(self, session: zenoh.Session, device: str | torch.device = "cpu", *, step_timeout_s: float = 10.0,
                 request_timeout_s: float = 30.0, min_servers: int = 0, wait_for_servers_s: float = 0.0,
                 reply_limits: Limits = REPLY_LIMITS, preset: str | None = None, obs_limit: float = OBS_LIMIT,
                 max_bad_replies: int = MAX_BAD_REPLIES):
        """session: an open Zenoh session (the learner's router session or a client).
        step_timeout_s: a server that takes longer to answer a step is dropped.
        request_timeout_s: the same for info and reset (they carry the terrain and first obs).
        min_servers / wait_for_servers_s: wait up to this long for that many servers before the
        first sync (the training loop also waits while num_envs is 0).
        preset: the learner's preset name; a server that runs another one is refused, by name.
        obs_limit: a reply with an observation or reward beyond ±this (or NaN/Inf) is bad: its columns are left
        out of the rollout; max_bad_replies: after this many bad replies in a row the server is dropped and
        refused until it restarts (its liveliness token goes)."""
        self.preset = preset
        self.session = session
        self.device = torch.device(device)
        self.step_timeout_s = step_timeout_s
        self.request_timeout_s = request_timeout_s
        self.reply_limits = reply_limits
        self.obs_limit = float(obs_limit)
        self.max_bad_replies = int(max_bad_replies)
        self.bad_replies: dict[str, int] = {}  # server id -> step replies left out for bad values, ever
        self.num_actions = NUM_ACTIONS
        self.num_envs = 0
        self.max_episode_length = 1
        self.step_dt = 0.0  # seconds of sim time per step (the servers' control_dt), once servers joined
        self.cfg: dict[str, Any] = {}
        self.members: list[Member] = []
        self.valid_mask = torch.ones(0, dtype=torch.bool, device=self.device)
        self.episode_length_buf = torch.zeros(0, dtype=torch.long, device=self.device)
        self.stats = TransportStats()
        self._spec: dict | None = None  # observation spec every member must share
        self._stagger = False  # what the learner's last reset asked: members that join later are reset so too
        self._refused: set[str] = set()  # live servers that are incompatible (not retried until they leave)
        self._lock = threading.Lock()
        self._live = LiveServers(session, on_change=self._on_liveliness)
        deadline = time.monotonic() + wait_for_servers_s
        while len(self.live_servers()) < min_servers and time.monotonic() < deadline:
            time.sleep(0.1)
        self.sync_membership()

    # ---- membership ------------------------------------------------------------------------

    def _on_liveliness(self, server_id: str, alive: bool) -> None:
        if not alive:
            with self._lock:
                self._refused.discard(server_id)

    def live_servers(self, timeout_s: float = 2.0) -> set[str]:
        """Ids of the servers whose liveliness token is alive now: those a liveliness query finds, and those the
        liveliness subscriber heard appear and not go. The query alone is not enough: through a router in
        another process (`prior router`, `--connect`) about one query in thirty comes back empty at once while
        every token is alive, and a sync that believed it would drop every server."""
        return self._live.query(timeout_s) | self._live.ids()

    def sync_membership(self) -> bool:
        """Apply membership changes (call at an iteration boundary). Returns True when the set of
        servers changed or a member was dropped since the last sync (it may rejoin at once, reset,
        when it is still alive); then num_envs and the column layout may differ and reset() is due."""
        before = [m.server_id for m in self.members]
        live = self.live_servers()
        self._live.take_left()  # the sync sees them gone itself
        with self._lock:
            refused = set(self._refused)
        for m in self.members:
            if m.alive and m.server_id not in live:
                self._drop(m, "its liveliness token is gone")
            elif m.alive and self._live.departures(m.server_id) != m.departures:
                self._drop(m, "its liveliness token went and came back (restarted with the same id, or its link "
                              "broke): joining it again as a new server")
        dropped = {m.server_id for m in self.members if not m.alive}  # in the rollout or just now
        self.members = [m for m in self.members if m.alive]
        current = {m.server_id for m in self.members}
        joiners = sorted(live - current - refused)
        if joiners:
            self.members.extend(self._join(joiners))
        self._layout()
        after = [m.server_id for m in self.members]
        changed = after != before or bool(dropped)
        if changed:
            joined, left = sorted(set(after) - set(before)), sorted(set(before) - set(after))
            rejoined = sorted(dropped & set(after))
            (log.warning if left or dropped else log.info)(
                "membership: %d server(s), %d envs (joined: %s; rejoined after a failure: %s; left: %s)",
                len(after), self.num_envs, ", ".join(joined) or "-", ", ".join(rejoined) or "-",
                ", ".join(left) or "-")
        return changed

    def _join(self, server_ids: list[str]) -> list[Member]:
        infos = self._query_all([(keys.sim_info(sid), pack(InfoRequest().to_wire())) for sid in server_ids],
                                self.request_timeout_s)
        candidates = []
        for sid, result in zip(server_ids, infos):
            try:
                info = InfoReply.from_wire(self._unpack_reply(sid, result))
                self._check_compatible(info)
            except (ServerFailure, ProtocolError) as e:
                log.warning("server %s not joined: %s", sid, e)
                if isinstance(e, ProtocolError) and e.code == "incompatible":
                    with self._lock:
                        self._refused.add(sid)
                continue
            candidates.append(Member(sid, info, departures=self._live.departures(sid)))
        resets = self._reset_members(candidates)
        return [m for m, ok in zip(candidates, resets) if ok]

    def _check_compatible(self, info: InfoReply) -> None:
        spec = {k: (f.shape, f.wire_dtype) for k, f in info.observation_spec.items()}
        if info.num_actions != NUM_ACTIONS:
            raise ProtocolError(f"num_actions {info.num_actions} != {NUM_ACTIONS}", field="num_actions",
                                code="incompatible")
        if self.preset is not None and info.preset != self.preset:
            raise ProtocolError(f"sim server {info.server_id} runs preset {info.preset or '(unnamed)'!r}, this learner "
                                f"{self.preset!r}: start both with the same --preset", field="preset",
                                code="incompatible")
        reference = self._spec if self._spec is not None else spec
        if spec != reference:
            raise ProtocolError(f"observation spec {spec} differs from the other servers' {reference}",
                                field="observation_spec", code="incompatible")
        self._spec = reference

    def _layout(self) -> None:
        start = 0
        for m in self.members:
            m.start = start
            start += m.num_envs
        self.num_envs = start
        self.valid_mask = torch.ones(start, dtype=torch.bool, device=self.device)
        self.episode_length_buf = torch.zeros(start, dtype=torch.long, device=self.device)
        if self.members:
            first = self.members[0].info
            self.max_episode_length = first.max_episode_length
            self.step_dt = first.control_dt
            self.cfg = first.config

    def _drop(self, member: Member, reason: str) -> None:
        if not member.alive:
            return
        member.alive = False
        if self.valid_mask.numel() >= member.start + member.num_envs:
            self.valid_mask[member.columns] = False
        log.warning("dropping sim server %s (%d envs): %s; its columns are invalid until the next sync",
                    member.server_id, member.num_envs, reason)

    def _drop_departed(self) -> None:
        left = self._live.take_left()
        for m in self.members:
            if m.alive and m.server_id in left:
                self._drop(m, "its liveliness token was withdrawn")
            elif m.alive and self._live.departures(m.server_id) != m.departures:
                self._drop(m, "its liveliness token went and came back (restarted with the same id, or its link "
                              "broke)")

    def _refuse(self, member: Member, reason: str) -> None:
        """Drop `member` and leave it out of every sync until its liveliness token goes (it restarts)."""
        with self._lock:
            self._refused.add(member.server_id)
        self._drop(member, f"{reason}; refused until it restarts")

    def _check_instance(self, member: Member, instance: str) -> None:
        if member.instance and instance != member.instance:
            raise ServerFailure(f"answered by instance {instance or '(none)'}, not {member.instance} that joined: "
                                "the server restarted with the same id")

    def _bad_values(self, member: Member, obs: dict[str, np.ndarray], reward: np.ndarray | None = None
                    ) -> str | None:
        """None when every observation and reward is finite and within ±obs_limit, else what is wrong first
        (the key, the env and the value). Keys sent as integers (depth in uint16 mm) cannot be wrong."""
        spec = member.info.observation_spec
        arrays = [(f"obs.{name}", value) for name, value in obs.items()
                  if name not in spec or spec[name].wire_dtype.startswith("float")]
        if reward is not None:
            arrays.append(("reward", reward))
        for name, value in arrays:
            if value.size == 0 or float(np.abs(value).max()) <= self.obs_limit:  # NaN fails the comparison
                continue
            bad = ~np.isfinite(value) | (np.abs(np.nan_to_num(value)) > self.obs_limit)
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            envs = int(np.unique(np.argwhere(bad)[:, 0]).size)
            what = "not finite" if not np.isfinite(value[where]) else f"beyond ±{self.obs_limit:g}"
            return (f"{name}[{', '.join(map(str, where))}] = {float(value[where])!r} is {what} "
                    f"({int(bad.sum())} value(s) in {envs} env(s))")
        return None

    # ---- requests --------------------------------------------------------------------------

    def _send_all(self, requests: list[tuple[str, bytes]], timeout_s: float) -> list[Any]:
        """Send every query (key, payload) at once; returns their reply handlers."""
        handlers = []
        for key, payload in requests:
            self.stats.bytes_sent += len(payload)
            handlers.append(self.session.get(key, payload=payload, timeout=timeout_s))
        return handlers

    def _query_all(self, requests: list[tuple[str, bytes]], timeout_s: float) -> list[Any]:
        """Send every query, then gather: one reply (or a ServerFailure) per request, in order."""
        return [self._first_reply(h) for h in self._send_all(requests, timeout_s)]

    @staticmethod
    def _first_reply(handler) -> zenoh.Reply | ServerFailure:
        for reply in handler:
            return reply
        return ServerFailure("no reply (server gone)")

    def _unpack_reply(self, server_id: str, result: Any) -> dict:
        if isinstance(result, ServerFailure):
            raise result
        if result.ok is None:
            raw = result.err.payload.to_bytes()
            if raw == b"Timeout":  # Zenoh's own error reply when a query times out
                raise ServerFailure("no reply in time (timed out: a slow, frozen or overloaded server)")
            try:
                error = ErrorReply.from_wire(unpack(raw))
            except ProtocolError:
                raise ServerFailure(f"error reply: {raw[:200]!r}") from None
            raise ServerFailure(f"error reply {error}")
        raw = result.ok.payload.to_bytes()
        self.stats.bytes_received += len(raw)
        try:
            return unpack(raw, limits=self.reply_limits)
        except ProtocolError as e:
            raise ServerFailure(f"bad reply: {e}") from None

    def _reset_members(self, members: list[Member]) -> list[bool]:
        payload = pack(ResetRequest(stagger=self._stagger).to_wire())
        results = self._query_all([(keys.sim_reset(m.server_id), payload) for m in members], self.request_timeout_s)
        ok = []
        for m, result in zip(members, results):
            try:
                reply = ResetReply.from_wire(self._unpack_reply(m.server_id, result), spec=m.info.observation_spec,
                                             num_envs=m.num_envs, depth=m.info.depth, limits=self.reply_limits)
                self._check_instance(m, reply.instance)
                problem = self._bad_values(m, reply.obs)
                if problem is not None:
                    raise ServerFailure(f"its first observations are bad: {problem}")
            except (ServerFailure, ProtocolError) as e:
                if m in self.members:
                    self._drop(m, f"reset failed: {e}")
                else:
                    log.warning("server %s not joined: reset failed: %s", m.server_id, e)
                ok.append(False)
                continue
            m.next_step, m.obs = reply.next_step, reply.obs
            ok.append(True)
        return ok

    # ---- VecEnv ----------------------------------------------------------------------------

    def reset(self, stagger: bool = False) -> TensorDict:
        """Reset every env of every member (`stagger`: and so members that join later); returns the first
        observations."""
        self._stagger = stagger
        self._drop_departed()
        self._reset_members([m for m in self.members if m.alive])
        self.episode_length_buf.zero_()
        return self.get_observations()

    def get_observations(self) -> TensorDict:
        return self._gather_obs()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        t0 = time.perf_counter()
        self._drop_departed()
        a = np.ascontiguousarray(actions.detach().to("cpu", torch.float32).numpy())
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must be ({self.num_envs}, {self.num_actions}), got {tuple(a.shape)}")
        live = [m for m in self.members if m.alive]
        self._check_actions(a, live)
        requests = [(keys.sim_step(m.server_id), pack(StepRequest(m.next_step, a[m.columns]).to_wire())) for m in live]
        handlers = self._send_all(requests, self.step_timeout_s)  # every server steps at once
        t_sent = time.perf_counter()
        results = [self._first_reply(h) for h in handlers]
        t2 = time.perf_counter()

        n = self.num_envs
        reward = np.zeros(n, np.float32)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        logs: list[tuple[int, dict[str, float]]] = []
        slowest = 0.0
        for m, result in zip(live, results):
            try:
                reply = StepReply.from_wire(self._unpack_reply(m.server_id, result), spec=m.info.observation_spec,
                                            num_envs=m.num_envs, depth=m.info.depth, limits=self.reply_limits)
                self._check_instance(m, reply.instance)
                if reply.step != m.next_step:
                    raise ServerFailure(f"reply for step {reply.step}, expected {m.next_step}")
            except (ServerFailure, ProtocolError) as e:
                self._drop(m, f"step {m.next_step} failed: {e}")
                continue
            m.next_step += 1
            cols = m.columns
            slowest = max(slowest, reply.sim_s)
            problem = self._bad_values(m, reply.obs, reply.reward)
            if problem is not None:  # NaN/Inf or a blown-up value: none of it reaches the learner
                self._bad_reply(m, problem)
                continue
            m.bad_streak = 0
            m.obs = reply.obs
            reward[cols], terminated[cols], truncated[cols] = reply.reward, reply.terminated, reply.truncated
            logs.append((m.num_envs, reply.log))

        obs = self._gather_obs()
        dones = terminated | truncated
        dones_t = torch.from_numpy(dones).to(self.device)
        self.episode_length_buf += 1
        self.episode_length_buf[dones_t] = 0
        extras = {"time_outs": torch.from_numpy(truncated).to(self.device), "log": log_scalars(merge_logs(logs))}
        t3 = time.perf_counter()

        s = self.stats
        s.steps += 1
        s.encode_send_s += t_sent - t0
        s.wait_s += t2 - t_sent
        s.decode_s += t3 - t2
        s.wall_s += t3 - t0
        s.server_sim_s += slowest
        s.env_steps += sum(m.num_envs for m in live if m.alive)
        return (obs, torch.from_numpy(reward).to(self.device), dones_t, extras)

    def _bad_reply(self, m: Member, problem: str) -> None:
        """A step reply with bad values: its columns are invalid for this rollout and read as a dropped
        member's (zeros, no done); after max_bad_replies in a row the server is dropped and refused until it
        restarts."""
        m.bad_streak += 1
        self.bad_replies[m.server_id] = self.bad_replies.get(m.server_id, 0) + 1
        self.stats.bad_replies += 1
        m.obs = {}  # zeros in _gather_obs, as for a dropped member
        self.valid_mask[m.columns] = False
        reason = f"{m.bad_streak} step replies in a row with bad values (last, step {m.next_step - 1}: {problem})"
        if m.bad_streak >= self.max_bad_replies:
            self._refuse(m, reason)
        elif m.bad_streak == 1:
            log.warning("sim server %s: step %d reply left out: %s; its %d envs are out of this rollout (%d bad "
                        "replies in total; dropped after %d in a row)", m.server_id, m.next_step - 1, problem,
                        m.num_envs, self.bad_replies[m.server_id], self.max_bad_replies)

    def _check_actions(self, a: np.ndarray, live: list[Member]) -> None:
        """NonFiniteActions when an action for a live member is NaN/Inf (a dead member's columns are not sent)."""
        if np.isfinite(a).all():
            return
        sent = np.zeros(len(a), bool)
        for m in live:
            sent[m.columns] = True
        bad = ~np.isfinite(a) & sent[:, None]
        if not bad.any():
            return
        col, joint = (int(i) for i in np.argwhere(bad)[0])
        owner = next(m for m in live if m.start <= col < m.start + m.num_envs)
        raise NonFiniteActions(f"the learner's actions hold NaN/Inf: {int(bad.sum())} value(s) in "
                               f"{int(bad.any(axis=1).sum())} env(s), first actions[{col}, {joint}] = "
                               f"{float(a[col, joint])!r} (sim server {owner.server_id}, its env {col - owner.start}): "
                               "the policy diverged; nothing was sent")

    def _gather_obs(self) -> TensorDict:
        """The members' latest observations side by side; zeros for dropped members."""
        n = self.num_envs
        spec = self._spec or {}
        arrays = {}
        for name, (shape, _) in spec.items():
            parts = [m.obs[name] if m.alive and m.obs else np.zeros((m.num_envs, *shape), np.float32)
                     for m in self.members]
            arrays[name] = np.concatenate(parts) if parts else np.zeros((0, *shape), np.float32)
        if not arrays:
            return TensorDict({}, batch_size=[n], device=self.device)
        return obs_to_tensordict(arrays, self.device)

    def reset_stats(self) -> TransportStats:
        stats, self.stats = self.stats, TransportStats()
        return stats

    def close(self) -> None:
        self._live.close()


def merge_logs(logs: list[tuple[int, dict[str, float]]]) -> dict[str, float]:
    """Per-server log scalars -> one dict, each key averaged over the servers that report it,
    weighted by their env counts."""
    sums: dict[str, float] = {}
    weights: dict[str, int] = {}
    for num_envs, entries in logs:
        for k, v in entries.items():
            sums[k] = sums.get(k, 0.0) + v * num_envs
            weights[k] = weights.get(k, 0) + num_envs
    return {k: sums[k] / weights[k] for k in sums}
