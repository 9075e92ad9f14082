"""Message models: round trips through bytes and the refusals a server relies on."""

import numpy as np
import pytest

from prior_common.protocol import (
    DepthRange, EpisodeFrame, ErrorReply, InfoReply, InfoRequest, ObsField, ProtocolError, ResetReply,
    ResetRequest, StepReply, StepRequest, encode_array, pack, unpack,
)
from prior_common.protocol.messages import wire_observation_spec

N = 4
DEPTH = DepthRange(0.0, 3.0)
ENV_SPEC = {"proprio": ((45,), "float32"), "phase": ((1,), "float32"), "depth": ((36, 64), "float32")}
SPEC = wire_observation_spec(ENV_SPEC, DEPTH)


def wire(msg) -> dict:
    return unpack(pack(msg.to_wire() if hasattr(msg, "to_wire") else msg))


def obs(n=N):
    rng = np.random.default_rng(0)
    return {"proprio": rng.normal(size=(n, 45)).astype(np.float32), "phase": rng.random((n, 1)).astype(np.float32),
            "depth": rng.random((n, 36, 64)).astype(np.float32)}


def test_spec_sends_depth_as_uint16():
    assert SPEC["depth"] == ObsField((36, 64), "float32", "uint16")
    assert SPEC["proprio"].wire_dtype == "float32"
    assert wire_observation_spec(ENV_SPEC, None)["depth"].wire_dtype == "float32"


def test_step_request_round_trip():
    a = np.random.default_rng(0).normal(size=(N, 12)).astype(np.float32)
    back = StepRequest.from_wire(wire(StepRequest(7, a)), num_envs=N)
    assert back.step == 7
    np.testing.assert_array_equal(back.actions, a)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_step_request_refuses_non_finite_actions(value):
    a = np.zeros((N, 12), np.float32)
    a[2, 5] = value
    with pytest.raises(ProtocolError) as e:
        StepRequest.from_wire(wire(StepRequest(0, a)), num_envs=N)
    assert (e.value.code, e.value.field) == ("non_finite", "actions")
    assert "(2, 5)" in str(e.value)


@pytest.mark.parametrize("actions, field, code", [
    (np.zeros((N, 11), np.float32), "actions.shape", "shape"),
    (np.zeros((N + 1, 12), np.float32), "actions.shape", "shape"),
    (np.zeros((N * 12,), np.float32), "actions.shape", "shape"),
    (np.zeros((N, 12), np.float64), "actions.dtype", "dtype"),
    (np.zeros((N, 12), np.float16), "actions.dtype", "dtype"),
])
def test_step_request_refuses_wrong_actions(actions, field, code):
    msg = {"type": "step", "step": 0, "actions": encode_array(actions)}
    with pytest.raises(ProtocolError) as e:
        StepRequest.from_wire(wire(msg), num_envs=N)
    assert (e.value.field, e.value.code) == (field, code)


@pytest.mark.parametrize("msg, field", [
    ({"type": "step", "actions": encode_array(np.zeros((N, 12), np.float32))}, "step"),
    ({"type": "step", "step": -1, "actions": encode_array(np.zeros((N, 12), np.float32))}, "step"),
    ({"type": "step", "step": "3", "actions": encode_array(np.zeros((N, 12), np.float32))}, "step"),
    ({"type": "step", "step": True, "actions": encode_array(np.zeros((N, 12), np.float32))}, "step"),
    ({"type": "step", "step": 0}, "actions"),
    ({"type": "reset", "step": 0}, "type"),
    ({"step": 0}, "type"),
])
def test_step_request_refuses_bad_fields(msg, field):
    with pytest.raises(ProtocolError) as e:
        StepRequest.from_wire(wire(msg), num_envs=N)
    assert e.value.field == field


def test_reset_and_info_requests():
    assert ResetRequest.from_wire(wire(ResetRequest(seed=3))).seed == 3
    assert ResetRequest.from_wire(wire(ResetRequest())).seed is None
    assert isinstance(InfoRequest.from_wire(wire(InfoRequest())), InfoRequest)
    with pytest.raises(ProtocolError):
        ResetRequest.from_wire(wire({"type": "reset", "seed": "x"}))
    assert ResetRequest.from_wire(wire(ResetRequest(stagger=True))).stagger is True
    assert ResetRequest.from_wire(wire({"type": "reset"})).stagger is False  # a learner from before the field
    with pytest.raises(ProtocolError) as e:
        ResetRequest.from_wire(wire({"type": "reset", "stagger": 1}))
    assert e.value.field == "stagger"


def test_step_reply_round_trip_decodes_depth_to_normalised_float():
    o = obs()
    reply = StepReply("s1", 3, o, np.arange(N, dtype=np.float32), np.array([0, 1, 0, 0], bool),
                      np.array([0, 0, 1, 0], bool), {"reward/x": 0.5, "episode/length": 3}, 0.01)
    back = StepReply.from_wire(wire(reply.to_wire(DEPTH)), spec=SPEC, num_envs=N, depth=DEPTH)
    assert back.server_id == "s1" and back.step == 3 and back.log == {"reward/x": 0.5, "episode/length": 3.0}
    np.testing.assert_array_equal(back.obs["proprio"], o["proprio"])
    assert back.obs["depth"].dtype == np.float32
    assert np.abs(back.obs["depth"] - o["depth"]).max() < 1e-3 / 3.0
    assert back.terminated.tolist() == [False, True, False, False]
    assert back.truncated.dtype == bool


