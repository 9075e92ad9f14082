"""`prior bench soak`: train for M minutes while sim servers are killed (SIGKILL) and restarted, and the
router is restarted once; one JSON object of what the training lost and how the processes' memory went.

    prior bench soak --minutes 30 --kill-every 60 [--workers 3] [--envs 16] [--preset flat-blind] --json

The system as `prior up` builds it, but with the router standalone so that it can be restarted without
the learner: `prior router --listen EP`, `prior learner --connect EP` (from the preset's shipped policy,
as `prior up`), `--workers` × `prior sim-server --connect EP --id simK` and `prior viewer --connect EP`
(no browser). The clock starts at the learner's first iteration. Every --kill-every seconds the next sim
server in turn is SIGKILLed and started again at once (a restart policy's `always`, the same id); at
--router-restart-at of the run the router is SIGKILLed and started again on the same port. Progress lines
go to stderr; stdout gets one JSON object: iterations completed, env steps collected and lost (from the
learner's TensorBoard scalars: samples = steps_per_s × iteration_s against num_envs × num_steps_per_env),
servers killed / dropped / back, checkpoints written, what the router restart did to training, and the peak
RSS (VmRSS sampled every second, VmHWM at each kill and stop) of every process over its incarnations.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from prior_cli.harness import Proc, free_endpoint

PROGRESS = re.compile(r"\[learner\] it\s+(\d+)/\d+ \| (\d+) envs \|\s+([\d.]+) steps/s")
DROPPING = re.compile(r"dropping sim server (\S+) \((\d+) envs\)")


def register_bench(b) -> None:
    p = b.add_parser("soak", help="train while sim servers are killed and restarted and the router restarts once")
    add_arguments(p)
    p.set_defaults(func=cmd_soak)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=30.0, help="training time under faults (from the first iteration)")
    p.add_argument("--kill-every", type=float, default=60.0, help="seconds between sim-server kills (0: none)")
    p.add_argument("--workers", type=int, default=3, help="sim-server processes")
    p.add_argument("--envs", type=int, default=16, help="envs per sim server")
    p.add_argument("--preset", default="flat-blind")
    p.add_argument("--checkpoint", default=None,
                   help="initial weights (default: the preset's shipped policy, as `prior up`; 'none': from scratch)")
    p.add_argument("--router-restart-at", type=float, default=0.5,
                   help="when to restart the router, as a fraction of the run (negative: never)")
    p.add_argument("--save-interval", type=int, default=None, help="checkpoint every N iterations (default: the "
                                                                     "preset's learner.save_interval)")
    p.add_argument("--learner-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override for the learner only (e.g. learner.num_steps_per_env=8)")
    p.add_argument("--viewer", action=argparse.BooleanOptionalAction, default=True,
                   help="run a viewer (idle, no browser) as `prior up` does")
    p.add_argument("--out", default=None, help="run folder (default: a temporary one, removed after a good run)")
    p.add_argument("--startup-timeout", type=float, default=900.0, help="seconds to the first iteration at most")
    p.add_argument("--json", action="store_true", help="progress lines to stderr, then the JSON object only on stdout")


def cmd_soak(args) -> int:
    log = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731 - progress lines even with --json
    result = run_soak(minutes=args.minutes, kill_every_s=args.kill_every, workers=args.workers, envs=args.envs,
                      preset=args.preset, checkpoint=args.checkpoint, router_restart_at=args.router_restart_at,
                      save_interval=args.save_interval, learner_overrides=args.learner_set, viewer=args.viewer,
                      out=args.out, startup_timeout_s=args.startup_timeout, log=log)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2), flush=True)
    return 0 if result["ok"] else 1


class LearnerWatch:
    """What the learner's output says: one entry per iteration (time, iteration, envs) and the drops."""

    def __init__(self) -> None:
        self.iterations: list[tuple[float, int, int]] = []
        self.drops: list[tuple[float, str]] = []
        self.first = threading.Event()
        self.lock = threading.Lock()

    def on_line(self, _name: str, line: str) -> None:
        now = time.monotonic()
        m = PROGRESS.search(line)
        if m:
            with self.lock:
                self.iterations.append((now, int(m.group(1)), int(m.group(2))))
            self.first.set()
            return
        m = DROPPING.search(line)
        if m:
            with self.lock:
                self.drops.append((now, m.group(1)))

    def snapshot(self) -> tuple[list, list]:
        with self.lock:
            return list(self.iterations), list(self.drops)


