# The hospital ward of Fig 8 as a room (issue 26): ward.yaml's ten 2 m x 1 m beds rotating three bays
# along the ring, inside walls 13 m x 10.1 m (0.2 m thick, margin 0.9 m: the beds' goals keep it) with a
# 2.4 m door in the right wall, where a nurse (priority 1000, scripted) comes in at t = 3 s, waits in the
# doorway until t = 15 s, and leaves. The paper's scenes have no walls ("No walls constrain the area").
# yield-hdsm converges in ~19 s (374 steps), no overlap, min clearance 0.39 m, to the walls 0.22 m;
# safe-hdsm stalls (its printed emergency stop is final against a wall: docs/interpretation.md #41).
dt: 0.05
max_steps: 1500
law: yield-hdsm
agents:
- name: bed1
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [-4.4, 3.0, 1.5708]
  goal: [2.2, 3.0, 1.5708]
- name: bed2
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [-2.2, 3.0, 1.5708]
  goal: [4.4, 3.0, 1.5708]
- name: bed3
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [0.0, 3.0, 1.5708]
  goal: [4.4, -3.0, 1.5708]
- name: bed4
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [2.2, 3.0, 1.5708]
  goal: [2.2, -3.0, 1.5708]
- name: bed5
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [4.4, 3.0, 1.5708]
  goal: [0.0, -3.0, 1.5708]
- name: bed6
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [4.4, -3.0, 1.5708]
  goal: [-2.2, -3.0, 1.5708]
- name: bed7
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [2.2, -3.0, 1.5708]
  goal: [-4.4, -3.0, 1.5708]
- name: bed8
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [0.0, -3.0, 1.5708]
  goal: [-4.4, 3.0, 1.5708]
- name: bed9
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [-2.2, -3.0, 1.5708]
  goal: [-2.2, 3.0, 1.5708]
- name: bed10
  shape: rectangle
  length: 2.0
  width: 1.0
  margin: 0.9
  start: [-4.4, -3.0, 1.5708]
  goal: [0.0, 3.0, 1.5708]
- name: nurse
  shape: circle
  radius: 0.3
  margin: 0.6
  priority: 1000.0
  controlled: false
  start: [9.0, 0.0, 3.14159]
  path:
  - [9.0, 0.0, 0.0]
  - [6.0, 0.0, 3.0]
  - [6.0, 0.0, 15.0]
  - [9.0, 0.0, 18.0]
walls:
- points:
  - [6.5, 1.2]
  - [6.5, 5.05]
  - [-6.5, 5.05]
  - [-6.5, -5.05]
  - [6.5, -5.05]
  - [6.5, -1.2]
  thickness: 0.2
  margin: 0.9
