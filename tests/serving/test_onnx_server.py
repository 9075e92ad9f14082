"""`prior policy-server --onnx`: the exported graph on onnxruntime, without torch, answers as the torch
server does (within 1e-4) over a recorded sequence, for the shipped mirror-averaged flat-blind policy and
for a small real mirror-averaged depth checkpoint (depth stacks of distinct camera frames), with
concurrent clients on real Zenoh; and the process never imports torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from prior_common.client import PolicyClient
from prior_common.config import PriorConfig
from services.learner.envs.synthetic_env import SyntheticVecEnv
from services.learner.runner import LearnerRunner
from services.learner.serving.export import export_onnx
from services.learner.serving.onnx_server import OnnxPolicyService
from services.learner.serving.policy_server import PolicyService
from services.learner.serving.shipped import load_policy, resolve_checkpoint
from tests.learner.helpers import small_config
from tests.serving.helpers import record_sequence, rows, serving
from tests.sim_server.processes import REPO, free_endpoint

ATOL = 1e-4


def symmetric_depth_checkpoint(path):
    """A small real depth policy acting mirror-averaged (learner.symmetric_inference in its run config)."""
    cfg = small_config(use_depth=True, symmetric_inference=True)
    runner = LearnerRunner(SyntheticVecEnv(2, depth_shape=(36, 64), seed=0), cfg, print_progress=False,
                           config_json=PriorConfig().model_copy(update={"learner": cfg}).model_dump_json())
    return runner.save(path)


@pytest.fixture(scope="module")
def graphs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("onnx")
    depth_ckpt = symmetric_depth_checkpoint(tmp / "depth.pt")
    return {"flat-blind": ("flat-blind", export_onnx(resolve_checkpoint("flat-blind"), tmp / "flat-blind.onnx")),
            "depth": (str(depth_ckpt), export_onnx(depth_ckpt, tmp / "depth.onnx"))}


@pytest.mark.parametrize("which", ["flat-blind", "depth"])
def test_onnx_server_equals_the_torch_server_over_a_recorded_sequence(graphs, which):
    checkpoint, graph = graphs[which]
    loaded = load_policy(checkpoint)
    assert loaded.symmetric_inference  # both act mirror-averaged (DEPLOY.md's two-stream recipe)
    frames, resets, actions = record_sequence(loaded, robots=3, steps=16, reset_at=8)
    torch_service, onnx_service = PolicyService(checkpoint, window_ms=3.0), OnnxPolicyService(graph, window_ms=3.0)
    assert onnx_service.backend.symmetric and (onnx_service.backend.uses_depth == (which == "depth"))
    with serving(torch_service) as t_end, serving(onnx_service) as o_end:
        torch_info, onnx_info = PolicyClient(connect=t_end).info_typed(), PolicyClient(connect=o_end).info_typed()
        assert onnx_info.backend == "onnxruntime" and onnx_info.observations == torch_info.observations
        assert onnx_info.iteration == torch_info.iteration
        errors, got = [], {}

        def run(k):  # robot k through both servers, 3 concurrent clients on each
            t_client, o_client = PolicyClient(connect=t_end), PolicyClient(connect=o_end)
            try:
                for t in range(len(frames)):
                    obs = rows(frames[t], k, k + 1)
                    a_t = t_client.act(obs, resets[t][k:k + 1])
                    a_o = o_client.act(obs, resets[t][k:k + 1])
                    np.testing.assert_allclose(a_o, a_t, atol=ATOL, rtol=0)
                    np.testing.assert_allclose(a_t, actions[t][k:k + 1], atol=1e-5, rtol=0)
                    got.setdefault(k, []).append(a_o)
            except Exception as err:  # noqa: BLE001
                errors.append(err)
            finally:
                t_client.close()
                o_client.close()

        threads = [threading.Thread(target=run, args=(k,)) for k in range(3)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(120)
    assert not errors, errors
    assert len(got) == 3
    if which == "depth":  # the stack held distinct frames: a repeated frame left it as it was
        state = next(iter(onnx_service.table.entries.values())).state
        stack = state.streams[0].depth
        assert not np.array_equal(stack[0, 0], stack[0, 1])


BLOCKER = textwrap.dedent("""
    import importlib.abc, json, sys, threading, time
    import numpy as np
    BLOCKED = {"torch", "tensordict", "rsl_rl"}

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
            return None

    sys.meta_path.insert(0, Block())
    from prior_cli.main import main
    graph, endpoint = sys.argv[1], sys.argv[2]
    threading.Thread(target=main, args=(["policy-server", "--onnx", graph, "--mode", "router", "--listen",
                                         endpoint],), daemon=True).start()
    from prior_common.client import PolicyClient
    client = PolicyClient(connect=endpoint, reconnect_s=60)
    obs = {"proprio": np.linspace(-1, 1, 90, dtype=np.float32).reshape(2, 45), "phase": np.full((2, 1), 0.3, np.float32)}
    actions = client.act(obs, reset=np.ones(2, bool))
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    print("RESULT " + json.dumps({"actions": actions.tolist(), "loaded": loaded, "info": client.info()["backend"]}),
          flush=True)
    import os
    os._exit(0)
""")


def test_onnx_server_runs_without_torch(graphs):
    _, graph = graphs["flat-blind"]
    endpoint = free_endpoint()
    proc = subprocess.run([sys.executable, "-c", BLOCKER, str(graph), endpoint], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, proc.stdout + proc.stderr
    result = json.loads(lines[0][len("RESULT "):])
    assert result["loaded"] == [] and result["info"] == "onnxruntime"
    obs = {"proprio": np.linspace(-1, 1, 90, dtype=np.float32).reshape(2, 45), "phase": np.full((2, 1), 0.3, np.float32)}
    reference = load_policy("flat-blind").inference_policy(2)(obs)
    np.testing.assert_allclose(np.array(result["actions"], np.float32), reference, atol=ATOL)
