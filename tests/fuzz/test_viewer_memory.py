"""A finding of `prior bench fuzz`: the viewer keeps the newest payload of every server id that ever published on
`prior/learner/estimates/<id>` (services/viewer/streams.py StreamHub._estimates is never pruned for ids that sent
no episode frames), so a publisher of many ids grows its memory without bound. Expected to fail until fixed."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import msgpack
import pytest

from prior_cli.harness import Proc, free_endpoint, free_port
from prior_common.protocol.session import open_session

pytestmark = pytest.mark.slow  # a router and a viewer process


def test_viewer_memory_is_bounded_whatever_server_ids_publish_estimates():
    logs = Path(tempfile.mkdtemp(prefix="prior-viewer-mem-"))
    endpoint, port = free_endpoint(), free_port()
    router = Proc("router", ["router", "--listen", endpoint], logs=logs).start(ready="READY")
    viewer = Proc("viewer", ["viewer", "--connect", endpoint, "--port", str(port), "--host", "127.0.0.1"], logs=logs)
    session = None
    try:
        router.wait_ready(120)
        viewer.start(ready="[viewer] http").wait_ready(300)
        session = open_session("client", connect=endpoint)
        time.sleep(3.0)
        before = viewer.memory_mb()[0]
        payload = msgpack.packb({"v": 1, "type": "learner_estimates", "padding": bytes(1 << 20)})
        for i in range(200):  # 200 server ids that never existed, 1 MiB each
            session.put(f"prior/learner/estimates/ghost{i}", payload)
            time.sleep(0.01)
        time.sleep(5.0)
        grown = viewer.memory_mb()[0] - before
        assert viewer.alive()
        assert grown < 64, f"the viewer grew by {grown:.0f} MB for 200 × 1 MiB on unknown server ids"
    finally:
        if session is not None:
            session.close()
        viewer.stop()
        router.stop()
