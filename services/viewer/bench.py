"""What a viewer costs the training: sim-server step throughput without a viewer, with an idle
viewer (no browser), and with a viewer that a browser watches.

    prior bench viewer [--envs 64] [--seconds 15] [--repeats 2] [--preset P] [--chromium] [--json]
    python -m services.viewer.bench [the same options] [--json FILE]

Processes, all real: a Zenoh router (in this process), `python -m services.sim_server`, this process
stepping it as fast as it answers (the learner's role, zero actions), and `python -m services.viewer`.
"A browser watches" is a headless stand-in for a remote browser by default: a websocket client that
speaks viser's protocol, registers a camera and reads every message, so the viewer subscribes to the
episode stream and renders at full rate, but no page is drawn on this machine (a real browser draws
on the user's machine). --chromium adds a phase with a local headless Chromium (its software WebGL
then competes with the sim server for this machine's CPU: a worst case, not the deployment).

Phases alternate (none, idle, watched, none, ...) so drift in the machine's load shows up; the
report gives steps/s per phase and the watched/none ratio. `run_bench(...)` returns the numbers;
`prior bench viewer` prints them as one JSON object on stdout (progress lines on stderr, none with
--json).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _chromium_path() -> str:
    return os.environ.get("PRIOR_CHROMIUM") or shutil.which("chromium") or "chromium"


def _wait_for_viewer(proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until the viewer prints its URL (it serves from then on); then keep draining its output."""
    deadline = time.monotonic() + timeout_s
    for line in proc.stdout:
        if line.startswith("[viewer] http") or time.monotonic() > deadline:
            break
    if proc.poll() is not None:
        raise RuntimeError(f"the viewer exited with {proc.returncode}")
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()


def _wait_for_server(proc: subprocess.Popen, session, server_id: str, timeout_s: float = 60.0) -> None:
    """Until the sim server printed READY and its liveliness token reached this session (then its
    queryables have too: it declares them first); then keep draining its output."""
    from prior_common.protocol import keys

    output = []
    for line in proc.stdout:
        output.append(line)
        if line.startswith("READY"):
            break
    else:
        raise RuntimeError(f"the sim server exited with {proc.wait()}:\n{''.join(output[-30:])}")
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
    deadline = time.monotonic() + timeout_s
    while not any(r.ok is not None for r in session.liveliness().get(keys.sim_liveliness(server_id), timeout=2.0)):
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError(f"the sim server {server_id} did not become live")
        time.sleep(0.1)


