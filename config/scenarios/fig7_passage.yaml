# Fig 7 (Sec VII-C): a bed (blue), its long axis across the direction of travel, crosses to the right
# between a table (red) and a person (yellow). Both are passive: controlled, with their start as goal,
# they hold their place and yield only when disturbed. Compare hdsm with drag-hdsm
# (`furniture-eval --experiments` reports how far each passive agent was pushed).
dt: 0.05
max_steps: 600
law: drag-hdsm
agents:
  - name: bed
    shape: rectangle
    length: 2.0
    width: 1.0
    margin: 0.9
    start: [-5.0, 0.0, 1.5707963267948966]
    goal: [5.0, 0.0, 1.5707963267948966]
  - name: table
    shape: rectangle
    length: 1.2
    width: 0.6
    margin: 0.6
    start: [0.0, -1.6, 0.0]
  - name: person
    shape: circle
    radius: 0.3
    margin: 0.6
    start: [0.0, 1.5, 0.0]
