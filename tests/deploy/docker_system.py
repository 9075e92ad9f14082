"""`make test-docker`: the compose system for real, checked from the host; prints one JSON line.

    nice -n 19 .venv/bin/python tests/deploy/docker_system.py [--iterations K] [--envs N] [--remove-images]

1. the tools (Debian's docker.io, docker-compose, mmdebstrap, chromium) are installed where missing, and
   a Docker engine is started if none runs (`dockerd --iptables=false --ip-masq=false --bridge=none
   --storage-driver=vfs`, niced); only an engine this script started is stopped at the end;
2. deploy/docker/build-offline.sh builds the images (no registry needed);
3. `docker-compose -p prior-test up -d --scale sim-server=3` with PRIOR_ITERATIONS=K and N envs per server;
4. from the host: the learner's status (prior/learner/status through the published router port) reports
   three servers; the viewer answers on 8080 and a headless Chromium screenshot of it is not blank;
   PolicyClient gets a 12-D action from the policy server's port; one sim-server container killed with
   `docker kill` is dropped while training goes on, and rejoins when `docker-compose up` restarts it (Docker
   keeps a `docker kill`ed container stopped, whatever its restart policy); one whose process dies by
   itself (kill -9 from the host) is brought back by the restart policy and rejoins;
   the learner completes K iterations and exits 0; every service with a health check reported healthy;
5. `docker-compose down -v` leaves no container, network or volume of the project behind.

Not part of `make test`: it needs root, an engine and minutes (most of them building on vfs).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCKER_DIR = ROOT / "deploy" / "docker"
COMPOSE_FILE = DOCKER_DIR / "compose.yaml"
PROJECT = "prior-test"
SCREENSHOT_TOOL = ROOT.parent / "shared" / "tools" / "screenshot"
TOOLS = {"dockerd": "docker.io", "docker-compose": "docker-compose", "mmdebstrap": "mmdebstrap", "chromium": "chromium"}

sys.path.insert(0, str(ROOT))


def log(msg: str) -> None:
    print(f"[test-docker {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def run(cmd: list[str], *, check: bool = True, timeout: float = 600, env: dict | None = None,
        capture: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=capture, text=True, timeout=timeout, env=env, cwd=ROOT)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {r.returncode}: {(r.stderr or '')[-2000:]}")
    return r


# ---- tools and engine ---------------------------------------------------------------------------

def install_tools() -> list[str]:
    missing = [pkg for tool, pkg in TOOLS.items() if shutil.which(tool) is None]
    if missing:
        if os.geteuid() != 0:
            raise SystemExit(f"test-docker: {', '.join(missing)} missing and not root to install them")
        log(f"apt-get install {' '.join(missing)}")
        run(["apt-get", "update", "-qq"], timeout=600)
        run(["apt-get", "install", "-y", "-qq", *missing], timeout=1200,
            env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    return missing


def engine_answers() -> bool:
    return subprocess.run(["docker", "info"], capture_output=True, timeout=60).returncode == 0


def start_engine(workdir: Path) -> subprocess.Popen | None:
    """None when an engine already runs; else the dockerd this script started."""
    if engine_answers():
        log("a Docker engine is running: using it")
        return None
    log("starting dockerd (vfs, no iptables, no default bridge)")
    out = open(workdir / "dockerd.log", "w")
    proc = subprocess.Popen(["nice", "-n", "19", "dockerd", "--iptables=false", "--ip-masq=false", "--bridge=none",
                             "--storage-driver=vfs"], stdout=out, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"dockerd exited {proc.returncode}: {(workdir / 'dockerd.log').read_text()[-2000:]}")
        if engine_answers():
            return proc
        time.sleep(1)
    raise RuntimeError("dockerd did not answer within 120 s")


def stop_engine(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    log(f"stopping the dockerd this test started (pid {proc.pid})")
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(90)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(30)


# ---- compose --------------------------------------------------------------------------------

def compose_env(args, ports: dict[str, int]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PRIOR_", "COMPOSE_"))}
    env.update(COMPOSE_HTTP_TIMEOUT="900",  # creating a container copies its whole image on vfs
               PRIOR_ENVS=str(args.envs), PRIOR_SIM_THREADS="1", PRIOR_ITERATIONS=str(args.iterations),
               PRIOR_RUN="test-docker", PRIOR_ROUTER_PORT=str(ports["router"]),
               PRIOR_POLICY_PORT=str(ports["policy"]), PRIOR_VIEWER_PORT=str(ports["viewer"]))
    return env


def compose(env: dict, *args: str, timeout: float = 900, check: bool = True) -> subprocess.CompletedProcess:
    return run(["docker-compose", "-p", PROJECT, "-f", str(COMPOSE_FILE), *args], env=env, timeout=timeout,
               check=check)


def free_port(preferred: int) -> int:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", preferred))
            return preferred
        except OSError:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]


def inspect(container: str, fmt: str) -> str:
    return run(["docker", "inspect", "-f", fmt, container], check=False).stdout.strip()


def leftovers() -> dict[str, list[str]]:
    label = f"label=com.docker.compose.project={PROJECT}"
    return {kind: run(["docker", *cmd, "--filter", label], check=False).stdout.split()
            for kind, cmd in (("containers", ["ps", "-aq"]), ("networks", ["network", "ls", "-q"]),
                              ("volumes", ["volume", "ls", "-q"]))}


# ---- what the host sees -------------------------------------------------------------------------

class StatusWatch:
    """prior/learner/status through the published router port, every message with its arrival time."""

    def __init__(self, endpoint: str):
        from prior_common.protocol import keys
        from prior_common.protocol.codec import unpack
        from prior_common.protocol.session import open_session

        self.seen: list[tuple[float, dict]] = []
        self.cond = threading.Condition()
        self.session = open_session("client", connect=endpoint, connect_timeout_s=-1)

        def on_status(sample):
            with self.cond:
                self.seen.append((time.monotonic(), unpack(sample.payload.to_bytes())))
                self.cond.notify_all()

        self.sub = self.session.declare_subscriber(keys.LEARNER_STATUS, on_status)

    def wait(self, pred, timeout: float, what: str, after: float | None = None) -> tuple[float, dict]:
        """The first status (arrival time, message) that satisfies pred, of those that arrived after
        `after` (a time.monotonic(); None: all of them, the ones before this call included)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            start = 0 if after is None else sum(1 for t, _ in self.seen if t <= after)
            while True:
                for t, s in self.seen[start:]:
                    if pred(s):
                        return t, s
                start = len(self.seen)
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self.seen[-1][1] if self.seen else {}
                    last = {k: last.get(k) for k in ("iteration", "servers")}
                    raise TimeoutError(f"no learner status {what} within {timeout:.0f} s (last: {last})")
                self.cond.wait(min(left, 1.0))

    def close(self):
        self.sub.undeclare()
        self.session.close()


