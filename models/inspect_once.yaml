# yaml-language-server: $schema=../schemas/mission.schema.json
# A finite mission on the solar farm of models/solar_farm.yaml: every panel inspected once, then
# done (no new round). The same map, team, durations and battery model, except that the charger
# does not idle: two inspector robots (High -> Low with probability 0.25 after each move or
# inspection; a Low one may call the charger, recharge 180) and one mobile charger.
# The questions are reachability ones (docs/objectives.md): the expected time until all four
# panels are inspected (`--objective time --until "r.Inspected >= 4"`), and the probability of
# being done within a deadline.
# Rewards: -1 per time unit per Low-battery inspector (for `--objective total --until ...`).
kind: mission
name: inspect_once
map: ../maps/solar_farm.yaml
sets:
  battery: [High, Low]
classes:
  inspector: {location: "<node>_Inspector<battery>"}
  charger: {location: "<node>_Charger"}
templates:
  inspector_navigation:
    per: edge
    over: [battery]
    class: inspector
    places: ["<from>_Inspector<battery>", "InspectorNav_<from>_<to>_<battery>"]
    transitions:
      - {name: "InspectorGo_<from>_<to>_<battery>", kind: action,
         in: ["<from>_Inspector<battery>"], out: ["InspectorNav_<from>_<to>_<battery>"]}
      - {name: "InspectorArrived_<from>_<to>_<battery>", kind: timed,
         in: ["InspectorNav_<from>_<to>_<battery>"], out: ["BatteryCheck_<to>_<battery>"]}
  battery:                      # the discharge random switch after each move or inspection
    per: node
    over: [battery]
    class: inspector
    places: ["BatteryCheck_<node>_<battery>", "<node>_Inspector<battery>", "<node>_Inspector<battery+1>"]
    transitions:
      - {name: "BatteryKeep_<node>_<battery>", kind: random, weight: 3, priority: 2,
         in: ["BatteryCheck_<node>_<battery>"], out: ["<node>_Inspector<battery>"]}
      # left out for the last level (Low): <battery+1> is past the end of the set
      - {name: "BatteryDrop_<node>_<battery>", kind: random, weight: 1, priority: 2,
         in: ["BatteryCheck_<node>_<battery>"], out: ["<node>_Inspector<battery+1>"]}
  inspection:
    per: node
    over: [battery]
    class: inspector
    places:
      - "<node>_Inspector<battery>"
      - "Inspecting_<node>_<battery>"
      - {name: "r.Required_<node>", tokens: 1}
      - "r.Inspected"
    transitions:
      - {name: "Inspect_<node>_<battery>", kind: action,
         in: ["<node>_Inspector<battery>", "r.Required_<node>"], out: ["Inspecting_<node>_<battery>"]}
      - {name: "FinishedInspect_<node>_<battery>", kind: timed, mean: 90,
         in: ["Inspecting_<node>_<battery>"], out: ["BatteryCheck_<node>_<battery>", "r.Inspected"]}
  charger_navigation:
    per: edge
    class: charger
    places: ["<from>_Charger", "ChargerNav_<from>_<to>", "<to>_Charger"]
    transitions:
      - {name: "ChargerGo_<from>_<to>", kind: action, in: ["<from>_Charger"], out: ["ChargerNav_<from>_<to>"]}
      - {name: "ChargerArrived_<from>_<to>", kind: timed, in: ["ChargerNav_<from>_<to>"], out: ["<to>_Charger"]}
  recharge:                     # cooperative: a Low inspector waits for the charger at its node
    per: node
    places:
      - {name: "<node>_InspectorLow", class: inspector}
      - {name: "<node>_InspectorHigh", class: inspector}
      - {name: "WaitingCharge_<node>_Low", class: inspector}
      - {name: "<node>_Charger", class: charger}
      - {name: "Recharging_<node>_InspectorLow", class: inspector}
      - {name: "Recharging_<node>_Charger", class: charger}
    transitions:
      # a Low inspector stops and calls the charger; it waits (time passes) until the charger comes
      - {name: "CallCharger_<node>", kind: action, in: ["<node>_InspectorLow"], out: ["WaitingCharge_<node>_Low"]}
      - {name: "Recharge_<node>", kind: action, in: ["WaitingCharge_<node>_Low", "<node>_Charger"],
         out: ["Recharging_<node>_InspectorLow", "Recharging_<node>_Charger"]}
      - {name: "FinishedRecharge_<node>", kind: timed, mean: 180, servers: 1,
         in: ["Recharging_<node>_InspectorLow", "Recharging_<node>_Charger"],
         out: ["<node>_InspectorHigh", "<node>_Charger"]}
apply:
  - {template: inspector_navigation, edges: all}
  - {template: charger_navigation, edges: all}
  - {template: battery, nodes: all}
  - {template: inspection, tags: [panel]}
  - {template: recharge, nodes: all}
robots:
  - {class: inspector, at: Center, count: 2, state: {battery: High}}
  - {class: charger, at: Center}
rewards:
  - {place: "*Low*", value: -1, per_token: true}
