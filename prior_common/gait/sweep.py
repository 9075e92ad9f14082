"""Speed-ramp check of the generator: forward command 0 → max → 0 (triangle), one env.

Per control step the change of θ_d splits into
    θ_d(φ', u') − θ_d(φ, u) = [θ_d(φ', u') − θ_d(φ', u)]  +  [θ_d(φ', u) − θ_d(φ, u)]
                                command-induced jump          motion along the gait
"max_step_jump_rad" is the largest command-induced part over all joints and steps: the
discontinuity a speed change (template switch, standing threshold) puts into the reference.
"max_step_change_rad" is the whole per-step change; it is dominated by the gait itself
(the knee swings at up to ~8 rad/s, i.e. ~0.17 rad per 20 ms step at the fastest template).
"""

from __future__ import annotations

import numpy as np

from prior_common.gait.generator import GaitGenerator


def ramp_commands(max_speed: float, duration_s: float, rate_hz: float) -> np.ndarray:
    """(steps+1, 3) forward commands rising linearly to max_speed at half time, back to 0."""
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    vx = max_speed * (1.0 - np.abs(2.0 * t / duration_s - 1.0))
    return np.stack([vx, np.zeros_like(vx), np.zeros_like(vx)], axis=1)


def run_ramp(gen: GaitGenerator, commands: np.ndarray) -> dict[str, np.ndarray]:
    """Drive a 1-env generator through commands; returns per-step histories and jumps."""
    keys = ("theta_d", "phase", "contact_ref", "stance_ratio", "period")
    gen.reset(phase=0.0, commands=commands[:1])
    hist = {k: [getattr(gen, k)[0]] for k in keys}
    jumps = [0.0]
    for prev_cmd, cmd in zip(commands[:-1], commands[1:]):
        gen.step(cmd[None])
        same_phase_old_cmd = gen.evaluate(gen.phase, prev_cmd[None])["theta_d"]
        jumps.append(float(np.abs(gen.theta_d - same_phase_old_cmd).max()))
        for k in keys:
            hist[k].append(getattr(gen, k)[0])
    out = {k: np.array(v) for k, v in hist.items()}
    out["jump"] = np.array(jumps)
    out["commands"] = commands
    return out


def sweep_report(gen: GaitGenerator, max_speed: float | None = None,
                 duration_s: float = 10.0, rate_hz: float = 50.0) -> dict:
    """The `prior gait sweep` JSON: smoothness of a 0 → max → 0 ramp and the stance ratios."""
    if abs(gen.dt - 1.0 / rate_hz) > 1e-12:
        raise ValueError(f"generator dt {gen.dt} does not match rate {rate_hz} Hz")
    speeds = gen.library.nominal_speeds
    max_speed = float(speeds[-1] if max_speed is None else max_speed)
    commands = ramp_commands(max_speed, duration_s, rate_hz)
    h = run_ramp(gen, commands)
    zero = np.zeros((1, 3))
    at_zero = gen.evaluate(np.array([0.37]), zero)
    standing_at_zero = bool(at_zero["standing"][0] and np.array_equal(at_zero["theta_d"][0], gen.theta_stand)
                            and np.array_equal(h["theta_d"][0], gen.theta_stand)
                            and np.array_equal(h["theta_d"][-1], gen.theta_stand))
    return {
        "max_step_jump_rad": float(h["jump"].max()),
        "max_step_change_rad": float(np.abs(np.diff(h["theta_d"], axis=0)).max()),
        "standing_at_zero": standing_at_zero,
        "stance_ratio": {f"{t.nominal_speed:.3f}": round(t.stance_ratio, 4) for t in gen.library.walks},
        "period_s": {f"{t.nominal_speed:.3f}": round(t.period, 4) for t in gen.library.walks},
        "max_speed_mps": max_speed,
        "v_th_mps": gen.cfg.v_th,
        "steps": len(commands) - 1,
        "dt_s": gen.dt,
    }
