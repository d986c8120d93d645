name: s-curve
description: "Sine path (60 m, amplitude 3 m) with two obstacles on the curve"
dh: 0.05
v_r: 1.0
robot: {radius: 1.0, x: 0.0, y: -1.0, theta: 0.0, v: 0.0, omega: 0.0}
path: {type: sine, start: [0.0, 0.0], heading_deg: 0.0, length_m: 60.0, amplitude: 3.0, wavelength: 40.0}
obstacles:
  - {x: 20.0, y: 0.0, radius: 1.0}
  - {x: 40.0, y: 0.0, radius: 0.8}
