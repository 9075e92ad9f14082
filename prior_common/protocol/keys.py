"""Zenoh key expressions of PRIOR (see PROTOCOL.md)."""

from __future__ import annotations

import re

PREFIX = "prior"
SIM_LIVELINESS_ALL = f"{PREFIX}/sim/*"  # liveliness tokens of every sim server
SIM_SELECT_ALL = f"{PREFIX}/sim/*/select"  # every server's select key (the learner follows them)
EPISODES_ALL = f"{PREFIX}/episodes/*"
LEARNER_STATUS = f"{PREFIX}/learner/status"
LEARNER_ESTIMATES_ALL = f"{PREFIX}/learner/estimates/*"
POLICY_ACT = f"{PREFIX}/policy/act"
POLICY_INFO = f"{PREFIX}/policy/info"

_SERVER_ID = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_server_id(server_id: str) -> str:
    """A server id is one key chunk: 1-64 of [A-Za-z0-9_.-] (no '/', '*', '$', '?', '#')."""
    if not isinstance(server_id, str) or not _SERVER_ID.match(server_id):
        raise ValueError(f"invalid server id {server_id!r}: use 1-64 characters of [A-Za-z0-9_.-]")
    return server_id


def sim_liveliness(server_id: str) -> str:
    return f"{PREFIX}/sim/{check_server_id(server_id)}"


def sim_info(server_id: str) -> str:
    return f"{sim_liveliness(server_id)}/info"


def sim_reset(server_id: str) -> str:
    return f"{sim_liveliness(server_id)}/reset"


def sim_step(server_id: str) -> str:
    return f"{sim_liveliness(server_id)}/step"


def sim_select(server_id: str) -> str:
    """Where a viewer asks the server which env's depth and height scan to stream (a put)."""
    return f"{sim_liveliness(server_id)}/select"


def episodes(server_id: str) -> str:
    return f"{PREFIX}/episodes/{check_server_id(server_id)}"


def learner_estimates(server_id: str) -> str:
    return f"{PREFIX}/learner/estimates/{check_server_id(server_id)}"


def server_id_from_select_key(key: str) -> str | None:
    """'prior/sim/<id>/select' -> '<id>'; None for any other key."""
    parts = str(key).split("/")
    if len(parts) == 4 and parts[3] == "select":
        return server_id_from_key("/".join(parts[:3]))
    return None


def server_id_from_key(key: str) -> str | None:
    """'prior/sim/<id>' (a liveliness key) -> '<id>'; None for any other key."""
    parts = str(key).split("/")
    if len(parts) == 3 and parts[0] == PREFIX and parts[1] == "sim" and _SERVER_ID.match(parts[2]):
        return parts[2]
    return None