def server_ids(status: dict) -> list[str]:
    return [s["id"] for s in status.get("servers") or []]


def screenshot(url: str, out: Path, wait_s: int = 20) -> dict:
    if SCREENSHOT_TOOL.is_file():
        run(["bash", str(SCREENSHOT_TOOL), url, str(out), "1280x800", str(wait_s)], timeout=300,
            env={**os.environ, "PYTHON": sys.executable})
    else:  # the same as the tool: playwright driving Debian's chromium, after a real wait
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox", "--disable-gpu"])
            page = b.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            time.sleep(wait_s)
            page.screenshot(path=str(out))
            b.close()
    from PIL import Image

    img = Image.open(out).convert("RGB")
    small = img.resize((160, 100))
    pixels = list(small.tobytes()[i:i + 3] for i in range(0, small.width * small.height * 3, 3))
    common = max(set(pixels), key=pixels.count)
    other = sum(1 for p in pixels if sum(abs(a - b) for a, b in zip(p, common)) > 30) / len(pixels)
    colors = len(img.getcolors(maxcolors=1 << 24) or [])
    return {"path": str(out), "size": list(img.size), "colors": colors, "non_background": round(other, 3),
            "blank": colors < 64 or other < 0.05}


def policy_action(endpoint: str) -> list[int]:
    import numpy as np

    from prior_common.client import PolicyClient

    client = PolicyClient(connect=endpoint, timeout_s=30)
    try:
        info = client.info()
        obs = {"proprio": np.zeros((1, 45), np.float32), "phase": np.zeros((1, 1), np.float32)}
        if "depth" in info["observations"]:
            obs["depth"] = np.ones((1, *info["observations"]["depth"]), np.float32)
        a = client.act(obs, reset=np.ones(1, bool))
        assert np.all(np.isfinite(a)), a
        return list(a.shape)
    finally:
        client.close()


