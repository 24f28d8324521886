# The seed paper's solar farm (models/solar_farm.yaml): how the long-run inspection rate of the
# optimal policy depends on the team (one or two inspectors) and on travel times (x1, x1.5).
# 4 cells, a few seconds each:
#   gspnr sweep studies/solar_farm_team.yaml -o out/team/
kind: sweep
name: solar_farm_team
base: ../models/solar_farm.yaml
seed: 1
vary:
  product:
    robots.inspector@Center: [1, 2]   # the mission's inspector entry (class@start node)
    edges.scale: [1.0, 1.5]           # every edge of maps/solar_farm.yaml
do:
  solve: {objective: average}
  evaluate: {policies: [solved, random, ../models/solar_farm_handcrafted.yaml]}
  simulate: {policies: [solved], runs: 100, horizon: 3600}
  track: ["FinishedInspect_*"]        # throughput: panels inspected per unit of time
  metrics: [value, reward_rate, throughput]
