"""Key expressions and Zenoh session configuration (a real router and client on loopback)."""

import json
import socket
import time

import pytest
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.session import build_config, open_session


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cfg_json(config, key):
    return json.loads(config.get_json(key))


def test_key_expressions():
    assert keys.sim_liveliness("a-1") == "prior/sim/a-1"
    assert keys.sim_step("a-1") == "prior/sim/a-1/step"
    assert keys.sim_info("a") == "prior/sim/a/info" and keys.sim_reset("a") == "prior/sim/a/reset"
    assert keys.episodes("a") == "prior/episodes/a"
    assert keys.learner_estimates("a") == "prior/learner/estimates/a"
    assert keys.server_id_from_key("prior/sim/host.1_2") == "host.1_2"
    assert keys.server_id_from_key("prior/sim/a/step") is None
    for bad in ["", "a/b", "a*", "$x", "a b", "x" * 65]:
        with pytest.raises(ValueError):
            keys.sim_step(bad)


def test_defaults_are_loopback_and_no_multicast(monkeypatch):
    for var in ("PRIOR_ZENOH_CONNECT", "PRIOR_ZENOH_LISTEN", "PRIOR_ZENOH_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    router = build_config("router")
    assert cfg_json(router, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert cfg_json(router, "scouting/multicast/enabled") is False
    client = build_config("client")
    assert cfg_json(client, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert cfg_json(client, "mode") == "client"
    assert cfg_json(build_config("peer"), "listen/endpoints") == ["tcp/127.0.0.1:0"]
    with pytest.raises(ValueError):
        build_config("server")


def test_endpoints_from_args_and_env(monkeypatch, tmp_path):
    monkeypatch.setenv("PRIOR_ZENOH_CONNECT", "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447")
    monkeypatch.setenv("PRIOR_ZENOH_LISTEN", "tcp/0.0.0.0:9000")
    assert cfg_json(build_config("client"), "connect/endpoints") == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert cfg_json(build_config("router"), "listen/endpoints") == ["tcp/0.0.0.0:9000"]
    assert cfg_json(build_config("client", connect=["tcp/1.2.3.4:1"]), "connect/endpoints") == ["tcp/1.2.3.4:1"]
    c = build_config("router", listen="tcp/127.0.0.1:1234", lease_ms=2000, connect_timeout_s=-1)
    assert cfg_json(c, "listen/endpoints") == ["tcp/127.0.0.1:1234"]
    assert cfg_json(c, "transport/link/tx/lease") == 2000 and cfg_json(c, "connect/timeout_ms") == -1


def test_user_config_file_is_passed_through(tmp_path, monkeypatch):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ transport: { auth: { usrpwd: { user: "alice", password: "secret" } } }, '
                    'scouting: { multicast: { enabled: true } } }')
    c = build_config("client", config_file=str(path))
    assert cfg_json(c, "transport/auth/usrpwd/user") == "alice"
    assert cfg_json(c, "scouting/multicast/enabled") is False  # ours wins
    monkeypatch.setenv("PRIOR_ZENOH_CONFIG", str(path))
    assert cfg_json(build_config("router"), "transport/auth/usrpwd/user") == "alice"


def test_router_and_client_talk_over_loopback():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=endpoint)
    client = open_session("client", connect=endpoint)
    try:
        queryable = client.declare_queryable("prior/test/echo", lambda q: q.reply(q.key_expr, q.payload))
        for _ in range(100):  # the declaration reaches the router asynchronously
            replies = list(router.get("prior/test/echo", payload=b"hello", timeout=5))
            if replies:
                break
            time.sleep(0.02)
        assert [r.ok.payload.to_bytes() for r in replies] == [b"hello"]
        queryable.undeclare()
    finally:
        client.close()
        router.close()
