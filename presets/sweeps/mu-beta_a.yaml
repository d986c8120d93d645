# The worked example of docs/sweeps.md: P-DHP on single-obstacle, mu x beta_a, 8 x 8 cells,
# 20 seeds each (1280 trainings, about a minute on two cores).
#   pdhp-lab sweep mu-beta_a --out runs/mu-beta_a
name: mu-beta_a
description: "P-DHP on single-obstacle: barrier weight mu against the sub-actor rate beta_a"
base: single-obstacle
methods: [pdhp]
seeds: 20
axes:
  - name: mu
    logspace: {start: 0.01, stop: 100, num: 8}
  - name: beta_a
    logspace: {start: 0.01, stop: 1.0, num: 8}
cells: grid
