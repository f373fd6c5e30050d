# The walker: 5 gaits that keep the expert's forward speed but differ in body height and posture.
algorithm: doi
skills: 5
# epsilon 1.5, with behaviour cloning that leaves the falling episodes out and policies that
# do not read the phase clock (both below). What this config measured, and what each
# setting below was chosen against: docs/results/2026-12-15-walker-demo-config.md.
epsilon: 1.5
seed: 0
character: walker
data:
  behaviour: mixed
  episodes: 150
  expert_episodes: 10
  seed: 0
  expert_seed: 1
# Imitation sees the forward and vertical velocity (the expert's pace); the skills may
# differ in how high the torso rides and how it pitches. Falls need no expert feature of
# their own: a fall is a terminal, which leads into the absorbing state the expert never
# reaches, so the ratios move weight away from falling episodes (docs/method.md,
# "Terminals").
expert_features: [torso_vx, torso_vy]
# The styles are posture: how high the torso rides and how it pitches. In the offline data
# each walking style rides at its own height (npcskills/behaviours/walker.py), so these
# features tell the styles apart; the knees' angles and other placements were tried.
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
# A fall is this character's only terminal, so behaviour cloning leaves the falling episodes
# out (the ratios still see them; docs/method.md, "Policy extraction").
policy_skip_terminal_episodes: true
# The policies do not read the scripted gait's phase clock (phase_sin, phase_cos): a studio's
# logs have no such column, and on this data the skills moved better without it. Each policy
# reads every other feature over the last 4 frames (history; docs/asset-format.md).
policy_features: [torso_height, torso_pitch, torso_vx, torso_vy, torso_pitch_rate,
  front_left_hip_angle, front_left_hip_vel, front_left_knee_angle, front_left_knee_vel,
  front_right_hip_angle, front_right_hip_vel, front_right_knee_angle, front_right_knee_vel,
  hind_left_hip_angle, hind_left_hip_vel, hind_left_knee_angle, hind_left_knee_vel,
  hind_right_hip_angle, hind_right_hip_vel, hind_right_knee_angle, hind_right_knee_vel,
  front_left_foot_contact, front_right_foot_contact, hind_left_foot_contact,
  hind_right_foot_contact]
history: 4
policy_hidden: [256, 256]
lr_mu: 10.0
