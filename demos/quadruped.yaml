# The quadruped: 5 trots at the expert's velocity, free in base height and posture
# (the published DOI choice: the imitation constraint sees base velocities only).
algorithm: doi
skills: 5
epsilon: 1.0
seed: 0
character: quadruped
data:
  behaviour: mixed
  episodes: 150
  expert_episodes: 10
  seed: 0
  expert_seed: 1
expert_features: [base_vx, base_vy, yaw_rate]
diversity_features: [base_height, gravity_x, gravity_y]
hidden: [128, 128]
batch_size: 512
discriminator_steps: 500
expert_value_steps: 1000
skill_init_steps: 200
outer_iterations: 18
value_steps: 300
skill_steps: 100
policy_steps: 6000
policy_hidden: [256, 256]
lr_mu: 10.0
# Without a clip one skill's ratios concentrated on a few samples and its KL kept swinging
# around 1.1 epsilon; clipping log eta at +-5 settled every skill (docs/results/2026-12-14-early-design-measurements.md).
log_ratio_clip: 5.0
