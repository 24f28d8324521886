# yaml-language-server: $schema=../schemas/execution.schema.json
# Executes models/large/cleaning_grid.yaml: 20 cleaning robots on a 4 x 4 grid of rooms, a net too
# large to enumerate, so the policy is a planner file, a rules file, random or first, decided on
# the net marking by marking (docs/execution.md). test_msgs/action/Fibonacci stands in for the
# robots' actions (`order` = the mean duration).
kind: execution
name: cleaning_grid
robots:
  - {id: cleaner_1, namespace: /cleaner_1, place: R0_0}
  - {id: cleaner_2, namespace: /cleaner_2, place: R0_0}
  - {id: cleaner_3, namespace: /cleaner_3, place: R0_0}
  - {id: cleaner_4, namespace: /cleaner_4, place: R0_0}
  - {id: cleaner_5, namespace: /cleaner_5, place: R0_0}
  - {id: cleaner_6, namespace: /cleaner_6, place: R0_0}
  - {id: cleaner_7, namespace: /cleaner_7, place: R0_0}
  - {id: cleaner_8, namespace: /cleaner_8, place: R0_0}
  - {id: cleaner_9, namespace: /cleaner_9, place: R0_0}
  - {id: cleaner_10, namespace: /cleaner_10, place: R0_0}
  - {id: cleaner_11, namespace: /cleaner_11, place: R0_0}
  - {id: cleaner_12, namespace: /cleaner_12, place: R0_0}
  - {id: cleaner_13, namespace: /cleaner_13, place: R0_0}
  - {id: cleaner_14, namespace: /cleaner_14, place: R0_0}
  - {id: cleaner_15, namespace: /cleaner_15, place: R0_0}
  - {id: cleaner_16, namespace: /cleaner_16, place: R0_0}
  - {id: cleaner_17, namespace: /cleaner_17, place: R0_0}
  - {id: cleaner_18, namespace: /cleaner_18, place: R0_0}
  - {id: cleaner_19, namespace: /cleaner_19, place: R0_0}
  - {id: cleaner_20, namespace: /cleaner_20, place: R0_0}
activities:
  - {place: "Navigating<from>-<to>", server: navigate, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"},
     timeout: 200, retries: 1}
  - {place: "Vacuuming_<node>", server: vacuum, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"}}
  - {place: "Mopping_<node>", server: mop, type: test_msgs/action/Fibonacci, goal: {order: "<mean>"}}
timers: ["Resting_*"]               # resting is waiting on the clock: no goal
