# How far from the path may the obstacle of single-obstacle sit, and how big may it be?
#   pdhp-lab sweep obstacle-offset --out runs/obstacle-offset
name: obstacle-offset
description: "P-DHP on single-obstacle: the obstacle's lateral offset against its radius"
base: single-obstacle
methods: [pdhp]
seeds: 10
axes:
  - name: obstacles[0].offset
    linspace: {start: -2.0, stop: 2.0, num: 9}
  - name: obstacles[0].radius
    values: [0.5, 1.0, 1.5]
