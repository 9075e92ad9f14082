"""Real `prior` processes for the system benches (`prior bench fuzz`, `prior bench soak`): start one with
its output in a log file, wait for its ready line, read its memory from /proc, stop or kill it.

    proc = Proc("sim0", ["sim-server", "--connect", ep, "--id", "sim0"], logs=Path("logs")).start(ready="READY")
    proc.wait_ready()                  # until a line of its output holds the start(ready=...) text
    proc.memory_mb()                   # (VmRSS, VmHWM) in MB, from /proc/PID/status
    proc.kill()                        # SIGKILL (as a crash); proc.stop() is SIGINT, then SIGKILL

Every child gets PR_SET_PDEATHSIG (SIGTERM when this process dies), so an aborted bench leaves none behind.
"""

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

REPO_ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def memory_mb(pid: int) -> tuple[float, float] | None:
    """(VmRSS, VmHWM) of a live process in MB (10^6 bytes), or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    values = {}
    for line in text.splitlines():
        if line.startswith(("VmRSS:", "VmHWM:")):
            key, rest = line.split(":", 1)
            values[key] = int(rest.split()[0]) * 1024 / 1e6  # kB
    if "VmRSS" not in values:
        return None  # a zombie
    return values["VmRSS"], values.get("VmHWM", values["VmRSS"])


class Proc:
    """One `python -m prior_cli ...` child (or any argv with `raw=True`), output to <logs>/<name>.log
    (incarnation n > 0 of the same name: <name>.<n>.log) and scanned for ready lines."""

    def __init__(self, name: str, args: list[str], *, logs: Path, raw: bool = False, env: dict | None = None,
                 nice: int = 0):
        self.name, self.args, self.logs, self.raw, self.nice = name, list(args), Path(logs), raw, nice
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), self.env.get("PYTHONPATH", "")) if p)
        self.proc: subprocess.Popen | None = None
        self.incarnation = -1
        self.lines: list[str] = []  # this incarnation's output
        self.peak_rss_mb = 0.0  # over every incarnation (sampled VmRSS and VmHWM)
        self.log_path: Path | None = None
        self.started_at = 0.0
        self._ready = threading.Event()
        self._ready_prefix = ""
        self._lock = threading.Lock()
        self.on_line = None  # optional callback(name, line) from the reader thread

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def argv(self) -> list[str]:
        return self.args if self.raw else [sys.executable, "-m", "prior_cli", *self.args]

    def start(self, ready: str | None = None) -> Proc:
        self.incarnation += 1
        self.logs.mkdir(parents=True, exist_ok=True)
        suffix = f".{self.incarnation}" if self.incarnation else ""
        self.log_path = self.logs / f"{self.name}{suffix}.log"
        self.lines = []
        self._ready.clear()
        self._ready_prefix = ready or ""
        nice = self.nice

        def pre() -> None:
            _die_with_parent()
            if nice:
                try:
                    os.nice(nice)
                except OSError:
                    pass

        self.proc = subprocess.Popen(self.argv(), cwd=REPO_ROOT, env=self.env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, errors="replace", preexec_fn=pre)
        self.started_at = time.monotonic()
        threading.Thread(target=self._read, args=(self.proc, self.log_path), daemon=True,
                         name=f"log-{self.name}").start()
        return self

    def _read(self, proc: subprocess.Popen, path: Path) -> None:
        with open(path, "w") as log:
            for line in proc.stdout:
                log.write(line)
                log.flush()
                if proc is self.proc:
                    self.lines.append(line)
                    if self._ready_prefix and self._ready_prefix in line:
                        self._ready.set()
                    if self.on_line is not None:
                        try:
                            self.on_line(self.name, line)
                        except Exception:  # noqa: BLE001 - a monitor's bug must not stop the log
                            pass

    def wait_ready(self, timeout_s: float = 180.0) -> float:
        """Seconds from start to the ready line; RuntimeError (with the log's tail) if it exits or times out."""
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                why = f"exited with {self.proc.returncode}" if self.proc.poll() is not None else "timed out"
                raise RuntimeError(f"{self.name} did not become ready ({why}):\n{self.tail()}")
        return time.monotonic() - self.started_at

    @property
    def ready(self) -> bool:
        """Whether this incarnation printed its ready line."""
        return self._ready.is_set()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def memory_mb(self) -> tuple[float, float] | None:
        got = memory_mb(self.proc.pid) if self.alive() else None
        if got is not None:
            self.peak_rss_mb = max(self.peak_rss_mb, *got)
        return got

    def tail(self, n: int = 40) -> str:
        return "".join(self.lines[-n:])

    def count(self, needle: str) -> int:
        return sum(needle in line for line in self.lines)

    def kill(self) -> None:
        """SIGKILL, as a crash (its peak memory read first)."""
        if self.alive():
            self.memory_mb()
            self.proc.kill()
        if self.proc is not None:
            self.proc.wait(timeout=30)

    def stop(self, timeout_s: float = 20.0, sig: int = signal.SIGINT) -> int | None:
        """A clean stop (SIGINT, then SIGKILL after timeout_s); its exit code."""
        if self.proc is None:
            return None
        if self.alive():
            self.memory_mb()
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=30)
        return self.proc.returncode
