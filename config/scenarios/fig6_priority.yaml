# Fig 6b (Sec VII-B): as fig6_equal.yaml, but the person has priority 1e3 and the others 1e-3,
# so the bed keeps further from the person. Run with drag-hdsm (`furniture-eval --experiments`).
dt: 0.05
max_steps: 400
law: drag-hdsm
agents:
  - name: bed
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    priority: 1.0e-3
    start: [-5.0, 0.0, 0.0]
    goal: [5.0, 0.0, 0.0]
  - name: chair
    shape: rectangle
    length: 0.6
    width: 0.6
    margin: 0.9
    priority: 1.0e-3
    start: [0.0, -1.6, 0.0]
    controlled: false
  - name: person
    shape: circle
    radius: 0.3
    margin: 0.9
    priority: 1.0e+3
    start: [0.0, 1.6, 0.0]
    controlled: false
