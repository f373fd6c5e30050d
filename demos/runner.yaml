# The quickstart: collect the runner's data, then learn 5 skills that each run to the goal
# like the expert but by their own route. Every key not here takes its default
# (`npcskills init runner` writes them all, commented).
character: runner
features:
  # imitation sees forward speed and progress towards the goal; the skill discriminator
  # sees the lateral position, so skills may differ in the route they take
  expert: [vx, goal_dx]
  diversity: [y]
networks:
  # 6 inputs and 2 actions: at three training seeds these sizes reach the goal as often as
  # the defaults (128x128, 256x256 policies) with more distinct skills, at 0.4x the CPU
  # (docs/results/2026-12-21-profile-seeds-and-warnings.md)
  hidden: [64, 64]
  policy_hidden: [128, 128]
loop:
  outer_iterations: 12
extraction:
  steps: 3000
