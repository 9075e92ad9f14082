"""Real PRIOR processes for the fault-injection tests, started in a fraction of a second.

A `prior ...` command started with `python -m prior_cli` spends 15-40 s importing numpy, mujoco, torch and
the config on a loaded 2-core machine; the kill-and-restart loops here start dozens. `Launcher` starts one
multiprocessing *forkserver* that imports those modules once; every `prior ...` command is then a fork of it
running `prior_cli.main.main(argv)`: a real, separate process (own pid, own Zenoh session, own exit code,
killable with SIGKILL), with the same code path as the installed command after the imports.

    launcher = Launcher()                         # one per test module (fixture)
    proc = launcher.start(["sim-server", "--connect", ep, "--id", "a", *TINY], tmp_path / "a.log")
    proc.wait_for("READY")                        # a line of its output
    proc.kill(); proc.exitcode                    # -9
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TINY_PRESET = str(Path(__file__).with_name("fault-tiny.yaml"))
TINY = ("--preset", TINY_PRESET)  # the smallest real system (tests/faults/fault-tiny.yaml)
PRELOAD = ["numpy", "mujoco", "zenoh", "torch", "tensordict", "prior_cli.main", "services.sim_server.cli",
           "services.sim_server.server", "services.learner.cli", "services.learner.runner",
           "services.learner.envs.remote_env", "prior_common.env", "prior_cli.train", "prior_cli.policy",
           "services.learner.serving.policy_server"]


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def run_prior(argv: list[str], log_path: str) -> None:
    """The body of a forked child: `prior <argv>` with stdout and stderr to log_path; its exit code is
    main()'s. Runs in a fork of the forkserver (its parent), which dies with the test process."""
    _die_with_parent()
    os.chdir(REPO)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
    sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a fresh interpreter: KeyboardInterrupt
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    import logging

    # timestamps on every log line of every process, to line up what each saw (sim servers configure their own)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    code = 1
    try:
        from prior_cli.main import main

        code = main(list(argv))
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except BaseException:  # noqa: BLE001 - print it into the log, exit non-zero
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(code or 0))


class Proc:
    """One forked `prior ...` process and its log."""

    def __init__(self, process: multiprocessing.Process, log_path: Path, argv: list[str]):
        self.process, self.log_path, self.argv = process, log_path, argv

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def alive(self) -> bool:
        return self.process.is_alive()

    @property
    def exitcode(self) -> int | None:
        return self.process.exitcode

    def wait_for(self, text: str, timeout_s: float = 60.0, start: int = 0) -> int:
        """Wait until `text` appears in the output after character `start`; returns its end offset."""
        deadline = time.monotonic() + timeout_s
        while True:
            out = self.output()
            i = out.find(text, start)
            if i >= 0:
                return i + len(text)
            if not self.alive():
                raise RuntimeError(f"{self.argv[0]} exited ({self.exitcode}) before {text!r}:\n{out[-4000:]}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {text!r} from {self.argv[0]} within {timeout_s} s:\n{out[-4000:]}")
            time.sleep(0.05)

    def signal(self, sig: int) -> None:
        if self.alive():
            os.kill(self.pid, sig)

    def kill(self) -> None:
        if self.alive():
            self.process.kill()
        self.process.join(10)

    def stop(self, timeout_s: float = 20.0) -> int | None:
        """SIGTERM, wait; SIGKILL if it does not exit. Returns the exit code."""
        if self.alive():
            self.process.terminate()
        self.process.join(timeout_s)
        if self.alive():
            self.kill()
        return self.exitcode

    def join(self, timeout_s: float) -> int | None:
        self.process.join(timeout_s)
        return self.exitcode


class Launcher:
    """A multiprocessing forkserver with PRIOR's heavy modules imported; `start` forks a `prior` command."""

    def __init__(self, preload: list[str] = PRELOAD):
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        self.ctx = multiprocessing.get_context("forkserver")
        self.ctx.set_forkserver_preload(list(preload))
        self.procs: list[Proc] = []

    def warm(self) -> None:
        """Start the forkserver now (it imports in the background): the first `start` waits less."""
        from multiprocessing import forkserver

        forkserver.ensure_running()

    def start(self, argv: list[str], log_path: str | Path) -> Proc:
        log_path = Path(log_path)
        p = self.ctx.Process(target=run_prior, args=(list(argv), str(log_path)), daemon=False)
        p.start()
        proc = Proc(p, log_path, list(argv))
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """SIGKILL whatever this launcher started and is still running."""
        for proc in self.procs:
            proc.kill()
