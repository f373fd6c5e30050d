# The walker: 5 gaits that keep the expert's forward speed but differ in body height and posture.
algorithm: doi
skills: 5
# epsilon 1.5, with behaviour cloning that leaves the falling episodes out (below). Measured
# on this config (npcskills eval RUN --baseline RUN-smodice --episodes 10, eval seeds 123 and
# 7): falls 0 and 0 in 50 episodes, worst skill 0.84 m/s (expert 0.888), identifiability
# 1.00 and 1.00, closest pair of skills 0.20 std apart in rollouts, against 0.92-0.98 and
# 0.13-0.14 at epsilon 1. At epsilon 1.5 without that switch (tried in an earlier
# session), a skill leaned forward and fell in 8 and 7 of 10 episodes.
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
# seed 0: the expert ratios put 2.9% of their weight on falling episodes, 3.4% of the rows;
# before the absorbing state, 20.2%). Taking torso_height and torso_pitch into the expert
# features instead (tried before the absorbing state existed) also stopped the falls, but
# one skill barely moved (task 0.13 against the expert's 0.89) and another ended at 1.2
# epsilon with an effective sample size of 155 (docs/method.md, "Terminals").
expert_features: [torso_vx, torso_vy]
# The styles are posture: how high the torso rides and how it pitches. Adding the knees'
# angles (front_left_knee_angle, hind_left_knee_angle: crouch front and back) was tried at
# epsilon 1: the skills' successor features spread further (158.9 against 95.2), but one
# skill stalled in some episodes (0.70 +- 0.31 of the expert's 0.89 m/s) and the skills were
# told apart less often in rollouts (identifiability 0.74 against 0.94; eval seed 123).
# These two features hold three postures in the offline data's walking gaits (per-behaviour
# means of the cached dataset, seed 0): crouched 0.417 m, tall 0.564 m, and expert,
# high_step, long_stride and quick_steps all at 0.504-0.510 m (within 0.12 offline std);
# every gait's mean pitch is within 0.003 rad of 0. So five skills that each keep to a gait
# have two at one posture, and the closest pair of skills differs by 0.13-0.14 std in
# rollouts at epsilon 1 and by 0.20 at 1.5: the other gaits differ in stride, cadence and
# lift, which no state mean shows. Tried at epsilon 1: two more styles in the data at the
# expert's height, nose up and nose down (gait pitch +-0.15 rad aimed at, +0.078 and -0.085
# rad held). The closest pair moved apart (0.27
# and 0.50 std at eval seeds 123 and 7) but a skill fell once at each seed, SF spread fell to
# 1.44-1.45x SMODICE's (88.3 / 60.7 at seed 123; its members then differed in height) and
# identifiability to 0.90 and 0.88; the data stayed as it is.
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
# out (the ratios still see them): one skill puts 7-10% of its weight on them (3.4% of the
# rows). At epsilon 1, eval seeds 123 and 7: falls 0 and 0 in 50 episodes (1 at seed 7
# without it); with the phase clock left out of policy_features (history 4), 0 and 0 (2, 2,
# 10, 0, 0 at seed 123 without it). docs/method.md, "Policy extraction".
policy_skip_terminal_episodes: true
policy_hidden: [256, 256]
lr_mu: 10.0