def test_step_reply_refuses_obs_that_do_not_match_the_spec():
    o = obs()
    del o["phase"]
    reply = StepReply("s1", 0, o, np.zeros(N, np.float32), np.zeros(N, bool), np.zeros(N, bool))
    with pytest.raises(ProtocolError) as e:
        StepReply.from_wire(wire(reply.to_wire(DEPTH)), spec=SPEC, num_envs=N, depth=DEPTH)
    assert e.value.field == "obs"
    reply = StepReply("s1", 0, obs(N + 1), np.zeros(N, np.float32), np.zeros(N, bool), np.zeros(N, bool))
    with pytest.raises(ProtocolError) as e:
        StepReply.from_wire(wire(reply.to_wire(DEPTH)), spec=SPEC, num_envs=N, depth=DEPTH)
    assert e.value.field.startswith("obs.")


def test_reset_reply_round_trip():
    back = ResetReply.from_wire(wire(ResetReply("s1", 0, obs()).to_wire(DEPTH)), spec=SPEC, num_envs=N, depth=DEPTH)
    assert back.next_step == 0 and set(back.obs) == set(SPEC)


def test_info_reply_round_trip():
    info = InfoReply("s1", N, 12, SPEC, DEPTH, 1000, 0.02, None, preset="cpu-small", max_request_bytes=1 << 20,
                     config={"env": {"num_envs": N}}, terrain={"rows": 2, "tiles": [{"box_pos": np.zeros((2, 3))}]})
    back = InfoReply.from_wire(wire(info))
    assert back.observation_spec == SPEC and back.depth == DEPTH and back.next_step is None
    assert back.terrain["rows"] == 2 and back.preset == "cpu-small"
    assert InfoReply.from_wire(wire(InfoReply("s1", N, 12, {}, None, 10, 0.02, 5))).depth is None


def test_error_reply_round_trip():
    e = ErrorReply.from_wire(wire(ErrorReply("step_counter", "expected 4, got 3", "step", expected_step=4)))
    assert (e.code, e.field, e.expected_step) == ("step_counter", "step", 4)
    assert "step" in str(e)
    e = ErrorReply.from_exception(ProtocolError("bad", field="actions.shape", code="shape"))
    assert ErrorReply.from_wire(wire(e)) == ErrorReply("shape", "bad", "actions.shape")


def test_episode_frame_round_trip():
    n = 3
    frame = EpisodeFrame("s1", 10, 0.2, np.arange(n, dtype=np.int32), np.zeros((n, 30), np.float32),
                         tile=np.zeros((n, 2), np.int32), command=np.ones((n, 3), np.float32),
                         phase=np.zeros(n, np.float32), reward_terms={"a": 1.0},
                         depth=np.full((36, 64), 1500, np.uint16), height_scan=np.zeros((17, 11), np.float32),
                         extra={"note": "x"})
    back = EpisodeFrame.from_wire(wire(frame))
    assert back.step == 10 and back.extra == {"note": "x"} and back.depth.dtype == np.uint16
    assert back.base_lin_vel is None and back.command.shape == (n, 3)
    bad = frame.to_wire()
    bad["tile"] = encode_array(np.zeros((n + 1, 2), np.int32))
    with pytest.raises(ProtocolError) as e:
        EpisodeFrame.from_wire(wire(bad))
    assert e.value.field == "tile.shape"


def test_learner_status_and_estimates_round_trip_and_refuse_bad_fields():
    from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, ServerShare

    status = LearnerStatus(iteration=3, num_envs=8, steps_per_s=1234.5, mean_reward=1.5, terrain_level=0.5,
                           terrain_levels={"boxes": 1.0}, losses={"kl": 0.01}, servers=[ServerShare("a", 8)])
    assert LearnerStatus.from_wire(unpack(pack(status.to_wire()))) == status
    for bad, field_name in (({"mode": "dance"}, "mode"), ({"servers": [{"id": 3, "envs": 1}]}, "servers[0].id"),
                            ({"iteration": -1}, "iteration"), ({"terrain_levels": {"boxes": "high"}}, "terrain_levels.boxes")):
        with pytest.raises(ProtocolError) as err:
            LearnerStatus.from_wire(unpack(pack({**status.to_wire(), **bad})))
        assert err.value.field == field_name
    est = LearnerEstimates("a", np.array([0, 2], np.int32), height_scan_hat=np.zeros((2, 17, 11), np.float32),
                           base_lin_vel_hat=np.ones((2, 3), np.float32))
    again = LearnerEstimates.from_wire(unpack(pack(est.to_wire())))
    np.testing.assert_array_equal(again.row(2, "base_lin_vel_hat"), [1, 1, 1])
    assert again.row(1, "base_lin_vel_hat") is None and again.height_scan_hat.shape == (2, 17, 11)
    wrong = est.to_wire()
    wrong["base_lin_vel_hat"] = LearnerEstimates("a", np.array([0], np.int32),
                                                            base_lin_vel_hat=np.ones((1, 3), np.float32)
                                                            ).to_wire()["base_lin_vel_hat"]
    with pytest.raises(ProtocolError) as err:  # one row for two envs
        LearnerEstimates.from_wire(unpack(pack(wrong)))
    assert err.value.field.startswith("base_lin_vel_hat")
