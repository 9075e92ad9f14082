"""The hostile-message generator of `prior bench fuzz` (prior_cli/hostile.py), and a short in-process run
of it: thousands of generated messages through every receiver's validators and through the request
handlers of a real SimServer and a BatchingServer (the policy API's worker thread), interleaved with a
valid client whose replies must not change. The real-process version is tests/fuzz/test_fuzz_bench.py."""

from __future__ import annotations

import argparse
import collections
import threading

import numpy as np
import pytest

from prior_cli.hostile import (SIM_REQUEST_BYTES, TARGETS, Hostile, ValidatorCrash, accepts,
                               pack_raw, templates)
from prior_common.client import ActRequest, ObsSpec, PolicyError, observation_spec
from prior_common.protocol.codec import ProtocolError, pack, unpack

SPEC = observation_spec(None)


def _deep(depth: int) -> bytes:
    return b"\x91" * depth + b"\xc0"


def test_the_generator_is_seeded_and_covers_the_mutation_families():
    t = templates(4)
    a, b = Hostile(7), Hostile(7)
    first = [a.message(target, t[target], caps=(SIM_REQUEST_BYTES,)) for target in TARGETS * 60]
    second = [b.message(target, t[target], caps=(SIM_REQUEST_BYTES,)) for target in TARGETS * 60]
    assert first == second  # the same seed, the same bytes
    families = {label.split(".")[0] for label in a.labels}
    assert {"field", "version", "type", "array", "nesting", "bytes", "keys", "ext_type", "number"} <= families, families
    labels = set(a.labels)
    assert len(labels) >= 30, labels
    assert any(len(p) == 0 or len(p) < 8 for p, _ in first)  # empty and tiny payloads too
    assert Hostile(8).message("sim_step", t["sim_step"]) != Hostile(7).message("sim_step", t["sim_step"])


def test_the_templates_are_valid_messages():
    t = templates(4, step=3, client_id="c", robots=2, seq=5)
    for target in TARGETS:
        ok, _ = accepts(target, pack_raw(t[target]), num_envs=4, policy_spec=SPEC)
        assert ok, target


@pytest.mark.parametrize("depth", [990, 1000, 1010, 1020, 1023])
@pytest.mark.parametrize("field", ["v", "type", "dtype", "shape", "junk"])
def test_deep_nesting_anywhere_is_a_protocol_error_not_a_recursion_error(field, depth):
    """Regression: `{x!r}` of a value nested ~1000 deep (msgpack decodes up to 1023) raised RecursionError out of
    unpack / expect_type / decode_array / ActRequest.from_wire, which killed the policy server's batching worker."""
    t = templates(4)
    for target in TARGETS:
        m = dict(t[target])
        if field in ("dtype", "shape"):
            name = next((k for k, v in m.items() if isinstance(v, dict) and "dtype" in v), None)
            if name is None:
                continue
            m[name] = {**m[name], field: "\x00deep\x00"}
        else:
            m[field] = "\x00deep\x00"
        payload = pack_raw(m, _deep(depth))
        accepts(target, payload, num_envs=4, policy_spec=SPEC)  # no ValidatorCrash


@pytest.mark.parametrize("case", ["type", "actions", "obs"])
def test_error_messages_stay_short_whatever_the_payload_holds(case):
    """Regression: error replies (and the servers' log lines) quoted the offending value whole: a 1 MiB string,
    the 64 Ki keys of a map, ... (a sim-server error reply of 578 kB)."""
    from prior_common.protocol.messages import StepRequest

    many = {str(i): 0 for i in range(65536)}
    if case == "obs":
        with pytest.raises(ProtocolError) as e:
            ActRequest.from_wire(unpack(pack_raw({"v": 1, "type": "policy_act", "obs": many})), SPEC)
    else:
        m = {"v": 1, "type": "s" * (1 << 20)} if case == "type" else {"v": 1, "type": "step", "step": 0,
                                                                        "actions": many}
        with pytest.raises(ProtocolError) as e:
            StepRequest.from_wire(unpack(pack_raw(m)))
    assert len(str(e.value)) < 300


def test_thousands_of_hostile_messages_through_every_validator():
    gen = Hostile(0)
    t = templates(4)
    crashes, accepted = collections.Counter(), collections.Counter()
    for i in range(1800):
        target = TARGETS[i % len(TARGETS)]
        payload, label = gen.message(target, t[target], caps=(SIM_REQUEST_BYTES,))
        try:
            accepted[target] += accepts(target, payload, num_envs=4, policy_spec=SPEC)[0]
        except ValidatorCrash as e:
            crashes[f"{target} {type(e.error).__name__} ({label})"] += 1
    assert not crashes, crashes
    assert accepted["policy_info"] == 200  # any payload
    assert all(accepted[t_] < 200 for t_ in TARGETS if t_ != "policy_info")  # most are refused


