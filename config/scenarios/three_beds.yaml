# Three hospital beds (2 m x 1 m, margin 0.9 m) swapping sides of a 7 m x 5 m room: two pass each
# other head-on, the third crosses their path. Small enough for the ROS tests (about 10 s of
# simulated time); the default of scripts/run_scenario.sh until config/scenarios/ward.yaml exists.
dt: 0.05
max_steps: 600
law: safe-hdsm
agents:
  - name: bed1
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    start: [0.0, 0.0, 0.0]
    goal: [6.0, 0.5, 0.0]
  - name: bed2
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    start: [6.0, 2.5, 3.141592653589793]
    goal: [0.0, 2.0, 3.141592653589793]
  - name: bed3
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    priority: 2.0
    start: [3.0, -3.0, 1.5707963267948966]
    goal: [3.0, 5.0, 1.5707963267948966]
