"""One pydantic tree for the whole system: robot, terrain, sensors, commands, randomisation,
rewards, gait, env timing and the learner. Presets (presets/*.yaml) override its defaults."""

from __future__ import annotations

import math

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from prior_common.config.learner import LearnerConfig
from prior_common.gait.config import GaitConfig
from prior_common.robot import constants as C
from prior_common.terrain.config import TerrainConfig


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


Range = tuple[float, float]


def _check_range(value: Range, name: str) -> Range:
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{name} must be a finite (low, high) with low <= high, got {value}")
    return value


class RobotConfig(Strict):
    kp: float = Field(C.KP_DEFAULT, gt=0, description="Default PD stiffness (N·m/rad).")
    kd: float = Field(C.KD_DEFAULT, ge=0, description="Default PD damping (N·m·s/rad).")
    kp_overrides: dict[str, Annotated[float, Field(gt=0)]] = Field(
        default_factory=lambda: dict(C.KP_OVERRIDES), description="Per-joint Kp (see robot/constants.py for why).")
    kd_overrides: dict[str, Annotated[float, Field(ge=0)]] = Field(
        default_factory=lambda: dict(C.KD_OVERRIDES), description="Per-joint Kd.")
    action_scale: float = Field(0.25, gt=0, description="θ_target = θ_default + action_scale · a (rad).")
    clip_actions: float = Field(10.0, gt=0, description="Actions are clipped to ±this before scaling.")

    @field_validator("kp_overrides", "kd_overrides")
    @classmethod
    def _known_joints(cls, value: dict[str, float], info):
        unknown = sorted(set(value) - set(C.JOINT_NAMES))
        if unknown:
            raise ValueError(f"{info.field_name}: unknown joint(s) {unknown}")
        return value


class DepthConfig(Strict):
    enabled: bool = True
    full_resolution: tuple[int, int] = Field((45, 80), description="(rows, cols) of the camera footprint.")
    crop: tuple[int, int] = Field((36, 64), description="(rows, cols) of the centred window that is kept and cast.")
    fovy_deg: float = Field(58.0, gt=0, lt=180, description="Vertical FOV of the full footprint.")
    rate_hz: float = Field(30.0, gt=0, description="Depth refresh rate (camera rangefinder interval).")
    delay_s: float = Field(0.0, ge=0, le=1.0,
                           description="Sensor latency (rangefinder delay; its history is kept per env).")
    near: float = Field(0.0, ge=0, description="Depth (m) mapped to 0.")
    far: float = Field(3.0, gt=0, description="Depth (m) mapped to 1; misses read as far.")
    bias: Range = Field((-0.04, 0.04), description="Per-episode depth bias U(low, high) (m).")
    noise_std: float = Field(0.02, ge=0, description="Per-pixel Gaussian noise σ (m).")
    hole_prob: float = Field(0.03, ge=0, le=1, description="Probability a pixel reads as a hole (far).")

    _bias = field_validator("bias")(lambda v: _check_range(v, "sensors.depth.bias"))

    @model_validator(mode="after")
    def _crop_fits(self):
        (fr, fc), (cr, cc) = self.full_resolution, self.crop
        if cr > fr or cc > fc or min(cr, cc) < 1:
            raise ValueError(f"depth.crop {self.crop} must fit inside depth.full_resolution {self.full_resolution}")
        if self.far <= self.near:
            raise ValueError("depth.far must be greater than depth.near")
        return self


MAX_HEIGHT_SCAN_POINTS = 16384  # 88× the 17 × 11 here (2 cm over a 2.5 × 1.6 m footprint fits); more is a typo


class HeightScanConfig(Strict):
    size: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]] = Field(
        (1.6, 1.0), description="(length along heading, width) of the grid (m).")
    resolution: float = Field(0.1, gt=0, description="Grid spacing (m).")
    offset: float = Field(0.5, description="Value is clip(base_z − offset − h, −1, 1).")

    @model_validator(mode="after")
    def _a_grid(self):
        rows, cols = self.shape
        if rows * cols > MAX_HEIGHT_SCAN_POINTS:
            raise ValueError(f"sensors.height_scan: size {self.size} at resolution {self.resolution} is "
                             f"{rows} × {cols} points, over {MAX_HEIGHT_SCAN_POINTS}")
        return self

    @property
    def shape(self) -> tuple[int, int]:
        return (int(round(self.size[0] / self.resolution)) + 1, int(round(self.size[1] / self.resolution)) + 1)


