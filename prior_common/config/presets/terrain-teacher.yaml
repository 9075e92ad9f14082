# The privileged terrain teacher (issue 16's first stage): flat-blind's walking recipe (rewards, gait
# calibration, mirror loss and mirror-averaged acting) on the paper's terrain curriculum, with an MLP
# actor that reads the true base velocity and height scan instead of estimating them. No depth is
# cast, so a step costs about what a blind step costs; the perceptive student is distilled from it.
base: flat-blind
name: terrain-teacher
env:
  num_envs: 384
  curriculum: true
# Forward commands only, as Isaac Lab's humanoid rough-terrain configs (H1, G1: lin_vel_x 0-1, no lateral):
# cpu-small's [-0.3, 1.0] asks a quarter of the envs in a pit of inverted stairs to climb out backwards
commands:
  lin_vel_x: [0.0, 1.0]
  lin_vel_y: [-0.1, 0.1]
  # Heading commands (Isaac Lab's): B6 walked circles on the centre platform of inverted stairs (ω_z 0 asked,
  # 8 m walked, ending 1 m from the start) rather than climb; a fixed yaw-rate command let it turn away from the
  # stairs for free, a heading tells it to turn back, and a straight path is one the curriculum can promote
  heading_fraction: 0.8
terrain:
  # inverted stairs (climbing out of a pit) is the skill B4 lacked (level 0.1-0.2 against 1.1-1.6): more of the envs
  proportions: {pyramid_stairs: 0.2, inverted_stairs: 0.35, boxes: 0.2, plane: 0.1, gaps: 0.0}
  cols: 20
  # a 3 m centre square left room to walk circles at the foot of inverted stairs (B7: 10 of 12 level-0
  # episodes did, a 1 m radius at 0.4 m/s, whatever the yaw weight); at 1.6 m the first riser is 0.3-1.3 m
  # from any spawn and a turning robot meets a riser within a stride or two. 10 steps instead of 8
  stairs_platform: 1.6
  max_boxes: 48
rewards:
  terms:
    # turning is what B6/B7 did instead of climbing: on level-0 inverted stairs (5 cm risers), asked for 0.5 m/s
    # straight ahead, 9 of 12 episodes walked 8 m in circles on the centre platform (yaw rate ~0.4 rad/s), never
    # touching a riser; the forward velocity is tracked in the base frame, so only the yaw term pays for it.
    # At 2.5 (flat-blind's 1.0) circling cost what standing still did; the 1.6 m platform below is what ended it.
    # B8: 1.5, and the velocity 3.0 (flat-blind's 2.0): B7 stood 0.2-0.3 m short of the first drop of every
    # level-2 and level-4 pyramid for the whole 20 s (0 falls), earning the yaw term in full: standing paid ~2.7
    # of walking's ~4.5 per step. Within 2,200 iterations B8 descended: level-0 pyramid success 0.40 -> 0.95
    # B10: paid in proportion to the velocity tracking (lin_gate_sigma). `prior eval --by-outcome` of B9 on
    # level-5 pyramids: 18 of 20 stood at the top earning 0.035 per step (0.028 of it this term, in full), the one
    # that descended 0.030. Within 900 iterations level-5 pyramid success went 0 -> 0.55, stalls 0.9 -> 0 (the gate,
    # lin_gate_sigma 0.1, is flat-blind's since)
    # B19: both judged along the way the base has come from its start (bearing_weight 1), after B11-B15 stalled on
    # level-5 pyramids at the commanded speed along the steps (paid in full in the base frame) and B16-B18's
    # heading frame cost the pits (a random heading makes the robot climb out at an angle to the risers). Within
    # 850 iterations of B15: level-5 pyramids 0.23 -> 0.87, stalls 0.37 -> 0, inverted stairs 0.87
    track_ang_vel_z: {weight: 1.5, params: {bearing_weight: 1.0}}
    track_lin_vel_xy: {weight: 3.0, params: {bearing_weight: 1.0}}
    # B9: 0 (from -1), as Isaac Lab's H1 and G1 rough-terrain configs: a stair moves the base up or down, and on
    # level-3/4 pyramids B8's descents earned 0.033 per step against 0.039 for standing at the top, lin_vel_z
    # -0.0025 of the difference. Within 600 iterations inverted stairs' level went 4.6 -> 5.2
    lin_vel_z: {weight: 0.0}
    # and what climbing cost: a foot in contact within 6 cm of an edge pays every step of its stance, 12 of a
    # tread's 30 cm; a B7 robot that climbed the 8 steps spent 266 foot-steps there (-10.6 of a return of ~25)
    foot_edge: {weight: -0.5}
    # clearance over the step ahead: B4 lifted its feet 4-6 cm over the floor under them and caught
    # level-0 risers (5 cm) with its toes, then yawed along the stairs and fell sideways
    swing_height: {weight: -20.0, params: {target: 0.08, lookahead: 0.15}}
    # the paper's gait weights (Table III), not cpu-small's 2-10x: the reference is flat-ground walking, and at
    # gait_pos 1.0 a swing lifted the 0.1 m a riser needs costs half that term, so B4 turned along the
    # stairs rather than climb them
    gait_pos: {weight: 0.10, params: {lambda: 5.0}}
    gait_vel: {weight: 0.05}
    gait_delta: {weight: 0.05}
    gait_ankle: {weight: 0.05}
    gait_contact: {weight: 0.10}
learner:
  actor: privileged
  # The stages' PPO settings (training/terrain-teacher/README.md): it is trained from stage A's DAgger
  # weights, not from scratch (from scratch it learned to stand), so a small first step (1e-4: at the
  # default 1e-3 the first update's KL was 0.77); entropy 0.005 with the noise restarted at 0.25 (stage B6);
  # issue 18's cheaper 3 x 2 update comes from cpu-small, through flat-blind
  learning_rate: 0.0001
  # B15: the entropy bonus had grown the ankle rolls' std to 0.66 rad, and acting with it the teacher fell on 10 of
  # 20 level-4 pyramids against 1 of 20 on its mean (training/terrain-teacher/README.md)
  max_action_std: 0.25
  entropy_coef: 0.005
  proprio_history_length: 1
  # The scan in metres is ~0.1 on flat ground and a stair changes it by the riser height: at scale 1
  # stage B3's 880 iterations left the actor's scan weights at their initial norms (0.602 -> 0.607,
  # the proprio columns 1.46 -> 1.50), a blind walker with random terrain features. legged_gym's 5.
  height_scan_scale: 5.0
