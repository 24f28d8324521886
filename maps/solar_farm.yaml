# yaml-language-server: $schema=../schemas/map.schema.json
# The paper's solar farm (Section 3.6): four panels around a center node where robots start.
# Mean travel times (time units, e.g. seconds x 10) from the center: 11, 17, 23, 29.
kind: map
name: solar_farm
nodes:
  - {name: Center, x: 0, y: 0}                # x, y: metres in the robots' map frame
  - {name: P1, tags: [panel], x: 11, y: 0}
  - {name: P2, tags: [panel], x: 0, y: 17}
  - {name: P3, tags: [panel], x: -23, y: 0}
  - {name: P4, tags: [panel], x: 0, y: -29}
edges:
  - {from: Center, to: P1, duration: 11, two_way: true}
  - {from: Center, to: P2, duration: 17, two_way: true}
  - {from: Center, to: P3, duration: 23, two_way: true}
  - {from: Center, to: P4, duration: 29, two_way: true}
