# The walker: 5 gaits that keep the expert's forward speed but differ in body height and posture.
algorithm: doi
skills: 5
epsilon: 1.0
seed: 0
character: walker
data:
  behaviour: mixed
  episodes: 150
  expert_episodes: 10
  seed: 0
  expert_seed: 1
# Imitation sees the forward and vertical velocity; the skills may differ in how high
# the torso rides and how it pitches.
expert_features: [torso_vx, torso_vy]
diversity_features: [torso_height, torso_pitch]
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