def _json_safe(x: Any) -> Any:
    """NaN and inf as null (JSON has neither)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


class _Driver:
    """Resets the sim server once, then steps it back to back (zero actions)."""

    def __init__(self, session, server_id: str):
        from prior_common.protocol import keys
        from prior_common.protocol.codec import Limits, pack, unpack
        from prior_common.protocol.messages import InfoReply, ResetRequest

        self.session, self.server_id = session, server_id
        self._keys, self._pack, self._unpack = keys, pack, unpack
        self._limits = Limits(max_message_bytes=1 << 30, max_array_bytes=1 << 30)
        info = InfoReply.from_wire(self._get(keys.sim_info(server_id), None))
        self.num_envs = info.num_envs
        self._get(keys.sim_reset(server_id), pack(ResetRequest().to_wire()))
        self.counter = 0

    def _get(self, key: str, payload: bytes | None) -> dict:
        replies = list(self.session.get(key, payload=payload, timeout=30.0))
        if not replies or replies[0].ok is None:
            raise RuntimeError(f"no reply from {key}")
        return self._unpack(replies[0].ok.payload.to_bytes(), limits=self._limits)

    def run(self, seconds: float) -> float:
        from prior_common.protocol.messages import StepRequest

        actions = np.zeros((self.num_envs, 12), np.float32)
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            request = self._pack(StepRequest(self.counter, actions).to_wire())
            reply = self._get(self._keys.sim_step(self.server_id), request)
            if reply.get("type") == "error":
                raise RuntimeError(str(reply))
            self.counter += 1
            n += 1
        return n * self.num_envs / (time.perf_counter() - t0)


class RemoteBrowserStub:
    """A websocket client of the viser page: sends one camera pose (so the viewer counts it as a
    connected client and renders for it) and reads every message. Runs in its own thread."""

    def __init__(self, port: int):
        self.port = port
        self.messages = 0
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)

    def start(self) -> RemoteBrowserStub:
        self._thread.start()
        return self

    async def _main(self) -> None:
        import viser
        import websockets
        from viser._messages import ViewerCameraMessage

        camera = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(-3.0, 0.0, 1.5), fov=1.0, near=0.01,
                                     far=1000.0, image_height=800, image_width=1280, look_at=(0.0, 0.0, 0.6),
                                     up_direction=(0.0, 0.0, 1.0))
        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=None) as ws:
            import msgspec

            await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            while not self._stop.is_set():
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=0.2)
                except asyncio.TimeoutError:
                    continue
                self.messages += 1
                self.bytes += len(data)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def run_bench(envs: int = 64, seconds: float = 15.0, repeats: int = 2, preset: str = "cpu-small", threads: int = 1,
              chromium: bool = False, max_fps: float = 30.0, verbose: bool = True) -> dict[str, Any]:
    from prior_common.protocol.session import open_session
    from services.viewer.cli import spawn_viewer

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_session("router", listen=endpoint)
    session = open_session("client", connect=endpoint)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    server = subprocess.Popen([sys.executable, "-m", "services.sim_server", "--connect", endpoint, "--id", "bench",
                               "--envs", str(envs), "--threads", str(threads), "--preset", preset],
                              cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    viewer = None
    results: dict[str, list[float]] = {"none": [], "idle": [], "watched": []}
    if chromium:
        results["chromium"] = []
    extra: dict[str, Any] = {}
    try:
        _wait_for_server(server, session, "bench")
        driver = _Driver(session, "bench")
        driver.run(2.0)  # warm up
        port = _free_port()

        def log(msg: str) -> None:
            if verbose:
                print(msg, file=sys.stderr, flush=True)

        for r in range(repeats):
            results["none"].append(driver.run(seconds))
            log(f"[bench] {r}: no viewer        {results['none'][-1]:10.0f} env steps/s")
            viewer = spawn_viewer(endpoint, port, host="127.0.0.1", extra=["--max-fps", str(max_fps)],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            _wait_for_viewer(viewer)
            time.sleep(2.0)  # its first info query and subscriptions settle
            cpu0 = _cpu_seconds(viewer.pid)
            results["idle"].append(driver.run(seconds))
            extra.setdefault("viewer_cpu_idle", []).append((_cpu_seconds(viewer.pid) - cpu0) / seconds)
            log(f"[bench] {r}: idle viewer      {results['idle'][-1]:10.0f} env steps/s")
            # the browser stand-in in its own process (in this one it would take the driver's GIL)
            stub = subprocess.Popen([sys.executable, "-m", "services.viewer.bench", "--stub-client", str(port),
                                     "--seconds", str(seconds + 3.0)], cwd=REPO_ROOT, env=env,
                                    stdout=subprocess.PIPE, text=True)
            time.sleep(3.0)
            cpu0 = _cpu_seconds(viewer.pid)
            results["watched"].append(driver.run(seconds))
            extra.setdefault("viewer_cpu_watched", []).append((_cpu_seconds(viewer.pid) - cpu0) / seconds)
            out, _ = stub.communicate(timeout=30)
            try:
                got = json.loads(out.strip().splitlines()[-1])
                extra.setdefault("ws_kbytes_per_s", []).append(got["bytes"] / (seconds + 3.0) / 1024)
            except (ValueError, IndexError, KeyError):
                extra.setdefault("ws_kbytes_per_s", []).append(float("nan"))
            log(f"[bench] {r}: watched viewer   {results['watched'][-1]:10.0f} env steps/s "
                f"(viewer CPU {extra['viewer_cpu_watched'][-1] * 100:.0f} %, "
                f"{extra['ws_kbytes_per_s'][-1]:.0f} kB/s to the browser)")
            if chromium:
                from playwright.sync_api import sync_playwright

                with sync_playwright() as p:
                    browser = p.chromium.launch(executable_path=_chromium_path(), args=[
                        "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    page.goto(f"http://127.0.0.1:{port}/")
                    time.sleep(5.0)
                    results["chromium"].append(driver.run(seconds))
                    browser.close()
                log(f"[bench] {r}: local chromium   {results['chromium'][-1]:10.0f} env steps/s")
            viewer.terminate()
            viewer.wait(timeout=20)
            viewer = None
    finally:
        if viewer is not None:
            viewer.kill()
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
        session.close()
        router.close()
    summary = {k: float(np.mean(v)) for k, v in results.items() if v}
    summary["watched_over_none"] = summary["watched"] / summary["none"]
    summary["idle_over_none"] = summary["idle"] / summary["none"]
    return _json_safe({"envs": envs, "seconds_per_phase": seconds, "repeats": repeats, "preset": preset,
                       "max_fps": max_fps, "steps_per_s": results, "mean": summary,
                       **{k: float(np.nanmean(v)) if np.isfinite(v).any() else math.nan for k, v in extra.items()}})


def add_bench_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--envs", type=int, default=64, help="envs of the sim server (default 64)")
    p.add_argument("--threads", type=int, default=1, help="MuJoCo threads of the sim server (default 1)")
    p.add_argument("--seconds", type=float, default=15.0, help="stepping time per phase (default 15)")
    p.add_argument("--repeats", type=int, default=2, help="rounds of the phases (default 2)")
    p.add_argument("--preset", default="cpu-small", help="preset of the sim server (default cpu-small)")
    p.add_argument("--chromium", action="store_true", help="also measure with a local headless Chromium")
    p.add_argument("--max-fps", type=float, default=30.0, help="the viewer's scene rate (default 30)")


def register_bench(bench_subparsers) -> None:
    """`prior bench viewer ...` (prior_cli/bench.py calls this)."""
    p = bench_subparsers.add_parser("viewer", help="sim-server steps/s without a viewer, with an idle one and a "
                                                   "watched one (what a viewer costs the training)")
    add_bench_arguments(p)
    p.add_argument("--json", action="store_true", help="print the JSON object only (no progress lines)")
    p.set_defaults(func=cmd_bench_viewer)


def _run_from_args(args: argparse.Namespace, verbose: bool) -> dict[str, Any]:
    return run_bench(args.envs, args.seconds, args.repeats, args.preset, args.threads, args.chromium, args.max_fps,
                     verbose=verbose)


def _summary_line(result: dict[str, Any]) -> str:
    m = result["mean"]
    return (f"[bench] none {m['none']:.0f}, idle {m['idle']:.0f} ({(m['idle_over_none'] - 1) * 100:+.1f} %), "
            f"watched {m['watched']:.0f} ({(m['watched_over_none'] - 1) * 100:+.1f} %) env steps/s")


def cmd_bench_viewer(args: argparse.Namespace) -> int:
    result = _run_from_args(args, verbose=not args.json)
    if not args.json:
        print(_summary_line(result), file=sys.stderr, flush=True)
    print(json.dumps(result), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.viewer.bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bench_arguments(p)
    p.add_argument("--json", default=None, metavar="FILE", help="also write the result here")
    p.add_argument("--stub-client", type=int, default=None, metavar="PORT", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.stub_client is not None:  # the remote-browser stand-in process of a bench run
        os.nice(19)  # it stands for a browser on another machine: keep it off the training's CPU
        stub = RemoteBrowserStub(args.stub_client).start()
        time.sleep(args.seconds)
        stub.stop()
        print(json.dumps({"messages": stub.messages, "bytes": stub.bytes}), flush=True)
        return 0
    result = _run_from_args(args, verbose=True)
    print(_summary_line(result), file=sys.stderr, flush=True)
    print(json.dumps(result), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