class StatusWatch:
    """prior/learner/status as this process's own Zenoh client sees it (it may lose the router for good when
    the router restarts: then the learner's output is all there is)."""

    def __init__(self, endpoint: str):
        from prior_common.protocol import keys
        from prior_common.protocol.session import open_session

        self.messages: list[tuple[float, int, list[str]]] = []
        self.session = open_session("client", connect=endpoint)
        self.sub = self.session.declare_subscriber(keys.LEARNER_STATUS, self._on)

    def _on(self, sample) -> None:
        from prior_common.protocol.codec import unpack
        from prior_common.protocol.messages import LearnerStatus

        try:
            s = LearnerStatus.from_wire(unpack(sample.payload.to_bytes()))
        except Exception:  # noqa: BLE001
            return
        self.messages.append((time.monotonic(), s.iteration, [x.server_id for x in s.servers]))

    def close(self) -> None:
        for x in (self.sub, self.session):
            try:
                (x.undeclare if x is self.sub else x.close)()
            except Exception:  # noqa: BLE001
                pass


def run_soak(*, minutes: float = 30.0, kill_every_s: float = 60.0, workers: int = 3, envs: int = 16,
             preset: str = "flat-blind", checkpoint: str | None = None, router_restart_at: float = 0.5,
             save_interval: int | None = None, learner_overrides: list[str] | None = None, viewer: bool = True,
             out: str | None = None, startup_timeout_s: float = 900.0, log=None) -> dict[str, Any]:
    from prior_cli.harness import free_port
    from prior_common.config.cli_args import load_config
    from prior_common.policies import shipped_policies

    say = log or (lambda line: None)
    out_dir = Path(out) if out else Path(tempfile.mkdtemp(prefix="prior-soak-"))
    logs = out_dir / "logs"
    endpoint = free_endpoint()
    overrides = list(learner_overrides or [])
    if save_interval is not None:
        overrides.append(f"learner.save_interval={int(save_interval)}")
    cfg = load_config(argparse.Namespace(preset=preset, overrides=overrides))
    steps_per_env = int(cfg.learner.num_steps_per_env)
    if checkpoint is None:
        checkpoint = preset if preset in shipped_policies() else "none"
    learner_args = ["learner", "--connect", endpoint, "--out", str(out_dir / "run"), "--preset", preset,
                    "--min-servers", str(workers), "--wait-servers", str(startup_timeout_s),
                    "--iterations", str(10**7), *[x for o in overrides for x in ("--set", o)]]
    if checkpoint != "none":
        learner_args += ["--checkpoint", checkpoint]
    router = Proc("router", ["router", "--listen", endpoint], logs=logs)
    learner = Proc("learner", learner_args, logs=logs)
    sims = [Proc(f"sim{i}", ["sim-server", "--connect", endpoint, "--id", f"sim{i}", "--envs", str(envs),
                             "--threads", "1", "--preset", preset], logs=logs) for i in range(workers)]
    procs = [router, learner, *sims]
    if viewer:
        procs.append(Proc("viewer", ["viewer", "--connect", endpoint, "--port", str(free_port()), "--host",
                                     "127.0.0.1"], logs=logs))
    watch = LearnerWatch()
    learner.on_line = watch.on_line
    status: StatusWatch | None = None
    kills: list[dict] = []
    router_restart: dict[str, Any] = {}
    result: dict[str, Any] = {"minutes": minutes, "kill_every_s": kill_every_s, "workers": workers,
                              "envs_per_server": envs, "preset": preset, "checkpoint": checkpoint,
                              "num_steps_per_env": steps_per_env, "learner_overrides": overrides}
    stop_sampling = threading.Event()

    def sample() -> None:
        while not stop_sampling.wait(1.0):
            for p in procs:
                p.memory_mb()

    sampler = threading.Thread(target=sample, daemon=True)
    t_start = t0 = time.monotonic()  # t0: the first iteration, once there is one
    try:
        router.start(ready="READY").wait_ready(120)
        for p in procs[1:]:
            p.start(ready="READY" if p in sims else "[viewer] http" if p.name == "viewer" else None)
        sampler.start()
        status = StatusWatch(endpoint)
        say(f"[soak] started {len(procs)} processes (router {endpoint}); waiting for the first iteration "
            f"(logs in {logs})")
        deadline = time.monotonic() + startup_timeout_s
        while not watch.first.wait(1.0):
            dead = [p.name for p in procs if not p.alive()]
            if dead or time.monotonic() > deadline:
                raise RuntimeError(f"no first iteration ({'exited: ' + ', '.join(dead) if dead else 'timed out'}):\n"
                                   f"{learner.tail()}")
        t0 = time.monotonic()
        result["startup_s"] = round(t0 - t_start, 1)
        say(f"[soak] first iteration after {t0 - t_start:.0f} s; soaking for {minutes:g} min, a sim server killed "
            f"every {kill_every_s:g} s")
        duration = minutes * 60.0
        next_kill = kill_every_s if kill_every_s > 0 else math.inf
        router_at = router_restart_at * duration if router_restart_at >= 0 else math.inf
        if math.isfinite(router_at) and math.isfinite(next_kill):  # midway between two kills, not on one
            router_at = (math.floor(router_at / kill_every_s) + 0.5) * kill_every_s
        if math.isfinite(router_at):
            say(f"[soak] the router restarts at {router_at:.0f} s")
        next_report = 0.0
        victim = 0
        while (now := time.monotonic() - t0) < duration:
            if not learner.alive():
                result["learner_exited"] = learner.proc.returncode
                break
            if now >= router_at:
                router_at = math.inf
                router_restart = _restart_router(router, watch, t0, say)
            if now >= next_kill:
                next_kill += kill_every_s
                p = sims[victim % workers]
                victim += 1
                kills.append(_kill_and_restart(p, t0, say))
            for k in kills:  # when each restarted server became ready again
                if k.get("ready_again_s") is None and k["proc"].alive() and k["proc"].ready:
                    k["ready_again_s"] = round(time.monotonic() - t0, 1)
            if now >= next_report:
                next_report += 30.0
                its, drops = watch.snapshot()
                say(f"[soak] {now:6.0f} s: iteration {its[-1][1] if its else '-'} ({its[-1][2] if its else 0} envs), "
                    f"{len(kills)} kills, {len(drops)} drops seen, {_checkpoints(out_dir)} checkpoints, peak RSS "
                    + ", ".join(f"{p.name} {p.peak_rss_mb:.0f}" for p in procs) + " MB")
            time.sleep(0.5)
        result["soak_s"] = round(time.monotonic() - t0, 1)
        if router_restart:  # does a client that connects now hear the learner (the router relays again)?
            router_restart["fresh_client_hears_status"] = _fresh_status(endpoint, timeout_s=60.0)
    except Exception as e:  # noqa: BLE001 - reported in the JSON with what was measured
        result["error"] = f"{type(e).__name__}: {e}"[:2000]
    finally:
        stop_sampling.set()
        exits = {}
        for p in [p for p in procs if p.name == "viewer"] + sims + [learner, router]:
            if p.proc is None:
                continue
            alive = p.alive()
            code = p.stop(timeout_s=90 if p is learner else 20)  # the learner flushes TensorBoard on SIGINT
            exits[p.name] = {"alive_at_end": alive, "exit_code": code}
        if status is not None:
            status.close()
    its, drops = watch.snapshot()
    say(f"[soak] done: {len(its)} iterations, {len(kills)} kills, {len(drops)} drops seen in the learner's log")
    result["exits"] = exits
    result.update(_summary(its, drops, kills, router_restart, status, t0, workers * envs, envs, steps_per_env,
                           out_dir, procs))
    ok = ("error" not in result and "learner_exited" not in result and result["iterations_completed"] > 0
          and result["servers"]["killed"] == result["servers"]["back"]
          and (not router_restart or router_restart.get("training_resumed", False)))
    result["ok"] = bool(ok)
    if ok and out is None:
        shutil.rmtree(out_dir, ignore_errors=True)
        result["out"] = None
    else:
        result["out"] = str(out_dir)
    return _json_safe(result)


