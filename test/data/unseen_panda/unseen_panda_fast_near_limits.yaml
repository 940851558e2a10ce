name: unseen_panda_fast_near_limits
description: "panda held out: amplitudes to 85 % of each range, speeds lowered (5 % steps) until the reference torque is at most 0.9 of the limits (rigid-body torque of the reference at most 0.89 of the effort limit)"
robot: {name: panda}
duration: 10.0
dt: 0.001
initial_state: {position: [0, 0, 0, -1.5708, 0, 1.8675, 0], velocity: [0, 0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 2.463, frequency: 0.676, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 1.498, frequency: 1.113, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.463, frequency: 0.676, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 1.276, frequency: 1.306, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.463, frequency: 0.812, phase: 0}]}
  - {offset: 1.8675, sines: [{amplitude: 1.602, frequency: 1.248, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.463, frequency: 0.812, phase: 0}]}
plant:
  payload_mass: 1.5
  payload_com: [0, 0, 0.2104]
  payload_inertia: [0.0025, 0.0025, 0.0025]
  viscous: [0.435, 0.435, 0.435, 0.435, 0.06, 0.06, 0.06]
  friction: [0.87, 0.87, 0.87, 0.87, 0.12, 0.12, 0.12]
  disturbance_amplitude: [1.74, 1.74, 1.74, 1.74, 0.24, 0.24, 0.24]
model_error: 0.0
