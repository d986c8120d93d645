name: circle
description: "Three-quarter circle of radius 15 m (71 m) with two obstacles on it"
dh: 0.05
v_r: 1.0
robot: {radius: 1.0, x: 0.0, y: -1.0, theta: 0.0, v: 0.0, omega: 0.0}
path: {type: arc, start: [0.0, 0.0], heading_deg: 0.0, radius: 15.0, angle_deg: 270.0}
obstacles:
  - {x: 15.0, y: 15.0, radius: 1.0}
  - {x: 0.0, y: 30.0, radius: 1.0}
