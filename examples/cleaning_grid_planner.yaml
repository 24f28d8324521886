# yaml-language-server: $schema=../schemas/planner.schema.json
# The online planner on models/large/cleaning_grid.yaml (20 robots, far beyond enumeration;
# docs/planner.md): rollouts of the handcrafted rules, 8 per choice over 30 time units.
#   gspnr simulate models/large/cleaning_grid.yaml -p examples/cleaning_grid_planner.yaml --runs 100 --horizon 500
kind: planner
name: planner
base: ../models/large/cleaning_grid_rules.yaml
budget_ms: 50
seed: 1
rollouts: 8
batch: 4
horizon: 30
