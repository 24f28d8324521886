# yaml-language-server: $schema=../schemas/map.schema.json
# The paper's Figure 1 map: three locations, L1 connected to L2 and L3 both ways.
kind: map
name: three_locations
nodes: [L1, L2, L3]
edges:
  - {from: L1, to: L3, duration: 10, two_way: true}   # rate 0.1 each way
  - {from: L1, to: L2, duration: 20, two_way: true}   # rate 0.05 each way
