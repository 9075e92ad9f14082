"""Termination terms: small pure functions of the batched state after a control step, (N,) bool each.

Each term is registered by name (TERMINATION_REASONS, in registration order) and reads its parameters
from the config's env.termination (TerminationConfig). An episode ends as a failure when any term is
true; the env logs each term's share of the episodes that ended as `termination/<name>`. The time-out
is no term: it ends an episode without failing it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from prior_common.config.schema import TerminationConfig


@dataclass
class TerminationState:
    """What the termination terms see after a control step (numpy, N envs). Unsanitised: a diverged
    sim's NaNs are there for `diverged` to see."""

    projected_gravity: np.ndarray  # (N, 3)
    base_height: np.ndarray  # (N,) above the terrain under the base
    base_contact: np.ndarray  # (N, B) pelvis and torso contact sensors (> 0: touching)
    qpos: np.ndarray  # (N, nq)
    qvel: np.ndarray  # (N, nv)
    sim_error: np.ndarray  # (N,) bool: the physics step failed for these sims


TerminationFn = Callable[[TerminationState, TerminationConfig], np.ndarray]
TERMINATION_FUNCTIONS: dict[str, TerminationFn] = {}


def termination(fn: TerminationFn) -> TerminationFn:
    TERMINATION_FUNCTIONS[fn.__name__] = fn
    return fn


@termination
def base_contact(s, t):
    """The pelvis or the torso touches something (off with `base_contact: false`)."""
    if not t.base_contact:
        return np.zeros(s.base_height.shape[0], dtype=bool)
    return np.any(s.base_contact > 0, axis=1)


@termination
def tilt(s, t):
    """The base tilts more than `max_tilt_rad` from upright."""
    return s.projected_gravity[:, 2] > -np.cos(t.max_tilt_rad)


@termination
def low_base(s, t):
    """The base is less than `min_base_height` above the terrain under it."""
    return s.base_height < t.min_base_height


@termination
def diverged(s, t):
    """The sim blew up: its step failed, its state is not finite, or a speed is past `max_qvel`."""
    finite = np.all(np.isfinite(s.qpos), axis=1) & np.all(np.isfinite(s.qvel), axis=1)
    return s.sim_error | ~finite | np.any(np.abs(s.qvel) > t.max_qvel, axis=1)


TERMINATION_REASONS = tuple(TERMINATION_FUNCTIONS)


def compute_terminations(state: TerminationState, cfg: TerminationConfig):
    """(failed (N,) bool: any term, {reason: (N,) bool} of every term)."""
    reasons = {name: fn(state, cfg) for name, fn in TERMINATION_FUNCTIONS.items()}
    return np.logical_or.reduce(list(reasons.values())), reasons
