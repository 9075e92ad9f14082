"""Process supervision and listening ports, for every PRIOR process that starts others or listens.

Children die with their supervisor:
    proc = supervised_popen(argv)          # Popen whose child gets SIGTERM when this process dies
    watch_supervisor()                     # in the child (prior_cli/main.py calls it): the fallback

`supervised_popen` sets PR_SET_PDEATHSIG (Linux, through ctypes' prctl) in the child before exec, so the
kernel sends it SIGTERM the moment its parent dies, SIGKILL included, and puts the parent's pid in
$PRIOR_SUPERVISOR_PID. `watch_supervisor` (run by the child at start) pops that variable and watches its
parent pid from a daemon thread: when the parent is gone (on a system without PDEATHSIG the first sign of
it) it sends itself SIGTERM, and SIGKILL `grace_s` later if it is still there.

Listening ports (a second `prior up` on a busy port):
    check_port_free("tcp/127.0.0.1:7447")  # raises PortInUseError naming the endpoint and, where it can, its holder
    port_in_use_from_zenoh(err)            # the same error from Zenoh's "Address already in use" ZError, else None

The holder comes from /proc/net/tcp{,6} and /proc/<pid>/fd (Linux; only processes this user may inspect),
else from `ss -ltnp` when it is installed; elsewhere the message names the endpoint only.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

ENV_SUPERVISOR = "PRIOR_SUPERVISOR_PID"
PR_SET_PDEATHSIG = 1


# ---- children die with their supervisor ------------------------------------------------------

_PRCTL = None  # libc's prctl, resolved in the parent: the child between fork and exec only calls it


def _resolve_prctl():
    global _PRCTL
    if _PRCTL is None and sys.platform.startswith("linux"):
        try:
            import ctypes

            _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
        except (OSError, AttributeError):
            _PRCTL = False
    return _PRCTL or None


def die_with_parent(parent_pid: int | None = None, sig: int = signal.SIGTERM) -> None:
    """A preexec_fn: the kernel sends `sig` to this child when its parent dies (Linux). If the parent died
    before the prctl took effect (the child was already re-parented), the child kills itself at once."""
    prctl = _PRCTL if _PRCTL is not None else _resolve_prctl()
    if prctl:
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)


def supervised_popen(argv: Sequence[str], *, env: dict[str, str] | None = None, **kwargs) -> subprocess.Popen:
    """subprocess.Popen(argv) whose child dies with this process (PDEATHSIG on Linux; the child's
    watch_supervisor() elsewhere). Spawn from the main thread: Linux's PDEATHSIG fires when the spawning
    *thread* ends."""
    parent = os.getpid()
    full_env = dict(os.environ if env is None else env)
    full_env[ENV_SUPERVISOR] = str(parent)
    if os.name == "posix":
        _resolve_prctl()
        kwargs.setdefault("preexec_fn", lambda: die_with_parent(parent))
    return subprocess.Popen(list(argv), env=full_env, **kwargs)


def watch_supervisor(grace_s: float = 5.0, poll_s: float = 0.5) -> threading.Thread | None:
    """In a child of supervised_popen: stop this process when its supervisor is gone (SIGTERM, then SIGKILL
    after grace_s). Pops $PRIOR_SUPERVISOR_PID so this process's own children do not inherit it. None when
    this process has no supervisor."""
    value = os.environ.pop(ENV_SUPERVISOR, None)
    if not value or os.name != "posix":
        return None
    try:
        parent = int(value)
    except ValueError:
        return None

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(grace_s)
        finally:
            os.kill(os.getpid(), signal.SIGKILL)

    thread = threading.Thread(target=watch, name="watch-supervisor", daemon=True)
    thread.start()
    return thread


def stop_processes(procs: Sequence[subprocess.Popen], grace_s: float = 8.0, sig: int = signal.SIGINT) -> float:
    """Send `sig` to every live process, wait up to grace_s in all, SIGKILL what is left and reap it.
    Returns the seconds it took (at most grace_s plus the reaping)."""
    t0 = time.monotonic()
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
    deadline = t0 + grace_s
    for p in procs:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            pass
    return time.monotonic() - t0


# ---- listening ports ---------------------------------------------------------------------------

class PortInUseError(OSError):
    """An endpoint this process should listen on is taken: one line naming it and, where known, its holder."""

    def __init__(self, endpoint: str, holder: str | None = None, hint: str = ""):
        self.endpoint, self.holder = endpoint, holder
        by = f" by {holder}" if holder else ""
        super().__init__(errno.EADDRINUSE, f"{endpoint} is already in use{by}{': ' + hint if hint else ''}")

    def __str__(self) -> str:
        return self.strerror


_ENDPOINT = re.compile(r"^(?:(?P<proto>[a-z0-9]+)/)?\[?(?P<host>[^\]\s]*?)\]?:(?P<port>\d+)(?:#.*)?$")


def parse_endpoint(endpoint: str) -> tuple[str, str, int]:
    """'tcp/127.0.0.1:7447' -> ('tcp', '127.0.0.1', 7447); 'tls/[::1]:7447' -> ('tls', '::1', 7447)."""
    m = _ENDPOINT.match(endpoint.strip())
    if not m:
        raise ValueError(f"not an endpoint of the form PROTO/HOST:PORT: {endpoint!r}")
    return m.group("proto") or "tcp", m.group("host"), int(m.group("port"))


def _socket_rows(table: str) -> list[list[str]]:
    """The fields of each socket of a /proc/net table (local address, remote, state, ..., inode at 9)."""
    try:
        lines = Path(table).read_text().splitlines()[1:]
    except OSError:
        return []
    return [f for f in (line.split() for line in lines) if len(f) > 9]


def _listening_inodes(port: int) -> list[int]:
    return [int(f[9]) for table in ("/proc/net/tcp", "/proc/net/tcp6") for f in _socket_rows(table)
            if f[3] == "0A" and int(f[1].rsplit(":", 1)[1], 16) == port]


def _pids_of_inodes(inodes: list[int]) -> list[int]:
    wanted = {f"socket:[{i}]" for i in inodes if i}
    pids = []
    if not wanted:
        return pids
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                if os.readlink(fd) in wanted:
                    pids.append(int(proc.name))
                    break
        except OSError:
            continue
    return pids


def _pids_from_ss(port: int) -> list[int]:
    ss = shutil.which("ss")
    if not ss:
        return []
    try:
        out = subprocess.run([ss, "-Hltnp", f"sport = :{port}"], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return sorted({int(p) for p in re.findall(r"pid=(\d+)", out)})


def _describe(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        cmd = " ".join(a.decode(errors="replace") for a in argv if a)
    except OSError:
        cmd = ""
    if len(cmd) > 100:
        cmd = cmd[:97] + "..."
    return f"pid {pid} ({cmd})" if cmd else f"pid {pid}"


def port_holders(port: int) -> list[int]:
    """The pids listening on TCP `port` that this user may see (/proc, else `ss -ltnp`); [] if unknown."""
    pids = _pids_of_inodes(_listening_inodes(port)) if os.path.isdir("/proc/net") else []
    return sorted(set(pids)) or _pids_from_ss(port)


def describe_port_holder(port: int) -> str | None:
    """'pid 123 (python -m prior_cli up ...)' for the process listening on TCP `port`, None if unknown."""
    pids = [p for p in port_holders(port) if p != os.getpid()] or port_holders(port)
    return ", ".join(_describe(p) for p in pids[:3]) or None


def check_port_free(endpoint: str, hint: str = "") -> None:
    """Raise PortInUseError if a TCP listener cannot bind `endpoint` (tcp/ or tls/HOST:PORT; port 0 and
    other protocols pass). Binds and closes at once, with SO_REUSEADDR as the servers set it, so a port in
    TIME_WAIT counts as free."""
    proto, host, port = parse_endpoint(endpoint)
    if proto not in ("tcp", "tls", "ws", "http") or port == 0:
        return
    host = host or "0.0.0.0"
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror:
        return  # a name that does not resolve here: the server reports it
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                raise PortInUseError(endpoint, describe_port_holder(port), hint) from None
            raise


def port_in_use_from_zenoh(err: BaseException, hint: str = "") -> PortInUseError | None:
    """A PortInUseError for Zenoh's "Can not create a new TCP listener bound to tcp/H:P: [...Address already
    in use...]" ZError, None for any other error."""
    text = str(err)
    if type(err).__name__ != "ZError" or "Address already in use" not in text:
        return None
    m = re.search(r"bound to ([a-z0-9]+/\[[^\]]+\]:\d+|[a-z0-9]+/[^\s:\[\]]+(?::\d+)?)", text)
    endpoint = m.group(1).rstrip(":") if m else "the listen endpoint"
    try:
        port = parse_endpoint(endpoint)[2]
    except ValueError:
        port = None
    return PortInUseError(endpoint, describe_port_holder(port) if port else None, hint)