# ----------------------------------------------------------------------------- a SimServer in this process

class FakePayload:
    def __init__(self, data: bytes):
        self.data = data

    def __len__(self) -> int:
        return len(self.data)

    def to_bytes(self) -> bytes:
        return self.data


class FakeQuery:
    def __init__(self, data: bytes):
        self.payload = FakePayload(data)
        self.replies: list[tuple[str, bytes]] = []

    def reply(self, _key, data: bytes) -> None:
        self.replies.append(("ok", data))

    def reply_err(self, data: bytes) -> None:
        self.replies.append(("err", data))


@pytest.fixture(scope="module")
def env_pair():
    from prior_common.config.cli_args import load_config
    from prior_common.env import LocomotionEnv

    cfg = load_config(argparse.Namespace(preset="flat-blind", overrides=[]))
    return LocomotionEnv(cfg, num_envs=2, num_threads=1), LocomotionEnv(cfg, num_envs=2, num_threads=1)


def test_a_sim_server_answers_every_hostile_request_once_and_a_valid_client_sees_a_clean_run(env_pair):
    from prior_common.protocol.messages import ErrorReply, StepReply, StepRequest
    from services.sim_server.server import SimServer

    served, reference = env_pair
    server = SimServer(served, None, "fuzz-in-process", preset="flat-blind")
    server.handle("reset", "k", q := FakeQuery(pack({"type": "reset"})))
    assert q.replies[0][0] == "ok"
    reference.reset()
    gen, rng = Hostile(3), np.random.default_rng(0)
    codes = collections.Counter()
    counter = 0
    for i in range(500):
        kind = ("info", "reset", "step")[i % 3]
        template = templates(2, step=counter + 10**9 if i % 2 else max(counter - 1, 0))[f"sim_{kind}"]
        payload, label = gen.message(f"sim_{kind}", template, caps=(SIM_REQUEST_BYTES,))
        if kind in ("reset", "step"):
            ok, req = accepts(f"sim_{kind}", payload, num_envs=2)
            if ok and (kind == "reset" or req.step >= counter):
                continue  # a valid reset or the next step would be a legitimate change
        server.handle(kind, "k", q := FakeQuery(payload))
        assert len(q.replies) == 1, label
        if q.replies[0][0] == "err":
            err = ErrorReply.from_wire(unpack(q.replies[0][1]))
            codes[err.code] += 1
            assert err.code != "internal", (label, err)
        if i % 10 == 0:  # the valid client's next step, checked against the same env stepped here
            a = rng.uniform(-0.5, 0.5, (2, 12)).astype(np.float32)
            server.handle("step", "k", q := FakeQuery(pack(StepRequest(counter, a).to_wire())))
            assert q.replies[0][0] == "ok"
            reply = StepReply.from_wire(unpack(q.replies[0][1]), spec=server.spec, num_envs=2, depth=None)
            obs, reward, *_ = reference.step(a)
            assert reply.step == counter and np.array_equal(reply.reward, reward)
            assert all(np.array_equal(reply.obs[k], obs[k]) for k in obs)
            counter += 1
    assert {"decode", "version", "type"} <= set(codes), codes


# ----------------------------------------------------------------------------- the policy API's batching worker

class EchoBackend:
    """A numpy stand-in for the policy: actions = the first 12 proprio values + the client's call count."""

    name, iteration = "echo", 7

    def observation_spec(self) -> dict[str, ObsSpec]:
        return SPEC

    def depth_range(self) -> tuple[float, float]:
        return (0.1, 3.0)

    def info_fields(self) -> dict:
        return {"checkpoint": "echo", "iteration": 7, "preset": "flat-blind", "depth_range_m": (0.1, 3.0),
                "num_actions": 12, "action_scale": 0.25, "clip_actions": 10.0, "joint_names": ["j"] * 12,
                "default_joint_pos": [0.0] * 12, "control_dt": 0.02, "symmetric_inference": False, "config": {}}

    def new_state(self, n: int) -> dict:
        return {"calls": np.zeros(n, np.float32)}

    def act(self, states, obs, resets):
        out = []
        for s, o, r in zip(states, obs, resets):
            if r is not None:
                s["calls"][r] = 0.0
            s["calls"] += 1.0
            out.append(o["proprio"][:, :12] + s["calls"][:, None])
        return out