def image_checks() -> dict:
    """The sim image has no torch; no host path of this checkout in either image's metadata or venv;
    the shipped policies inside."""
    out: dict = {}
    probe = ("import importlib.util, pathlib, prior_common.policies as p; "
             "print(importlib.util.find_spec('torch') is not None, sorted(p.shipped_policies()))")
    for name, image in (("sim", "prior-locomotion-sim:latest"), ("learner", "prior-locomotion:latest")):
        r = run(["docker", "run", "--rm", "--network", "none", image, "python", "-c", probe])
        has_torch, policies = r.stdout.strip().split(" ", 1)
        history = run(["docker", "history", "--no-trunc", "--format", "{{.CreatedBy}}", image]).stdout
        config = run(["docker", "image", "inspect", "--format", "{{json .Config}}", image]).stdout
        found = run(["docker", "run", "--rm", "--network", "none", image, "sh", "-c",
                     f"grep -rIl -e '{ROOT}' /opt/prior/bin /opt/prior/pyvenv.cfg "
                     "/opt/prior/lib/python3.11/site-packages/*.dist-info || true"]).stdout.split()
        out[name] = {"torch": has_torch == "True", "policies": policies.strip(),
                     "host_path": bool(found) or str(ROOT) in history or str(ROOT) in config}
    if out["sim"]["torch"] or any(v["host_path"] or "flat-blind" not in v["policies"] for v in out.values()):
        raise AssertionError(f"image checks failed: {out}")
    return out


# ---- the test -------------------------------------------------------------------------------

