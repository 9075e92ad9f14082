"""`prior bench fuzz`: hostile input at volume against real processes, with valid traffic beside it.

    prior bench fuzz --seconds 60 [--seed 0] [--envs 4] [--preset flat-blind] [--rss-bound-mb 128] --json

Processes, all real and on a private router (`prior router` on a free port): `prior sim-server` (tiny:
4 envs, one thread), `prior policy-server` (the shipped flat-blind), `prior viewer`, and a headless
browser stand-in (a websocket client of the viewer's page, `python -m prior_cli.fuzz --stub-client PORT`)
so the viewer subscribes to the episode stream and renders. This process then, for --seconds:

- sends generated hostile messages (prior_cli/hostile.py: seeded, structured mutations of valid
  templates and byte-level damage) to every queryable (`prior/sim/<id>/info|reset|step`,
  `prior/policy/act|info`) and puts them on every subscribed key (`prior/sim/<id>/select`,
  `prior/learner/status`, `prior/learner/estimates/<id>` and `prior/episodes/<id>`, the viewer's; 5 % of
  the last two on fresh server ids, 256 KiB each), each query waiting for its reply;
- keeps a valid sim client stepping the server (every reply checked against the same env stepped in this
  process from the same seed: bit for bit), a valid select now and then (the server's info must show it),
  a valid policy client at 50 Hz (a fixed observation, cycles of 8 calls from a reset: every action
  within 1e-5 of the clean run's before the fuzzing started; bit for bit unless a hostile call that the
  server accepted shared its batch) and, every few seconds, a marker status and
  marker estimates that the viewer must show in the browser stand-in's stream;
- samples every process's memory (/proc/PID/status: VmRSS every 0.5 s, VmHWM at the end). Bounded means:
  peak growth over the RSS at the start below --rss-bound-mb (128: a few requests at the 4 MiB cap in flight and
  the allocator's high-water mark after 64 Ki-entry maps; the growth levels off within ~30 s) and growth over
  the second half of the run below --rss-trend-mb (8: a leak keeps growing).

Hostile messages that would legitimately change what the valid clients see (a valid reset, a step with
the counter the server expects next, a valid select, a call or release under the valid policy client's
id that the server would accept) are never sent: the receiver's own validators decide (`accepts`).
One JSON object: messages sent, errors answered, crashes (processes that exited, threads that died),
hangs (queries without a reply), valid replies correct, memory growth; `ok` when all hold and at least
--min-messages were sent (exit code 0, else 1). The processes' logs are kept when it is not ok.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import re
import shutil
import sys
import tempfile
import threading
import time
import urllib.request
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from prior_cli.harness import Proc, free_endpoint, free_port

SIM_ID = "fuzzsim"
VALID_CLIENT = "fuzz-valid"
POLICY_CYCLE = 8  # calls per valid-policy cycle (the first resets)
FAR = 10**9  # a counter this far ahead of the valid client's is never reached
MARK_STATUS = re.compile(rb"fuzzmark(\d+) \(1 envs\)")
MARK_EST = re.compile(rb"\| estimated \| \+(\d+)\.00 \| -77\.00 \|")
EST_BASE = 50  # marker k shows v̂x = EST_BASE + k, v̂y = -77
MARKER_TIMEOUT_S = 10.0
GHOST_SHARE, GHOST_BYTES = 0.05, 256 << 10  # of the estimates and episodes puts: on a fresh server id, this big
# refusals for the receiver's state rather than the message (a stale counter, a client's robot count, ...)
ADMISSION_CODES = {"sim_step": ("step_counter", "not_reset", "busy"), "sim_info": ("busy",), "sim_reset": ("busy",),
                   "policy_act": ("seq", "state_expired", "busy", "shape"), "policy_info": ()}


def register_bench(b) -> None:
    p = b.add_parser("fuzz", help="hostile messages at volume against real sim / policy servers and a viewer")
    add_arguments(p)
    p.set_defaults(func=cmd_fuzz)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0, help="fuzzing time, after the processes are up")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, default=4, help="envs of the sim server")
    p.add_argument("--preset", default="flat-blind", help="preset of the sim server")
    p.add_argument("--checkpoint", default="flat-blind", help="policy the policy server serves")
    p.add_argument("--rss-bound-mb", type=float, default=128.0,
                   help="the growth of each process's peak memory (VmHWM / sampled VmRSS over its RSS at the start) "
                        "this bench accepts: a few messages at the 4 MiB request cap in flight, the allocator's high "
                        "water mark after 64 Ki-entry maps")
    p.add_argument("--rss-trend-mb", type=float, default=8.0,
                   help="the RSS growth over the second half of the run it accepts (a leak keeps growing)")
    p.add_argument("--min-messages", type=int, default=10_000, help="hostile messages the run must send")
    p.add_argument("--marker-every", type=float, default=5.0, help="seconds between viewer marker checks")
    p.add_argument("--no-viewer", dest="viewer", action="store_false", help="leave the viewer out")
    p.add_argument("--logs", default=None, help="folder for the processes' logs (default: a temporary one, "
                                                 "kept when the run fails)")
    p.add_argument("--json", action="store_true", help="print the JSON object only (no progress lines)")


def cmd_fuzz(args) -> int:
    log = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    result = run_fuzz(seconds=args.seconds, seed=args.seed, envs=args.envs, preset=args.preset,
                      checkpoint=args.checkpoint, rss_bound_mb=args.rss_bound_mb, rss_trend_mb=args.rss_trend_mb,
                      min_messages=args.min_messages,
                      marker_every_s=args.marker_every, viewer=args.viewer, logs=args.logs, log=log)
    print(json.dumps(result))
    return 0 if result["ok"] else 1


# ----------------------------------------------------------------------------- replies

def _query(session, key: str, payload: bytes, timeout_s: float) -> tuple[str, bytes | None, int]:
    """("ok" | "err" | "none", the first reply's payload, how many replies came)."""
    replies = list(session.get(key, payload=payload, timeout=timeout_s))
    if not replies:
        return "none", None, 0
    r = replies[0]
    if r.ok is not None:
        return "ok", r.ok.payload.to_bytes(), len(replies)
    data = r.err.payload.to_bytes()
    if data == b"Timeout":  # Zenoh's own error reply when no queryable answered in time
        return "none", None, 0
    return "err", data, len(replies)


def _error_code(payload: bytes | None) -> str | None:
    """The `error.code` of an error map, "malformed" for an error payload that is not one, None for no error."""
    from prior_common.protocol.codec import Limits, unpack

    try:
        m = unpack(payload, limits=Limits(max_message_bytes=1 << 30, max_array_bytes=1 << 30))
    except Exception:  # noqa: BLE001
        return "malformed"
    if m.get("type") != "error":
        return None
    e = m.get("error")
    if not isinstance(e, dict) or not isinstance(e.get("code"), str) or not isinstance(e.get("message"), str):
        return "malformed"
    return e["code"]


class TargetStats:
    def __init__(self) -> None:
        self.sent = self.ok = self.error = self.no_reply = self.skipped = self.multiple = 0
        self.codes: Counter = Counter()
        self.max_error_bytes = 0
        self.mismatch = 0  # the receiver's validators (run here) and the server disagreed
        self.examples: list[str] = []
        self.validator_crashes: Counter = Counter()
        self.lock = threading.Lock()

    def to_json(self) -> dict:
        out = {"sent": self.sent}
        if self.ok or self.error or self.no_reply:
            out.update(ok=self.ok, error=self.error, no_reply=self.no_reply, codes=dict(self.codes.most_common()),
                       max_error_reply_bytes=self.max_error_bytes, validator_disagrees=self.mismatch)
        if self.multiple:
            out["multiple_replies"] = self.multiple
        out["not_sent_would_interfere"] = self.skipped
        if self.validator_crashes:
            out["validator_exceptions"] = dict(self.validator_crashes)
        if self.examples:
            out["examples"] = self.examples[:5]
        return out


# ----------------------------------------------------------------------------- the valid clients

class SimValid:
    """Steps the sim server as a learner would and checks every reply against the same env stepped here."""

    def __init__(self, session, num_envs: int, cfg, log):
        from prior_common.env import LocomotionEnv

        self.session, self.num_envs, self.log = session, num_envs, log
        self.ref = LocomotionEnv(cfg, num_envs=num_envs, num_threads=1)
        self.sent_counter = 0  # the counter of the last step request sent (hostile steps avoid [this, +FAR))
        self.steps = self.equal = self.wellformed = self.errors = 0
        self.selects = self.selects_applied = 0
        self.info_checks = self.info_ok = 0
        self.first_bad: str | None = None
        self.replayable: list[bytes] = []  # valid step payloads already answered (stale counters)
        self.max_step_s = 0.0
        self._select = 0

    def _get(self, key: str, payload: bytes | None, timeout_s: float = 60.0) -> dict:
        from prior_common.protocol.codec import Limits, unpack

        status, data, _ = _query(self.session, key, payload if payload is not None else b"", timeout_s)
        if status == "none":
            raise TimeoutError(f"no reply from {key}")
        m = unpack(data, limits=Limits(max_message_bytes=1 << 30, max_array_bytes=1 << 30))
        if status == "err" or m.get("type") == "error":
            raise RuntimeError(f"{key}: error reply {m.get('error')}")
        return m

    def start(self) -> None:
        from prior_common.protocol import keys
        from prior_common.protocol.codec import pack
        from prior_common.protocol.messages import InfoReply, ResetReply, ResetRequest

        self.info = InfoReply.from_wire(self._get(keys.sim_info(SIM_ID), pack({"type": "info"})))
        reply = ResetReply.from_wire(self._get(keys.sim_reset(SIM_ID), pack(ResetRequest().to_wire())),
                                     spec=self.info.observation_spec, num_envs=self.num_envs, depth=self.info.depth)
        self._check_obs(reply.obs, self.ref.reset(), "reset")
        self.counter = 0

    def _quantised(self, name: str, value: np.ndarray) -> np.ndarray:
        from prior_common.protocol.codec import mm_to_normalized_depth, normalized_depth_to_mm

        d = self.info.depth
        if name == "depth" and d is not None:
            return mm_to_normalized_depth(normalized_depth_to_mm(value, d.near_m, d.far_m), d.near_m, d.far_m)
        return np.asarray(value, np.float32)

    def _check_obs(self, got: dict, want: dict, what: str) -> bool:
        same = got.keys() == want.keys() and all(np.array_equal(got[k], self._quantised(k, want[k])) for k in got)
        if not same and self.first_bad is None:
            self.first_bad = f"{what}: observations differ from the clean run"
        return same

    def actions(self, i: int) -> np.ndarray:
        return (0.3 * np.sin(0.1 * i + np.arange(self.num_envs * 12).reshape(self.num_envs, 12))).astype(np.float32)

    def step(self) -> None:
        from prior_common.protocol import keys
        from prior_common.protocol.codec import pack
        from prior_common.protocol.messages import StepReply, StepRequest

        a = self.actions(self.counter)
        payload = pack(StepRequest(self.counter, a).to_wire())
        self.sent_counter = self.counter
        t0 = time.monotonic()
        try:
            m = self._get(keys.sim_step(SIM_ID), payload)
            reply = StepReply.from_wire(m, spec=self.info.observation_spec, num_envs=self.num_envs,
                                        depth=self.info.depth)
        except Exception as e:  # noqa: BLE001 - a wrong or missing reply: counted, then the check stops
            self.errors += 1
            self.first_bad = self.first_bad or f"step {self.counter}: {type(e).__name__}: {e}"[:300]
            raise
        self.max_step_s = max(self.max_step_s, time.monotonic() - t0)
        obs, reward, terminated, truncated, _ = self.ref.step(a)
        self.steps += 1
        finite = all(np.isfinite(v).all() for v in reply.obs.values()) and np.isfinite(reply.reward).all()
        self.wellformed += int(reply.step == self.counter and finite)
        same = (self._check_obs(reply.obs, obs, f"step {self.counter}") and np.array_equal(reply.reward, reward)
                and np.array_equal(reply.terminated, terminated) and np.array_equal(reply.truncated, truncated))
        if not same and self.first_bad is None:
            self.first_bad = f"step {self.counter}: reward or dones differ from the clean run"
        self.equal += int(same)
        if len(self.replayable) < 64:
            self.replayable.append(payload)
        self.counter += 1

    def check_select_and_info(self) -> None:
        """A valid select (a put), then info must show it, and info's next_step must be ours."""
        from prior_common.protocol import keys
        from prior_common.protocol.codec import pack
        from prior_common.protocol.messages import InfoReply, SelectRequest

        self._select = (self._select + 1) % self.num_envs
        self.session.put(keys.sim_select(SIM_ID), pack(SelectRequest(self._select).to_wire()))
        self.selects += 1
        deadline = time.monotonic() + 5.0
        while True:
            info = InfoReply.from_wire(self._get(keys.sim_info(SIM_ID), pack({"type": "info"})))
            if info.selected == self._select or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        self.selects_applied += int(info.selected == self._select)
        self.info_checks += 1
        self.info_ok += int(info.next_step == self.counter)
        if info.selected != self._select and self.first_bad is None:
            self.first_bad = f"select {self._select} not applied (info says {info.selected})"
        if info.next_step != self.counter and self.first_bad is None:
            self.first_bad = f"info next_step {info.next_step}, the valid client's is {self.counter}"

    def correct(self) -> bool:
        return (self.steps > 0 and self.equal == self.steps == self.wellformed and self.errors == 0
                and self.selects_applied == self.selects and self.info_ok == self.info_checks)

    def to_json(self) -> dict:
        return {"steps": self.steps, "equal_to_clean_run": self.equal, "well_formed": self.wellformed,
                "errors": self.errors, "selects": self.selects, "selects_applied": self.selects_applied,
                "info_checks": self.info_checks, "info_next_step_right": self.info_ok,
                "max_step_reply_s": round(self.max_step_s, 3), "first_problem": self.first_bad}


class PolicyValid:
    """A robot at 50 Hz: a fixed observation, cycles of POLICY_CYCLE calls from a reset, each action
    against the clean run's."""

    def __init__(self, session):
        self.session = session
        rng = np.random.default_rng(1234)
        proprio = (0.2 * rng.standard_normal((1, 45))).astype(np.float32)
        proprio[0, 3:6] = (0.0, 0.0, -1.0)  # projected gravity
        self.obs = {"proprio": proprio, "phase": np.full((1, 1), 0.25, np.float32)}
        self.seq = 0
        self.sent_seq = 0
        self.reference: list[np.ndarray] = []
        self.calls = self.equal = self.close = self.errors = 0
        self.max_diff = 0.0
        self.first_bad: str | None = None
        self.replayable: list[bytes] = []  # answered payloads without a reset (stale seq)
        self.codes: Counter = Counter()

    def call(self, i: int) -> np.ndarray | None:
        from prior_common.client import ActReply, ActRequest
        from prior_common.protocol import keys
        from prior_common.protocol.codec import pack, unpack

        reset = np.array([i % POLICY_CYCLE == 0])
        payload = pack(ActRequest(VALID_CLIENT, self.obs, reset, self.seq).to_wire())
        self.sent_seq = self.seq
        status, data, _ = _query(self.session, keys.POLICY_ACT, payload, 15.0)
        if status == "none":
            self.errors += 1
            self.codes["no_reply"] += 1
            self.first_bad = self.first_bad or f"call {i}: no reply"
            return None
        try:
            m = unpack(data)
            reply = ActReply.from_wire(m)
        except Exception as e:  # noqa: BLE001
            self.errors += 1
            self.codes[getattr(e, "code", type(e).__name__)] += 1
            self.first_bad = self.first_bad or f"call {i}: {type(e).__name__}: {e}"[:300]
            return None
        ok = (reply.actions.shape == (1, 12) and np.isfinite(reply.actions).all() and reply.seq == self.seq
              and reply.client_id == VALID_CLIENT)
        if not ok:
            self.errors += 1
            self.first_bad = self.first_bad or f"call {i}: malformed reply {m}"[:300]
            return None
        self.seq += 1
        if not reset[0] and len(self.replayable) < 64:
            self.replayable.append(payload)
        return reply.actions

    def clean_run(self) -> None:
        for i in range(POLICY_CYCLE):
            a = self.call(i)
            if a is None:
                raise RuntimeError(f"the policy server did not answer the clean run: {self.first_bad}")
            self.reference.append(a)
        self.replayable.clear()  # replays must be stale for the fuzzed run too (they are: seq only grows)

    def check(self, i: int) -> None:
        a = self.call(i)
        self.calls += 1
        if a is None:
            self.first_bad = self.first_bad or f"call {i} failed"
            return
        diff = float(np.max(np.abs(a - self.reference[i % POLICY_CYCLE])))
        self.max_diff = max(self.max_diff, diff)
        self.equal += int(diff == 0.0)
        self.close += int(diff <= 1e-5)
        if diff > 1e-5 and self.first_bad is None:
            self.first_bad = f"call {i}: action differs from the clean run by {diff:.3g}"

    def correct(self) -> bool:
        return self.calls > 0 and self.close == self.calls and self.errors == 0

    def to_json(self) -> dict:
        return {"calls": self.calls, "equal_to_clean_run": self.equal, "within_1e-5": self.close,
                "max_abs_diff": self.max_diff, "errors": self.errors, "error_codes": dict(self.codes),
                "first_problem": self.first_bad}


# ----------------------------------------------------------------------------- the run

def run_fuzz(*, seconds: float = 60.0, seed: int = 0, envs: int = 4, preset: str = "flat-blind",
             checkpoint: str = "flat-blind", rss_bound_mb: float = 128.0, rss_trend_mb: float = 8.0,
             min_messages: int = 10_000,
             marker_every_s: float = 5.0, viewer: bool = True, logs: str | None = None, log=None) -> dict[str, Any]:
    from prior_common.config.cli_args import load_config
    from prior_common.protocol.session import open_session

    say = log or (lambda line: None)
    log_dir = Path(logs) if logs else Path(tempfile.mkdtemp(prefix="prior-fuzz-"))
    endpoint = free_endpoint()
    viewer_port = free_port()
    procs: dict[str, Proc] = {
        "router": Proc("router", ["router", "--listen", endpoint], logs=log_dir),
        "sim_server": Proc("sim_server", ["sim-server", "--connect", endpoint, "--id", SIM_ID, "--envs", str(envs),
                                          "--threads", "1", "--preset", preset], logs=log_dir),
        "policy_server": Proc("policy_server", ["policy-server", "--connect", endpoint, "--checkpoint", checkpoint],
                              logs=log_dir),
    }
    if viewer:
        procs["viewer"] = Proc("viewer", ["viewer", "--connect", endpoint, "--port", str(viewer_port),
                                          "--host", "127.0.0.1"], logs=log_dir)
    stub = Proc("browser_stub", [sys.executable, "-m", "prior_cli.fuzz", "--stub-client", str(viewer_port)],
                logs=log_dir, raw=True) if viewer else None
    marks: dict[str, dict[int, float]] = {"status": {}, "est": {}}
    stub_stats = {"messages": 0, "bytes": 0}

    def on_stub_line(_name: str, line: str) -> None:
        parts = line.split()
        if len(parts) == 3 and parts[0] == "MARK":
            marks[parts[1]].setdefault(int(parts[2]), time.monotonic())
        elif len(parts) == 3 and parts[0] == "STATS":
            stub_stats.update(messages=int(parts[1]), bytes=int(parts[2]))

    session = None
    result: dict[str, Any] = {"seconds": seconds, "seed": seed, "preset": preset, "envs": envs,
                              "checkpoint": checkpoint, "logs": str(log_dir)}
    t_setup = time.monotonic()
    try:
        procs["router"].start(ready="READY").wait_ready(120)
        for name, ready in (("sim_server", "READY"), ("policy_server", "READY"), ("viewer", "[viewer] http")):
            if name in procs:
                procs[name].start(ready=ready)
        cfg = load_config(argparse.Namespace(preset=preset, overrides=[]))
        session = open_session("client", connect=endpoint)
        for name in ("sim_server", "policy_server", "viewer"):
            if name in procs:
                procs[name].wait_ready(300)
        say(f"[fuzz] processes up in {time.monotonic() - t_setup:.0f} s (logs in {log_dir})")
        _wait_live(session, SIM_ID)
        sim = SimValid(session, envs, cfg, say)
        sim.start()
        policy = PolicyValid(session)
        _wait_answers(session, policy)
        policy.clean_run()
        frame_template = _capture_frame(session, sim)
        if stub is not None:
            stub.on_line = on_stub_line
            stub.start(ready="CONNECTED").wait_ready(120)
            time.sleep(2.0)
        result.update(_fuzz(session, procs, sim, policy, frame_template, seconds=seconds, seed=seed, envs=envs,
                            marks=marks if viewer else None, marker_every_s=marker_every_s, say=say))
        result["setup_s"] = round(time.monotonic() - t_setup - seconds, 1)
        if viewer:
            result["viewer_http"] = _http_status(f"http://127.0.0.1:{viewer_port}/")
            result["browser_stub"] = dict(stub_stats)
    finally:
        if session is not None:
            try:
                session.close()
            except Exception:  # noqa: BLE001
                pass
        exits = {}
        for name, p in [("browser_stub", stub)] * bool(stub) + list(procs.items())[::-1]:
            if p is not None and p.proc is not None:
                alive = p.alive()
                code = p.stop(timeout_s=20)
                exits[name] = {"alive_at_end": alive, "exit_code": code}
        result["exits"] = exits
    result["logs_findings"] = {name: _log_findings(p) for name, p in procs.items()}
    return _verdict(result, procs, rss_bound_mb, rss_trend_mb, min_messages, log_dir, logs is None)


def _wait_live(session, server_id: str, timeout_s: float = 120.0) -> None:
    from prior_common.protocol import keys

    deadline = time.monotonic() + timeout_s
    while not any(r.ok is not None for r in session.liveliness().get(keys.sim_liveliness(server_id), timeout=2.0)):
        if time.monotonic() > deadline:
            raise RuntimeError(f"sim server {server_id} did not become live")
        time.sleep(0.2)


def _wait_answers(session, policy: PolicyValid, timeout_s: float = 120.0) -> None:
    from prior_common.protocol import keys

    deadline = time.monotonic() + timeout_s
    while _query(session, keys.POLICY_INFO, b"", 5.0)[0] == "none":
        if time.monotonic() > deadline:
            raise RuntimeError("the policy server does not answer info")
        time.sleep(0.2)
    from prior_common.client import PolicyInfo
    from prior_common.protocol.codec import unpack

    info = PolicyInfo.from_wire(unpack(_query(session, keys.POLICY_INFO, b"", 10.0)[1]))
    policy.spec = info.observation_spec
    policy.max_request_bytes = int(info.batching.get("max_request_bytes", 0)) or None
    policy.max_robots = info.max_robots


def _capture_frame(session, sim: SimValid) -> dict | None:
    """One real episode frame of the sim server (a template for hostile ones)."""
    from prior_common.protocol import keys
    from prior_common.protocol.codec import unpack

    got: list[bytes] = []
    sub = session.declare_subscriber(keys.episodes(SIM_ID), lambda s: got.append(s.payload.to_bytes()))
    try:
        deadline = time.monotonic() + 30
        while not got and time.monotonic() < deadline:
            sim.step()
            time.sleep(0.05)
    finally:
        sub.undeclare()
    return unpack(got[0]) if got else None


def _fuzz(session, procs: dict[str, Proc], sim: SimValid, policy: PolicyValid, frame_template: dict | None, *,
          seconds: float, seed: int, envs: int, marks: dict | None, marker_every_s: float, say) -> dict[str, Any]:
    from prior_cli.hostile import SIM_REQUEST_BYTES, TARGETS, Hostile, ValidatorCrash, accepts, pack_raw, templates
    from prior_common.protocol import keys
    from prior_common.protocol.codec import pack
    from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, ServerShare

    stats = {t: TargetStats() for t in TARGETS}
    mutations: Counter = Counter()
    stop = threading.Event()
    viewer_quiet = threading.Event()  # set while a marker must reach the browser undisturbed
    failures: list[str] = []
    generator_errors: Counter = Counter()  # bugs of the generator itself (the message is then random bytes)
    memory: dict[str, dict[str, float]] = {}
    for name, p in procs.items():
        got = p.memory_mb()
        memory[name] = {"start_rss": got[0], "start_hwm": got[1], "max_rss": got[0]} if got else {}
    keys_of = {"sim_info": keys.sim_info(SIM_ID), "sim_reset": keys.sim_reset(SIM_ID),
               "sim_step": keys.sim_step(SIM_ID), "policy_act": keys.POLICY_ACT, "policy_info": keys.POLICY_INFO,
               "sim_select": keys.sim_select(SIM_ID), "learner_status": keys.LEARNER_STATUS,
               "learner_estimates": keys.learner_estimates(SIM_ID), "episodes": keys.episodes(SIM_ID)}
    caps = {"sim_info": (SIM_REQUEST_BYTES,), "sim_reset": (SIM_REQUEST_BYTES,), "sim_step": (SIM_REQUEST_BYTES,),
            "sim_select": (SIM_REQUEST_BYTES,), "policy_act": (policy.max_request_bytes or 1 << 20,),
            "policy_info": (), "learner_status": (), "learner_estimates": (), "episodes": ()}

    def judge(target: str, payload: bytes, st: TargetStats, always: bool) -> tuple[bool | None, bool]:
        """(whether the receiver's validators accept it (None: not run), whether the receiver would accept it
        in a way that changes what the valid clients see)."""
        if not always and target not in ("sim_reset", "sim_step", "sim_select", "policy_act"):
            return None, False
        try:
            ok, req = accepts(target, payload, num_envs=envs, policy_spec=policy.spec,
                              policy_limits_bytes=policy.max_request_bytes, max_robots=policy.max_robots)
        except ValidatorCrash as e:
            with st.lock:
                st.validator_crashes[f"{type(e.error).__name__}: {str(e.error)[:80]}"] += 1
            return None, False
        if not ok or target in ("sim_info", "policy_info", "learner_status", "learner_estimates", "episodes"):
            return ok, False
        if target == "sim_step":
            return ok, not (req.step < sim.sent_counter or req.step >= sim.sent_counter + FAR)
        if target == "policy_act":
            if isinstance(req, tuple):  # a release
                return ok, req[1] == VALID_CLIENT
            if req.client_id != VALID_CLIENT or (not req.resets_all and req.num_robots != 1):
                return ok, False  # another client, or refused: a state of 1 robot, a call of n without a reset
            if req.resets_all or req.seq is None:
                return ok, True
            return ok, not (req.seq < policy.sent_seq or req.seq >= policy.sent_seq + FAR)
        return ok, True  # a valid reset or select

    def template(target: str, rng: random.Random) -> dict:
        step = (rng.randrange(sim.sent_counter) if sim.sent_counter and rng.random() < 0.5
                else sim.sent_counter + FAR + rng.randrange(1000))
        client = VALID_CLIENT if rng.random() < 0.2 else f"h{rng.randrange(400)}"
        seq = rng.choice((0, rng.randrange(1 << 20), policy.sent_seq + FAR, max(policy.sent_seq - 1, 0), None))
        t = templates(envs, step=step, client_id=client, robots=rng.choice((1, 1, 2, 4)), seq=seq,
                      episode_frame=frame_template)
        return t[target]

    def record(target: str, label: str, status: str, data: bytes | None, n: int, predicted: bool | None) -> None:
        st = stats[target]
        with st.lock:
            st.sent += 1
            mutations[label.split("+")[0]] += 1
            if n > 1:
                st.multiple += 1
            if status == "none":
                st.no_reply += 1
                if len(st.examples) < 5:
                    st.examples.append(f"no reply: {label}")
                return
            code = _error_code(data) if status == "err" or target.startswith("policy") else None
            if status == "err" and code is None:
                code = "malformed"
            if code is None:
                st.ok += 1
            else:
                st.error += 1
                st.codes[code] += 1
                st.max_error_bytes = max(st.max_error_bytes, len(data or b""))
                if code in ("internal", "malformed") and len(st.examples) < 5:
                    st.examples.append(f"{code}: {label}")
            # the server's answer against its own validators run here (a refusal for the state, such as a
            # stale counter, is not a disagreement)
            if predicted is not None and (code is None) != predicted and code not in ADMISSION_CODES[target]:
                st.mismatch += 1
                if len(st.examples) < 5:
                    st.examples.append(f"validators {'accept' if predicted else 'refuse'}, server "
                                       f"{'answered' if code is None else code}: {label}")

    def hostile_queries(targets: tuple[str, ...], weights: tuple[float, ...], k: int) -> None:
        gen, rng = Hostile(seed * 1000 + k), random.Random(seed * 1000 + k + 7)
        while not stop.is_set():
            target = rng.choices(targets, weights)[0]
            st = stats[target]
            if target == "sim_step" and sim.replayable and rng.random() < 0.04:
                payload, label = rng.choice(sim.replayable), "replay.stale_step"
            elif target == "policy_act" and policy.replayable and rng.random() < 0.04:
                payload, label = rng.choice(policy.replayable), "replay.stale_seq"
            else:
                payload, label = _generate(gen, target, template(target, rng), caps[target], generator_errors)
            predicted, skip = judge(target, payload, st, always=True)
            if skip:
                st.skipped += 1
                continue
            try:
                status, data, n = _query(session, keys_of[target], payload, 30.0)
            except Exception as e:  # noqa: BLE001 - the session itself refused (a payload too big for it?)
                status, data, n = "none", None, 0
                label += f" (get raised {type(e).__name__})"
            record(target, label, status, data, n, predicted)

    def hostile_puts(k: int) -> None:
        gen, rng = Hostile(seed * 1000 + k), random.Random(seed * 1000 + k + 7)
        targets = ("sim_select", "learner_status", "learner_estimates", "episodes")
        while not stop.is_set():
            target = rng.choice(targets)
            if target != "sim_select" and viewer_quiet.is_set():
                target = "sim_select"
            st = stats[target]
            payload, label = _generate(gen, target, template(target, rng), caps[target], generator_errors)
            if judge(target, payload, st, always=False)[1]:
                st.skipped += 1
                continue
            key = keys_of[target]
            if target in ("learner_estimates", "episodes") and rng.random() < GHOST_SHARE:  # an id never seen
                ghost = "".join(rng.choice("abcdefghijklmnopqrstuvwxyz0123456789_.-") for _ in range(rng.randint(1, 64)))
                key = (keys.learner_estimates if target == "learner_estimates" else keys.episodes)(ghost)
                payload = pack_raw({**template(target, rng), "server_id": ghost, "padding": bytes(GHOST_BYTES)})
                label = "ghost_id"
            try:
                session.put(key, payload)
            except Exception as e:  # noqa: BLE001
                label += f" (put raised {type(e).__name__})"
            with st.lock:
                st.sent += 1
                mutations[label.split("+")[0]] += 1
            time.sleep(0.001)  # about the queries' pace: the viewer and router see a stream, not a flood

    def valid_sim() -> None:
        last_select = time.monotonic()
        while not stop.is_set():
            try:
                sim.step()
                if time.monotonic() - last_select > 3.0:
                    sim.check_select_and_info()
                    last_select = time.monotonic()
            except Exception as e:  # noqa: BLE001
                failures.append(f"valid sim client: {type(e).__name__}: {e}"[:300])
                return

    def valid_policy() -> None:
        i = 0
        next_t = time.monotonic()
        while not stop.is_set():
            policy.check(i)
            i += 1
            next_t += 0.02
            time.sleep(max(0.0, next_t - time.monotonic()))
            if policy.errors >= 3:
                failures.append(f"valid policy client: {policy.first_bad}")
                return

    marker_log: list[dict] = []

    def markers() -> None:
        k = 0
        while not stop.wait(marker_every_s):
            k += 1
            viewer_quiet.set()
            time.sleep(0.3)
            status = LearnerStatus(iteration=900000 + k, num_envs=1, steps_per_s=1.0,
                                   servers=[ServerShare(f"fuzzmark{k}", 1)]).to_wire()
            est = LearnerEstimates(SIM_ID, np.arange(envs, dtype=np.int32),
                                   base_lin_vel_hat=np.tile(np.float32([EST_BASE + k, -77.0, 0.0]), (envs, 1))).to_wire()
            t0 = time.monotonic()
            # undisturbed until the browser stand-in shows both (the estimates panel needs a rendered frame,
            # which needs a step of the valid client, which waits behind the hostile queries), resent (a put
            # can be dropped), MARKER_TIMEOUT_S at most
            while time.monotonic() - t0 < MARKER_TIMEOUT_S and not (k in marks["status"] and k in marks["est"]):
                session.put(keys.LEARNER_STATUS, pack(status))
                session.put(keys.learner_estimates(SIM_ID), pack(est))
                time.sleep(0.3)
            viewer_quiet.clear()
            marker_log.append({"k": k, "status": k in marks["status"], "estimates": k in marks["est"],
                               "s": round(max(marks["status"].get(k, t0), marks["est"].get(k, t0)) - t0, 2)})

    def monitor() -> None:
        while not stop.wait(0.5):
            for name, p in procs.items():
                got = p.memory_mb()
                if got and memory[name]:
                    memory[name]["max_rss"] = max(memory[name]["max_rss"], got[0])
                    memory[name]["last_rss"] = got[0]

    sim_targets, policy_targets = (("sim_info", "sim_reset", "sim_step"), (1, 1, 1.5)), (("policy_act", "policy_info"), (3, 1))
    threads = [threading.Thread(target=hostile_queries, args=(*targets, k), daemon=True)
               for k, targets in enumerate((sim_targets, policy_targets) * 3, start=1)]
    threads += [threading.Thread(target=hostile_puts, args=(k,), daemon=True) for k in (10, 11)]
    threads += [threading.Thread(target=valid_sim, daemon=True), threading.Thread(target=valid_policy, daemon=True),
                threading.Thread(target=monitor, daemon=True)]
    if marks is not None:
        threads.append(threading.Thread(target=markers, daemon=True))
    t0 = time.monotonic()
    for t in threads:
        t.start()
    last = t0
    while time.monotonic() - t0 < seconds:
        time.sleep(1.0)
        if time.monotonic() - last >= 10:
            last = time.monotonic()
            sent = sum(s.sent for s in stats.values())
            for name, p in procs.items():
                if memory[name]:
                    memory[name].setdefault("series", []).append(round(memory[name].get("last_rss", 0.0), 1))
            say(f"[fuzz] {last - t0:5.0f} s: {sent} hostile messages, valid sim steps {sim.steps} "
                f"(equal {sim.equal}), policy calls {policy.calls} (equal {policy.close}), "
                f"markers {sum(m['status'] and m['estimates'] for m in marker_log)}/{len(marker_log)}")
        dead = [n for n, p in procs.items() if not p.alive()]
        if dead:
            failures.append(f"exited during the run: {', '.join(dead)}")
            break
    stop.set()
    for t in threads:
        t.join(timeout=60)
    elapsed = time.monotonic() - t0
    # after the storm: the servers still answer valid requests, and the viewer still shows a new marker
    after: dict[str, Any] = {}
    try:
        sim.step()
        sim.check_select_and_info()
        after["sim"] = "answers"
    except Exception as e:  # noqa: BLE001
        after["sim"] = f"{type(e).__name__}: {e}"[:200]
    before = policy.calls
    policy.check(POLICY_CYCLE * (policy.calls // POLICY_CYCLE + 1))  # a new cycle: a reset call
    after["policy"] = "answers" if policy.calls == before + 1 and policy.errors == 0 else policy.first_bad
    if marks is not None:
        k = len(marker_log) + 1000
        status = LearnerStatus(iteration=k, num_envs=1, steps_per_s=1.0, servers=[ServerShare(f"fuzzmark{k}", 1)])
        est = LearnerEstimates(SIM_ID, np.arange(envs, dtype=np.int32),
                               base_lin_vel_hat=np.tile(np.float32([EST_BASE + k, -77.0, 0.0]), (envs, 1)))
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and not (k in marks["status"] and k in marks["est"]):
            session.put(keys.LEARNER_STATUS, pack(status.to_wire()))
            session.put(keys.learner_estimates(SIM_ID), pack(est.to_wire()))
            try:
                sim.step()
            except Exception:  # noqa: BLE001
                pass
            time.sleep(0.3)
        after["viewer_marker"] = bool(k in marks["status"] and k in marks["est"])
    for name, p in procs.items():
        got = p.memory_mb()
        if got and memory[name]:
            memory[name].update(end_rss=got[0], end_hwm=got[1], max_rss=max(memory[name]["max_rss"], got[0]))
    sent = sum(s.sent for s in stats.values())
    errors = sum(s.error for s in stats.values())
    return {
        "fuzz_s": round(elapsed, 1), "messages_sent": sent, "messages_per_s": round(sent / elapsed, 1),
        "errors_answered": errors, "accepted_answered": sum(s.ok for s in stats.values()),
        "no_reply": sum(s.no_reply for s in stats.values()),
        "not_sent_would_interfere": sum(s.skipped for s in stats.values()),
        "targets": {t: s.to_json() for t, s in stats.items()},
        "mutations": dict(mutations.most_common()),
        "valid": {"sim": sim.to_json(), "policy": policy.to_json(),
                  "viewer_markers": {"shown": sum(m["status"] and m["estimates"] for m in marker_log),
                                     "published": len(marker_log),
                                     "missed": [m for m in marker_log if not (m["status"] and m["estimates"])][:5],
                                     "max_s": max((m["s"] for m in marker_log), default=None)} if marks else None,
                  "after_the_run": after},
        "_valid_ok": bool(sim.correct() and policy.correct() and not failures
                          and (marks is None or (all(m["status"] and m["estimates"] for m in marker_log)
                                                 and after.get("viewer_marker"))) and after.get("sim") == "answers"
                          and after.get("policy") == "answers"),
        "failures": failures, "_memory": memory,
        **({"generator_errors": dict(generator_errors)} if generator_errors else {}),
    }


def _generate(gen, target: str, template: dict, caps: tuple, errors: Counter) -> tuple[bytes, str]:
    try:
        return gen.message(target, template, caps=caps)
    except Exception as e:  # noqa: BLE001 - a bug of the generator must not stop the run
        errors[f"{type(e).__name__}: {e}"[:120]] += 1
        return bytes(gen.rng.getrandbits(8) for _ in range(gen.rng.randint(0, 64))), "bytes.garbage"


def _http_status(url: str) -> int | str:
    try:
        with urllib.request.urlopen(url, timeout=20) as r:
            return r.status
    except Exception as e:  # noqa: BLE001
        return f"{type(e).__name__}: {e}"[:200]


def _log_findings(p: Proc) -> dict:
    text = "".join(p.lines)
    ignored = len(re.findall(r"ignored select message", text)) + sum(
        int(n) for n in re.findall(r"\((\d+) more ignored since the last report\)", text))
    out = {"tracebacks": text.count("Traceback (most recent call last)"),
           "thread_died": len(re.findall(r"Exception in thread", text)),
           "lines": len(p.lines)}
    if "request failed" in text:
        out["internal_errors_logged"] = text.count("request failed")
    if ignored:
        out["selects_ignored_logged"] = ignored
    m = re.findall(r"Exception in thread ([^\n]+)\n(?:.*\n){0,40}?(\w+Error[^\n]*)", text)
    if m:
        out["thread_deaths"] = [f"{a} {b}"[:200] for a, b in m[:3]]
    return out


def _verdict(result: dict, procs: dict[str, Proc], bound: float, trend_mb: float, min_messages: int, log_dir: Path,
             temporary: bool) -> dict:
    memory = result.pop("_memory", {})
    rss = {}
    for name, m in memory.items():
        if not m:
            continue
        peak = max(m.get("max_rss", 0.0), m.get("end_hwm", 0.0) if m.get("end_hwm", 0.0) > m["start_hwm"] else 0.0)
        series = m.get("series", [])
        trend = series[-1] - series[len(series) // 2] if len(series) >= 2 else 0.0
        rss[name] = {"start_mb": round(m["start_rss"], 1), "end_mb": round(m.get("end_rss", float("nan")), 1),
                     "last_half_growth_mb": round(trend, 1),
                     "peak_mb": round(peak, 1), "peak_growth_mb": round(peak - m["start_rss"], 1),
                     "retained_growth_mb": round(m.get("end_rss", m["start_rss"]) - m["start_rss"], 1),
                     "every_10_s_mb": m.get("series", [])}
    result["rss"] = rss
    result["rss_bound_mb"] = {"peak_growth": bound, "last_half_growth": trend_mb}
    result["rss_within_bound"] = all(r["peak_growth_mb"] < bound and r["last_half_growth_mb"] < trend_mb
                                     for r in rss.values())
    over = [n for n, r in rss.items() if not (r["peak_growth_mb"] < bound and r["last_half_growth_mb"] < trend_mb)]
    if over:
        result["rss_over_bound"] = over
    crashed = [n for n, e in result.get("exits", {}).items() if n in procs and not e["alive_at_end"]]
    result["crashes"] = len(crashed) + sum(f.get("thread_died", 0) for f in result["logs_findings"].values())
    if crashed:
        result["crashed"] = crashed
    targets = result.get("targets", {})
    result["hangs"] = sum(t.get("no_reply", 0) for t in targets.values())
    valid_ok = result.pop("_valid_ok", False)
    result["valid_all_correct"] = valid_ok
    result["min_messages"] = min_messages
    result["ok"] = bool(result["crashes"] == 0 and result["hangs"] == 0 and valid_ok and result["rss_within_bound"]
                        and result.get("messages_sent", 0) >= min_messages and not result.get("failures"))
    if result["ok"] and temporary:
        shutil.rmtree(log_dir, ignore_errors=True)
        result["logs"] = None
    return _json_safe(result)


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


# ----------------------------------------------------------------------------- the browser stand-in

def _viser_text(data: bytes) -> bytes:
    """The msgpack part of one viser websocket message ([8 B size][8 B compressed size][zstd msgpack][buffers])."""
    if len(data) < 16:
        return b""
    size, compressed = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
    try:
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data[16:16 + compressed], max_output_size=size)
    except Exception:  # noqa: BLE001 - another layout (a future viser): search the raw bytes
        return data


def stub_client(port: int) -> int:
    """A websocket client of the viewer's page (as services/viewer/bench.py's): registers a camera so the
    viewer renders for it, reads every message and prints the markers it sees (MARK status|est K)."""
    import asyncio

    async def main() -> None:
        import msgspec
        import viser
        import websockets
        from viser._messages import ViewerCameraMessage

        camera = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(-3.0, 0.0, 1.5), fov=1.0, near=0.01,
                                     far=1000.0, image_height=800, image_width=1280, look_at=(0.0, 0.0, 0.6),
                                     up_direction=(0.0, 0.0, 1.0))
        seen = {"status": set(), "est": set()}
        messages = nbytes = 0
        last = time.monotonic()
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            print("CONNECTED", flush=True)
            while True:
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except asyncio.TimeoutError:
                    data = b""
                if isinstance(data, str):
                    data = data.encode()
                messages += bool(data)
                nbytes += len(data)
                text = _viser_text(data)
                for kind, pattern in (("status", MARK_STATUS), ("est", MARK_EST)):
                    for m in pattern.finditer(text):
                        k = int(m.group(1)) - (EST_BASE if kind == "est" else 0)
                        if k not in seen[kind]:
                            seen[kind].add(k)
                            print(f"MARK {kind} {k}", flush=True)
                if time.monotonic() - last > 2.0:
                    last = time.monotonic()
                    print(f"STATS {messages} {nbytes}", flush=True)

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m prior_cli.fuzz", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.add_argument("--stub-client", type=int, default=None, metavar="PORT", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.stub_client is not None:
        return stub_client(args.stub_client)
    return cmd_fuzz(args)


if __name__ == "__main__":
    sys.exit(main())
