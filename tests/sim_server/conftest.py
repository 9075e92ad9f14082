"""Fixtures of the sim-server tests: one Zenoh router on a free loopback port per test module."""

import pytest

from tests.sim_server.processes import LoopbackRouter


@pytest.fixture(scope="module")
def loopback():
    r = LoopbackRouter()
    yield r
    r.close()
