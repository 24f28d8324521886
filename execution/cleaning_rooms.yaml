# yaml-language-server: $schema=../schemas/execution.schema.json
# Executes models/cleaning_rooms.yaml: two cleaning robots; travel, vacuum and mop are actions
# of each robot's own servers (test_msgs/action/Fibonacci stands in; `order` = the mean).
kind: execution
name: cleaning_rooms
robots:
  - {id: cleaner_1, namespace: /cleaner_1, place: L1}
  - {id: cleaner_2, namespace: /cleaner_2, place: L1}
activities:
  - {place: "Navigating<from>-<to>", server: navigate, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"},
     timeout: 200, retries: 1}
  - {place: "Vacuuming_<node>", server: vacuum, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"}}
  - {place: "Mopping_<node>", server: mop, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"}}
timers: ["Resting_*"]               # resting is waiting on the clock: no goal
