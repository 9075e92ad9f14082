"""A real LocomotionEnv streamed over Zenoh the way a sim server streams it (PROTOCOL.md): a
liveliness token `prior/sim/<id>`, an info queryable `prior/sim/<id>/info` (InfoReply with the
terrain description) and episode frames on `prior/episodes/<id>` (EpisodeFrame, DROP, ≤ 30 Hz).

Used by the viewer tests when services/sim_server cannot be started, and by `python -m
tests.viewer.viewer_env_stream --connect ENDPOINT` to look at the viewer by hand.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np
import zenoh

from prior_common.config.schema import PriorConfig
from prior_common.env.locomotion_env import LocomotionEnv
from prior_common.protocol import keys
from prior_common.protocol.codec import normalized_depth_to_mm, pack, unpack
from prior_common.protocol.messages import DepthRange, EpisodeFrame, InfoReply, SelectRequest, wire_observation_spec
from prior_common.protocol.session import open_session


class EnvStreamer:
    def __init__(self, connect: str, server_id: str = "sim-test", num_envs: int = 2, rate_hz: float = 30.0,
                 seed: int = 0, cfg: PriorConfig | None = None, wiggle: float = 0.3):
        self.connect, self.server_id, self.rate_hz, self.wiggle = connect, server_id, rate_hz, wiggle
        self.cfg = cfg or PriorConfig()
        self.env = LocomotionEnv(self.cfg, num_envs=num_envs, num_threads=1, seed=seed)
        self.env.reset()
        d = self.cfg.sensors.depth
        self.depth = DepthRange(d.near, d.far) if d.enabled else None
        self.selected = 0
        self.frames = 0
        self.info_queries = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._log: dict[str, float] = {}
        self.session: zenoh.Session | None = None

    def start(self) -> EnvStreamer:
        self.session = open_session("client", connect=self.connect)
        s = self.session
        self._info_q = s.declare_queryable(keys.sim_info(self.server_id), self._on_info)
        self._select_sub = s.declare_subscriber(keys.sim_select(self.server_id), self._on_select)
        self._pub = s.declare_publisher(keys.episodes(self.server_id), congestion_control=zenoh.CongestionControl.DROP,
                                        priority=zenoh.Priority.DATA_LOW)
        self._token = s.liveliness().declare_token(keys.sim_liveliness(self.server_id))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _on_select(self, sample: zenoh.Sample) -> None:
        try:
            self.selected = SelectRequest.from_wire(unpack(sample.payload.to_bytes()),
                                                    num_envs=self.env.num_envs).selected
        except Exception:  # noqa: BLE001 - a bad select is ignored, as the sim server does
            pass

    def _on_info(self, query: zenoh.Query) -> None:
        env = self.env
        reply = InfoReply(
            server_id=self.server_id, num_envs=env.num_envs, num_actions=12,
            observation_spec=wire_observation_spec(env.observation_spec, self.depth), depth=self.depth,
            max_episode_length=env.max_episode_length, control_dt=env.dt, next_step=0, preset="default",
            episode_rate_hz=self.rate_hz, config=self.cfg.model_dump(mode="json"), terrain=env.terrain_description())
        self.info_queries += 1
        query.reply(query.key_expr, pack(reply.to_wire()))

    def _run(self) -> None:
        env = self.env
        step, period = 0, 1.0 / self.rate_hz
        rng = np.random.default_rng(0)
        while not self._stop.is_set():
            t0 = time.monotonic()
            actions = (self.wiggle * np.sin(step * env.dt * 2 * np.pi * 1.5 + np.arange(12))[None]
                       + 0.05 * rng.standard_normal((env.num_envs, 12))).astype(np.float32)
            _, _, _, _, info = env.step(actions)
            step += 1
            f = env.episode_frame(np.arange(env.num_envs), selected=self.selected)
            terms = {k.split("/", 1)[1]: v for k, v in info["log"].items() if k.startswith("reward/")}
            frame = EpisodeFrame(
                server_id=self.server_id, step=step, sim_time=env.total_steps * env.dt, env_ids=f["env_ids"],
                qpos=f["qpos"], tile=f["tile"], command=f["command"], base_lin_vel=f["base_lin_vel"],
                phase=f["phase"], episode_return=f["episode_return"], reward_terms=terms, selected=f["selected"],
                depth=normalized_depth_to_mm(f["depth"], self.depth.near_m, self.depth.far_m)
                if self.depth is not None and "depth" in f else None,
                height_scan=f.get("height_scan"))
            self._pub.put(pack(frame.to_wire()))
            self.frames += 1
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for h in ("_token", "_pub", "_select_sub", "_info_q"):
            try:
                getattr(self, h).undeclare()
            except Exception:  # noqa: BLE001
                pass
        if self.session is not None:
            self.session.close()
            self.session = None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--connect", default="tcp/127.0.0.1:7447")
    p.add_argument("--server-id", default="sim-demo")
    p.add_argument("--envs", type=int, default=8)
    args = p.parse_args()
    s = EnvStreamer(args.connect, args.server_id, args.envs).start()
    print(f"streaming {args.envs} envs as {args.server_id} to {args.connect}; Ctrl-C to stop", flush=True)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        s.stop()


if __name__ == "__main__":
    main()
