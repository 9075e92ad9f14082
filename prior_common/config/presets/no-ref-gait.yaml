# Ablation "PRIOR w/o reference gait": the gait-aware reward terms are off.
base: paper
name: no-ref-gait
rewards:
  terms:
    gait_pos: {weight: 0.0}
    gait_vel: {weight: 0.0}
    gait_delta: {weight: 0.0}
    gait_ankle: {weight: 0.0}
    gait_contact: {weight: 0.0}
