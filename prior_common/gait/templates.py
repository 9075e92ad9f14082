"""Gait templates D_robot_clip = {θ, θ̇, v, ω, c, T} and the versioned library file.

A template is one periodic gait cycle sampled at P+1 phases φ_k = k/P (k = 0..P; the last
sample repeats the first, so θ(0) = θ(1)). Phase 0 is the left heel strike. Joint arrays are
absolute Z1 leg-joint angles in LEG_JOINT_NAMES order. Contact info per foot (left, right):
μ = centre of the stance interval in phase, σ = its half-width, so the foot is down where the
wrapped distance |φ − μ| ≤ σ and the stance ratio is 2σ.

Library file (.npz, no pickles): templates stacked along axis 0 with the standing template
first (name "stand"), then walking templates by rising nominal speed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from prior_common.robot.constants import LEG_JOINT_NAMES

FORMAT_VERSION = 1
STAND_NAME = "stand"


@dataclass(frozen=True)
class GaitTemplate:
    name: str
    nominal_speed: float  # m/s (gait speed s, see config.py)
    period: float  # s, one full stride (left heel strike to left heel strike)
    theta: np.ndarray  # (P+1, 12) rad
    dtheta: np.ndarray  # (P+1, 12) rad/s, periodic derivative
    v: np.ndarray  # (P+1, 3) m/s, base linear velocity in the base frame
    omega: np.ndarray  # (P+1, 3) rad/s, base angular velocity in the base frame
    contact_mu: np.ndarray  # (2,) phase of the stance centre (left, right)
    contact_sigma: np.ndarray  # (2,) stance half-width in phase (left, right)

    @property
    def num_phase_samples(self) -> int:
        return self.theta.shape[0] - 1

    @property
    def stance_ratio(self) -> float:
        return float(np.mean(2.0 * self.contact_sigma))


@dataclass(frozen=True)
class GaitLibrary:
    stand: GaitTemplate
    walks: tuple[GaitTemplate, ...]  # by rising nominal speed
    source: str = ""
    build_info: dict = field(default_factory=dict)
    joint_names: tuple[str, ...] = LEG_JOINT_NAMES

    def __post_init__(self):
        speeds = [t.nominal_speed for t in self.walks]
        if not self.walks or any(b <= a for a, b in zip(speeds, speeds[1:])):
            raise ValueError(f"walking templates need strictly rising nominal speeds, got {speeds}")
        if tuple(self.joint_names) != LEG_JOINT_NAMES:
            raise ValueError(f"library joint order {self.joint_names} is not LEG_JOINT_NAMES")

    @property
    def all(self) -> tuple[GaitTemplate, ...]:
        return (self.stand, *self.walks)

    @property
    def nominal_speeds(self) -> np.ndarray:
        return np.array([t.nominal_speed for t in self.walks])

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        ts = self.all
        arrays = {
            "format_version": np.array(FORMAT_VERSION),
            "source": np.array(self.source),
            "build_info": np.array(json.dumps(self.build_info, sort_keys=True)),
            "joint_names": np.array(self.joint_names),
            "names": np.array([t.name for t in ts]),
            "nominal_speed": np.array([t.nominal_speed for t in ts]),
            "period": np.array([t.period for t in ts]),
        }
        for key in ("theta", "dtheta", "v", "omega", "contact_mu", "contact_sigma"):
            arrays[key] = np.stack([getattr(t, key) for t in ts])
        with open(path, "wb") as f:  # np.savez_compressed would append .npz to other suffixes
            np.savez_compressed(f, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "GaitLibrary":
        with np.load(Path(path), allow_pickle=False) as z:
            version = int(z["format_version"])
            if version != FORMAT_VERSION:
                raise ValueError(f"{path}: library format {version}, this code reads {FORMAT_VERSION}")
            names = [str(n) for n in z["names"]]
            if names[0] != STAND_NAME:
                raise ValueError(f"{path}: first template must be {STAND_NAME!r}, got {names[0]!r}")
            ts = [
                GaitTemplate(
                    name=name, nominal_speed=float(z["nominal_speed"][i]), period=float(z["period"][i]),
                    theta=z["theta"][i], dtheta=z["dtheta"][i], v=z["v"][i], omega=z["omega"][i],
                    contact_mu=z["contact_mu"][i], contact_sigma=z["contact_sigma"][i],
                )
                for i, name in enumerate(names)
            ]
            return cls(
                stand=ts[0], walks=tuple(ts[1:]), source=str(z["source"]),
                build_info=json.loads(str(z["build_info"])),
                joint_names=tuple(str(n) for n in z["joint_names"]),
            )


def libraries_equal(a: GaitLibrary, b: GaitLibrary, atol: float = 1e-12) -> bool:
    """Same templates (names, speeds, periods, all arrays within atol)."""
    if [t.name for t in a.all] != [t.name for t in b.all]:
        return False
    for ta, tb in zip(a.all, b.all):
        for key in ("nominal_speed", "period", "theta", "dtheta", "v", "omega", "contact_mu", "contact_sigma"):
            if not np.allclose(getattr(ta, key), getattr(tb, key), rtol=0.0, atol=atol):
                return False
    return True