def _kill_and_restart(p: Proc, t0: float, say) -> dict:
    p.kill()
    at = time.monotonic() - t0
    p.start(ready="READY")
    say(f"[soak] {at:6.0f} s: killed {p.name} (SIGKILL) and started it again")
    return {"server": p.name, "killed_s": round(at, 1), "proc": p, "ready_again_s": None}


def _restart_router(router: Proc, watch: LearnerWatch, t0: float, say) -> dict:
    its, _ = watch.snapshot()
    at = time.monotonic() - t0
    router.kill()
    router.start(ready="READY")
    try:
        ready = router.wait_ready(120)
    except RuntimeError as e:
        say(f"[soak] the router did not come back: {e}")
        return {"at_s": round(at, 1), "back": False, "iteration_before": its[-1][1] if its else None}
    say(f"[soak] {at:6.0f} s: restarted the router (SIGKILL, the same port; ready after {ready:.1f} s)")
    return {"at_s": round(at, 1), "ready_after_s": round(ready, 1), "iteration_before": its[-1][1] if its else None}


def _fresh_status(endpoint: str, timeout_s: float) -> bool:
    watch = StatusWatch(endpoint)
    try:
        deadline = time.monotonic() + timeout_s
        while not watch.messages and time.monotonic() < deadline:
            time.sleep(0.5)
        return bool(watch.messages)
    finally:
        watch.close()


