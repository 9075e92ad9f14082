"""`prior gait plot`: the templates per speed and the blended reference during a speed ramp."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prior_common.gait.generator import GaitGenerator
from prior_common.gait.sweep import ramp_commands, run_ramp
from prior_common.robot.constants import LEG_JOINT_NAMES

MAIN_JOINTS = ("left_hip_pitch", "left_hip_roll", "left_knee", "left_ankle_pitch")
RAMP_JOINTS = ("left_hip_pitch", "left_knee", "left_ankle_pitch")


def plot_gait(gen: GaitGenerator, out: str | Path, duration_s: float = 10.0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lib = gen.library
    fig = plt.figure(figsize=(16, 11), constrained_layout=True)
    grid = fig.add_gridspec(3, len(MAIN_JOINTS), height_ratios=[1.2, 0.7, 1.1])
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(lib.walks)))
    phase = np.linspace(0, 100, lib.stand.theta.shape[0])

    for col, joint in enumerate(MAIN_JOINTS):
        ax = fig.add_subplot(grid[0, col])
        j = LEG_JOINT_NAMES.index(joint)
        for t, c in zip(lib.walks, colours):
            ax.plot(phase, t.theta[:, j], color=c,
                    label=f"{t.name}: {t.nominal_speed:.2f} m/s, T {t.period:.2f} s, ρ {t.stance_ratio:.2f}")
            ax.axvline(100 * 2 * t.contact_sigma[0], color=c, lw=0.8, ls=":")
        ax.plot(phase, lib.stand.theta[:, j], "k--", label="stand (default pose)")
        ax.set_title(f"{joint} template")
        ax.set_xlabel("gait phase φ (% of stride, 0 = left heel strike)")
        ax.set_ylabel("rad")
        ax.grid(alpha=0.3)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncol=len(labels), fontsize=9,
               title="templates per speed (dotted verticals: left toe-off, i.e. the end of the stance phase)",
               title_fontsize=9)

    rate = 1.0 / gen.dt
    h = run_ramp(gen, ramp_commands(float(lib.nominal_speeds[-1]), duration_s, rate))
    t = np.arange(len(h["phase"])) * gen.dt

    ax = fig.add_subplot(grid[1, :])
    ax.plot(t, h["commands"][:, 0], "k", label="command vx (m/s)")
    ax.plot(t, h["period"], "tab:purple", label="period T (s)")
    ax.plot(t, h["stance_ratio"], "tab:orange", label="stance ratio ρ")
    ax.plot(t, h["phase"], color="0.6", lw=0.8, label="phase φ")
    ax.axhline(gen.cfg.v_th, color="tab:red", lw=0.8, ls=":", label=f"standing threshold v_th = {gen.cfg.v_th} m/s")
    ax.set_title("speed ramp 0 → max → 0 (the reference below is blended from the templates above)")
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(0.0, 1.45 * max(h["commands"][:, 0].max(), h["period"].max(), 1.0))
    ax.legend(fontsize=8, ncol=5, loc="upper left")
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(grid[2, :], sharex=ax)
    for joint, c in zip(RAMP_JOINTS, ("tab:blue", "tab:green", "tab:brown")):
        ax.plot(t, h["theta_d"][:, LEG_JOINT_NAMES.index(joint)], color=c, label=f"θ_d {joint}")
    low = ax.get_ylim()[0]
    for k, (name, c) in enumerate((("left", "tab:blue"), ("right", "tab:red"))):
        y0 = low - 0.12 * (k + 1)
        ax.fill_between(t, y0, y0 + 0.1 * h["contact_ref"][:, k], color=c, alpha=0.5, step="mid",
                        label=f"{name} foot contact r(φ)")
    top = h["theta_d"][:, [LEG_JOINT_NAMES.index(j) for j in RAMP_JOINTS]].max()
    ax.set_ylim(low - 0.3, top + 0.45)
    ax.set_xlabel(f"time (s), {rate:.0f} Hz control")
    ax.set_ylabel("rad")
    ax.set_title(f"blended reference during the ramp (largest command-induced step jump "
                 f"{h['jump'].max():.3f} rad)")
    ax.legend(fontsize=8, ncol=5, loc="upper left")
    ax.grid(alpha=0.3)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