class NoiseConfig(Strict):
    """Uniform observation noise U(±x) per channel (before the observation scales)."""

    enabled: bool = True
    ang_vel: float = Field(0.2, ge=0)
    gravity: float = Field(0.05, ge=0)
    joint_pos: float = Field(0.01, ge=0)
    joint_vel: float = Field(1.5, ge=0)
    height_scan: float = Field(0.0, ge=0)


class SensorsConfig(Strict):
    depth: DepthConfig = DepthConfig()
    height_scan: HeightScanConfig = HeightScanConfig()
    noise: NoiseConfig = NoiseConfig()


class CommandConfig(Strict):
    lin_vel_x: Range = Field((-0.5, 1.0), description="Forward command range (m/s).")
    lin_vel_y: Range = Field((-0.3, 0.3), description="Lateral command range (m/s).")
    ang_vel_z: Range = Field((-0.5, 0.5), description="Yaw-rate command range (rad/s).")
    standing_fraction: float = Field(0.1, ge=0, le=1, description="Share of episodes commanded to stand still.")
    resample_s: float = Field(10.0, gt=0, description="Commands are resampled every this many seconds.")
    min_speed: float = Field(0.2, ge=0, description="Walking commands below this norm are set to zero (stand).")
    heading_fraction: float = Field(
        0.0, ge=0, le=1,
        description="Share of walking commands that steer to a heading drawn uniformly in (-π, π] instead of a fixed "
        "yaw rate: ω_z = clip(heading_stiffness · wrap(heading − yaw), ang_vel_z) every step (Isaac Lab's heading "
        "command). A robot that turns away from an obstacle is then told to turn back.")
    heading_stiffness: float = Field(0.5, gt=0, description="Heading command: yaw rate (rad/s) per rad of heading error.")

    _ranges = field_validator("lin_vel_x", "lin_vel_y", "ang_vel_z")(lambda v, info: _check_range(v, info.field_name))

    @model_validator(mode="after")
    def _some_walking(self):
        fastest = math.hypot(max(map(abs, self.lin_vel_x)), max(map(abs, self.lin_vel_y)))
        if fastest > 0 and self.min_speed > fastest:
            raise ValueError(f"commands.min_speed {self.min_speed} is over the fastest command the ranges allow "
                             f"({fastest:.3f} m/s): every walking command would be set to zero (lower it, or set "
                             "the planar ranges to 0 to command turning in place)")
        return self


POSITIVE_FACTORS = ("link_mass", "friction", "kp_factor", "init_joint_scale")  # randomisation ranges that stay > 0
NON_NEGATIVE_RANGES = ("kd_factor", "armature")


class RandomizationConfig(Strict):
    enabled: bool = True
    payload: Range = Field((-5.0, 5.0), description="Base payload (kg).")
    link_mass: Range = Field((0.8, 1.2), description="Link mass factor.")
    com_shift: Range = Field((-0.15, 0.15), description="Base CoM shift (m), per axis x/y; z a third of it.")
    friction: Range = Field((0.2, 1.5), description="Friction coefficient (terrain and feet).")
    kp_factor: Range = (0.9, 1.1)
    kd_factor: Range = (0.9, 1.1)
    armature: Range = Field((2e-3, 2e-2), description="Joint armature (kg·m²).")
    init_xy: Range = Field((-0.5, 0.5), description="Initial base x/y offset (m).")
    init_yaw: Range = Field((-math.pi, math.pi), description="Initial yaw (rad).")
    init_lin_vel: Range = Field((-0.5, 0.5), description="Initial base linear velocity (m/s).")
    init_ang_vel: Range = Field((-0.5, 0.5), description="Initial base angular velocity (rad/s).")
    init_joint_scale: Range = Field((0.5, 1.5), description="Initial joint positions = default × U(range).")
    push_interval_s: float = Field(0.0, ge=0, description="Push every env every this many seconds of its episode "
                                   "(0: off): its base's planar velocity set to U(±push_vel) per axis (legged_gym).")
    push_vel: float = Field(0.5, ge=0, description="Push: the largest planar base velocity it sets (m/s).")

    @field_validator("payload", "link_mass", "com_shift", "friction", "kp_factor", "kd_factor", "armature",
                     "init_xy", "init_yaw", "init_lin_vel", "init_ang_vel", "init_joint_scale")
    @classmethod
    def _ranges(cls, v, info):
        v = _check_range(v, f"randomization.{info.field_name}")
        if info.field_name in POSITIVE_FACTORS and not v[0] > 0:
            raise ValueError(f"randomization.{info.field_name} must stay > 0 (it scales a physical quantity), got {v}")
        if info.field_name in NON_NEGATIVE_RANGES and not v[0] >= 0:
            raise ValueError(f"randomization.{info.field_name} must stay >= 0, got {v}")
        return v


