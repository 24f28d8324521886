# yaml-language-server: $schema=../schemas/execution.schema.json
# Executes the Figure-1 net (models/navigation.yaml: two robots, three locations) on ROS 2.
# Each navigation place runs a goal on the robot's own action server. These configs use
# test_msgs/action/Fibonacci, which ships as a wheel, so they run on any machine against
# `gspnr mock-robots` (the mocks read `order` as the activity's mean duration, <mean>).
# On real robots, use nav2_msgs/action/NavigateToPose (see the README).
kind: execution
name: navigation
robots:
  - {id: robot_1, namespace: /robot_1, place: L1}
  - {id: robot_2, namespace: /robot_2, place: L1}
activities:
  - place: "Navigating<from>-<to>"      # every NavigatingA-B place of the navigation template
    server: navigate                     # -> /robot_1/navigate, /robot_2/navigate
    type: test_msgs/action/Fibonacci
    goal: {order: "<mean>"}
    timeout: 200                         # model time units; a goal running longer is cancelled
    retries: 1
