"""Helpers for the security tests: a throwaway secure config folder (deploy/docker/zenoh/make-secure.sh: a CA,
certificates, users.txt and the role configs, in a tmp dir; nothing is ever committed), sessions on loopback."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh

from tests.sim_server.processes import REPO

MAKE_SECURE = REPO / "deploy" / "docker" / "zenoh" / "make-secure.sh"
ROLES = ("learner", "sim", "viewer", "policy", "robot")


def make_secure(out: Path) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("make-secure.sh needs the openssl command")
    subprocess.run(["bash", str(MAKE_SECURE), str(out)], check=True, capture_output=True, text=True, timeout=120)
    return out


def client_config(path: Path | None, endpoint: str, settings: dict | None = None, timeout_s: float = 2.0) -> zenoh.Config:
    """A client Config to `endpoint`: from a role file (None: from nothing) with `settings` ("a/b/c" -> value)
    on top; how the tests build a client without credentials or certificate."""
    config = zenoh.Config.from_file(str(path)) if path else zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("connect/timeout_ms", str(int(timeout_s * 1000)))
    for key, value in (settings or {}).items():
        config.insert_json5(key, json.dumps(value))
    return config


def passwords(folder: Path) -> dict[str, str]:
    return dict(line.split(":", 1) for line in (folder / "users.txt").read_text().split())


def refused(config: zenoh.Config) -> bool:
    """Whether the router refuses this client (zenoh.open fails)."""
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        return True
    session.close()
    return False
