"""Helpers for tests on real Zenoh over loopback: free endpoints, sim servers as real
subprocesses (`python -m services.sim_server`), and a small protocol client."""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import Limits, pack, unpack
from prior_common.protocol.messages import InfoReply, ResetReply, ResetRequest, StepReply, StepRequest

REPO = Path(__file__).resolve().parents[2]
BIG = Limits(max_message_bytes=1 << 30, max_array_bytes=1 << 30)
# Small and fast: 4 envs, one thread, the cpu-small preset (depth on: the wire carries it).
SERVER_ARGS = ("--preset", "cpu-small", "--envs", "4", "--threads", "1")


def die_with_parent() -> None:
    """In the child before exec: SIGTERM it when the test process dies (Linux), so an aborted
    test run leaves no sim server behind."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class ServerProcess:
    """`python -m services.sim_server` in a subprocess; waits for its READY line."""

    def __init__(self, endpoint: str, server_id: str, *extra: str, wait: bool = True):
        self.server_id = server_id
        cmd = [sys.executable, "-m", "services.sim_server", "--connect", endpoint, "--id", server_id,
               *SERVER_ARGS, *extra]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, preexec_fn=die_with_parent)
        self.output: list[str] = []
        self._ready = threading.Event()
        # one reader thread: it watches for READY and keeps draining, so the pipe never fills
        threading.Thread(target=self._read_output, daemon=True).start()
        if wait:
            self.wait_ready()

    def _read_output(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            if line.startswith("READY"):
                self._ready.set()

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"sim server {self.server_id} did not start:\n{''.join(self.output)}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout_s)


def start_servers(endpoint: str, server_ids: list[str], *extra: str) -> list[ServerProcess]:
    """Start several servers at once (they build their envs in parallel), then wait for all."""
    servers = [ServerProcess(endpoint, sid, *extra, wait=False) for sid in server_ids]
    try:
        for s in servers:
            s.wait_ready()
    except Exception:
        for s in servers:
            s.kill()
        raise
    return servers


def serving(router: LoopbackRouter, server_id: str, *extra: str):
    """A sim server the router sees live, for a fixture to `yield from`; killed afterwards."""
    proc = ServerProcess(router.endpoint, server_id, *extra)
    try:
        assert wait_until(lambda: server_id in live_ids(router.session)), f"{server_id} not live"
        yield proc
    finally:
        proc.kill()


def wait_until(predicate, timeout_s: float = 10.0, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def live_ids(session: zenoh.Session) -> set[str]:
    return {keys.server_id_from_key(str(r.ok.key_expr)) for r in session.liveliness().get(keys.SIM_LIVELINESS_ALL)
            if r.ok is not None}


class SimClient:
    """Speaks the protocol to one server; `raw` returns ("ok" | "err", decoded map)."""

    def __init__(self, session: zenoh.Session, server_id: str):
        self.session, self.server_id = session, server_id
        self.info_reply: InfoReply | None = None
        self.counter = 0
        self.was_reset = False

    def raw(self, kind: str, payload: bytes | None, timeout_s: float = 20.0) -> tuple[str, dict]:
        key = {"info": keys.sim_info, "reset": keys.sim_reset, "step": keys.sim_step}[kind](self.server_id)
        replies = list(self.session.get(key, payload=payload, timeout=timeout_s))
        assert len(replies) == 1, f"expected one reply, got {len(replies)}"
        r = replies[0]
        if r.ok is not None:
            return "ok", unpack(r.ok.payload.to_bytes(), limits=BIG)
        return "err", unpack(r.err.payload.to_bytes())

    def info(self) -> InfoReply:
        status, m = self.raw("info", None)
        assert status == "ok", m
        self.info_reply = InfoReply.from_wire(m)
        return self.info_reply

    def reset(self) -> ResetReply:
        info = self.info_reply or self.info()
        status, m = self.raw("reset", pack(ResetRequest().to_wire()))
        assert status == "ok", m
        self.counter, self.was_reset = 0, True
        return ResetReply.from_wire(m, spec=info.observation_spec, num_envs=info.num_envs, depth=info.depth,
                                    limits=BIG)

    def step(self, actions: np.ndarray | None = None) -> StepReply:
        info = self.info_reply or self.info()
        if not self.was_reset:
            self.reset()
        if actions is None:
            actions = np.zeros((info.num_envs, 12), np.float32)
        status, m = self.raw("step", pack(StepRequest(self.counter, actions).to_wire()))
        assert status == "ok", m
        reply = StepReply.from_wire(m, spec=info.observation_spec, num_envs=info.num_envs, depth=info.depth,
                                    limits=BIG)
        assert reply.step == self.counter
        self.counter += 1
        return reply


class LoopbackRouter:
    """A Zenoh router session in the test process on a free loopback port."""

    def __init__(self):
        from prior_common.protocol.session import open_session

        self.endpoint = free_endpoint()
        self.session = open_session("router", listen=self.endpoint)

    def close(self) -> None:
        self.session.close()


def alive(pid: int) -> bool:
    """The process exists and is not a zombie (Linux /proc)."""
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