# Params whose value here means "off" (the term as without them): dropped when a config is built, so a config
# that sets one to it is the config that never named it (a shipped policy's record, from before the param, stays
# equal to a preset that pins it off).
NEUTRAL_PARAMS = {"heading_weight": 0.0, "bearing_weight": 0.0}


LIST_PARAMS = ("joints",)  # the one param that is a list of names; every other is a number


class RewardTerm(Strict):
    weight: float
    params: dict[str, float | list[str]] = Field(default_factory=dict)  # numbers, or names (joints)

    @field_validator("params")
    @classmethod
    def _numbers_or_names(cls, v: dict) -> dict:
        """Each param a finite number, or (`joints`) a list of names."""
        for k, x in v.items():
            if isinstance(x, list) != (k in LIST_PARAMS):
                raise ValueError(f"{k} must be {'a list of names' if k in LIST_PARAMS else 'a number'}, got {x!r}")
            if not isinstance(x, list) and not math.isfinite(x):
                raise ValueError(f"{k} must be finite, got {x}")
        return v


def default_reward_terms() -> dict[str, RewardTerm]:
    """Task tracking, stability, smoothness, safety, the paper's landing-state terms (Table I)
    and the gait-aware terms (Table III). Weights are per second (multiplied by dt)."""
    T = RewardTerm
    return {
        # task tracking
        "track_lin_vel_xy": T(weight=1.5, params={"sigma": 0.25}),
        "track_ang_vel_z": T(weight=0.8, params={"sigma": 0.25}),
        # stability
        "lin_vel_z": T(weight=-1.0),
        "ang_vel_xy": T(weight=-0.05),
        "orientation": T(weight=-2.0),
        "base_height": T(weight=-10.0, params={"target": 0.64}),
        "termination": T(weight=-100.0),
        # smoothness
        "action_rate": T(weight=-0.01),
        "joint_acc": T(weight=-2.5e-7),
        "joint_torque": T(weight=-1e-5),
        # safety
        "joint_limits": T(weight=-2.0),
        "feet_distance": T(weight=-1.0, params={"min": 0.12}),
        "joint_deviation": T(weight=-0.5, params={"joints": ["hip_roll", "hip_yaw"]}),
        "alive": T(weight=0.0),
        # landing state (Table I)
        "feet_air_time": T(weight=1.25, params={"threshold": 0.3}),
        "feet_slide": T(weight=-0.10),
        "double_air": T(weight=-1.00),
        "swing_height": T(weight=-20.0, params={"target": 0.08}),
        "stumble": T(weight=-30.0),
        "foot_edge": T(weight=-2.00, params={"margin": 0.06}),
        # gait-aware (Table III), r = exp(-λ e); e: ||θ − θ_d||² (rad²), ||v_b − v_cmd||² ((m/s)²),
        # ||Δθ − Δθ_d||₁ per control step (rad), Σ ankle (θ − θ_d)² (rad²), mean |contact − r(φ)|
        "gait_pos": T(weight=0.10, params={"lambda": 5.0}),
        "gait_vel": T(weight=0.05, params={"lambda": 4.0}),
        "gait_delta": T(weight=0.05, params={"lambda": 5.0}),
        "gait_ankle": T(weight=0.05, params={"lambda": 20.0}),
        "gait_contact": T(weight=0.10, params={"lambda": 3.0}),
    }


