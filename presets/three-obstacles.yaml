# Fig. 9-like comparison scene: three obstacle sizes on a gently curving path
# of about 72 m (the paper does not give the exact path; see docs/scenario.md).
name: three-obstacles
description: "Fig. 9 / Table II: ~72 m curved path, r = 1.3 m, r_o = 0.7 / 1.0 / 1.3 m"
dh: 0.05
v_r: 1.0
robot: {radius: 1.3, x: 0.0, y: -1.0, theta: 0.0, v: 0.0, omega: 0.0}
path:
  type: spline
  waypoints: [[0.0, 0.0], [12.0, 2.0], [24.0, 0.0], [36.0, -2.0], [48.0, 0.0], [60.0, 2.0], [71.0, 0.5]]
obstacles:
  - {x: 16.0, y: 1.6, radius: 0.7}
  - {x: 36.0, y: -2.0, radius: 1.0}
  - {x: 54.0, y: 1.3, radius: 1.3}
