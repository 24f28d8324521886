# yaml-language-server: $schema=../schemas/rules.schema.json
# The seed paper's handcrafted greedy policy for the solar farm (models/solar_farm.yaml over
# maps/solar_farm.yaml), as rules (docs/rules.md):
#
# - an inspector with a High battery inspects the panel it stands at if the panel still needs
#   inspection this round; otherwise it heads for the closest panel not yet inspected and not
#   targeted by the other inspector (travel is along map edges only, Center <-> Pk, so from a
#   panel it first returns to Center);
# - an inspector whose battery ran Low calls the charger and waits where it is;
# - the charger idles where it is until an inspector waits for it; then it goes to the closest
#   waiting inspector (through Center) and recharges it.
#
# Panels are ordered by their distance from Center (P1 11, P2 17, P3 23, P4 29), and every trip
# between two panels goes through Center, so "closest" is the same order from any node.
#
# In a marking where several robots can act, the team takes one action at a time (time does
# not pass in between): the first rule below that matches an available action decides, and the
# next marking asks again. Rule order therefore only says who acts first.
kind: policy-rules
name: handcrafted
fallback: error           # every decision state the team can reach is covered (tests/test_rules.py)
rules:
  # the charger recharges an inspector waiting at its node (also straight from idling)
  - prefer: ["Recharge_*", "RechargeIdle_*"]
  # a Low inspector calls the charger (it never inspects or travels Low)
  - prefer: ["CallCharger_*"]
  # a High inspector inspects the panel it stands at when the panel is still required
  - prefer: ["Inspect_*_High"]
  # ...otherwise it leaves the panel (to Center, the only way on)
  - prefer: ["InspectorGo_P*_Center_High"]

  # a High inspector at Center: the closest required panel nobody is heading to or standing at
  - when: "r.Required_P1 and sum(InspectorNav_Center_P1_*) + P1_InspectorHigh == 0"
    prefer: ["InspectorGo_Center_P1_High"]
  - when: "r.Required_P2 and sum(InspectorNav_Center_P2_*) + P2_InspectorHigh == 0"
    prefer: ["InspectorGo_Center_P2_High"]
  - when: "r.Required_P3 and sum(InspectorNav_Center_P3_*) + P3_InspectorHigh == 0"
    prefer: ["InspectorGo_Center_P3_High"]
  - when: "r.Required_P4 and sum(InspectorNav_Center_P4_*) + P4_InspectorHigh == 0"
    prefer: ["InspectorGo_Center_P4_High"]
  # ...every required panel is taken by the other inspector: the closest required one
  - {when: "r.Required_P1", prefer: ["InspectorGo_Center_P1_High"]}
  - {when: "r.Required_P2", prefer: ["InspectorGo_Center_P2_High"]}
  - {when: "r.Required_P3", prefer: ["InspectorGo_Center_P3_High"]}
  - {when: "r.Required_P4", prefer: ["InspectorGo_Center_P4_High"]}
  # ...no panel is left this round (the last ones are being inspected): the model has no
  # waiting at Center, so the inspector moves on anyway, to the closest panel
  - prefer: ["InspectorGo_Center_P1_High"]

  # the charger at Center goes to the closest waiting inspector
  - when: "WaitingCharge_P1_Low"
    prefer: ["ChargerGo_Center_P1"]
  - when: "WaitingCharge_P2_Low"
    prefer: ["ChargerGo_Center_P2"]
  - when: "WaitingCharge_P3_Low"
    prefer: ["ChargerGo_Center_P3"]
  - when: "WaitingCharge_P4_Low"
    prefer: ["ChargerGo_Center_P4"]
  # the charger at a panel, with an inspector waiting elsewhere, returns to Center
  - when: "sum(WaitingCharge_*) >= 1"
    prefer: ["ChargerGo_P*_Center"]
  # nobody waits: the charger stays where it is (idles, and decides again later or when called)
  - prefer: ["ChargerRest_*"]
