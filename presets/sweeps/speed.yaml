# P-DHP and the two MPCs on three-obstacles as the leader speeds up (one axis: lines with bands).
#   pdhp-lab sweep speed --out runs/speed
name: speed
description: "three-obstacles: P-DHP (10 seeds) and MPC-lc / MPC-dc against the leader speed v_r"
base: three-obstacles
methods: [pdhp, mpc-lc, mpc-dc]
seeds: 10
axes:
  - name: v_r
    values: [0.8, 1.0, 1.3, 1.6, 2.0]
