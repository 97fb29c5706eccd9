# A doorway (issue 26): a wall across a 10 m x 8 m room leaves a door 2 m wide between its
# surfaces; a hospital bed (2.1 m x 1.0 m, margin 0.9 m) standing across its path turns its long
# axis into the motion (drag heading, Eq 11-12) and crosses through the door to the other side. The
# walls' margin (0.8 m) is just above a bed's reach beyond its control points (0.78 m).
dt: 0.05
max_steps: 1000
law: yield-hdsm
agents:
  - name: bed
    shape: rectangle
    length: 2.1
    width: 1.0
    margin: 0.9
    start: [-1.5, -2.5, 0.0]
    goal: [1.5, 2.0, 1.5707963267948966]
walls:
  - points: [[-5.1, -4.1], [5.1, -4.1], [5.1, 4.1], [-5.1, 4.1], [-5.1, -4.1]]
    thickness: 0.2
    margin: 0.8
  - points: [[-5.1, 0.0], [-1.1, 0.0]]
    thickness: 0.2
    margin: 0.8
  - points: [[1.1, 0.0], [5.1, 0.0]]
    thickness: 0.2
    margin: 0.8
