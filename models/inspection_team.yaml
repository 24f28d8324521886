# yaml-language-server: $schema=../schemas/mission.schema.json
# A drone and a ground robot inspect a small site (maps/inspection_site.yaml); explained line by
# line in docs/missions.md.
#
# The drone photographs the two masts; each photo costs one battery level (Full -> Half ->
# Empty) and it recharges one level at a time at the dock. The rover takes gas readings at
# the tanks and is the team's radio link: when both masts are photographed and the rover is at
# Base, it uploads the photos (a cooperative transition), which starts a new round.
# Durations (means, time units): travel = the map's edge durations; photo 20; recharge 30 per
# level; gas reading 25.
# Rewards: +100 per upload (both masts); +5 per gas reading; -1 per time unit with an empty drone.
kind: mission
name: inspection_team
map: ../maps/inspection_site.yaml
sets:
  battery: [Full, Half, Empty]
classes:
  drone: {location: "<node>_Drone<battery>"}
  rover: {location: "<node>_Rover"}
templates:
  flight:                       # the drone flies any edge, at any battery level
    per: edge
    over: [battery]
    class: drone
    places: ["<from>_Drone<battery>", "Flying_<from>_<to>_<battery>", "<to>_Drone<battery>"]
    transitions:
      - {name: "Fly_<from>_<to>_<battery>", kind: action,
         in: ["<from>_Drone<battery>"], out: ["Flying_<from>_<to>_<battery>"]}
      - {name: "Landed_<from>_<to>_<battery>", kind: timed,
         in: ["Flying_<from>_<to>_<battery>"], out: ["<to>_Drone<battery>"]}
  drive:                        # the rover drives the roads it is applied to
    per: edge
    class: rover
    places: ["<from>_Rover", "Driving_<from>_<to>", "<to>_Rover"]
    transitions:
      - {name: "Drive_<from>_<to>", kind: action, in: ["<from>_Rover"], out: ["Driving_<from>_<to>"]}
      - {name: "Arrived_<from>_<to>", kind: timed, in: ["Driving_<from>_<to>"], out: ["<to>_Rover"]}
  photo:                        # at each mast: one photo per round, one battery level each
    per: node
    over: [battery]
    class: drone
    places:
      - "<node>_Drone<battery>"
      - "Photographing_<node>_<battery+1>"      # left out for Empty: no photo on an empty battery
      - "<node>_Drone<battery+1>"
      - {name: "r.Due_<node>", tokens: 1}
      - "r.Photos"
    transitions:
      - {name: "Photo_<node>_<battery>", kind: action,
         in: ["<node>_Drone<battery>", "r.Due_<node>"], out: ["Photographing_<node>_<battery+1>"]}
      - {name: "PhotoDone_<node>_<battery>", kind: timed, mean: 20,
         in: ["Photographing_<node>_<battery+1>"], out: ["<node>_Drone<battery+1>", "r.Photos"]}
      # every mast adds its refill arc to the one global Upload transition (net: below)
      - {name: Upload, kind: action, out: ["r.Due_<node>"]}
  charge:                       # at the dock: up one level (left out for Full: nothing above it)
    per: node
    over: [battery]
    class: drone
    places: ["<node>_Drone<battery>", "Charging_<node>_<battery-1>", "<node>_Drone<battery-1>"]
    transitions:
      - {name: "Charge_<node>_<battery>", kind: action,
         in: ["<node>_Drone<battery>"], out: ["Charging_<node>_<battery-1>"]}
      - {name: "Charged_<node>_<battery>", kind: timed, mean: 30,
         in: ["Charging_<node>_<battery-1>"], out: ["<node>_Drone<battery-1>"]}
apply:
  - {template: flight, edges: all}
  - {template: drive, edges: ["Base->Tanks", [Tanks, Base]]}
  - {template: photo, tags: [mast]}
  - {template: charge, tags: [dock]}
actions:
  - {name: GasReading, class: rover, nodes: [Tanks], mean: 25}
net:
  places: [{name: Base_Rover, class: rover}]
  transitions:
    # both photos in and the rover at Base (its radio link): upload them, start a new round
    - {name: Upload, kind: action, in: {r.Photos: 2, Base_Rover: 1}, out: {Base_Rover: 1}}
robots:
  - {class: drone, at: Base, state: {battery: Full}}
  - {class: rover, at: Base}
rewards:
  - {transition: Upload, value: 100}
  - {transition: "FinishedGasReading_*", value: 5}
  - {place: "*_DroneEmpty", value: -1, per_token: true}
