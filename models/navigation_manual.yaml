# yaml-language-server: $schema=../schemas/net.schema.json
# The paper's Figure 1 net written by hand (its "manual design" code snippet as a file).
# Composes to the same net_id as models/navigation.yaml.
kind: net
name: navigation_manual
places:
  - {name: L1, tokens: 2}
  - L2
  - L3
  - NavigatingL1-L3
  - NavigatingL3-L1
  - NavigatingL1-L2
  - NavigatingL2-L1
transitions:
  - {name: GoL1-L3, kind: action}
  - {name: GoL3-L1, kind: action}
  - {name: GoL1-L2, kind: action}
  - {name: GoL2-L1, kind: action}
  - {name: ArrivedL1-L3, kind: timed, rate: 0.1}
  - {name: ArrivedL3-L1, kind: timed, rate: 0.1}
  - {name: ArrivedL1-L2, kind: timed, rate: 0.05}
  - {name: ArrivedL2-L1, kind: timed, rate: 0.05}
arcs:
  - {from: L1, to: GoL1-L3}
  - {from: GoL1-L3, to: NavigatingL1-L3}
  - {from: NavigatingL1-L3, to: ArrivedL1-L3}
  - {from: ArrivedL1-L3, to: L3}
  - {from: L3, to: GoL3-L1}
  - {from: GoL3-L1, to: NavigatingL3-L1}
  - {from: NavigatingL3-L1, to: ArrivedL3-L1}
  - {from: ArrivedL3-L1, to: L1}
  - {from: L1, to: GoL1-L2}
  - {from: GoL1-L2, to: NavigatingL1-L2}
  - {from: NavigatingL1-L2, to: ArrivedL1-L2}
  - {from: ArrivedL1-L2, to: L2}
  - {from: L2, to: GoL2-L1}
  - {from: GoL2-L1, to: NavigatingL2-L1}
  - {from: NavigatingL2-L1, to: ArrivedL2-L1}
  - {from: ArrivedL2-L1, to: L1}
rewards:
  - {place: NavigatingL1-L3, value: 1}
  - {transition: GoL1-L3, value: 5}
