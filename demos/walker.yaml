# The walker: 5 gaits that keep the expert's forward speed but differ in body height and posture.
algorithm: doi
skills: 5
# epsilon 1.5, with behaviour cloning that leaves the falling episodes out and policies that
# do not read the phase clock (both below). Measured on this config (npcskills eval RUN
# --baseline RUN-smodice --episodes 10, eval seeds 123 and 7): falls 0 and 0 in 50 episodes,
# worst skill 0.86 m/s at both seeds (expert 0.888), identifiability 0.98 and 1.00 (SMODICE
# 0.58 and 0.50), successor-feature spread 2.83x and 2.60x the SMODICE run's, closest pair of
# skills 0.337 and 0.350 std apart in rollouts. At epsilon 2 (with the clock, quick steps at
# 0.528 m): identifiability 0.70 and 0.80, closest pair 0.05 and 0.04. At epsilon 1.5
# without that switch (an earlier session, earlier data), a skill leaned forward and fell
# in 8 and 7 of 10 episodes.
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
# reaches, so the ratios move weight away from falling episodes (measured on this config,
# seed 0: the expert ratios put 2.0% of their weight on falling episodes, 3.4% of the rows;
# before the absorbing state, on earlier data, 20.2%). Taking torso_height and torso_pitch
# into the expert features instead (tried before the absorbing state existed) also stopped
# the falls, but one skill barely moved (task 0.13 against the expert's 0.89) and another
# ended at 1.2 epsilon with an effective sample size of 155 (docs/method.md, "Terminals").
expert_features: [torso_vx, torso_vy]
# The styles are posture: how high the torso rides and how it pitches. Adding the knees'
# angles (front_left_knee_angle, hind_left_knee_angle: crouch front and back) was tried at
# epsilon 1 on the earlier data: the skills' successor features spread further (158.9
# against 95.2), but one skill stalled in some episodes (0.70 +- 0.31 of the expert's 0.89
# m/s) and the skills were told apart less often in rollouts (identifiability 0.74 against
# 0.94; eval seed 123). In the offline data's walking gaits each style rides at its own
# height (per-behaviour means of the cached dataset, seed 0; offline std 0.058 m): crouched
# 0.417 m, long stride 0.466, expert 0.506 and high step 0.510, quick steps 0.541, tall
# 0.564; every gait's mean pitch is within 0.003 rad of 0. The skills keep to one or two
# gaits each (by the dataset's behaviour labels, read after training: 91% crouched, 94% long
# stride, 73% tall, 64% quick steps, and 68% high step with 31% expert). With long stride
# and quick steps at the expert's height (earlier releases) the data held three postures:
# the closest pair was 0.20 std apart at both eval seeds, and without the phase clock two
# skills stalled in some episodes (0.29x-0.65x the expert). Tried: quick steps at 0.528 m
# (torso): with the clock closest pair 0.249 and 0.269, identifiability 1.00 and 1.00;
# without it 0.20 and 0.21, 0.84 and 0.78; long stride 0.443 and quick steps 0.473 m: a
# skill crouched below every gait and stalled (0.19 m/s); two styles nose up and nose down
# at the expert's height (on the earlier data): a skill fell once at each seed.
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
# out (the ratios still see them): one skill puts 7.7% of its weight on them (3.4% of the
# rows; 7-10% on the earlier data). Measured on the earlier data at epsilon 1, eval seeds 123
# and 7: falls 0 and 0 in 50 episodes (1 at seed 7 without it); with the phase clock left
# out of policy_features (history 4), 0 and 0 (2, 2, 10, 0, 0 at seed 123 without it).
# docs/method.md, "Policy extraction".
policy_skip_terminal_episodes: true
# The policies do not read the scripted gait's phase clock (phase_sin, phase_cos): a studio's
# logs have no such column, and on this data the skills move better without it. With it
# (history 1), the skill that blends the expert's gait with high step (cadences 2.0 and 1.7
# Hz) stalled in some episodes: 0.55 +- 0.30 and 0.32 +- 0.23 m/s, identifiability 0.94 and
# 0.98, closest pair 0.12 and 0.15 std. Each policy reads every other feature over the last
# 4 frames (history; docs/asset-format.md).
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
