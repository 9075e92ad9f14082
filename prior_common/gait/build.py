"""build_library: motion sources → versioned template library (.npz).

Sources: the Schwartz 2008 json (five speed bins), GMR pickles (.pkl) and .npz clips (one
template each, at the clip's own speed), or folders holding such files. The standing template
is DEFAULT_POSE's legs with both feet down, its period that of the slowest walk.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prior_common.gait.config import GaitConfig
from prior_common.gait.loaders import load_motion, load_schwartz
from prior_common.gait.preprocess import template_from_clip, template_from_cycle
from prior_common.gait.templates import STAND_NAME, GaitLibrary, GaitTemplate
from prior_common.robot.constants import DEFAULT_POSE, LEG_JOINT_NAMES

MOTION_SUFFIXES = (".json", ".pkl", ".pickle", ".npz")


def _expand(sources) -> list[Path]:
    paths = []
    for s in [sources] if isinstance(sources, (str, Path)) else sources:
        p = Path(s)
        if p.is_dir():
            paths += sorted(f for f in p.iterdir() if f.suffix.lower() in MOTION_SUFFIXES)
        elif p.is_file():
            paths.append(p)
        else:
            raise FileNotFoundError(p)
    if not paths:
        raise ValueError(f"no motion files in {sources}")
    return paths


def standing_template(period: float, num_phase: int) -> GaitTemplate:
    pose = np.array([DEFAULT_POSE.get(j, 0.0) for j in LEG_JOINT_NAMES])
    n = num_phase + 1
    return GaitTemplate(
        name=STAND_NAME, nominal_speed=0.0, period=float(period),
        theta=np.tile(pose, (n, 1)), dtheta=np.zeros((n, 12)), v=np.zeros((n, 3)), omega=np.zeros((n, 3)),
        contact_mu=np.array([0.5, 0.5]), contact_sigma=np.array([0.5, 0.5]),
    )


def build_library(sources: str | Path | Sequence[str | Path], out: str | Path | None = None,
                  cfg: GaitConfig | None = None) -> GaitLibrary:
    cfg = cfg or GaitConfig()
    walks: list[GaitTemplate] = []
    paths = _expand(sources)
    for path in paths:
        if path.suffix.lower() == ".json":
            for c in load_schwartz(path, cfg):
                walks.append(template_from_cycle(
                    c.name, c.theta, c.period, c.nominal_speed, c.contact_mu, c.contact_sigma,
                    cfg.preprocess, v=c.v, omega=c.omega))
        else:
            walks.append(template_from_clip(load_motion(path), cfg))
    walks.sort(key=lambda t: t.nominal_speed)
    slow = [t.name for t in walks if t.nominal_speed <= cfg.v_th]
    if slow:
        raise ValueError(f"templates {slow} are at or below the standing threshold v_th={cfg.v_th} m/s")
    lib = GaitLibrary(
        stand=standing_template(walks[0].period, cfg.preprocess.num_phase_samples),
        walks=tuple(walks),
        source=", ".join(p.name for p in paths),
        build_info={
            "robot_leg_length_m": cfg.robot_leg_length_m,
            "human": cfg.human.model_dump(mode="json"),
            "clip": cfg.clip.model_dump(mode="json"),
            "preprocess": cfg.preprocess.model_dump(mode="json"),
        },
    )
    if out is not None:
        lib.save(out)
    return lib
