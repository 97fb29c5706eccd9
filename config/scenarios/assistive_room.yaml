# The assistive living room of Fig 1: a bed, two tables and three chairs rearrange while a person
# walks through the room on a scripted path (uncontrolled, priority 1e3 against the furniture's 1,
# as in Sec III). The furniture must keep out of the person's way: the person is never inside any
# agent's margin. Room about 10 m x 7 m, map frame, metres and radians; the person leaves by the
# door on the right after 16 s.
dt: 0.05
max_steps: 1200
law: yield-hdsm
agents:
  - {name: bed, shape: rectangle, length: 2.0, width: 1.0, margin: 0.9, start: [-3.5, 2.0, 0.0], goal: [3.0, -1.8, 1.5708]}
  - {name: table1, shape: rectangle, length: 1.2, width: 0.8, margin: 0.6, start: [1.5, 2.2, 0.0], goal: [-3.0, -2.0, 0.0]}
  - {name: table2, shape: rectangle, length: 1.2, width: 0.8, margin: 0.6, start: [3.8, 2.0, 1.5708], goal: [-1.0, 2.4, 0.0]}
  - {name: chair1, shape: rectangle, length: 0.5, width: 0.5, margin: 0.5, start: [-1.0, -2.5, 0.0], goal: [-4.0, 0.2, 0.0]}
  - {name: chair2, shape: rectangle, length: 0.5, width: 0.5, margin: 0.5, start: [0.5, -2.5, 0.0], goal: [1.6, 2.6, 0.0]}
  - {name: chair3, shape: rectangle, length: 0.5, width: 0.5, margin: 0.5, start: [2.0, -2.6, 0.0], goal: [4.3, 2.4, 1.5708]}
  - name: person
    shape: circle
    radius: 0.3
    margin: 0.6
    priority: 1000.0
    controlled: false
    start: [-5.0, -0.4, 0.0]
    path: [[-5.0, -0.4, 0.0], [-1.0, 0.2, 6.0], [2.5, 0.0, 11.0], [6.5, 0.5, 16.0]]
