# Fig. 5 of the paper: straight path, one obstacle in the centre of the road.
name: single-obstacle
description: "Fig. 5: straight 50 m path, r = 1 m, one obstacle r_o = 1 m on the path"
dh: 0.05
v_r: 1.0
robot: {radius: 1.0, x: 0.0, y: -1.0, theta: 0.0, v: 0.0, omega: 0.0}
path: {type: line, start: [0.0, 0.0], heading_deg: 0.0, length_m: 50.0}
obstacles:
  - {x: 25.0, y: 0.0, radius: 1.0}
