# Ablation "PRIOR w/o landing state reward": Table I's terms are off.
base: paper
name: no-landing-reward
rewards:
  terms:
    feet_air_time: {weight: 0.0}
    feet_slide: {weight: 0.0}
    double_air: {weight: 0.0}
    swing_height: {weight: 0.0}
    stumble: {weight: 0.0}
    foot_edge: {weight: 0.0}