def _act(server, payload: bytes, timeout_s: float = 20.0) -> dict:
    got: list[bytes] = []
    t = threading.Thread(target=lambda: got.append(server.handle_act(payload)), daemon=True)
    t.start()
    t.join(timeout_s)
    assert got, "no reply: the batching worker stopped answering"
    return unpack(got[0])


def test_the_batching_worker_survives_hostile_calls_and_a_valid_client_is_unaffected():
    from services.learner.serving.batching import BatchingServer

    server = BatchingServer(EchoBackend(), window_ms=0.5, max_clients=16)
    server.start()
    try:
        gen, rng = Hostile(5), np.random.default_rng(1)
        proprio = rng.standard_normal((1, 45)).astype(np.float32)
        obs = {"proprio": proprio, "phase": np.zeros((1, 1), np.float32)}
        seq, codes = 0, collections.Counter()
        for i in range(400):
            template = templates(1, client_id="valid" if i % 5 == 0 else f"h{i % 40}",
                                 seq=[0, 10**9, None][int(rng.integers(3))], robots=int(rng.integers(1, 3)))["policy_act"]
            payload, label = gen.message("policy_act", template, caps=(server.max_request_bytes,))
            ok, req = accepts("policy_act", payload, policy_spec=SPEC, policy_limits_bytes=server.max_request_bytes)
            if ok and (isinstance(req, tuple) and req[1] == "valid" or not isinstance(req, tuple)
                       and req.client_id == "valid" and (req.resets_all or req.seq is None or req.seq == seq)):
                continue  # would legitimately advance or release the valid client
            m = _act(server, payload)
            if m.get("type") == "error":
                codes[m["error"]["code"]] += 1
                assert m["error"]["code"] != "internal", label
            if i % 4 == 0:  # the valid client: call k of its episode acts k (+ the observation)
                m = _act(server, pack(ActRequest("valid", obs, np.array([seq == 0]), seq).to_wire()))
                assert m.get("type") == "policy_act", m
                np.testing.assert_array_equal(unpack_actions(m), proprio[:, :12] + (seq + 1))
                seq += 1
        assert {"decode", "version", "type"} <= set(codes), codes
    finally:
        server.close()


def unpack_actions(m: dict) -> np.ndarray:
    from prior_common.client import ActReply

    return ActReply.from_wire(m).actions


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_validator_exception_other_than_protocol_error_does_not_stop_the_batching_worker(monkeypatch):
    """The weak spot the fuzzing found (see the report): BatchingServer._decode_payload catches only ProtocolError,
    so any other exception of a validator (a RecursionError, before the validators' reprs were bounded) ends the
    worker thread, and the server never answers act again. Here a validator that raises RuntimeError stands in."""
    from services.learner.serving import batching

    class Broken(batching.ActRequest):
        @classmethod
        def from_wire(cls, *args, **kwargs):
            raise RuntimeError("a validator bug")

    server = batching.BatchingServer(EchoBackend(), window_ms=0.5)
    server.start()
    try:
        monkeypatch.setattr(batching, "ActRequest", Broken)
        got: list[bytes] = []
        t = threading.Thread(target=lambda: got.append(server.handle_act(pack({"type": "policy_act"}))), daemon=True)
        t.start()
        t.join(5.0)
        monkeypatch.undo()
        assert got, "the batching worker died on a validator's own error: the server never answers act again"
        assert unpack(got[0])["type"] == "error"
        valid = {"proprio": np.zeros((1, 45), np.float32), "phase": np.zeros((1, 1), np.float32)}
        assert _act(server, pack(ActRequest("v", valid, np.array([True]), 0).to_wire()))["type"] == "policy_act"
    finally:
        server.close()


def test_prior_bench_registers_fuzz_and_soak():
    from prior_cli.fuzz import cmd_fuzz
    from prior_cli.main import build_parser
    from prior_cli.soak import cmd_soak

    parser = build_parser()
    args = parser.parse_args(["bench", "fuzz", "--seconds", "5", "--json"])
    assert args.func is cmd_fuzz and args.seconds == 5 and args.rss_bound_mb == 128
    args = parser.parse_args(["bench", "soak", "--minutes", "1", "--kill-every", "20", "--json"])
    assert args.func is cmd_soak and (args.minutes, args.kill_every) == (1, 20)


def test_policy_errors_are_protocol_errors():  # what the worker relies on to answer instead of dying
    assert issubclass(PolicyError, ProtocolError)
