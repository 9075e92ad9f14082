"""Children die with their supervisor (prior_common/supervision.py): PR_SET_PDEATHSIG on Linux, the child's
own watch on its parent pid elsewhere (and as the SIGKILL fallback); stop_processes is bounded by its grace;
`prior CMD` imports only CMD's module, so the sim server and router that `prior up` starts never import torch."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from prior_cli.main import COMMAND_MODULES, MODULE_OF_COMMAND
from prior_common.supervision import ENV_SUPERVISOR, stop_processes
from tests.sim_server.processes import REPO, alive

SLEEPER = "import time; time.sleep(120)"


def wait_gone(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not alive(pid)


def parent_with_child(spawn: str, child: str) -> tuple[subprocess.Popen, int]:
    """A parent process that starts `child` (python code) with `spawn`, prints its pid and sleeps."""
    code = textwrap.dedent(f"""
        import os, subprocess, sys, time
        from prior_common.supervision import supervised_popen, ENV_SUPERVISOR
        argv = [sys.executable, "-c", {child!r}]
        {spawn}
        print(p.pid, flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    line = parent.stdout.readline()
    assert line.strip().isdigit(), f"the parent did not start its child: {line!r}"
    return parent, int(line)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_supervised_child_dies_when_its_parent_is_sigkilled():
    parent, child = parent_with_child("p = supervised_popen(argv)", SLEEPER)
    try:
        assert alive(child)
        parent.kill()
        parent.wait(10)
        assert wait_gone(child, 5.0), "the child outlived its SIGKILLed parent"
    finally:
        _kill(parent.pid, child)


def test_without_pdeathsig_the_child_watches_its_parent_and_stops():
    """What a system without PR_SET_PDEATHSIG gets (and Linux too, after the grace): the child's watch."""
    child_code = ("from prior_common.supervision import watch_supervisor; watch_supervisor(grace_s=1.0, poll_s=0.1); "
                  "import signal; signal.signal(signal.SIGTERM, signal.SIG_IGN); " + SLEEPER)  # even ignoring TERM
    spawn = "p = subprocess.Popen(argv, env={**os.environ, ENV_SUPERVISOR: str(os.getpid())})  # no preexec_fn"
    parent, child = parent_with_child(spawn, child_code)
    try:
        time.sleep(1.0)  # the child is in its sleep, watching
        assert alive(child)
        parent.kill()
        parent.wait(10)
        assert wait_gone(child, 8.0), "the child outlived its parent without PDEATHSIG"
    finally:
        _kill(parent.pid, child)


def test_watch_supervisor_leaves_an_unsupervised_process_alone_and_unsets_the_variable():
    code = ("import os; from prior_common.supervision import watch_supervisor, ENV_SUPERVISOR; "
            "print(watch_supervisor() is None, ENV_SUPERVISOR in os.environ)")
    env = {k: v for k, v in os.environ.items() if k != ENV_SUPERVISOR}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["True", "False"], out.stderr


def test_stop_processes_kills_what_ignores_sigint_after_the_grace():
    ignores = subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGINT, "
                                "signal.SIG_IGN); print('ready', flush=True); time.sleep(120)"],
                               stdout=subprocess.PIPE, text=True)
    polite = subprocess.Popen([sys.executable, "-c", "import time; print('ready', flush=True); time.sleep(120)"],
                              stdout=subprocess.PIPE, text=True)
    assert ignores.stdout.readline() == polite.stdout.readline() == "ready\n"
    took = stop_processes([ignores, polite], grace_s=1.5)
    assert polite.returncode == 1 or polite.returncode == -signal.SIGINT  # KeyboardInterrupt
    assert ignores.returncode == -signal.SIGKILL
    assert 1.5 <= took < 1.5 + 10.0


def test_each_command_imports_only_its_module_and_the_sim_server_no_torch():
    for name in COMMAND_MODULES:
        sub = argparse.ArgumentParser().add_subparsers()
        module = importlib.import_module(name)
        if hasattr(module, "register"):
            module.register(sub)
        assert {c: name for c in sub.choices} == {c: m for c, m in MODULE_OF_COMMAND.items() if m == name}
    code = ("import sys; from prior_cli.main import build_parser; p = build_parser('sim-server'); "
            "p.parse_args(['sim-server', '--envs', '4']); build_parser('router'); build_parser('up'); "
            "build_parser('viewer'); print(sorted(m for m in ('torch', 'tensordict', 'rsl_rl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def _kill(*pids: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
