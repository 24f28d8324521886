# yaml-language-server: $schema=../schemas/execution.schema.json
# Executes the solar-farm mission (models/solar_farm.yaml): two inspectors and a mobile charger.
# Recharging is cooperative: FinishedRecharge_<node> fires when both the inspector's and the
# charger's recharge goals have succeeded. The charger's idling is a timer (no goal).
# test_msgs/action/Fibonacci stands in for the real actions (`order` = the mean duration, read
# by `gspnr mock-robots`); see the README for the Nav2 variant.
kind: execution
name: solar_farm
robots:
  - {id: inspector_1, namespace: /inspector_1, class: inspector, place: Center_InspectorHigh}
  - {id: inspector_2, namespace: /inspector_2, class: inspector, place: Center_InspectorHigh}
  - {id: charger, namespace: /charger, class: charger, place: Center_Charger}
activities:
  - place: "InspectorNav_<from>_<to>_<battery>"
    server: navigate
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
    timeout: 300
    retries: 1
  - place: "Inspecting_<node>_<battery>"
    server: inspect
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
    timeout: 900
  - place: "ChargerNav_<from>_<to>"
    server: navigate
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
    timeout: 300
    retries: 1
  - place: "Recharging_<node>_InspectorLow"
    server: dock
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
  - place: "Recharging_<node>_Charger"
    server: charge
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
timers: ["ChargerIdle_*"]
