"""`prior study depth-res`: the depth-resolution trade-off of the paper's §III-C, measured.

For each resolution R = rows × cols (the crop: the window that is kept, cast and fed to the policy):

- the camera keeps the nominal field of view: the full footprint scales with the crop at the base
  config's ratio (45:36 rows, 80:64 cols; rounded), and the full vertical FOV is set so the crop's
  vertical FOV equals the nominal crop's (47.8° for 36 of 45 rows at 58°). The horizontal FOV follows
  the aspect ratio (square pixels), so it differs by the rounding of cols/rows only;
- throughput: control steps per second of LocomotionEnv (summed over envs; physics, depth, height scan,
  rewards, resets) with that depth, random small actions, on the base config's terrain grid; measured in
  `rounds` interleaved slices over all resolutions and a no-depth reference, the best slice kept (the
  least disturbed by other load on a shared machine);
- bytes per step (per env, over the wire): depth as uint16 mm (rows·cols·2) + the rest (the other
  observation keys as float32, reward float32, terminated/truncated 1 byte each, actions 12 float32);
- the paper's analytic vertical resolution r_v = z0·sin(β/h) / (sin α · sin(α − β/h)) at the nominal
  camera pose z0 = 0.8 m, α = 45°, β = 58°, h = crop rows (`r_v_paper_m`; h = 36 gives 0.0463 m, the
  paper's check), and the same formula with the simulated camera's actual angle per pixel (the crop's
  vertical FOV / rows, `r_v_pixel_m`);
- the height-map reconstruction error: N (depth, height_scan) pairs are recorded from the env — rounds
  of all envs placed on random tiles of the terrain grid (uniform level and column), teleported to a
  uniformly random position and yaw on the tile and left 3 control steps in the PD standing pose (so
  the 30 Hz depth refreshes), with the training's randomisation and depth noise; the same recording
  seed at every resolution, so the poses are the same. A small CNN (the estimator's depth-encoder
  convs 16-32-32, kernels 5-3-3, stride 2, an adaptive average pool to 6 × 10 so that every resolution
  has the same parameter count, then MLP 128-256 → 187) is trained from scratch on 80%
  with a fixed budget (Adam, `train_steps` × batch 64, fixed torch seed) and the test MSE on the other
  20% is reported (height-scan units: clip(base_z − 0.5 − h, −1, 1), i.e. metres within ±1), with the
  MSE of predicting the training mean as a reference.

Outputs: <out>/depth_res.json and <out>/pareto.png (test MSE against throughput, labelled by resolution,
the Pareto front — no other resolution both faster and more accurate — joined by a line).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prior_common.config import config_from_dict
from prior_common.config.presets import deep_merge
from prior_common.config.schema import PriorConfig

DEFAULT_RESOLUTIONS = ((23, 40), (36, 64), (45, 80), (72, 128))
Z0, ALPHA_DEG, BETA_DEG = 0.8, 45.0, 58.0
SETTLE_STEPS = 3
ACTION_BYTES = 12 * 4
REPLY_EXTRA_BYTES = 4 + 1 + 1  # reward float32, terminated, truncated


def vertical_resolution(h: float, z0: float = Z0, alpha_deg: float = ALPHA_DEG, beta_deg: float = BETA_DEG) -> float:
    """The paper's r_v (m per pixel) for h image rows over a vertical FOV β at pitch α and height z0."""
    a, d = math.radians(alpha_deg), math.radians(beta_deg) / h
    return z0 * math.sin(d) / (math.sin(a) * math.sin(a - d))


