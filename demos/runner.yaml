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
  # 6 inputs and 2 actions: at three training seeds these sizes reach the goal in 9 of 10
  # episodes or more in all 30 skill evaluations (with 128x128 policies: 8 of 10 or more in
  # 28), identifiability 1.00 at all six, the same ratios, and less CPU
  # (docs/results/2026-12-21-demo-sizes-and-costs.md); on another CPU 8 of 10 or more in
  # all 30 (docs/results/2026-12-25-demos-at-three-seeds-on-avx2.md)
  hidden: [64, 64]
  policy_hidden: [64, 64]
loop:
  outer_iterations: 12
extraction:
  steps: 3000
  # each skill clones one mode of its heaviest episodes (extraction.focus: auto, the
  # default, is mode for doi), one route rather than the average of several: at three
  # training seeds all 30 skill evaluations reach the goal in 8 of 10 episodes or more,
  # blocked any-skill success 1.00 and identifiability 1.00 at all six
  # (docs/results/2026-12-21-demos-on-one-recipe.md)