def _any(value) -> None:
    pass


def _non_negative(value) -> None:
    if not value >= 0:
        raise ValueError("must be >= 0")


def _positive(value) -> None:
    if not value > 0:
        raise ValueError("must be > 0")


def _fraction(value) -> None:
    if not 0 <= value <= 1:
        raise ValueError("must be in [0, 1]")


def _leg_joints(names) -> None:
    C.leg_joint_indices(names)


_DIRECTION = {"heading_weight": _fraction, "bearing_weight": _fraction}
# Every param each term reads (prior_common/env/rewards.py; the env reads scan_weight, lookahead and the direction
# weights too) with the check of its value, run when the config loads: any other name is a misspelling, refused
# there rather than silently ignored, and a bad value fails there, not at the first step.
TERM_PARAMS: dict[str, dict] = {
    "track_lin_vel_xy": {"sigma": _positive, **_DIRECTION},
    "track_ang_vel_z": {"sigma": _positive, "lin_gate_sigma": _non_negative, **_DIRECTION},
    "base_height": {"target": _any, "scan_weight": _fraction},
    "joint_deviation": {"joints": _leg_joints},
    "feet_distance": {"min": _non_negative},
    "feet_air_time": {"threshold": _non_negative, "max": _non_negative},
    "swing_height": {"target": _any, "lookahead": _non_negative},
    "stumble": {"ratio": _non_negative},
    "foot_edge": {"margin": _non_negative},
    **{name: {"lambda": _positive} for name in ("gait_pos", "gait_vel", "gait_delta", "gait_ankle", "gait_contact")},
}

LANDING_TERMS = ("feet_air_time", "feet_slide", "double_air", "swing_height", "stumble", "foot_edge")
GAIT_TERMS = ("gait_pos", "gait_vel", "gait_delta", "gait_ankle", "gait_contact")


class RewardsConfig(Strict):
    terms: dict[str, RewardTerm] = Field(default_factory=default_reward_terms)
    only_positive: bool = Field(False, description="Clip the summed reward at 0 (legged_gym option).")

    @field_validator("terms", mode="before")
    @classmethod
    def _over_the_defaults(cls, value):
        """Given terms override the default terms one by one (weight, and params key by key); a term not
        given keeps its default, so a record written before a term existed loads with it at its default."""
        if not isinstance(value, dict):
            return value
        from prior_common.config.presets import deep_merge

        given = {k: (t.model_dump() if isinstance(t, RewardTerm) else t) for k, t in value.items()}
        merged = {k: t.model_dump() for k, t in default_reward_terms().items()}
        for name, term in given.items():
            merged[name] = deep_merge(merged[name], term) if name in merged and isinstance(term, dict) else term
        return merged

    @field_validator("terms")
    @classmethod
    def _known_terms(cls, value):
        known = default_reward_terms()
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise ValueError(f"rewards.terms: unknown term(s) {unknown}; known: {sorted(known)}")
        for name, term in value.items():
            accepted = TERM_PARAMS.get(name, {})
            unknown_params = sorted(set(term.params) - set(accepted))
            if unknown_params:
                raise ValueError(f"rewards.terms.{name}.params: unknown {unknown_params}; "
                                 f"{name} takes {sorted(accepted) if accepted else 'no params'}")
            for key, x in term.params.items():
                try:
                    accepted[key](x)
                except (ValueError, TypeError) as err:
                    raise ValueError(f"rewards.terms.{name}.params: {key} {err}, got {x}") from None
        # the neutral ones dropped only now, so that a term which does not read one still refuses it by name
        return {name: term.model_copy(update={"params": {k: x for k, x in term.params.items()
                                                         if not (k in NEUTRAL_PARAMS and x == NEUTRAL_PARAMS[k])}})
                for name, term in value.items()}


class TerminationConfig(Strict):
    max_tilt_rad: float = Field(1.0, gt=0, description="Fail when the base tilts more than this.")
    min_base_height: float = Field(0.30, description="Fail when the base is this low above the terrain under it.")
    base_contact: bool = Field(True, description="Fail on pelvis or torso contact with the terrain.")
    max_qvel: float = Field(1e3, gt=0, description="Treat a sim as diverged past this |qvel| (m/s, rad/s).")


