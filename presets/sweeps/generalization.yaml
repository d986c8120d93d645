# A policy trained once on single-obstacle (20 seeds), deployed on 13 x 6 edited scenes: how it
# generalizes as its obstacle moves across the path and grows (docs/sweeps.md, "Deployed policies").
#   pdhp-lab sweep generalization --out runs/generalization
name: generalization
description: "A policy trained on single-obstacle, deployed as its obstacle moves and grows (no retraining)"
base: single-obstacle
methods: [pdhp]
seeds: 20
deploy: true
axes:
  - name: obstacles[0].offset
    linspace: {start: -3.0, stop: 3.0, num: 13}
  - name: obstacles[0].radius
    values: [0.5, 0.75, 1.0, 1.5, 2.0, 2.5]
