"""The Z1's left/right mirror (prior_common/robot/symmetry.py) on torch tensors, for the two places
that mirror the actor's inputs and outputs: PPO's mirror loss (on stored histories) and
SymmetricPolicy (on each step's frames). A history mirrors frame by frame, so one map serves both:
proprio and actions through `x[..., perm] * sign`, the phase half a cycle on, depth flipped
left-right (the camera sits on the sagittal plane); the teacher's privileged inputs too: the base
velocity with y negated, the height scan's columns (y, left positive) reversed."""

from __future__ import annotations

import torch

from prior_common.robot import symmetry

from services.learner.models.obs_layout import BASE_LIN_VEL, DEPTH, DEPTH_HISTORY, HEIGHT_SCAN, PHASE, PROPRIO, PROPRIO_HISTORY


class Mirror:
    def __init__(self, device: torch.device | str = "cpu", height_scan_shape: tuple[int, int] = (17, 11)) -> None:
        self.height_scan_shape = height_scan_shape  # (rows along the heading, cols along y)
        def as_tensor(x, dtype=torch.float32):
            return torch.as_tensor(x, dtype=dtype, device=device)

        self._proprio = as_tensor(symmetry.PROPRIO_PERM, torch.long), as_tensor(symmetry.PROPRIO_SIGN)
        self._actions = as_tensor(symmetry.LEG_PERM, torch.long), as_tensor(symmetry.LEG_SIGN)

    def proprio(self, x: torch.Tensor) -> torch.Tensor:
        """o_t (…, 45), one frame or a history."""
        perm, sign = self._proprio
        return x[..., perm] * sign

    def actions(self, a: torch.Tensor) -> torch.Tensor:
        """The 12 leg actions (…, 12)."""
        perm, sign = self._actions
        return a[..., perm] * sign

    def observation(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The mirrored robot's actor inputs: frames (proprio, phase, depth) or histories
        (proprio_history, phase, depth_history); other keys are left out."""
        out = {PHASE: symmetry.mirror_phase(obs[PHASE])}
        for key in (PROPRIO, PROPRIO_HISTORY):
            if key in obs:
                out[key] = self.proprio(obs[key])
        for key in (DEPTH, DEPTH_HISTORY):
            if key in obs:
                out[key] = obs[key].flip(-1)
        if BASE_LIN_VEL in obs:
            out[BASE_LIN_VEL] = obs[BASE_LIN_VEL] * torch.tensor([1.0, -1.0, 1.0], device=obs[BASE_LIN_VEL].device)
        if HEIGHT_SCAN in obs:
            scan = obs[HEIGHT_SCAN]
            out[HEIGHT_SCAN] = scan.unflatten(-1, self.height_scan_shape).flip(-1).flatten(-2)
        return out
