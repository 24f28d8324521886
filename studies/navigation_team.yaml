# A small, fast study on the paper's Figure 1 mission: robot count x travel-time scale.
#   gspnr sweep studies/navigation_team.yaml -o out/navigation_team/
kind: sweep
name: navigation_team
base: ../models/navigation.yaml
seed: 1
vary:
  product:
    robots[0].count: [1, 2, 3]     # robots starting at L1
    edges.scale: [1.0, 1.5]        # every edge's duration x this
do:
  solve: {objective: average}
  evaluate: {policies: [solved, random]}
  simulate: {policies: [solved], runs: 200, horizon: 500}
  metrics: [value, reward_rate, throughput]
