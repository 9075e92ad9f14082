"""deploy/docker/compose.yaml is a valid compose file (`docker-compose config -q`), with what the
system around it relies on: one preset variable defaulting to the default preset of every command,
a scalable sim-server, the viewer on localhost:8080, health checks on every service.

The running system is `make test-docker` (tests/deploy/docker_system.py): it needs root, a Docker
engine and minutes, so it is not part of `make test`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from prior_common.config.cli_args import DEFAULT_PRESET

COMPOSE_FILE = Path(__file__).resolve().parents[2] / "deploy" / "docker" / "compose.yaml"
COMPOSE = shutil.which("docker-compose")

needs_compose = pytest.mark.skipif(COMPOSE is None, reason="docker-compose is not installed "
                                   "(apt-get install docker-compose; `make test-docker` installs it)")


def compose(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("PRIOR_", "COMPOSE_"))}
    return subprocess.run([COMPOSE, "-f", str(COMPOSE_FILE), *args], capture_output=True, text=True,
                          timeout=120, env={**clean, **(env or {})})


def ports(svc: dict) -> list[tuple[str, int, int]]:
    """(host ip, published, target) of each port; compose v1 prints "IP:PUB:TARGET/tcp", v2 a map."""
    out = []
    for p in svc.get("ports", []):
        if isinstance(p, str):
            ip, pub, target = p.split("/")[0].rsplit(":", 2)
            out.append((ip, int(pub), int(target)))
        else:
            out.append((p.get("host_ip", ""), int(p["published"]), int(p["target"])))
    return out


@needs_compose
def test_compose_config_is_valid():
    result = compose("config", "-q")
    assert result.returncode == 0, result.stderr


@needs_compose
def test_compose_resolved_services():
    result = compose("config")
    assert result.returncode == 0, result.stderr
    services = yaml.safe_load(result.stdout)["services"]
    assert set(services) == {"router", "learner", "sim-server", "viewer", "policy-server"}
    for name, svc in services.items():
        assert svc["environment"]["PRIOR_PRESET"] == DEFAULT_PRESET, name
        assert "healthcheck" in svc and svc["healthcheck"]["test"][:3] == ["CMD", "prior-docker", "health"], name
        assert svc.get("restart"), name
        if name != "router":
            assert svc["depends_on"]["router"]["condition"] == "service_healthy", name
    sim = services["sim-server"]
    assert "container_name" not in sim and "ports" not in sim  # --scale sim-server=N
    assert sim["restart"] == "always"  # a killed sim server comes back
    assert DEFAULT_PRESET in sim["command"]
    assert ports(services["viewer"]) == [("127.0.0.1", 8080, 8080)]
    assert [p[2] for p in ports(services["policy-server"])] == [7448]
    assert any((v if isinstance(v, str) else f"{v['source']}:{v['target']}").split(":")[:2] == ["runs", "/runs"]
               for v in services["learner"]["volumes"])


@needs_compose
def test_one_preset_variable_reaches_every_service():
    result = compose("config", env={"PRIOR_PRESET": "cpu-small"})
    assert result.returncode == 0, result.stderr
    services = yaml.safe_load(result.stdout)["services"]
    assert {svc["environment"]["PRIOR_PRESET"] for svc in services.values()} == {"cpu-small"}
    assert "cpu-small" in services["sim-server"]["command"]
    assert DEFAULT_PRESET not in json.dumps(services)
