# yaml-language-server: $schema=../schemas/mission.schema.json
# Two cleaning robots keep three rooms clean (the demo of `make demo`). The paper's Figures 3-4
# (models/cleaning.yaml) with rooms that get dirty again: each room is Dirty, then NeedsMop
# once vacuumed, then Clean once mopped, and a clean room gets dirty again after a while
# (mean 240 time units). Robots can only vacuum a dirty room and mop a vacuumed one, so the
# policy has to send them around the rooms; a robot with nothing to do rests (mean 15) and
# decides again.
# Mean durations: travel = the map's edges (10 and 20), vacuum 30, mop 45.
# Rewards: +10 per room vacuumed, +15 per room mopped, -0.1 per time unit per travelling
# robot, -0.05 per time unit per room that is not clean.
kind: mission
name: cleaning_rooms
map: ../maps/three_rooms.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
  room:                        # the state of one room: Dirty -> NeedsMop -> Clean -> Dirty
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
      - {name: "GetsDirty_<node>", kind: timed, mean: 240, in: ["r.Clean_<node>"], out: ["r.Dirty_<node>"]}
      # a robot with nothing to do may rest where it is (it decides again after a while)
      - {name: "Rest_<node>", kind: action, in: ["<node>"], out: ["Resting_<node>"]}
      - {name: "RestDone_<node>", kind: timed, mean: 15, in: ["Resting_<node>"], out: ["<node>"]}
apply:
  - {template: navigation, edges: all}
  - {template: room, nodes: all}
robots:
  - {at: L1, count: 2}
rewards:
  - {transition: "FinishedVacuum_*", value: 10}
  - {transition: "FinishedMop_*", value: 15}
  - {place: "Navigating*", value: -0.1, per_token: true}
  - {place: "r.Dirty_*", value: -0.05}
  - {place: "r.NeedsMop_*", value: -0.05}
