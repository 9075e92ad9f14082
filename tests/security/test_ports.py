"""A taken port is one line naming the endpoint and the process that holds it, never a traceback: for
`prior router`, `prior up` (its router and its viewer port, checked before anything starts), `prior learner`
with its embedded router, `prior policy-server --mode router` and `prior viewer` (which viser would otherwise
quietly move to the next port)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest
import zenoh

from prior_common.protocol.session import open_session
from prior_common.supervision import (PortInUseError, check_port_free, listening_sockets, parse_endpoint,
                                      port_in_use_from_zenoh)
from tests.sim_server.processes import REPO, free_endpoint

PRIOR = [sys.executable, "-m", "prior_cli"]


def listener(host: str = "127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    s.bind((host, 0))
    s.listen()
    return s


def finish(procs: dict[str, subprocess.Popen], timeout_s: float) -> dict[str, subprocess.CompletedProcess]:
    out = {}
    for name, p in procs.items():
        try:
            stdout, stderr = p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            stdout, stderr = p.communicate()
        out[name] = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    return out


def one_line_error(proc: subprocess.CompletedProcess, endpoint: str, holder_pid: int) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], err[-3000:])
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert f"{endpoint} is already in use by pid {holder_pid}" in err, err
    return err


def test_parse_endpoint_and_check_port_free():
    assert parse_endpoint("tcp/127.0.0.1:7447") == ("tcp", "127.0.0.1", 7447)
    assert parse_endpoint("tls/[::1]:7448") == ("tls", "::1", 7448)
    with listener() as s:
        port = s.getsockname()[1]
        with pytest.raises(PortInUseError) as err:
            check_port_free(f"tcp/127.0.0.1:{port}", hint="pick another")
        assert str(err.value).startswith(f"tcp/127.0.0.1:{port} is already in use by pid {os.getpid()} (")
        assert str(err.value).endswith(": pick another")
        assert (os.getpid(), "127.0.0.1", port) in listening_sockets([os.getpid()])
    check_port_free(f"tcp/127.0.0.1:{port}")  # closed: free again
    check_port_free("tcp/127.0.0.1:0")


def test_zenohs_address_in_use_error_becomes_the_one_line():
    with listener() as s:
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(zenoh.ZError) as raised:
            open_session("router", listen=endpoint)
        err = port_in_use_from_zenoh(raised.value)
        assert err is not None and err.endpoint == endpoint and f"pid {os.getpid()}" in str(err)
    assert port_in_use_from_zenoh(ValueError("Address already in use")) is None


def test_a_second_router_or_up_or_viewer_on_a_taken_port_is_one_line_naming_the_holder(tmp_path):
    endpoint = free_endpoint()
    first = subprocess.Popen([*PRIOR, "router", "--listen", endpoint], cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines = []
        for line in first.stdout:  # its log line, then READY
            lines.append(line)
            if line.startswith("READY"):
                break
        assert lines and lines[-1].startswith("READY"), f"the first router did not start: {lines}"
        runs = {
            "router": [*PRIOR, "router", "--listen", endpoint],
            "up": [*PRIOR, "up", "--workers", "1", "--envs", "4", "--no-viewer", "--listen", endpoint,
                   "--out", str(tmp_path / "up")],
        }
        with listener() as web:
            busy_web = web.getsockname()[1]
            runs["up-viewer"] = [*PRIOR, "up", "--workers", "1", "--listen", free_endpoint(), "--viewer-port",
                                 str(busy_web), "--out", str(tmp_path / "up2")]
            runs["viewer"] = [*PRIOR, "viewer", "--connect", endpoint, "--port", str(busy_web), "--nice", "0"]
            procs = {k: subprocess.Popen(v, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for k, v in runs.items()}
            done = finish(procs, 240)
        one_line_error(done["router"], endpoint, first.pid)
        one_line_error(done["up"], endpoint, first.pid)
        one_line_error(done["up-viewer"], f"tcp/127.0.0.1:{busy_web}", os.getpid())
        one_line_error(done["viewer"], f"tcp/127.0.0.1:{busy_web}", os.getpid())
        assert "--listen" in done["up"].stderr and "--viewer-port" in done["up-viewer"].stderr
        assert "[up]" not in done["up"].stdout  # nothing was started
    finally:
        first.terminate()
        first.wait(timeout=20)


@pytest.mark.slow  # two torch processes: ~30 s on the loaded 2-core machine
def test_the_learners_embedded_router_and_the_policy_router_on_a_taken_port(tmp_path):
    with listener() as s:
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        runs = {"learner": [*PRIOR, "learner", "--listen", endpoint, "--out", str(tmp_path / "run")],
                "policy": [*PRIOR, "policy-server", "--mode", "router", "--listen", endpoint]}
        procs = {k: subprocess.Popen(v, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for k, v in runs.items()}
        done = finish(procs, 300)
    for k in runs:
        one_line_error(done[k], endpoint, os.getpid())
