# yaml-language-server: $schema=../schemas/map.schema.json
# A small industrial site for models/inspection_team.yaml (explained in docs/missions.md):
# a charging dock at Base, two radio masts to photograph from the air, and a tank yard where
# the ground robot takes gas readings. Durations are mean travel times (time units).
kind: map
name: inspection_site
nodes:
  - {name: Base, x: 0, y: 0, tags: [dock]}
  - {name: MastA, x: -2, y: 3, tags: [mast]}
  - {name: MastB, x: 2, y: 3, tags: [mast]}
  - {name: Tanks, x: 3, y: 0, tags: [yard]}
edges:
  - {from: Base, to: MastA, duration: 10, two_way: true}
  - {from: Base, to: MastB, duration: 10, two_way: true}
  - {from: MastA, to: MastB, duration: 8, two_way: true}
  - {from: Base, to: Tanks, duration: 15, two_way: true}
