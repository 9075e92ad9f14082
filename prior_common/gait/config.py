"""Configuration of the reference gait priors (paper §III-B).

Dynamic similarity. The human data (Schwartz et al. 2008) comes in five speed bins defined on
the dimensionless speed v* = v / sqrt(g·L). Walking at equal v* (equal Froude number) with
the stride period scaled by sqrt(L/g) is dynamically similar, so a bin maps to the robot as

    v_robot = v* · sqrt(g · L_robot)        T_robot = T* · sqrt(L_robot / g)

With L_robot = 0.6 m, g = 9.81 m/s²: sqrt(g·L) = 2.426 m/s, sqrt(L/g) = 0.2473 s, and the
default bins give

    bin        v*     T*     v (m/s)  T (s)
    VerySlow   0.16   5.6    0.39     1.38
    Slow       0.30   4.2    0.73     1.04
    Free       0.43   3.6    1.04     0.89
    Fast       0.57   3.2    1.38     0.79
    VeryFast   0.70   2.9    1.70     0.72

The v* values are representative centres of the study's bins (its file holds no m/s values);
T* follows T* = 3.6 · (v*/0.43)^-0.45 (stride frequency rising roughly with the square root
of speed, free walking at T* ≈ 3.6, i.e. ≈ 1 s strides for a 0.7 m child leg).

How the command channels combine (the data has forward walking only): the generator works on
one gait speed

    s = || (vx, lateral_speed_scale · vy, yaw_speed_scale_m · wz) ||

which selects the two neighbouring templates and α (turning on the spot at 1 rad/s steps
like walking at 0.3 m/s). Lateral and yaw commands add small phase-dependent offsets on top:

    Δhip_roll = lateral_gain · vy · T / (4 L) · cos(2π ψ)      (ankle_roll gets −Δhip_roll)
    Δhip_yaw  = yaw_gain     · wz · T / 4     · cos(2π ψ)

ψ is the leg's own phase (0 at its heel strike). With gain 1 this is the hip rotation that
puts the foot at +half a step's lateral shift / heading change at heel strike; the same
sign for both legs because positive roll/yaw move either foot toward +y / +z.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

SHIPPED_LIBRARY = Path(__file__).parent / "library" / "templates_v1.npz"
SHIPPED_SOURCE = Path(__file__).parent / "data" / "Schwartz2008.json"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class SpeedBin(_Strict):
    """One speed bin of the human data, in dimensionless units."""

    name: str = Field(description="bin key in the data file (VerySlow, Slow, Free, Fast, VeryFast)")
    v_star: float = Field(gt=0, description="dimensionless speed v / sqrt(g·L)")
    period_star: float = Field(gt=0, description="dimensionless stride period T / sqrt(L/g)")


DEFAULT_BINS = (
    SpeedBin(name="VerySlow", v_star=0.16, period_star=5.6),
    SpeedBin(name="Slow", v_star=0.30, period_star=4.2),
    SpeedBin(name="Free", v_star=0.43, period_star=3.6),
    SpeedBin(name="Fast", v_star=0.57, period_star=3.2),
    SpeedBin(name="VeryFast", v_star=0.70, period_star=2.9),
)


class HumanMappingConfig(_Strict):
    """How the normative human curves become Z1 leg-joint clips (see loaders.py)."""

    speed_bins: tuple[SpeedBin, ...] = Field(default=DEFAULT_BINS, description="bins to use, slow to fast")
    gravity: float = Field(default=9.81, gt=0, description="m/s²")
    sagittal_scale: float = Field(default=1.0, ge=0, description="gain on hip/knee/ankle flexion curves")
    frontal_scale: float = Field(default=0.5, ge=0, description="gain on hip ab/adduction (mean removed)")
    transverse_scale: float = Field(default=0.5, ge=0, description="gain on hip rotation (mean removed)")
    toe_off_lead: float = Field(
        default=0.02, ge=0, lt=0.2,
        description="toe-off precedes the swing-phase plantarflexion peak by this cycle fraction",
    )


class ClipContactConfig(_Strict):
    """Foot contacts of a retargeted clip from a planar leg model (see preprocess.py)."""

    thigh_length_m: float = Field(default=0.30, gt=0)
    shank_length_m: float = Field(default=0.30, gt=0)
    hip_half_width_m: float = Field(default=0.10, ge=0, description="lateral hip offset from the root")
    height_threshold_m: float = Field(default=0.03, gt=0, description="contact: ankle below its lowest + this")
    speed_threshold_mps: float = Field(default=0.4, gt=0, description="contact: ankle ground speed below this")
    min_duration_s: float = Field(default=0.06, ge=0, description="contact/flight runs shorter than this are merged")


class PreprocessConfig(_Strict):
    """Cycle extraction and smoothing (paper §III-B-1)."""

    num_phase_samples: int = Field(default=100, ge=8, description="P: templates hold P+1 samples, φ = k/P")
    cycle_index: int = Field(default=1, ge=0, description="clip_range: which full cycle to keep (1 = the 2nd)")
    raw_filter_sigma_s: float = Field(default=0.02, ge=0, description="Gaussian σ on raw clip frames (s)")
    phase_filter_sigma: float = Field(default=0.01, ge=0, description="Gaussian σ on the cycle (fraction of it)")


class GaitConfig(_Strict):
    """Everything the template builder and the GaitGenerator read."""

    library_path: Path | None = Field(default=None, description="template library (.npz); None = shipped v1")
    robot_leg_length_m: float = Field(default=0.6, gt=0, description="L for dynamic similarity and offsets")
    v_th: float = Field(default=0.1, ge=0, description="standing threshold on the gait speed s (m/s)")
    epsilon: float = Field(default=1e-6, gt=0, description="ε in α = clip((s − u_l)/(u_u − u_l + ε), 0, 1)")
    lateral_speed_scale: float = Field(default=1.0, ge=0, description="weight of vy in the gait speed s")
    yaw_speed_scale_m: float = Field(default=0.3, ge=0, description="metres per rad: weight of wz in s")
    lateral_gain: float = Field(default=0.5, ge=0, description="fraction of the hip roll a lateral step needs")
    yaw_gain: float = Field(default=0.5, ge=0, description="fraction of the hip yaw a turning step needs")
    contact_softness: float = Field(default=0.02, ge=0, description="σ (phase) of the soft contact edges")
    ankle_joints: tuple[str, ...] = Field(
        default=("left_ankle_pitch", "right_ankle_pitch"), min_length=1, description="joints of the r_ankle term"
    )
    stride_speed_calibration: bool = Field(
        default=False, description="pick the reference whose stride, played on the robot's legs, moves the base at "
        "the commanded speed (calibration.py); off: the templates' Froude-scaled nominal speeds, ~10 % faster than "
        "their strides on the Z1. The map is measured on forward strides and applied to the gait speed s, "
        "lateral and yaw commands included")
    calibration_bridge_speed: float = Field(
        default=0.2, gt=0, description="m/s; below it the calibrated map runs linearly to v_th (the commands' "
        "min_speed: slower walking commands are zeroed)")
    human: HumanMappingConfig = HumanMappingConfig()
    clip: ClipContactConfig = ClipContactConfig()
    preprocess: PreprocessConfig = PreprocessConfig()

    @field_validator("ankle_joints")
    @classmethod
    def _leg_joints(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        from prior_common.robot.constants import LEG_JOINT_NAMES

        unknown = sorted(set(value) - set(LEG_JOINT_NAMES))
        if unknown:
            raise ValueError(f"gait.ankle_joints: unknown leg joint(s) {unknown}; known: {list(LEG_JOINT_NAMES)}")
        return value

    def resolved_library_path(self) -> Path:
        return self.library_path if self.library_path is not None else SHIPPED_LIBRARY
