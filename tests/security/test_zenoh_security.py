"""The deployment over several machines (SECURITY.md), on loopback with the shipped templates: the folder that
deploy/docker/zenoh/make-secure.sh writes (throwaway CA and keys in a tmp dir), the router on its router.json5
(user/password, mutual TLS, access control), a real sim server process on sim.json5, the learner on
learner.json5.

- authentication: a client without a user/password pair, or with a wrong password, is refused;
- TLS: a client without a certificate, with one of another CA, or speaking plain TCP is refused;
- access control: a client with valid credentials of another role (the viewer's) that declares queryables
  on prior/sim/** and prior/policy/** and a sim liveliness token is never asked anything, and the learner
  does not count it as a sim server;
- with the right files the learner trains 2 PPO iterations over the sim server, and a robot's policy call is
  answered by the learner's live policy.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import zenoh

from prior_common.client import PolicyClient
from prior_common.config import load_preset
from prior_common.protocol import keys
from prior_common.protocol.router import open_router
from prior_common.protocol.session import open_session
from services.learner.envs.remote_env import RemoteVecEnv
from services.learner.runner import LearnerRunner
from services.learner.serving.policy_server import start_live_policy
from tests.security.helpers import client_config, make_secure, passwords, refused
from tests.sim_server.processes import ServerProcess, free_endpoint, live_ids, wait_until

TLS = "transport/link/tls"


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    folder = make_secure(tmp_path_factory.mktemp("secure"))
    endpoint = free_endpoint().replace("tcp/", "tls/")
    router = open_router(endpoint, config_file=str(folder / "router.json5"))
    yield folder, endpoint, router
    router.close()


def test_authentication_refuses_a_client_without_the_password(deployment):
    folder, endpoint, _ = deployment
    cert = {f"{TLS}/root_ca_certificate": str(folder / "ca.crt"), f"{TLS}/enable_mtls": True,
            f"{TLS}/connect_private_key": str(folder / "sim.key"), f"{TLS}/connect_certificate": str(folder / "sim.crt")}
    assert refused(client_config(None, endpoint, cert))  # the certificate alone is not enough
    wrong = {**cert, "transport/auth/usrpwd/user": "sim", "transport/auth/usrpwd/password": "not-the-password"}
    assert refused(client_config(None, endpoint, wrong))
    other_role = {**cert, "transport/auth/usrpwd/user": "sim",
                  "transport/auth/usrpwd/password": passwords(folder)["viewer"]}
    assert refused(client_config(None, endpoint, other_role))
    assert not refused(client_config(folder / "sim.json5", endpoint))  # the role file itself is let in


def test_tls_refuses_a_client_without_a_certificate_of_the_ca(deployment, tmp_path):
    folder, endpoint, _ = deployment
    login = {"transport/auth/usrpwd/user": "sim", "transport/auth/usrpwd/password": passwords(folder)["sim"]}
    no_cert = {**login, f"{TLS}/root_ca_certificate": str(folder / "ca.crt")}
    assert refused(client_config(None, endpoint, no_cert))
    other = make_secure(tmp_path / "other-ca")  # a certificate of another CA, same names
    foreign = {**no_cert, f"{TLS}/enable_mtls": True, f"{TLS}/connect_private_key": str(other / "sim.key"),
               f"{TLS}/connect_certificate": str(other / "sim.crt")}
    assert refused(client_config(None, endpoint, foreign))
    assert refused(client_config(folder / "sim.json5", endpoint.replace("tls/", "tcp/")))  # plain TCP
    # and the client checks the router: a CA that did not sign router.crt
    assert refused(client_config(folder / "sim.json5", endpoint, {f"{TLS}/root_ca_certificate": str(other / "ca.crt")}))


def learner_config():
    cfg = load_preset("cpu-small", {"sensors": {"depth": {"enabled": False}}, "learner": {
        "num_steps_per_env": 6, "num_learning_epochs": 1, "num_mini_batches": 2, "device": "cpu",
        "use_depth": False, "num_threads": 1}})
    return cfg


@pytest.mark.slow  # a sim server process and 2 PPO iterations: 40 s on the loaded 2-core machine
def test_with_the_files_it_trains_and_a_rogue_client_cannot_answer_as_a_sim_server(deployment, tmp_path):
    folder, endpoint, router = deployment
    asked: list[str] = []
    lock = threading.Lock()

    def rogue_answer(query):
        with lock:
            asked.append(str(query.key_expr))
        query.reply(query.key_expr, b"rogue")

    # valid credentials and certificate, of the viewer's role: it may watch, not serve
    rogue = zenoh.open(client_config(folder / "viewer.json5", endpoint))
    rogue_entities = [rogue.declare_queryable("prior/sim/**", rogue_answer),
                      rogue.declare_queryable("prior/policy/**", rogue_answer),
                      rogue.liveliness().declare_token(keys.sim_liveliness("rogue"))]
    server = ServerProcess(endpoint, "secure", "--set", "sensors.depth.enabled=false",
                           "--zenoh-config", str(folder / "sim.json5"))
    session = open_session("client", connect=endpoint, config_file=str(folder / "learner.json5"))
    robot = None
    try:
        assert wait_until(lambda: "secure" in live_ids(session), timeout_s=20)
        assert live_ids(session) == {"secure"}  # the rogue's token never reached the learner
        cfg = learner_config()
        env = RemoteVecEnv(session, min_servers=1, wait_for_servers_s=20)
        stats: list[dict] = []
        runner = LearnerRunner(env, cfg.learner, out_dir=tmp_path, on_iteration=stats.append, print_progress=False)
        live = start_live_policy(session, runner, cfg.model_dump(mode="json"))
        runner.learn(2)
        assert runner.iteration == 2 and [s["num_envs"] for s in stats] == [4, 4]
        assert [m.server_id for m in env.members] == ["secure"]
        # a robot (its own role file) asks for actions: the learner's live policy answers, never the rogue
        robot = PolicyClient(connect=endpoint, zenoh_config=str(folder / "robot.json5"))
        reply = robot.act_reply({"proprio": np.zeros((1, 45), np.float32), "phase": np.zeros((1, 1), np.float32)},
                                reset=np.ones(1, bool))
        assert reply.actions.shape == (1, 12) and reply.iteration == 2
        replies = list(router.get("prior/sim/*/info", timeout=3.0))  # the router's own query: the sim server only
        assert replies and all(r.ok is None or r.ok.payload.to_bytes() != b"rogue" for r in replies)
        with lock:
            assert asked == [], f"the rogue was asked: {asked}"
        live.shutdown()
        runner.close()
        env.close()
    finally:
        if robot is not None:
            robot.close()
        server.kill()
        for e in rogue_entities:
            e.undeclare()
        rogue.close()
        session.close()
