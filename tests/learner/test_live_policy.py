"""`prior learner --serve-policy`: the learner's live policy answers prior/policy/act with the weights
of the latest iteration (a snapshot taken after each update), every reply carrying that iteration,
and prior/policy/info its preset, observation spec, units and control period; on real Zenoh with a
small real training run."""

from __future__ import annotations

import numpy as np
import torch

from prior_common.client import PolicyClient
from prior_common.config import load_preset
from prior_common.protocol.session import open_session
from prior_cli.main import build_parser
from services.learner.serving.policy import InferencePolicy
from services.learner.serving.policy_server import start_live_policy
from tests.learner.helpers import small_runner
from tests.sim_server.processes import free_endpoint


def test_the_learner_serves_its_live_weights_with_the_iteration_in_every_reply():
    runner = small_runner(num_envs=4, depth=False)
    config = load_preset("flat-blind").model_copy(update={"learner": runner.cfg}).model_dump(mode="json")
    seen = []
    runner.on_iteration = lambda stats: seen.append(stats["iteration"])  # the learner's own callback stays
    endpoint = free_endpoint()
    router = open_session("router", listen=endpoint)
    live = start_live_policy(router, runner, config)
    client = PolicyClient(connect=endpoint)
    rng = np.random.default_rng(0)
    obs = {"proprio": rng.standard_normal((2, 45)).astype(np.float32), "phase": rng.random((2, 1)).astype(np.float32)}
    try:
        info = client.info_typed()
        assert info.checkpoint == "live" and info.iteration == 0 and info.control_dt == 0.02
        assert info.observation_spec["proprio"].units and info.preset == config["name"]
        before = client.act_reply(obs, reset=np.ones(2, bool))
        assert before.iteration == 0
        runner.learn(1)
        assert seen == [1]
        after = client.act_reply(obs, reset=np.ones(2, bool))
        assert after.iteration == 1 and client.info_typed().iteration == 1
        reference = InferencePolicy(runner.actor, 2)(obs)  # the weights after the update
        np.testing.assert_allclose(after.actions, reference, atol=1e-5)
        assert not np.allclose(after.actions, before.actions, atol=1e-7)
        with torch.no_grad():  # weights changing between iterations never reach a reply
            for p in runner.actor.parameters():
                p.add_(1.0)
        np.testing.assert_allclose(client.act(obs, reset=np.ones(2, bool)), reference, atol=1e-5)
    finally:
        client.close()
        live.shutdown()
        router.close()
        runner.close()


def test_learner_command_has_the_serve_policy_flag():
    parser = build_parser()
    assert parser.parse_args(["learner", "--serve-policy"]).serve_policy is True
    assert parser.parse_args(["learner"]).serve_policy is False
