# A corridor 4 m wide between its walls' surfaces (issue 26): two hospital beds (2.1 m x 1.0 m,
# margin 0.9 m) meet head-on and swap ends. The walls (0.2 m thick, margin 0.9 m: more than a bed's
# reach beyond its control points, 0.78 m) leave a 2.2 m band for the beds' control points, and two
# beds side by side need 1.4 m between their axes: just room to pass. Their courses are 0.5 m apart.
dt: 0.05
max_steps: 1000
law: yield-hdsm
agents:
  - name: bed1
    shape: rectangle
    length: 2.1
    width: 1.0
    margin: 0.9
    start: [-5.0, 0.25, 0.0]
    goal: [5.0, 0.25, 0.0]
  - name: bed2
    shape: rectangle
    length: 2.1
    width: 1.0
    margin: 0.9
    start: [5.0, -0.25, 3.141592653589793]
    goal: [-5.0, -0.25, 3.141592653589793]
walls:
  - points: [[-9.0, 2.1], [9.0, 2.1]]
    thickness: 0.2
    margin: 0.9
  - points: [[-9.0, -2.1], [9.0, -2.1]]
    thickness: 0.2
    margin: 0.9
