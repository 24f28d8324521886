# yaml-language-server: $schema=../../schemas/rules.schema.json
# The handcrafted greedy policy of models/large/cleaning_grid.yaml (bench/cleaning_grid.py writes
# this file): a robot mops or vacuums the room it stands in when it needs it; otherwise it
# walks to a neighbouring room that needs work (the first in this file's order); otherwise
# it rests and looks again.
kind: policy-rules
name: greedy
fallback: random
rules:
  - prefer: ["Mop_*"]
  - prefer: ["Vacuum_*"]
  - {when: "(r.Dirty_R1_0 or r.NeedsMop_R1_0) and Vacuuming_R1_0 + Mopping_R1_0 == 0", prefer: ["GoR0_0-R1_0"]}
  - {when: "(r.Dirty_R0_0 or r.NeedsMop_R0_0) and Vacuuming_R0_0 + Mopping_R0_0 == 0", prefer: ["GoR1_0-R0_0"]}
  - {when: "(r.Dirty_R0_1 or r.NeedsMop_R0_1) and Vacuuming_R0_1 + Mopping_R0_1 == 0", prefer: ["GoR0_0-R0_1"]}
  - {when: "(r.Dirty_R0_0 or r.NeedsMop_R0_0) and Vacuuming_R0_0 + Mopping_R0_0 == 0", prefer: ["GoR0_1-R0_0"]}
  - {when: "(r.Dirty_R1_1 or r.NeedsMop_R1_1) and Vacuuming_R1_1 + Mopping_R1_1 == 0", prefer: ["GoR0_1-R1_1"]}
  - {when: "(r.Dirty_R0_1 or r.NeedsMop_R0_1) and Vacuuming_R0_1 + Mopping_R0_1 == 0", prefer: ["GoR1_1-R0_1"]}
  - {when: "(r.Dirty_R0_2 or r.NeedsMop_R0_2) and Vacuuming_R0_2 + Mopping_R0_2 == 0", prefer: ["GoR0_1-R0_2"]}
  - {when: "(r.Dirty_R0_1 or r.NeedsMop_R0_1) and Vacuuming_R0_1 + Mopping_R0_1 == 0", prefer: ["GoR0_2-R0_1"]}
  - {when: "(r.Dirty_R1_2 or r.NeedsMop_R1_2) and Vacuuming_R1_2 + Mopping_R1_2 == 0", prefer: ["GoR0_2-R1_2"]}
  - {when: "(r.Dirty_R0_2 or r.NeedsMop_R0_2) and Vacuuming_R0_2 + Mopping_R0_2 == 0", prefer: ["GoR1_2-R0_2"]}
  - {when: "(r.Dirty_R0_3 or r.NeedsMop_R0_3) and Vacuuming_R0_3 + Mopping_R0_3 == 0", prefer: ["GoR0_2-R0_3"]}
  - {when: "(r.Dirty_R0_2 or r.NeedsMop_R0_2) and Vacuuming_R0_2 + Mopping_R0_2 == 0", prefer: ["GoR0_3-R0_2"]}
  - {when: "(r.Dirty_R1_3 or r.NeedsMop_R1_3) and Vacuuming_R1_3 + Mopping_R1_3 == 0", prefer: ["GoR0_3-R1_3"]}
  - {when: "(r.Dirty_R0_3 or r.NeedsMop_R0_3) and Vacuuming_R0_3 + Mopping_R0_3 == 0", prefer: ["GoR1_3-R0_3"]}
  - {when: "(r.Dirty_R2_0 or r.NeedsMop_R2_0) and Vacuuming_R2_0 + Mopping_R2_0 == 0", prefer: ["GoR1_0-R2_0"]}
  - {when: "(r.Dirty_R1_0 or r.NeedsMop_R1_0) and Vacuuming_R1_0 + Mopping_R1_0 == 0", prefer: ["GoR2_0-R1_0"]}
  - {when: "(r.Dirty_R1_1 or r.NeedsMop_R1_1) and Vacuuming_R1_1 + Mopping_R1_1 == 0", prefer: ["GoR1_0-R1_1"]}
  - {when: "(r.Dirty_R1_0 or r.NeedsMop_R1_0) and Vacuuming_R1_0 + Mopping_R1_0 == 0", prefer: ["GoR1_1-R1_0"]}
  - {when: "(r.Dirty_R2_1 or r.NeedsMop_R2_1) and Vacuuming_R2_1 + Mopping_R2_1 == 0", prefer: ["GoR1_1-R2_1"]}
  - {when: "(r.Dirty_R1_1 or r.NeedsMop_R1_1) and Vacuuming_R1_1 + Mopping_R1_1 == 0", prefer: ["GoR2_1-R1_1"]}
  - {when: "(r.Dirty_R1_2 or r.NeedsMop_R1_2) and Vacuuming_R1_2 + Mopping_R1_2 == 0", prefer: ["GoR1_1-R1_2"]}
  - {when: "(r.Dirty_R1_1 or r.NeedsMop_R1_1) and Vacuuming_R1_1 + Mopping_R1_1 == 0", prefer: ["GoR1_2-R1_1"]}
  - {when: "(r.Dirty_R2_2 or r.NeedsMop_R2_2) and Vacuuming_R2_2 + Mopping_R2_2 == 0", prefer: ["GoR1_2-R2_2"]}
  - {when: "(r.Dirty_R1_2 or r.NeedsMop_R1_2) and Vacuuming_R1_2 + Mopping_R1_2 == 0", prefer: ["GoR2_2-R1_2"]}
  - {when: "(r.Dirty_R1_3 or r.NeedsMop_R1_3) and Vacuuming_R1_3 + Mopping_R1_3 == 0", prefer: ["GoR1_2-R1_3"]}
  - {when: "(r.Dirty_R1_2 or r.NeedsMop_R1_2) and Vacuuming_R1_2 + Mopping_R1_2 == 0", prefer: ["GoR1_3-R1_2"]}
  - {when: "(r.Dirty_R2_3 or r.NeedsMop_R2_3) and Vacuuming_R2_3 + Mopping_R2_3 == 0", prefer: ["GoR1_3-R2_3"]}
  - {when: "(r.Dirty_R1_3 or r.NeedsMop_R1_3) and Vacuuming_R1_3 + Mopping_R1_3 == 0", prefer: ["GoR2_3-R1_3"]}
  - {when: "(r.Dirty_R3_0 or r.NeedsMop_R3_0) and Vacuuming_R3_0 + Mopping_R3_0 == 0", prefer: ["GoR2_0-R3_0"]}
  - {when: "(r.Dirty_R2_0 or r.NeedsMop_R2_0) and Vacuuming_R2_0 + Mopping_R2_0 == 0", prefer: ["GoR3_0-R2_0"]}
  - {when: "(r.Dirty_R2_1 or r.NeedsMop_R2_1) and Vacuuming_R2_1 + Mopping_R2_1 == 0", prefer: ["GoR2_0-R2_1"]}
  - {when: "(r.Dirty_R2_0 or r.NeedsMop_R2_0) and Vacuuming_R2_0 + Mopping_R2_0 == 0", prefer: ["GoR2_1-R2_0"]}
  - {when: "(r.Dirty_R3_1 or r.NeedsMop_R3_1) and Vacuuming_R3_1 + Mopping_R3_1 == 0", prefer: ["GoR2_1-R3_1"]}
  - {when: "(r.Dirty_R2_1 or r.NeedsMop_R2_1) and Vacuuming_R2_1 + Mopping_R2_1 == 0", prefer: ["GoR3_1-R2_1"]}
  - {when: "(r.Dirty_R2_2 or r.NeedsMop_R2_2) and Vacuuming_R2_2 + Mopping_R2_2 == 0", prefer: ["GoR2_1-R2_2"]}
  - {when: "(r.Dirty_R2_1 or r.NeedsMop_R2_1) and Vacuuming_R2_1 + Mopping_R2_1 == 0", prefer: ["GoR2_2-R2_1"]}
  - {when: "(r.Dirty_R3_2 or r.NeedsMop_R3_2) and Vacuuming_R3_2 + Mopping_R3_2 == 0", prefer: ["GoR2_2-R3_2"]}
  - {when: "(r.Dirty_R2_2 or r.NeedsMop_R2_2) and Vacuuming_R2_2 + Mopping_R2_2 == 0", prefer: ["GoR3_2-R2_2"]}
  - {when: "(r.Dirty_R2_3 or r.NeedsMop_R2_3) and Vacuuming_R2_3 + Mopping_R2_3 == 0", prefer: ["GoR2_2-R2_3"]}
  - {when: "(r.Dirty_R2_2 or r.NeedsMop_R2_2) and Vacuuming_R2_2 + Mopping_R2_2 == 0", prefer: ["GoR2_3-R2_2"]}
  - {when: "(r.Dirty_R3_3 or r.NeedsMop_R3_3) and Vacuuming_R3_3 + Mopping_R3_3 == 0", prefer: ["GoR2_3-R3_3"]}
  - {when: "(r.Dirty_R2_3 or r.NeedsMop_R2_3) and Vacuuming_R2_3 + Mopping_R2_3 == 0", prefer: ["GoR3_3-R2_3"]}
  - {when: "(r.Dirty_R3_1 or r.NeedsMop_R3_1) and Vacuuming_R3_1 + Mopping_R3_1 == 0", prefer: ["GoR3_0-R3_1"]}
  - {when: "(r.Dirty_R3_0 or r.NeedsMop_R3_0) and Vacuuming_R3_0 + Mopping_R3_0 == 0", prefer: ["GoR3_1-R3_0"]}
  - {when: "(r.Dirty_R3_2 or r.NeedsMop_R3_2) and Vacuuming_R3_2 + Mopping_R3_2 == 0", prefer: ["GoR3_1-R3_2"]}
  - {when: "(r.Dirty_R3_1 or r.NeedsMop_R3_1) and Vacuuming_R3_1 + Mopping_R3_1 == 0", prefer: ["GoR3_2-R3_1"]}
  - {when: "(r.Dirty_R3_3 or r.NeedsMop_R3_3) and Vacuuming_R3_3 + Mopping_R3_3 == 0", prefer: ["GoR3_2-R3_3"]}
  - {when: "(r.Dirty_R3_2 or r.NeedsMop_R3_2) and Vacuuming_R3_2 + Mopping_R3_2 == 0", prefer: ["GoR3_3-R3_2"]}
  - prefer: ["Rest_*"]
