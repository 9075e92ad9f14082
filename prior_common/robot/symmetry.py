"""Mirror symmetry of the Z1 about its sagittal plane (y → −y), as index permutations and signs.

Mirroring swaps left and right and negates every roll and yaw angle (constants.py: both legs use
the same axes, so a mirrored roll or yaw has the opposite sign); pitch, knee and elbow angles keep
theirs. On vectors in the base frame: positions/linear velocities (x, −y, z), angular velocities
(−x, y, −z). A mirrored vector is `x[..., perm] * sign`; each map is its own inverse.

Used by the learner's symmetry loss (the policy of the mirrored observation, mirrored back, should
be the policy) and by tests that step a mirrored state.
"""

from __future__ import annotations

import numpy as np

from prior_common.robot import constants as C

_SIDES = {"left": "right", "right": "left"}


def joint_mirror(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) over joints given by name: x_mirrored = x[perm] * sign."""
    index = {n: i for i, n in enumerate(names)}
    perm, sign = [], []
    for name in names:
        side, _, rest = name.partition("_")
        other = f"{_SIDES[side]}_{rest}" if side in _SIDES else name
        perm.append(index[other])
        sign.append(-1.0 if ("roll" in name or "yaw" in name) else 1.0)
    return np.array(perm), np.array(sign)


LEG_PERM, LEG_SIGN = joint_mirror(C.LEG_JOINT_NAMES)  # the 12 actions, leg q and q̇
JOINT_PERM, JOINT_SIGN = joint_mirror(C.JOINT_NAMES)  # all 23 actuated joints
LINEAR_SIGN = np.array([1.0, -1.0, 1.0])  # base-frame linear vectors (velocity, gravity)
ANGULAR_SIGN = np.array([-1.0, 1.0, -1.0])  # base-frame angular velocity
COMMAND_SIGN = np.array([1.0, -1.0, -1.0])  # (vx, vy, wz)


def _proprio_mirror() -> tuple[np.ndarray, np.ndarray]:
    parts = {"ang_vel": (np.arange(3), ANGULAR_SIGN), "projected_gravity": (np.arange(3), LINEAR_SIGN),
             "command": (np.arange(3), COMMAND_SIGN), "joint_pos": (LEG_PERM, LEG_SIGN),
             "joint_vel": (LEG_PERM, LEG_SIGN), "prev_action": (LEG_PERM, LEG_SIGN)}
    perm, sign, start = [], [], 0
    for name, size in C.PROPRIO_LAYOUT:
        p, s = parts[name]
        assert len(p) == size, name
        perm.append(start + p)
        sign.append(s)
        start += size
    return np.concatenate(perm), np.concatenate(sign)


PROPRIO_PERM, PROPRIO_SIGN = _proprio_mirror()  # o_t (45)


def mirror_phase(phase):
    """The gait phase of the mirrored robot: the right heel strikes at φ = 0.5, so shift by half a cycle."""
    return (phase + 0.5) % 1.0
