"""Z1 stand-in constants: joint order, default pose, gains.

Sign convention (all hinge axes follow the parent frame, x forward, y left, z up):
  hip_pitch  < 0 swings the leg forward (flexion)      knee > 0 bends the knee (flexion)
  ankle_pitch > 0 points the toes down (plantarflexion) hip_roll > 0 abducts the left leg
  hip_yaw > 0 turns the left toes inward-left (about +z)
The right leg mirrors roll and yaw signs about the sagittal plane (same axes, so a right
abduction is hip_roll < 0).
"""

LEG_JOINTS_PER_SIDE = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
ARM_JOINTS_PER_SIDE = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
WAIST_JOINTS = ("waist_yaw", "waist_roll", "waist_pitch")

LEG_JOINT_NAMES = tuple(f"{s}_{j}" for s in ("left", "right") for j in LEG_JOINTS_PER_SIDE)


def leg_joint_indices(names) -> list[int]:
    """Columns of the (N, 12) leg arrays for leg joint suffixes such as "hip_roll" (both sides)."""
    names = list(names)
    unknown = sorted(set(names) - set(LEG_JOINTS_PER_SIDE))
    if unknown:
        raise ValueError(f"unknown leg joint(s) {unknown}; leg joints are {list(LEG_JOINTS_PER_SIDE)}")
    return [i for i, n in enumerate(LEG_JOINT_NAMES) if n.split("_", 1)[1] in names]
ARM_JOINT_NAMES = tuple(f"{s}_{j}" for s in ("left", "right") for j in ARM_JOINTS_PER_SIDE)
JOINT_NAMES = LEG_JOINT_NAMES + WAIST_JOINTS + ARM_JOINT_NAMES  # the 23 actuated joints, in order
NUM_JOINTS = len(JOINT_NAMES)  # 23
NUM_ACTIONS = len(LEG_JOINT_NAMES)  # 12: the policy moves the legs only

# Standing pose (rad), slightly crouched so the knees are not at their limit.
DEFAULT_POSE = {
    "left_hip_pitch": -0.20, "left_knee": 0.42, "left_ankle_pitch": -0.22,
    "right_hip_pitch": -0.20, "right_knee": 0.42, "right_ankle_pitch": -0.22,
    "left_shoulder_pitch": 0.2, "right_shoulder_pitch": 0.2,
    "left_shoulder_roll": 0.15, "right_shoulder_roll": -0.15,
    "left_elbow": 0.6, "right_elbow": 0.6,
}
DEFAULT_JOINT_POS = tuple(DEFAULT_POSE.get(n, 0.0) for n in JOINT_NAMES)

KP_DEFAULT = 60.0
KD_DEFAULT = 2.0

# Names used by sensors and rewards.
BASE_BODY = "pelvis"
TORSO_BODY = "torso"
FOOT_BODIES = ("left_foot", "right_foot")
DEPTH_CAMERA = "depth_camera"

# Geom groups: terrain is group 0 (the height scan sees only it), robot geoms group 1.
TERRAIN_GEOM_GROUP = 0
ROBOT_GEOM_GROUP = 1

# Per-joint gain overrides. With Kp 60 everywhere the Z1 (≈33 kg, CoM ≈0.65 m) cannot hold
# its standing pose passively: two ankles at 60 N·m/rad are below m·g·h ≈ 210 N·m/rad, so the
# body topples like an inverted pendulum in about a second. The load-bearing sagittal joints
# and the waist get Kp 200, Kd 4 (the standing test in tests/robot passes for 5 s); roll, yaw
# and arm joints keep the paper's 60 / 2.
_STIFF = ("hip_pitch", "knee", "ankle_pitch")
KP_OVERRIDES = {f"{s}_{j}": 200.0 for s in ("left", "right") for j in _STIFF} | {w: 200.0 for w in WAIST_JOINTS}
KD_OVERRIDES = {name: 4.0 for name in KP_OVERRIDES}

# o_t, the proprioceptive observation (45): its parts in order. The env builds it (env/observations.py);
# the mirror maps (symmetry.py) and a deployment (DEPLOY.md) read it in this order.
PROPRIO_LAYOUT = (("ang_vel", 3), ("projected_gravity", 3), ("command", 3), ("joint_pos", 12),
                  ("joint_vel", 12), ("prev_action", 12))
