# yaml-language-server: $schema=../schemas/map.schema.json
# A 4 x 4 grid of rooms (bench/cleaning_grid.py writes this file).
kind: map
name: cleaning_grid
nodes: [R0_0, R0_1, R0_2, R0_3, R1_0, R1_1, R1_2, R1_3, R2_0, R2_1, R2_2, R2_3, R3_0, R3_1, R3_2, R3_3]
edges:
  - {from: R0_0, to: R1_0, duration: 10}
  - {from: R1_0, to: R0_0, duration: 10}
  - {from: R0_0, to: R0_1, duration: 10}
  - {from: R0_1, to: R0_0, duration: 10}
  - {from: R0_1, to: R1_1, duration: 10}
  - {from: R1_1, to: R0_1, duration: 10}
  - {from: R0_1, to: R0_2, duration: 10}
  - {from: R0_2, to: R0_1, duration: 10}
  - {from: R0_2, to: R1_2, duration: 10}
  - {from: R1_2, to: R0_2, duration: 10}
  - {from: R0_2, to: R0_3, duration: 10}
  - {from: R0_3, to: R0_2, duration: 10}
  - {from: R0_3, to: R1_3, duration: 10}
  - {from: R1_3, to: R0_3, duration: 10}
  - {from: R1_0, to: R2_0, duration: 10}
  - {from: R2_0, to: R1_0, duration: 10}
  - {from: R1_0, to: R1_1, duration: 10}
  - {from: R1_1, to: R1_0, duration: 10}
  - {from: R1_1, to: R2_1, duration: 10}
  - {from: R2_1, to: R1_1, duration: 10}
  - {from: R1_1, to: R1_2, duration: 10}
  - {from: R1_2, to: R1_1, duration: 10}
  - {from: R1_2, to: R2_2, duration: 10}
  - {from: R2_2, to: R1_2, duration: 10}
  - {from: R1_2, to: R1_3, duration: 10}
  - {from: R1_3, to: R1_2, duration: 10}
  - {from: R1_3, to: R2_3, duration: 10}
  - {from: R2_3, to: R1_3, duration: 10}
  - {from: R2_0, to: R3_0, duration: 10}
  - {from: R3_0, to: R2_0, duration: 10}
  - {from: R2_0, to: R2_1, duration: 10}
  - {from: R2_1, to: R2_0, duration: 10}
  - {from: R2_1, to: R3_1, duration: 10}
  - {from: R3_1, to: R2_1, duration: 10}
  - {from: R2_1, to: R2_2, duration: 10}
  - {from: R2_2, to: R2_1, duration: 10}
  - {from: R2_2, to: R3_2, duration: 10}
  - {from: R3_2, to: R2_2, duration: 10}
  - {from: R2_2, to: R2_3, duration: 10}
  - {from: R2_3, to: R2_2, duration: 10}
  - {from: R2_3, to: R3_3, duration: 10}
  - {from: R3_3, to: R2_3, duration: 10}
  - {from: R3_0, to: R3_1, duration: 10}
  - {from: R3_1, to: R3_0, duration: 10}
  - {from: R3_1, to: R3_2, duration: 10}
  - {from: R3_2, to: R3_1, duration: 10}
  - {from: R3_2, to: R3_3, duration: 10}
  - {from: R3_3, to: R3_2, duration: 10}