def parse_resolutions(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        item = item.strip().lower()
        if not item:
            continue
        try:
            rows, cols = (int(v) for v in item.split("x"))
        except ValueError:
            raise ValueError(f"resolution {item!r}: expected ROWSxCOLS, e.g. 36x64") from None
        if rows < 2 or cols < 2:
            raise ValueError(f"resolution {item!r} is too small")
        out.append((rows, cols))
    if not out:
        raise ValueError("no resolutions given")
    return out


def resolution_config(cfg: PriorConfig, rows: int, cols: int) -> PriorConfig:
    """cfg with a rows × cols crop at the nominal field of view (see the module docstring)."""
    from prior_common.env.scene import crop_fovy_deg

    d = cfg.sensors.depth
    (fr, fc), (cr, cc) = d.full_resolution, d.crop
    full = (max(rows, int(round(rows * fr / cr))), max(cols, int(round(cols * fc / cc))))
    crop_fov = math.radians(crop_fovy_deg(d.fovy_deg, fr, cr))
    fovy = math.degrees(2 * math.atan(math.tan(crop_fov / 2) * full[0] / rows))
    over = {"sensors": {"depth": {"enabled": True, "crop": [rows, cols], "full_resolution": list(full),
                                  "fovy_deg": fovy}},
            "env": {"curriculum": False}, "learner": {"use_depth": True}}  # a depth policy reads what is cast
    return config_from_dict(deep_merge(cfg.model_dump(mode="json"), over), f"depth {rows}x{cols}")


def bytes_per_step(env) -> dict[str, int]:
    depth = rest = 0
    for key, (shape, _) in env.observation_spec.items():
        size = int(np.prod(shape))
        if key == "depth":
            depth = size * 2
        else:
            rest += size * 4
    rest += REPLY_EXTRA_BYTES + ACTION_BYTES
    return {"depth_bytes": depth, "rest_bytes": rest, "bytes_per_step": depth + rest}


def measure_throughput(env, seconds: float, seed: int = 0, warmup: int = 5) -> float:
    """Control steps per second of env.step, summed over envs."""
    rng = np.random.default_rng(seed)
    n = env.num_envs
    env.reset()
    for _ in range(warmup):
        env.step(0.1 * rng.standard_normal((n, 12)))
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(0.1 * rng.standard_normal((n, 12)))
        count += 1
    return count * n / (time.perf_counter() - start)


def record_samples(env, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(depth (S, rows, cols) float32, height_scan (S, 187) float32) from random poses on random tiles."""
    from prior_common.robot.z1 import STANDING_BASE_HEIGHT
    from prior_common.terrain.geometry import heights_from_boxes

    rng = np.random.default_rng(seed)
    n = env.num_envs
    reach = env.grid.tile_size / 2 - 0.4
    offsets = np.stack(np.meshgrid(np.linspace(-0.15, 0.15, 5), np.linspace(-0.15, 0.15, 5)), -1).reshape(-1, 2)
    depths, scans = [], []
    ids = np.arange(n)
    zeros = np.zeros((n, 12))
    got = 0
    while got < samples:
        env.curriculum.levels[:] = rng.integers(0, env.grid.rows, n)
        env.curriculum.cols[:] = rng.integers(0, env.grid.cols, n)
        env.reset_ids(ids)
        xy = rng.uniform(-reach, reach, (n, 2))
        yaw = rng.uniform(-math.pi, math.pi, n)
        ground = heights_from_boxes(env.box_pos, env.box_size, xy[:, None, :] + offsets[None]).max(axis=1)
        env.qpos[:, :2] = xy
        env.qpos[:, 2] = ground + STANDING_BASE_HEIGHT + 0.02
        env.qpos[:, 3:7] = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
        env.qvel[:] = 0.0
        env.start_xy[:] = xy
        env.batch.forward()
        env.prev_foot_pos[:] = env._foot_positions()
        for _ in range(SETTLE_STEPS):
            obs = env.step(zeros)[0]
        depths.append(obs["depth"].copy())
        scans.append(obs["height_scan"].copy())
        got += n
    return np.concatenate(depths)[:samples], np.concatenate(scans)[:samples]


POOLED_GRID = (6, 10)


def _height_net(shape: tuple[int, int], out_dim: int):
    """conv 16-32-32 (kernels 5-3-3, stride 2, as the estimator's depth CNN), then an adaptive average
    pool to a fixed 6 × 10 grid, so every resolution gets the same head and parameter count (with a
    plain flatten the head grows with the input and, on a small recorded set, the larger inputs
    overfit: train MSE falls while test MSE rises), then MLP 128-256 → out_dim."""
    import torch.nn as nn

    layers, ch = [], 1
    for c, k, s in zip((16, 32, 32), (5, 3, 3), (2, 2, 2)):
        layers += [nn.Conv2d(ch, c, k, s, padding=k // 2), nn.ELU()]
        ch = c
    gh, gw = POOLED_GRID
    return nn.Sequential(*layers, nn.AdaptiveAvgPool2d(POOLED_GRID), nn.Flatten(), nn.Linear(ch * gh * gw, 128),
                         nn.ELU(), nn.Linear(128, 256), nn.ELU(), nn.Linear(256, out_dim))


def train_estimator(depth: np.ndarray, scan: np.ndarray, train_steps: int, seed: int = 0, batch: int = 64,
                    test_fraction: float = 0.2, lr: float = 1e-3, torch_threads: int = 1) -> dict[str, float]:
    """Train the small CNN depth → height scan on a fixed budget; MSEs on the held-out split.
    One torch thread by default: the net is small, and on a busy 2-core machine more threads wait on
    each other (measured ~100× slower steps with 2 threads under load)."""
    from .benchmark import torch_threads as threads_ctx

    with threads_ctx(torch_threads):
        return _train(depth, scan, train_steps, seed, batch, test_fraction, lr)


def _train(depth, scan, train_steps, seed, batch, test_fraction, lr):
    import torch

    torch.manual_seed(seed)
    n = depth.shape[0]
    order = np.random.default_rng(seed).permutation(n)
    n_test = max(1, int(round(n * test_fraction)))
    test, train = order[:n_test], order[n_test:]
    x = torch.as_tensor(depth, dtype=torch.float32).unsqueeze(1)
    y = torch.as_tensor(scan, dtype=torch.float32)
    net = _height_net(tuple(depth.shape[1:]), y.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    train_t = torch.as_tensor(train)
    start = time.perf_counter()
    for _ in range(train_steps):
        pick = train_t[torch.randint(len(train_t), (min(batch, len(train_t)),), generator=gen)]
        loss = torch.nn.functional.mse_loss(net(x[pick]), y[pick])
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        mse = lambda idx: float(torch.nn.functional.mse_loss(net(x[idx]), y[idx]))  # noqa: E731
        mean = y[train].mean(0, keepdim=True)
        baseline = float(((y[test] - mean) ** 2).mean())
        return {"test_mse": mse(torch.as_tensor(test)), "train_mse": mse(train_t), "baseline_mse": baseline,
                "train_samples": int(len(train)), "test_samples": int(n_test),
                "parameters": int(sum(p.numel() for p in net.parameters())), "train_s": time.perf_counter() - start}


def pareto_front(points: Sequence[tuple[float, float]]) -> list[bool]:
    """Per point (throughput, error): True when no other point is at least as fast and as accurate and
    strictly better in one."""
    out = []
    for i, (t, e) in enumerate(points):
        dominated = any(t2 >= t and e2 <= e and (t2 > t or e2 < e) for j, (t2, e2) in enumerate(points) if j != i)
        out.append(not dominated)
    return out


def interleaved_throughput(envs: Sequence, seconds: float, rounds: int = 3, seed: int = 0) -> list[list[float]]:
    """Throughput of each env measured in `rounds` alternating slices of seconds/rounds each, so a load
    change on a shared machine hits every resolution alike; per env the list of round rates."""
    rates: list[list[float]] = [[] for _ in envs]
    for _ in range(max(1, rounds)):
        for i, env in enumerate(envs):
            rates[i].append(measure_throughput(env, seconds / max(1, rounds), seed))
    return rates


def run_study(cfg: PriorConfig, resolutions: Sequence[tuple[int, int]], out: str | Path, samples: int = 4000,
              num_envs: int = 64, seconds: float = 3.0, train_steps: int = 1500, seed: int = 0,
              num_threads: int | None = None, rounds: int = 3, log: Callable[[str], None] = print) -> dict[str, Any]:
    """The study (see the module docstring). Throughput is the best of `rounds` interleaved slices per
    resolution (the least disturbed by other load), with a no-depth env of the same config as reference."""
    from prior_common.env import LocomotionEnv
    from prior_common.env.scene import crop_fovy_deg

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    configs = [resolution_config(cfg, rows, cols) for rows, cols in resolutions]
    blind = config_from_dict(deep_merge(cfg.model_dump(mode="json"), {"sensors": {"depth": {"enabled": False}},
                                                                         "learner": {"use_depth": False},
                                                                         "env": {"curriculum": False}}), "no depth")
    envs = [LocomotionEnv(c, num_envs=num_envs, num_threads=num_threads, seed=seed) for c in configs + [blind]]
    rates = interleaved_throughput(envs, seconds, rounds, seed)
    no_depth = max(rates[-1])
    del envs[-1]
    rows_out = []
    for i, ((rows, cols), rcfg) in enumerate(zip(resolutions, configs)):
        env = envs[i]
        sps = max(rates[i])
        b = bytes_per_step(env)
        t0 = time.perf_counter()
        depth, scan = record_samples(env, samples, seed)
        record_s = time.perf_counter() - t0
        envs[i] = None  # free the batch before training
        del env
        fit = train_estimator(depth, scan, train_steps, seed)
        d = rcfg.sensors.depth
        crop_fov = crop_fovy_deg(d.fovy_deg, d.full_resolution[0], rows)
        entry = {"resolution": f"{rows}x{cols}", "rows": rows, "cols": cols,
                 "full_resolution": list(d.full_resolution), "full_fovy_deg": d.fovy_deg, "crop_fovy_deg": crop_fov,
                 "steps_per_s": sps, "steps_per_s_rounds": rates[i], "relative_to_no_depth": sps / no_depth, **b,
                 "r_v_paper_m": vertical_resolution(rows),
                 "r_v_pixel_m": vertical_resolution(rows, beta_deg=crop_fov),
                 "samples": int(depth.shape[0]), "record_s": record_s, **fit}
        log(f"[study] {rows}x{cols}: {sps:.0f} steps/s ({sps / no_depth:.0%} of no depth), {b['bytes_per_step']} B/step, "
            f"r_v {entry['r_v_paper_m']:.4f} m, test MSE {fit['test_mse']:.5f} (mean predictor {fit['baseline_mse']:.5f})")
        rows_out.append(entry)
    front = pareto_front([(r["steps_per_s"], r["test_mse"]) for r in rows_out])
    for r, f in zip(rows_out, front):
        r["pareto"] = f
    result = {
        "settings": {"preset": cfg.name, "samples": samples, "envs": num_envs, "throughput_seconds": seconds,
                     "throughput_rounds": rounds, "train_steps": train_steps, "batch": 64, "seed": seed,
                     "threads": num_threads, "torch_threads": 1},
        "nominal_camera": {"z0_m": Z0, "alpha_deg": ALPHA_DEG, "beta_deg": BETA_DEG,
                           "r_v_36_m": vertical_resolution(36)},
        "no_depth_steps_per_s": no_depth,
        "resolutions": rows_out,
    }
    (out / "depth_res.json").write_text(json.dumps(result, indent=2))
    plot_pareto(rows_out, out / "pareto.png", title=f"depth resolution on {cfg.name}: {samples} samples, "
                                                    f"{train_steps} steps; no depth {no_depth:.0f} steps/s")
    return result


def plot_pareto(rows: Sequence[dict], out: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8))
    x = [r["steps_per_s"] for r in rows]
    y = [r["test_mse"] for r in rows]
    ax.scatter(x, y, s=40, c=["C3" if r.get("pareto") else "C0" for r in rows], zorder=3)
    front = sorted((xi, yi) for xi, yi, r in zip(x, y, rows) if r.get("pareto"))
    if len(front) > 1:
        ax.plot(*zip(*front), color="C3", lw=1, alpha=0.7, label="Pareto front")
    for r, xi, yi in zip(rows, x, y):
        ax.annotate(f"{r['resolution']}\nr_v {100 * r['r_v_paper_m']:.1f} cm", (xi, yi), textcoords="offset points",
                    xytext=(6, 4), fontsize=8)
    baseline = [r["baseline_mse"] for r in rows]
    if baseline:
        ax.axhline(float(np.mean(baseline)), color="0.6", ls="--", lw=1, label="predict the mean")
    ax.set_xlabel("simulation throughput (control steps / s, all envs)")
    ax.set_ylabel("height-scan reconstruction test MSE")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.margins(x=0.25, y=0.2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
