# yaml-language-server: $schema=../schemas/rules.schema.json
# A handcrafted policy for the tutorial's navigation net (models/navigation.yaml): send robots
# to the nearer location L3 while it is free, otherwise to L2; robots at L2 or L3 come back.
kind: policy-rules
name: nearest-first
fallback: random                  # random | first | error: where no rule decides
rules:
  - when: "NavigatingL1-L3 == 0 and L3 == 0"    # marking predicate (docs/rules.md)
    prefer: ["GoL1-L3"]                          # glob patterns over action transitions
  - prefer: ["GoL1-L2", "Go*-L1"]
