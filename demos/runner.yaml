# The quickstart: collect the runner's data, then learn 5 skills that each run to the goal
# like the expert but by their own route. Every key not here takes its default
# (`npcskills init runner` writes them all, commented).
character: runner
features:
  # imitation sees forward speed and progress towards the goal; the skill discriminator
  # sees the lateral position, so skills may differ in the route they take
  expert: [vx, goal_dx]
  diversity: [y]
loop:
  outer_iterations: 12
extraction:
  steps: 3000
