# yaml-language-server: $schema=../schemas/mission.schema.json
# Two cleaning robots: navigation between rooms plus vacuum and mop at every room
# (the paper's Figures 3-4). Mean durations: vacuum 30, mop 45 time units.
# Rewards: +10 per room vacuumed, +15 per room mopped, -0.1 per time unit per travelling robot.
kind: mission
name: cleaning
map: ../maps/three_rooms.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
  vacuum:
    per: node
    places: ["<node>", "Vacuuming_<node>"]
    transitions:
      - {name: "Vacuum_<node>", kind: action, in: ["<node>"], out: ["Vacuuming_<node>"]}
      - {name: "FinishedVacuum_<node>", kind: timed, mean: 30, in: ["Vacuuming_<node>"], out: ["<node>"]}
  mop:
    per: node
    places: ["<node>", "Mopping_<node>"]
    transitions:
      - {name: "Mop_<node>", kind: action, in: ["<node>"], out: ["Mopping_<node>"]}
      - {name: "FinishedMop_<node>", kind: timed, mean: 45, in: ["Mopping_<node>"], out: ["<node>"]}
apply:
  - {template: navigation, edges: all}
  - {template: vacuum, nodes: all}
  - {template: mop, nodes: all}
robots:
  - {at: L1, count: 2}
rewards:
  - {transition: "FinishedVacuum_*", value: 10}
  - {transition: "FinishedMop_*", value: 15}
  - {place: "Navigating*", value: -0.1, per_token: true}
