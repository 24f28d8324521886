# yaml-language-server: $schema=../schemas/map.schema.json
# Three rooms for the cleaning example (the paper's Figures 3-4): L1 is the hub.
kind: map
name: three_rooms
nodes: [L1, L2, L3]
edges:
  - {from: L1, to: L2, duration: 10, two_way: true}
  - {from: L1, to: L3, duration: 20, two_way: true}
