# Fig 6a (Sec VII-B): a bed (blue) passes between a chair (red) and a person (yellow), both static;
# every agent has priority 1. Run with drag-hdsm (`furniture-eval --experiments`).
dt: 0.05
max_steps: 400
law: drag-hdsm
agents:
  - name: bed
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    priority: 1.0
    start: [-5.0, 0.0, 0.0]
    goal: [5.0, 0.0, 0.0]
  - name: chair
    shape: rectangle
    length: 0.6
    width: 0.6
    margin: 0.9
    priority: 1.0
    start: [0.0, -1.6, 0.0]
    controlled: false
  - name: person
    shape: circle
    radius: 0.3
    margin: 0.9
    priority: 1.0
    start: [0.0, 1.6, 0.0]
    controlled: false
