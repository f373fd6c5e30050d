# The quadruped: 5 trots at the expert's velocity, free in base height and posture (the
# published DOI choice: the imitation constraint sees base velocities only). Every key not
# here takes its default.
character: quadruped
data:
  episodes: 150
  expert_episodes: 10
features:
  expert: [base_vx, base_vy, yaw_rate]
  diversity: [base_height, gravity_x, gravity_y]
networks:
  # with focus: heaviest, at three training seeds no falls in 300 episodes, identifiability
  # 1.00 at all six evaluations, a skill under 0.7x the expert's speed at one of six (the
  # defaults, 128x128 with 256x256 policies: two), at 0.5x their CPU; 32x32 value networks
  # or 64x64 policies left a skill under 0.45 m/s at training seed 0
  # (docs/results/2026-12-21-demo-sizes-and-costs.md)
  hidden: [64, 64]
  policy_hidden: [128, 128]
ratios:
  # without a clip one skill's ratios concentrated on a few samples and its KL kept swinging
  # about its budget (docs/results/2026-12-14-early-design-measurements.md); without it at
  # the demo's other settings every bar held at 0 of six evaluations, against 3 of 6 with it
  # (both before the mode's light-episode trim; with it 4 of 6)
  # (docs/results/2026-12-25-demos-at-three-seeds-on-avx2.md)
  log_ratio_clip: 5.0
# extraction.focus is the default's (auto: mode for doi), each skill cloning one mode of its
# heaviest episodes: at three training seeds and three float orders of cloning, no falls and
# identifiability 0.94-1.00, every issue-8 bar at 3 to 6 of six evaluations by the float order
# (docs/results/2026-12-21-weighed-rows-and-default-focus.md), where cloning its heaviest
# episodes (focus: heaviest) left a skill at 0.30 and 0.47 m/s at seed 1
# (docs/results/2026-12-21-quadruped-clock-and-cadence.md), and cloning every weighted
# episode fell at every seed (docs/results/2026-12-21-profile-seeds-and-warnings.md)
