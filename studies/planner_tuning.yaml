# Tuning the online planner on a team too large to enumerate (docs/planner.md, docs/sweep.md):
# models/large/cleaning_grid.yaml (20 robots), examples/cleaning_grid_planner.yaml with its rollouts per
# choice and its rollout horizon varied, against the rules policy it plans over, all on the net-level engine.
#   gspnr sweep studies/planner_tuning.yaml -o out/tuning/ --jobs 2
kind: sweep
name: planner_tuning
base: ../models/large/cleaning_grid.yaml
seed: 1
vary:
  product:
    planner.rollouts: [4, 8, 16]
    planner.horizon: [15, 30]
do:
  simulate:
    policies: [../examples/cleaning_grid_planner.yaml, ../models/large/cleaning_grid_rules.yaml]
    runs: 10
    horizon: 100
    engine: net
  metrics: [reward_rate]
