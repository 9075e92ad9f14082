"""`prior bench policy`: the policy API under K concurrent clients, as one JSON object.

A policy server runs in its own process (`prior policy-server --mode router`, torch or `--onnx`);
K clients, each its own Zenoh session on loopback, run in a few client processes (threads inside),
and call `prior/policy/act` back to back for S seconds with the served policy's observation shapes
(depth included for a depth policy, as uint16 mm, a new camera frame every 30 Hz of simulated time).

Reported: p50_ms / p99_ms (round trip seen by the clients), queries_per_s, robots_per_s, batch_mean
(calls per forward pass, from the server), and `profile`: where a call's time goes, per call, in ms —
client encode/decode (serialisation on the client), server decode (unpack + checks), queue wait (the
batching window and the hand-over from Zenoh's thread to the batching worker),
forward (the batch's forward pass divided over its calls, and per batch), reply (encode + send),
and Zenoh (round trip minus everything the two ends measured: transport, scheduling, queueing).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def start_server(endpoint: str, checkpoint: str | None = None, onnx: str | None = None, window_ms: float = 1.0,
                 threads: int = 1, extra: tuple[str, ...] = (), timeout_s: float = 120.0) -> subprocess.Popen:
    """`prior policy-server` as a router on `endpoint` in a subprocess; returns once it is READY."""
    cmd = [sys.executable, "-m", "prior_cli.main", "policy-server", "--mode", "router", "--listen", endpoint,
           "--window-ms", str(window_ms), "--threads", str(threads), *extra]
    cmd += ["--onnx", onnx] if onnx else (["--checkpoint", checkpoint] if checkpoint else [])
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if "READY" in line:
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + timeout_s
    while not ready.wait(0.1):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError("the policy server did not start:\n" + "".join(lines[-30:]))
    proc.output = lines  # type: ignore[attr-defined]
    return proc


def make_observations(spec: dict, robots: int, steps: int, depth_range=(0.0, 3.0), seed: int = 0) -> list[dict]:
    """`steps` frames of `robots` robots with the policy's shapes: plausible proprio, an advancing phase,
    depth as uint16 mm that changes every 30 Hz camera frame (so about 3 frames in 5 are repeats)."""
    rng = np.random.default_rng(seed)
    frames = []
    depth = None
    for t in range(steps):
        obs = {"proprio": (0.3 * rng.standard_normal((robots, 45))).astype(np.float32),
               "phase": np.full((robots, 1), (t * 0.02 / 0.8) % 1.0, np.float32)}
        if "depth" in spec:
            if depth is None or int(t * 0.02 * 30) != int((t - 1) * 0.02 * 30):
                near, far = depth_range
                d = near + (far - near) * rng.random((robots, *spec["depth"]["shape"]))
                depth = np.rint(d * 1000).astype(np.uint16)
            obs["depth"] = depth
        frames.append(obs)
    return frames


def _client_process(endpoint: str, count: int, first_id: int, robots: int, start_at: float, seconds: float,
                    results) -> None:
    """`count` clients, each its own session and thread, calling back to back from start_at for seconds."""
    from prior_common.client import ActReply, ActRequest, PolicyClient
    from prior_common.protocol import keys
    from prior_common.protocol.codec import pack, unpack

    clients = [PolicyClient(connect=endpoint, client_id=f"bench-{first_id + i}", timeout_s=10.0, reconnect_s=0)
               for i in range(count)]
    info = clients[0].info()
    frames = make_observations(info["observation_spec"], robots, 250, tuple(info["depth_range_m"]), seed=first_id)
    out = [None] * count

    def loop(k: int) -> None:
        c = clients[k]
        lat, server_ms, client_s, batch = [], [], 0.0, []
        t = 0
        c.act(frames[0], reset=np.ones(robots, bool))  # warm-up, a new state
        while time.time() < start_at:
            time.sleep(0.001)
        end = time.perf_counter() + seconds
        while True:
            t0 = time.perf_counter()
            if t0 >= end:
                break
            request = ActRequest(c.client_id, frames[t % len(frames)], None, c.seq)
            payload = pack(request.to_wire())
            t1 = time.perf_counter()
            reply = next(iter(c.session.get(keys.POLICY_ACT, payload=payload, timeout=10.0)))
            t2 = time.perf_counter()
            r = ActReply.from_wire(unpack((reply.ok or reply.err).payload.to_bytes()))
            t3 = time.perf_counter()
            c.seq += 1
            t += 1
            lat.append(t3 - t0)
            server_ms.append(r.server_ms)
            batch.append(r.batch)
            client_s += (t1 - t0) + (t3 - t2)
        out[k] = {"latency_s": lat, "server_ms": server_ms, "client_s": client_s, "batch": batch}

    threads = [threading.Thread(target=loop, args=(k,)) for k in range(count)]
    for th in threads:
        th.start()
    while time.time() < start_at:
        time.sleep(0.001)
    cpu0 = time.process_time()
    for th in threads:
        th.join()
    if out:
        out[0]["process_cpu_s"] = time.process_time() - cpu0
    for c in clients:
        try:
            c.release()
        except Exception:  # noqa: BLE001
            pass
        c.close()
    results.put(out)


def run_policy_bench(clients: int = 1, seconds: float = 5.0, checkpoint: str | None = None, onnx: str | None = None,
                     robots: int = 1, window_ms: float = 1.0, processes: int | None = None, threads: int = 1,
                     endpoint: str | None = None) -> dict:
    from prior_common.client import PolicyClient

    endpoint = endpoint or free_endpoint()
    server = start_server(endpoint, checkpoint, onnx, window_ms, threads,
                          extra=("--max-clients", str(max(256, clients))))
    try:
        probe = PolicyClient(connect=endpoint, client_id="bench-probe", reconnect_s=5)
        info = probe.info()
        before = info["stats"]
        processes = processes or max(1, min(clients, 4, os.cpu_count() or 1))
        ctx = mp.get_context("spawn")
        results = ctx.Queue()
        share = [clients // processes + (1 if i < clients % processes else 0) for i in range(processes)]
        start_at = time.time() + 3.0 + 0.05 * clients  # every session opened and warm
        procs, first = [], 0
        for count in share:
            if count:
                p = ctx.Process(target=_client_process, args=(endpoint, count, first, robots, start_at, seconds,
                                                              results), daemon=True)
                p.start()
                procs.append(p)
                first += count
        while time.time() < start_at:
            time.sleep(0.005)
        cpu0 = _cpu_seconds(server.pid)
        outs = [x for _ in procs for x in results.get(timeout=seconds + 120)]
        server_cpu = _cpu_seconds(server.pid) - cpu0
        for p in procs:
            p.join(10)
        after = probe.info()["stats"]
        probe.close()
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
    lat = np.concatenate([o["latency_s"] for o in outs]) * 1e3
    server_ms = np.concatenate([o["server_ms"] for o in outs])
    queries = int(lat.size)
    d = {k: after[k] - before[k] for k in ("queries", "batches", "robots")}
    per_query = lambda key: (after[key] * after["queries"] - before[key] * before["queries"]) / max(d["queries"], 1)
    per_batch = (after["forward_ms_per_batch"] * after["batches"] - before["forward_ms_per_batch"] * before["batches"]
                 ) / max(d["batches"], 1)
    client_ms = 1e3 * sum(o["client_s"] for o in outs) / max(queries, 1)
    p50 = float(np.percentile(lat, 50)) if queries else float("nan")
    profile = {"client_serialisation_ms": client_ms, "server_decode_ms": per_query("decode_ms_per_query"),
               "queue_wait_ms": per_query("wait_ms_per_query"), "forward_ms": per_query("forward_ms_per_query"),
               "forward_ms_per_batch": per_batch, "reply_ms": per_query("reply_ms_per_query"),
               "server_ms_mean": float(server_ms.mean()) if queries else 0.0,
               "zenoh_and_scheduling_ms": float(lat.mean() - server_ms.mean() - client_ms) if queries else 0.0,
               "round_trip_ms_mean": float(lat.mean()) if queries else 0.0,
               "server_cpu_ms_per_query": 1e3 * server_cpu / max(queries, 1),
               "server_cpu_share": server_cpu / seconds,
               "client_cpu_ms_per_query": 1e3 * sum(o.get("process_cpu_s", 0.0) for o in outs) / max(queries, 1)}
    return {"clients": clients, "robots_per_client": robots, "seconds": seconds, "backend": info["backend"],
            "checkpoint": info["checkpoint"], "iteration": info["iteration"],
            "symmetric_inference": info["symmetric_inference"], "window_ms": window_ms,
            "client_processes": len(procs), "p50_ms": p50, "p99_ms": float(np.percentile(lat, 99)) if queries else 0.0,
            "queries_per_s": queries / seconds, "robots_per_s": queries * robots / seconds,
            "batch_mean": d["queries"] / max(d["batches"], 1), "queries": queries, "errors": after["errors"],
            "profile": profile, "cpu": _cpu(), "load_avg_1m": os.getloadavg()[0]}


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (Linux /proc), s."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x{os.cpu_count()}"
    except OSError:
        pass
    return f"{os.cpu_count()} CPUs"


def main_json(**kwargs) -> str:
    return json.dumps(run_policy_bench(**kwargs))
