# The walker: 5 gaits that keep the expert's forward speed but differ in body height and
# posture, with policies that do not read the scripted gait's phase clock (a studio's logs
# have no such column). Every key not here takes its default. What this config measured, and
# what each setting was chosen against: docs/results/2026-12-15-walker-demo-config.md.
character: walker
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
extraction:
  # a fall is this character's only terminal: behaviour cloning leaves the falling episodes
  # out (the ratios still see them; docs/method.md, "Policy extraction")
  leave_out: terminal_episodes