def _checkpoints(out_dir: Path) -> int:
    return len(list((out_dir / "run" / "checkpoints").glob("model_*.pt")))


def _tensorboard_samples(run: Path) -> dict[int, tuple[float, float]] | None:
    """iteration -> (samples, num_envs) from the learner's TensorBoard scalars, or None without them."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return None
    folder = run / "tensorboard"
    if not folder.exists():
        return None
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags().get("scalars", []))
    if not {"perf/steps_per_s", "perf/iteration_s", "perf/num_envs"} <= tags:
        return None
    sps = {e.step: e.value for e in acc.Scalars("perf/steps_per_s")}
    its = {e.step: e.value for e in acc.Scalars("perf/iteration_s")}
    envs = {e.step: e.value for e in acc.Scalars("perf/num_envs")}
    return {i: (round(sps[i] * its[i]), envs[i]) for i in sps if i in its and i in envs}


def _summary(its, drops, kills, router_restart, status, t0, full_envs, envs_per_server, steps_per_env, out_dir,
             procs) -> dict:
    full = [t for t, _, e in its if e >= full_envs]
    servers = {"killed": len(kills), "dropped_by_learner": 0, "back": 0, "events": []}
    for k in kills:
        p = k.pop("proc")
        after = k["killed_s"]
        drop = next((t - t0 for t, sid in drops if sid == k["server"] and after - 1.0 <= t - t0 <= after + 30.0),
                    None)
        ready = k.get("ready_again_s")
        back = next((t - t0 for t in full if ready is not None and t - t0 >= ready), None)
        k.update(dropped_after_s=None if drop is None else round(drop - after, 1),
                 back_in_training_after_s=None if back is None else round(back - after, 1))
        del p
        servers["dropped_by_learner"] += drop is not None
        servers["back"] += back is not None
        servers["events"].append(k)
    if router_restart:
        at = router_restart["at_s"]
        # a router's death takes every liveliness token with it: the learner drops every server, they rejoin
        router_restart["servers_dropped"] = sorted({sid for t, sid in drops if at - 1.0 <= t - t0 <= at + 15.0})
        after = [(t - t0, i, e) for t, i, e in its if t - t0 > at]
        router_restart["iterations_after"] = len(after)
        router_restart["training_resumed"] = bool(after)
        if after:
            router_restart["first_iteration_after_s"] = round(after[0][0] - at, 1)
            router_restart["envs_at_first_iteration_after"] = after[0][2]
            back = next((t for t, _, e in after if e >= full_envs), None)
            router_restart["all_servers_back_after_s"] = None if back is None else round(back - at, 1)
        if status is not None:  # this process's session from before the restart: did it get the router back?
            router_restart["status_messages_after_on_a_session_opened_before"] = sum(
                t - t0 > at for t, _, _ in status.messages)
    samples = _tensorboard_samples(out_dir / "run")
    attempted = sum(e for _, _, e in its) * steps_per_env
    out: dict[str, Any] = {"iterations_completed": len(its),
                           "last_iteration": its[-1][1] if its else None,
                           "iterations_with_all_servers": len(full)}
    if samples:
        collected = sum(s for s, _ in samples.values())
        attempted_tb = sum(e for _, e in samples.values()) * steps_per_env
        out["env_steps"] = {"collected": int(collected), "lost": int(attempted_tb - collected),
                            "attempted": int(attempted_tb), "source": "tensorboard (steps_per_s × iteration_s)"}
    else:  # each drop loses at most the server's columns of one rollout
        out["env_steps"] = {"collected": None, "lost": None, "attempted": attempted,
                            "lost_at_most": len(drops) * envs_per_server * steps_per_env,
                            "source": "progress lines only (no TensorBoard scalars)"}
    out["servers"] = servers
    out["drops_seen_in_learner_log"] = len(drops)
    out["router_restart"] = router_restart or None
    out["checkpoints_written"] = _checkpoints(out_dir)
    out["status_messages"] = len(status.messages) if status is not None else None
    out["peak_rss_mb"] = {p.name: {"peak": round(p.peak_rss_mb, 1), "incarnations": p.incarnation + 1}
                          for p in procs}
    out["learner_tail"] = [line.rstrip() for line in procs[1].lines[-5:]]
    return out


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m prior_cli.soak", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return cmd_soak(p.parse_args(argv))


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.exit(main())