def listening_sockets(pids: Sequence[int], udp: bool = False) -> list[tuple[int, str, int]]:
    """(pid, local address, port) of every TCP socket in LISTEN state held by `pids` (Linux /proc), and with
    udp, of every unconnected UDP socket (one that receives from anyone)."""
    tables = [("/proc/net/tcp", 4, "0A"), ("/proc/net/tcp6", 16, "0A")]
    if udp:
        tables += [("/proc/net/udp", 4, None), ("/proc/net/udp6", 16, None)]
    by_inode: dict[int, tuple[str, int]] = {}
    for table, width, state in tables:
        for f in _socket_rows(table):
            remote_port = int(f[2].rsplit(":", 1)[1], 16)
            if (state is not None and f[3] != state) or (state is None and remote_port != 0):
                continue
            hexaddr, hexport = f[1].rsplit(":", 1)
            by_inode[int(f[9])] = (_decode_addr(hexaddr, width), int(hexport, 16))
    out = []
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:["):
                inode = int(link[8:-1])
                if inode in by_inode:
                    out.append((pid, *by_inode[inode]))
    return out


def _decode_addr(hexaddr: str, width: int) -> str:
    raw = bytes.fromhex(hexaddr)
    # /proc/net/tcp prints each 32-bit word in host (little-endian) order
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4)) if sys.byteorder == "little" else raw
    return socket.inet_ntop(socket.AF_INET if width == 4 else socket.AF_INET6, raw)


def child_pids(pid: int) -> list[int]:
    """Every descendant of `pid` (Linux /proc), children first."""
    children: dict[int, list[int]] = {}
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                stat = (proc / "stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(proc.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(0), []):
            out.append(c)
            todo.append(c)
    return out