class EnvConfig(Strict):
    num_envs: int = Field(64, ge=1)
    num_threads: int = Field(0, ge=0, description="Batch thread-pool size (0: all CPUs).")
    physics_dt: float = Field(0.005, gt=0, description="Physics step (s): 200 Hz.")
    decimation: int = Field(4, ge=1, description="Physics steps per control step: 50 Hz control.")
    episode_s: float = Field(20.0, gt=0, description="Time-out (s); flagged apart from failures.")
    curriculum: bool = True
    termination: TerminationConfig = TerminationConfig()

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.decimation


GAIT_LAMBDA_TERMS = {"pos": "gait_pos", "vel": "gait_vel", "delta": "gait_delta", "ankle": "gait_ankle",
                     "contact": "gait_contact"}


class PriorConfig(Strict):
    name: str = "default"
    seed: int = Field(0, ge=0,
                      description="The one seed: the env's RNG; learner.seed and terrain.seed follow it unless set")
    robot: RobotConfig = RobotConfig()
    terrain: TerrainConfig = TerrainConfig()
    sensors: SensorsConfig = SensorsConfig()
    commands: CommandConfig = CommandConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    rewards: RewardsConfig = RewardsConfig()
    gait: GaitConfig = GaitConfig()
    env: EnvConfig = EnvConfig()
    learner: LearnerConfig = LearnerConfig()

    @model_validator(mode="before")
    @classmethod
    def _one_fact_each(cls, data):
        """A config dict as written (a preset, or a checkpoint's record): gait λ moved into the gait terms'
        params (configs before they lived there kept them in gait.reward_lambdas); learner.use_depth is
        sensors.depth.enabled unless set, and may not disagree with it."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        gait = data.get("gait")
        if isinstance(gait, dict) and "reward_lambdas" in gait:
            gait = dict(gait)
            lambdas = gait.pop("reward_lambdas") or {}
            data["gait"] = gait
            rewards = dict(data.get("rewards") or {})
            terms = {k: dict(v) for k, v in (rewards.get("terms") or {}).items()}
            for key, value in lambdas.items():
                term = terms.setdefault(GAIT_LAMBDA_TERMS[key], {})
                term["params"] = {**term.get("params", {}), "lambda": value}
            rewards["terms"] = terms
            data["rewards"] = rewards
        sensors = data.get("sensors") or {}
        depth = (sensors.get("depth") or {}) if isinstance(sensors, dict) else {}
        enabled = depth.get("enabled", True) if isinstance(depth, dict) else getattr(depth, "enabled", True)
        learner = data.get("learner")
        use_depth = learner.get("use_depth") if isinstance(learner, dict) else getattr(learner, "use_depth", None)
        if use_depth is None:
            data["learner"] = {**(learner if isinstance(learner, dict) else {}), "use_depth": bool(enabled)} \
                if not isinstance(learner, LearnerConfig) else learner
        elif bool(use_depth) != bool(enabled):
            raise ValueError(f"learner.use_depth is {use_depth} but sensors.depth.enabled is {enabled}: "
                             "the policy reads depth exactly when the sim casts it (set both, or only the sensor)")
        return data

    @model_validator(mode="after")
    def _at_least_a_control_step(self):
        dt = self.env.control_dt
        periods = {"env.episode_s": self.env.episode_s, "commands.resample_s": self.commands.resample_s}
        if self.randomization.push_interval_s > 0:  # 0: no pushes
            periods["randomization.push_interval_s"] = self.randomization.push_interval_s
        for key, value in periods.items():
            if round(value / dt) < 1:  # the env counts each in control steps, rounded
                raise ValueError(f"{key} {value} is shorter than a control step (env.control_dt {dt:g} s)")
        return self

    @model_validator(mode="after")
    def _derived_seeds(self):
        """learner.seed and terrain.seed left unset follow the one seed (seed + 1 and seed, the values
        they had as separate defaults)."""
        if self.learner.seed is None:
            object.__setattr__(self, "learner", self.learner.model_copy(update={"seed": self.seed + 1}))
        if self.terrain.seed is None:
            object.__setattr__(self, "terrain", self.terrain.model_copy(update={"seed": self.seed}))
        return self

