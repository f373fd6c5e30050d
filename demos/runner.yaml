# The quickstart: collect the runner's data, then learn 5 skills that each run to the goal
# like the expert but by their own route (about 3.5 minutes on 2 cores).
algorithm: doi
skills: 5
epsilon: 1.0
seed: 0
character: runner
data:
  behaviour: mixed
  episodes: 200
  expert_episodes: 20
  seed: 0
  expert_seed: 1
# The imitation constraint sees forward speed and progress towards the goal; the skill
# discriminator sees the lateral position, so skills may differ in the route they take.
# (The offline data's own KL to the expert, KL(d_O || d_E): summary.json's
# offline_kl_to_expert; measured: docs/results/2026-12-14-early-design-measurements.md.)
expert_features: [vx, goal_dx]
diversity_features: [y]
hidden: [128, 128]
batch_size: 512
discriminator_steps: 500
expert_value_steps: 1000
skill_init_steps: 200
outer_iterations: 12
value_steps: 300
skill_steps: 100
policy_steps: 3000
policy_hidden: [256, 256]
lr_mu: 10.0
