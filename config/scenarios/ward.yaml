# Hospital ward of Fig 8: ten 2 m x 1 m beds in two rows of bays (heads to the walls at y = +-4 m)
# rotate three bays along the ring (top row to the right, down, bottom row to the left, up).
# Each bed is an independent agent; margins 0.9 m as in Sec VII-D. Converges in ~20 s with safe-hdsm.
dt: 0.05
max_steps: 1000
law: safe-hdsm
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