def system_test(args, report: dict, workdir: Path) -> None:
    ports = {"router": free_port(7447), "policy": free_port(7448), "viewer": free_port(8080)}
    report["ports"] = ports
    env = compose_env(args, ports)
    compose(env, "down", "-v", "--remove-orphans", check=False)  # a previous run's leftovers

    log(f"docker-compose up -d --scale sim-server=3 (K={args.iterations}, {args.envs} envs per server)")
    t0 = time.monotonic()
    compose(env, "up", "-d", "--scale", "sim-server=3")
    report["up_s"] = round(time.monotonic() - t0, 1)
    try:
        watch = StatusWatch(f"tcp/127.0.0.1:{ports['router']}")
        try:
            t, s = watch.wait(lambda s: s.get("iteration", 0) >= 1, args.timeout, "of a first iteration")
            report["seconds_to_first_iteration"] = round(t - t0, 1)
            log(f"first iteration after {t - t0:.0f} s ({len(server_ids(s))} servers)")
            t, s = watch.wait(lambda s: len(server_ids(s)) == 3, args.timeout, "with three servers")
            report["servers"] = len(server_ids(s))
            report["iteration_with_3_servers"] = s["iteration"]
            log(f"three servers at iteration {s['iteration']}: {server_ids(s)}")

            # the viewer and its page
            with urllib.request.urlopen(f"http://127.0.0.1:{ports['viewer']}/", timeout=30) as r:
                report["viewer_http"] = r.status
            shot = screenshot(f"http://127.0.0.1:{ports['viewer']}/", workdir / "viewer.png")
            report["screenshot"] = shot
            log(f"viewer screenshot: {shot}")
            if shot["blank"]:
                raise AssertionError(f"the viewer's screenshot is blank: {shot}")

            # the policy API on its own port
            report["policy_action_shape"] = policy_action(f"tcp/127.0.0.1:{ports['policy']}")
            if report["policy_action_shape"] != [1, 12]:
                raise AssertionError(f"policy action shape {report['policy_action_shape']}")
            log(f"policy server: action {report['policy_action_shape']}")

            # kill one sim server with `docker kill`: dropped, training goes on; compose restarts it (Docker
            # leaves a killed container stopped whatever its restart policy) and it rejoins
            victim = compose(env, "ps", "-q", "sim-server").stdout.split()[0]
            host = inspect(victim, "{{.Config.Hostname}}")
            mine = lambda s: any(i.startswith(host + "-") for i in server_ids(s))  # noqa: E731
            before = watch.seen[-1][1]["iteration"]
            log(f"docker kill {victim[:12]} (server {host}-*) at iteration {before}")
            tk = time.monotonic()
            run(["docker", "kill", victim])
            t, s = watch.wait(lambda s: len(server_ids(s)) == 2 and not mine(s) and s["iteration"] > before,
                              args.timeout, "with the killed server dropped", after=tk)
            report["kill"] = {"dropped_after_s": round(t - tk, 1), "servers_after_kill": len(server_ids(s)),
                              "iteration_without_it": s["iteration"],
                              "restart_policy_restarted_it": inspect(victim, "{{.State.Running}}") == "true"}
            log(f"dropped after {t - tk:.0f} s; training goes on at iteration {s['iteration']} with 2 servers")
            tu = time.monotonic()
            compose(env, "up", "-d", "--no-recreate", "--scale", "sim-server=3")
            t, s = watch.wait(lambda s: len(server_ids(s)) == 3 and mine(s), args.timeout,
                              "with the killed server back", after=tu)
            report["kill"].update(rejoined_after_s=round(t - tk, 1), iteration_rejoined=s["iteration"])
            log(f"rejoined {t - tk:.0f} s after the kill (docker-compose up), iteration {s['iteration']}")

            # a sim server that dies by itself (its process killed from the host, as a crash or the OOM
            # killer would): the restart policy brings the container back and it rejoins. A restart can
            # be quicker than the learner notices the loss: then the server comes back under the same id
            # (same host name, same pid), its next step fails ("step before the first reset") and the
            # learner drops and rejoins it in one sync, so no status need show it missing.
            crashed = compose(env, "ps", "-q", "sim-server").stdout.split()[-1]
            host = inspect(crashed, "{{.Config.Hostname}}")
            init_pid = inspect(crashed, "{{.State.Pid}}")
            child = run(["ps", "-o", "pid=", "--ppid", init_pid]).stdout.split()[0]  # under docker-init
            restarts = int(inspect(crashed, "{{.RestartCount}}") or 0)
            log(f"kill -9 of sim server process {child} in {crashed[:12]}, iteration {watch.seen[-1][1]['iteration']}")
            tk = time.monotonic()
            os.kill(int(child), signal.SIGKILL)
            deadline = time.monotonic() + 120
            while int(inspect(crashed, "{{.RestartCount}}") or 0) <= restarts and time.monotonic() < deadline:
                time.sleep(0.5)
            tr = time.monotonic()
            restart_count = int(inspect(crashed, "{{.RestartCount}}") or 0)
            if restart_count <= restarts:
                raise AssertionError("the restart policy did not restart the crashed sim server within 120 s")
            restarted = watch.seen[-1][1]["iteration"]
            t, s = watch.wait(lambda s: len(server_ids(s)) == 3 and mine(s) and s["iteration"] > restarted + 1,
                              args.timeout, "with the crashed server restarted by its policy and back", after=tr)
            learner_log = run(["docker", "logs", compose(env, "ps", "-q", "learner").stdout.split()[0]],
                              check=False).stderr
            report["crash"] = {"restarted_after_s": round(tr - tk, 1), "restart_count": restart_count,
                               "status_showed_it_missing": any(not mine(st) for ts, st in watch.seen if ts > tk),
                               "learner_saw": [line.strip()[:160] for line in learner_log.splitlines()
                                               if host in line and "membership" in line][-2:],
                               "back_after_s": round(t - tk, 1), "iteration_back": s["iteration"]}
            log(f"the restart policy restarted it after {tr - tk:.1f} s; in the learner's status again at iteration "
                f"{s['iteration']}")
            if s["iteration"] >= args.iterations:
                raise AssertionError("the learner was done before the servers rejoined: raise --iterations")

            # the learner completes K iterations and exits 0
            learner = compose(env, "ps", "-q", "learner").stdout.split()[0]
            t, s = watch.wait(lambda s: s["iteration"] >= args.iterations, args.timeout,
                              f"at iteration {args.iterations}")
            report["iterations"] = s["iteration"]
            report["servers_at_end"] = len(server_ids(s))
            report["steps_per_s"] = round(float(s.get("steps_per_s") or 0), 1)
            deadline = time.monotonic() + 120
            while inspect(learner, "{{.State.Status}}") != "exited" and time.monotonic() < deadline:
                time.sleep(2)
            report["learner_exit"] = inspect(learner, "{{.State.Status}} {{.State.ExitCode}}")
            if report["learner_exit"] != "exited 0":
                raise AssertionError(f"the learner did not exit 0 after K iterations: {report['learner_exit']}")
            log(f"learner done: iteration {s['iteration']}, exited 0")
        finally:
            watch.close()
        deadline = time.monotonic() + 180  # a restarted sim server's first check comes after its interval
        while True:
            health = {}
            for svc in ("router", "sim-server", "viewer", "policy-server"):
                for cid in compose(env, "ps", "-q", svc).stdout.split():
                    health.setdefault(svc, []).append(inspect(cid, "{{.State.Health.Status}}"))
            if all(h == "healthy" for hs in health.values() for h in hs) or time.monotonic() > deadline:
                break
            time.sleep(5)
        report["health"] = health
        if any(h != "healthy" for hs in health.values() for h in hs):
            raise AssertionError(f"not every container is healthy: {health}")
    finally:
        logs = compose(env, "logs", "--no-color", "--tail", "200", check=False, timeout=120)
        (workdir / "compose.log").write_text(logs.stdout + logs.stderr)
        compose(env, "down", "-v", timeout=300, check=False)
        left = leftovers()
        report["leftovers"] = left
        if any(left.values()):
            report.setdefault("failures", []).append(f"down -v left {left}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=int(os.environ.get("TEST_DOCKER_ITERATIONS", 100)),
                   help="K: the learner's PRIOR_ITERATIONS (default 100; it must outlast the kill checks)")
    p.add_argument("--envs", type=int, default=16, help="envs per sim server (default 16)")
    p.add_argument("--timeout", type=float, default=900, help="seconds for each wait on the learner (default 900)")
    p.add_argument("--remove-images", action="store_true", help="remove the images after the test")
    args = p.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="prior-test-docker-"))
    report: dict = {"ok": False, "workdir": str(workdir)}
    engine = None
    t_all = time.monotonic()
    try:
        report["installed"] = install_tools()
        engine = start_engine(workdir)
        report["engine_started"] = engine is not None
        log("building the images offline (deploy/docker/build-offline.sh)")
        t = time.monotonic()
        build = run(["bash", str(DOCKER_DIR / "build-offline.sh")], timeout=5400, capture=True)
        (workdir / "build.log").write_text(build.stderr)
        report["build"] = json.loads(build.stdout.strip().splitlines()[-1])
        report["build_s"] = round(time.monotonic() - t, 1)
        report["images_mb"] = {"base": report["build"]["base_mb"], "sim": report["build"]["sim_image_mb"],
                               "learner": report["build"]["learner_image_mb"]}
        log(f"images: {report['images_mb']} MB, built in {report['build_s']:.0f} s")
        report["image_checks"] = image_checks()
        log(f"image checks: {report['image_checks']}")
        system_test(args, report, workdir)
        if args.remove_images:
            run(["docker", "rmi", "prior-locomotion-sim:latest", "prior-locomotion:latest"], check=False)
        report["ok"] = not report.get("failures")
    except Exception as err:  # noqa: BLE001 - reported in the JSON line, and the exit code
        report.setdefault("failures", []).append(f"{type(err).__name__}: {err}")
        log(f"FAILED: {type(err).__name__}: {err} (logs in {workdir})")
    finally:
        stop_engine(engine)
        report["total_s"] = round(time.monotonic() - t_all, 1)
        print(json.dumps(report), flush=True)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
