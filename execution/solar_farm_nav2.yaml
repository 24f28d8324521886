# yaml-language-server: $schema=../schemas/execution.schema.json
# The solar farm on real robots with Nav2: the inspectors and the charger navigate with
# nav2_msgs/action/NavigateToPose to the map's node coordinates (maps/solar_farm.yaml: x, y).
# Inspecting and recharging run the robots' own actions; replace the types and goals with
# yours. Needs the ROS package nav2_msgs (ros-jazzy-nav2-msgs) on the machine that runs
# `gspnr execute`; `gspnr validate` checks this file without it. The executor stamps each pose
# (header.stamp: ROS time when sent) and faces it from the <from> node to the <to> node (yaw);
# give `stamp` or `orientation` in a goal to override. Nav2's error_code / error_msg of a failed
# goal go into the run log and `gspnr report`. Tested against tests/support/nav2_fleet.py.
kind: execution
name: solar_farm_nav2
robots:
  - {id: inspector_1, namespace: /inspector_1, class: inspector, place: Center_InspectorHigh}
  - {id: inspector_2, namespace: /inspector_2, class: inspector, place: Center_InspectorHigh}
  - {id: charger, namespace: /charger, class: charger, place: Center_Charger}
activities:
  - place: "InspectorNav_<from>_<to>_<battery>"
    server: navigate_to_pose
    type: nav2_msgs/action/NavigateToPose
    goal: {pose: {header: {frame_id: map}, pose: {position: {x: "<to.x>", y: "<to.y>"}}}}
    timeout: 300
    retries: 1
    feedback: true          # log Nav2's feedback (distance_remaining, ...), one per goal per second
  - place: "ChargerNav_<from>_<to>"
    server: navigate_to_pose
    type: nav2_msgs/action/NavigateToPose
    goal: {pose: {header: {frame_id: map}, pose: {position: {x: "<to.x>", y: "<to.y>"}}}}
    timeout: 300
    retries: 1
    feedback: true          # log Nav2's feedback (distance_remaining, ...), one per goal per second
  - place: "Inspecting_<node>_<battery>"
    server: inspect_panel
    type: test_msgs/action/Fibonacci          # your inspection action
    goal: {order: "<mean>"}
    timeout: 900
  - place: "Recharging_<node>_InspectorLow"
    server: dock
    type: test_msgs/action/Fibonacci          # your docking action
    goal: {order: "<mean>"}
  - place: "Recharging_<node>_Charger"
    server: charge
    type: test_msgs/action/Fibonacci          # your charging action
    goal: {order: "<mean>"}
timers: ["ChargerIdle_*"]
