"""The viewer's uplot plots and the rolling time series behind them: the selected robot's velocity
and gait phase, the reward terms, the episode return and the training's mean reward."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from prior_common.protocol.messages import EpisodeFrame

VELOCITY_SERIES = ("vx cmd", "vx true", "vx est", "vy cmd", "vy true", "vy est")  # the selected robot's plot
RETURN_SERIES = ["selected env", "mean of watched"]
PALETTE = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324", "#469990",
           "#800000", "#808000", "#000075", "#a9a9a9", "#bfef45", "#fabed4", "#dcbeff", "#aaffc3", "#ffd8b1"]


@dataclass
class History:
    """Rolling time series (x = seconds of wall time) for the uplot panels."""

    window_s: float
    t: deque = field(default_factory=deque)
    values: dict[str, deque] = field(default_factory=dict)

    def add(self, t: float, values: dict[str, float]) -> None:
        for name in values:
            if name not in self.values:
                self.values[name] = deque([math.nan] * len(self.t))
        self.t.append(t)
        for name, series in self.values.items():
            v = values.get(name, math.nan)
            series.append(float(v) if v is not None and math.isfinite(v) else math.nan)
        while self.t and self.t[0] < t - self.window_s:
            self.t.popleft()
            for series in self.values.values():
                series.popleft()

    def clear(self) -> None:
        self.t.clear()
        self.values.clear()

    def arrays(self, names: list[str], now: float | None = None) -> tuple[np.ndarray, ...]:
        """(x, *series); x relative to `now` (seconds ago, ≤ 0) unless now is None."""
        x = np.asarray(self.t, np.float64) - (0.0 if now is None else now)
        out = [x]
        for n in names:
            a = np.asarray(self.values.get(n, [math.nan] * len(x)), np.float64)
            if a.size and np.isnan(a).any():  # uplot draws gaps for null; forward-fill for msgpack
                idx = np.where(~np.isnan(a), np.arange(a.size), 0)
                np.maximum.accumulate(idx, out=idx)
                a = a[idx]
                a[np.isnan(a)] = 0.0
            out.append(a)
        return tuple(out)


def add_uplot(gui: Any, names: list[str], title: str, *, dashes: set[str] = frozenset(), height: int = 160,
              x_label: str = "s", order: float | None = None, data: tuple[np.ndarray, ...] | None = None) -> Any:
    series = [viser.uplot.Series(label=x_label)]
    for i, n in enumerate(names):
        s = viser.uplot.Series(label=n, stroke=PALETTE[i % len(PALETTE)], width=1.5)
        if n in dashes:
            s["dash"] = [6, 4]
        series.append(s)
    if data is None:
        data = tuple(np.zeros(1) for _ in range(len(names) + 1))
    return gui.add_uplot(data, tuple(series), title=title, height=height, order=order,
                         scales={"x": viser.uplot.Scale(time=False, auto=True)}, legend=viser.uplot.Legend(show=True))


class Plots:
    """The histories and their plots; the plots are added where the panels' layout puts them."""

    def __init__(self, gui: Any, history_s: float):
        self.gui = gui
        self.motion = History(12.0)
        self.rewards = History(history_s)
        self.returns = History(history_s)
        self.training = History(float("inf"))
        self._reward_names: list[str] = []

    def add_robot_plots(self) -> None:
        self.velocity = add_uplot(self.gui, list(VELOCITY_SERIES), "base velocity (m/s)", dashes={"vx cmd", "vy cmd"},
                                  height=170)
        self.phase = add_uplot(self.gui, ["phase"], "reference gait phase φ", height=110)

    def add_training_plots(self, tab: Any) -> None:
        self._tab = tab
        self.train = add_uplot(self.gui, ["mean reward"], "mean reward per iteration", height=140, x_label="iteration")
        self.reward = add_uplot(self.gui, ["(none)"], "reward terms (mean over envs, per step)", height=230)
        self.ret = add_uplot(self.gui, RETURN_SERIES, "episode return (running)", height=140)

    def record(self, frame: EpisodeFrame, sel: int, est: np.ndarray | None, t: float) -> None:
        """One frame's values: row `sel` is the selected robot, `est` its estimated velocity."""
        values: dict[str, float] = {}
        if frame.command is not None:
            values["vx cmd"], values["vy cmd"] = float(frame.command[sel, 0]), float(frame.command[sel, 1])
        if frame.base_lin_vel is not None:
            values["vx true"], values["vy true"] = float(frame.base_lin_vel[sel, 0]), float(frame.base_lin_vel[sel, 1])
        if est is not None:
            values["vx est"] = float(est[0])
            if est.size > 1:
                values["vy est"] = float(est[1])
        if frame.phase is not None:
            values["phase"] = float(frame.phase[sel])
        self.motion.add(t, values)
        self.rewards.add(t, dict(frame.reward_terms))
        if frame.episode_return is not None:
            self.returns.add(t, {"selected env": float(frame.episode_return[sel]),
                                 "mean of watched": float(np.mean(frame.episode_return))})

    def clear_episodes(self) -> None:
        """Forget the series of the frames (another server is shown now); the training curve stays."""
        self.motion.clear()
        self.rewards.clear()
        self.returns.clear()

    def add_iteration(self, iteration: float, mean_reward: float) -> None:
        hist = self.training
        if not hist.t or iteration > hist.t[-1]:
            hist.add(float(iteration), {"mean reward": float(mean_reward)})
        elif iteration < hist.t[-1]:  # a new run
            hist.clear()
            hist.add(float(iteration), {"mean reward": float(mean_reward)})

    def update(self, now: float) -> None:
        h = self.motion
        if h.t:
            self.velocity.data = h.arrays(list(VELOCITY_SERIES), now)
            self.phase.data = h.arrays(["phase"], now)
        names = sorted(self.rewards.values)
        if names and self.rewards.t:
            data = self.rewards.arrays(names, now)
            if names != self._reward_names:  # a new set of terms: a new plot in the old one's place
                self._reward_names = names
                old = self.reward
                with self._tab:
                    self.reward = add_uplot(self.gui, names, "reward terms (mean over envs, per step)", height=230,
                                            order=old.order, data=data)
                old.remove()
            else:
                self.reward.data = data
        if self.returns.t:
            self.ret.data = self.returns.arrays(RETURN_SERIES, now)

    def update_training(self) -> None:
        if len(self.training.t) >= 1:
            self.train.data = self.training.arrays(["mean reward"])
