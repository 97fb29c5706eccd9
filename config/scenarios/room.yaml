# A room 10 m x 6 m inside its walls (issue 26), closed by one polyline of four walls (0.2 m thick,
# margin 0.9 m): two hospital beds (2.1 m x 1.0 m, margin 0.9 m) swap ends, passing each other in
# the middle and parking 0.95 m from the end walls.
dt: 0.05
max_steps: 1000
law: yield-hdsm
agents:
  - name: bed1
    shape: rectangle
    length: 2.1
    width: 1.0
    margin: 0.9
    start: [-3.0, 0.5, 0.0]
    goal: [3.0, 0.5, 0.0]
  - name: bed2
    shape: rectangle
    length: 2.1
    width: 1.0
    margin: 0.9
    start: [3.0, -0.5, 3.141592653589793]
    goal: [-3.0, -0.5, 3.141592653589793]
walls:
  - points: [[-5.1, -3.1], [5.1, -3.1], [5.1, 3.1], [-5.1, 3.1], [-5.1, -3.1]]
    thickness: 0.2
    margin: 0.9
