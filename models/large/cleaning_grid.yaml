# yaml-language-server: $schema=../../schemas/mission.schema.json
# 20 cleaning robots keep a 4 x 4 grid of rooms clean (bench/cleaning_grid.py writes this
# file): models/cleaning_rooms.yaml scaled up, far beyond enumeration (docs/planner.md).
kind: mission
name: cleaning_grid
map: ../../maps/cleaning_grid.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
  room:
    per: node
    places:
      - "<node>"
      - "Vacuuming_<node>"
      - "Mopping_<node>"
      - {name: "r.Dirty_<node>", tokens: 1}
      - "r.NeedsMop_<node>"
      - "r.Clean_<node>"
      - "Resting_<node>"
    transitions:
      - {name: "Vacuum_<node>", kind: action, in: ["<node>", "r.Dirty_<node>"], out: ["Vacuuming_<node>"]}
      - {name: "FinishedVacuum_<node>", kind: timed, mean: 30,
         in: ["Vacuuming_<node>"], out: ["<node>", "r.NeedsMop_<node>"]}
      - {name: "Mop_<node>", kind: action, in: ["<node>", "r.NeedsMop_<node>"], out: ["Mopping_<node>"]}
      - {name: "FinishedMop_<node>", kind: timed, mean: 45,
         in: ["Mopping_<node>"], out: ["<node>", "r.Clean_<node>"]}
      - {name: "GetsDirty_<node>", kind: timed, mean: 120, in: ["r.Clean_<node>"], out: ["r.Dirty_<node>"]}
      - {name: "Rest_<node>", kind: action, in: ["<node>"], out: ["Resting_<node>"]}
      - {name: "RestDone_<node>", kind: timed, mean: 15, in: ["Resting_<node>"], out: ["<node>"]}
apply:
  - {template: navigation, edges: all}
  - {template: room, nodes: all}
robots:
  - {at: R0_0, count: 20}
rewards:
  - {transition: "FinishedVacuum_*", value: 10}
  - {transition: "FinishedMop_*", value: 15}
  - {place: "Navigating*", value: -0.1, per_token: true}
  - {place: "r.Dirty_*", value: -0.05}
  - {place: "r.NeedsMop_*", value: -0.05}
