# The walker: 5 gaits that keep the expert's forward speed but differ in body height and
# posture, with policies that do not read the scripted gait's phase clock (a studio's logs
# have no such column). Every key not here takes its default. What this config measured, and
# what each setting was chosen against: docs/results/2026-12-15-walker-demo-config.md.
character: walker
# at the default epsilon of 1 two skills clone one player or two nearby ones: every bar at 0
# of six evaluations at three training seeds, against 4 of 6 at 1.5 (both before the mode's
# light-episode trim, which leaves 1.5 at 4 of 6)
# (docs/results/2026-12-25-demos-at-three-seeds-on-avx2.md)
epsilon: 1.5
data:
  episodes: 150
  expert_episodes: 10
features:
  # imitation sees the forward and vertical velocity (the expert's pace); a fall needs no
  # feature of its own: it is a terminal, which leads into the absorbing state the expert
  # never reaches (docs/method.md, "Terminals")
  expert: [torso_vx, torso_vy]
  # the styles are posture: how high the torso rides and how it pitches
  diversity: [torso_height, torso_pitch]
  # every feature but the phase clock (phase_sin, phase_cos), over the last 4 frames
  policy: [torso_height, torso_pitch, torso_vx, torso_vy, torso_pitch_rate,
    front_left_hip_angle, front_left_hip_vel, front_left_knee_angle, front_left_knee_vel,
    front_right_hip_angle, front_right_hip_vel, front_right_knee_angle, front_right_knee_vel,
    hind_left_hip_angle, hind_left_hip_vel, hind_left_knee_angle, hind_left_knee_vel,
    hind_right_hip_angle, hind_right_hip_vel, hind_right_knee_angle, hind_right_knee_vel,
    front_left_foot_contact, front_right_foot_contact, hind_left_foot_contact,
    hind_right_foot_contact]
  history: 4
networks:
  # the quadruped demo's sizes: with focus: mode at 6,000 cloning steps and three training
  # seeds, 140-179 s of training and every bar at 3 of 6 evaluations, against 240-297 s and 4
  # of 6 at the defaults' sizes (128x128 with 256x256 policies)
  # (docs/results/2026-12-21-demos-on-one-recipe.md)
  hidden: [64, 64]
  policy_hidden: [128, 128]
extraction:
  # each skill clones one mode of its heaviest episodes (extraction.focus: auto, the default,
  # is mode for doi), one gait rather than the average of several, for 12,000 steps
  # (6,000 by default): at 6,000 a skill fell at one of six evaluations, and cloning every
  # weighted episode (the demo until 2026-12-21) left the closest pair at 0.03-0.17
  # (docs/results/2026-12-21-demos-on-one-recipe.md). The falling episodes (random play,
  # this character's only terminals) were never among a skill's mode at those seeds, so
  # behaviour cloning needs no switch to leave them out.
  steps: 12000
