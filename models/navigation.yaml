# yaml-language-server: $schema=../schemas/mission.schema.json
# The paper's Figure 1 net, composed from a navigation template over maps/three_locations.yaml.
kind: mission
name: navigation
map: ../maps/three_locations.yaml
templates:
  navigation:
    per: edge                     # one instance per directed edge: <from> -> <to>
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      # the edge's duration sets the rate: 1/duration
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
apply:
  - {template: navigation, edges: all}
robots:
  - {at: L1, count: 2}
rewards:
  - {place: NavigatingL1-L3, value: 1}
  - {transition: GoL1-L3, value: 5}
