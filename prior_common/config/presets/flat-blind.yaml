# A quick walking policy on 2 CPU cores: plane only, no depth (the estimator runs on proprio
# history), no curriculum. The policy a new user sees first in the viewer. The reward and
# randomisation tuning for learning on a small budget is cpu-small's.
base: cpu-small
name: flat-blind
env:
  num_envs: 384
  curriculum: false
terrain:
  proportions: {pyramid_stairs: 0.0, inverted_stairs: 0.0, boxes: 0.0, plane: 1.0, gaps: 0.0}
  cols: 1
  max_boxes: 1  # a plane needs no boxes; every slot costs ray and collision tests
sensors:
  depth: {enabled: false}
learner:
  use_depth: false
  # flat-blind, terrain-teacher and perceptive were trained before learner.stagger_episodes existed, with every
  # env's episode starting at once: their presets keep the recipe their shipped records ran
  stagger_episodes: false
  # A mirror loss (actions of the mirrored observation history, mirrored back, against the actions):
  # without it the policy trained to a turning bias of −0.22 rad/s when commanded straight.
  symmetry_coef: 0.5
  # ... and acting with the action averaged with the mirrored robot's (exactly equivariant) removes
  # the turning the loss leaves (−0.06 rad/s at iteration 1225, +0.006 with this).
  symmetric_inference: true
  # No depth, so the env's pool idles during the update: two torch threads made it 1.3× faster here
  # (cpu-small keeps one, its depth-heavy collection needs the second core).
  num_threads: 2
  # (cpu-small's 3 x 2 update: 2.1x the fp32 update of 5 x 4, 3.2x with bf16; with the gated yaw term
  # below it walked from scratch by iteration 1,025, 24.9 training minutes: training/time-to-walk/)
# Fine-tuning stage (from iteration 1525 of the first 119-minute run): a plateau at 0.22 m/s
# tracking error, where exp(-e²/0.25) is already 0.85 of its maximum and barely pulls; a narrower
# kernel makes the last 0.1 m/s worth as much as the first. (Narrower still, σ 0.05 from iteration
# 2000 for 32 min, did not help: 0.10–0.14 m/s across checkpoints, walking faster than commanded.)
rewards:
  terms:
    track_lin_vel_xy: {weight: 2.0, params: {sigma: 0.1}}
    # the yaw term paid in proportion to the velocity tracking (what ended the terrain teacher's stall at
    # the top of the pyramids): ungated, from-scratch runs stood at 0.4-0.5 m/s error for 600+ iterations
    track_ang_vel_z: {weight: 1.0, params: {sigma: 0.15, lin_gate_sigma: 0.1}}
# Third stage (from iteration 2000): the reference gait at 0.5 m/s strode at 0.46 m/s on the Z1 and
# the policy walked at 0.44; the calibrated reference strides at the commanded speed.
gait:
  stride_speed_calibration: true
