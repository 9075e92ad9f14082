"""Fixtures of the fault-injection tests: one forkserver launcher per test session (its imports are paid
once), a Zenoh router in the test process on a free loopback port per test."""

import pytest

from tests.faults.procs import Launcher
from tests.sim_server.processes import LoopbackRouter

_LAUNCHER = Launcher()


def pytest_collection_modifyitems(config, items):
    if any("launcher" in getattr(item, "fixturenames", ()) for item in items):
        _LAUNCHER.warm()  # the forkserver imports torch & co. while the first tests without processes run


@pytest.fixture(scope="session")
def launcher():
    yield _LAUNCHER
    _LAUNCHER.close()


@pytest.fixture
def loopback():
    r = LoopbackRouter()
    yield r
    r.close()
