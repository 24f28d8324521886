# A net with one mistake, for the tutorial: an arrival rate must be > 0.
kind: net
places: [{name: L1, tokens: 1}, L3, NavigatingL1-L3]
transitions:
  - {name: GoL1-L3, kind: action, in: [L1], out: [NavigatingL1-L3]}
  - name: ArrivedL1-L3
    kind: timed
    in: [NavigatingL1-L3]
    rate: -1
    out: [L3]
