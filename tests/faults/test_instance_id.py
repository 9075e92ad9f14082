"""The sim server's instance id on the wire (PROTOCOL.md 3, "Restarts"), and LiveServers' count of a token's
departures, by which a restart with the same id is told from a server that never left."""

from __future__ import annotations

import numpy as np
import pytest

from prior_common.protocol.codec import ProtocolError, pack, unpack
from prior_common.protocol.membership import LiveServers
from prior_common.protocol.messages import InfoReply, ObsField, ResetReply, StepReply
from prior_common.protocol.session import open_session
from tests.sim_server.processes import wait_until

SPEC = {"proprio": ObsField((45,))}
OBS = {"proprio": np.zeros((2, 45), np.float32)}


def roundtrip(message: dict) -> dict:
    return unpack(pack(message))


def step_reply(instance: str) -> StepReply:
    return StepReply("a", 3, OBS, np.zeros(2, np.float32), np.zeros(2, bool), np.zeros(2, bool), instance=instance)


def info_reply(instance: str) -> InfoReply:
    return InfoReply("a", 2, 12, SPEC, None, 100, 0.02, None, instance=instance)


def test_instance_travels_in_info_reset_and_step_replies():
    assert InfoReply.from_wire(roundtrip(info_reply("0123abcd").to_wire())).instance == "0123abcd"
    reset = ResetReply("a", 0, OBS, "0123abcd").to_wire(None)
    assert ResetReply.from_wire(roundtrip(reset), spec=SPEC, num_envs=2, depth=None).instance == "0123abcd"
    step = step_reply("0123abcd").to_wire(None)
    assert StepReply.from_wire(roundtrip(step), spec=SPEC, num_envs=2, depth=None).instance == "0123abcd"


def test_a_reply_without_instance_reads_as_empty():
    wire = step_reply("x").to_wire(None)
    del wire["instance"]
    assert StepReply.from_wire(roundtrip(wire), spec=SPEC, num_envs=2, depth=None).instance == ""
    wire = info_reply("x").to_wire()
    del wire["instance"]
    assert InfoReply.from_wire(roundtrip(wire)).instance == ""


@pytest.mark.parametrize("bad", ["a b", "x" * 65, "é", "a/b"])
def test_a_malformed_instance_is_refused_naming_the_field(bad):
    with pytest.raises(ProtocolError) as err:
        InfoReply.from_wire(roundtrip(info_reply(bad).to_wire()))
    assert err.value.field == "instance" and err.value.code == "invalid"
    wire = info_reply("x").to_wire()
    wire["instance"] = 7
    with pytest.raises(ProtocolError, match="instance"):
        InfoReply.from_wire(roundtrip(wire))


def test_live_servers_count_departures_even_when_the_token_is_back(loopback):
    server = open_session("client", connect=loopback.endpoint)
    live = LiveServers(loopback.session)
    try:
        token = server.liveliness().declare_token("prior/sim/a")
        assert wait_until(lambda: "a" in live.ids())
        assert live.departures("a") == 0 and live.departures("never") == 0
        token.undeclare()
        token = server.liveliness().declare_token("prior/sim/a")  # a restart with the same id
        assert wait_until(lambda: live.departures("a") == 1 and "a" in live.ids())
        assert live.take_left() == set()  # back: not "left" any more, but it did leave once
        token.undeclare()
    finally:
        live.close()
        server.close()
