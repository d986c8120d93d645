# Phase 1 alone: path following without obstacles.
name: no-obstacle
description: "Phase-1 path following: straight 50 m path, no obstacles"
dh: 0.05
v_r: 1.0
robot: {radius: 1.0, x: 0.0, y: -1.0, theta: 0.0, v: 0.0, omega: 0.0}
path: {type: line, start: [0.0, 0.0], heading_deg: 0.0, length_m: 50.0}
obstacles: []
