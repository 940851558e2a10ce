name: unseen_ur5_fast_near_limits
description: "ur5 held out: amplitudes to 85 % of each range, peak speeds to 85 % of the velocity limits (rigid-body torque of the reference at most 0.68 of the effort limit)"
robot: {name: ur5}
duration: 10.0
dt: 0.001
initial_state: {position: [0, -1.5708, 0, -1.5708, 0, 0], velocity: [0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 3.095, frequency: 0.865, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 3.095, frequency: 0.865, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.67, frequency: 1.002, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 3.095, frequency: 0.878, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 3.095, frequency: 0.878, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 3.095, frequency: 0.878, phase: 0}]}
plant:
  payload_mass: 2.5
  payload_com: [0, 0.0823, 0]
  payload_inertia: [0.004167, 0.004167, 0.004167]
  viscous: [0.75, 0.75, 0.75, 0.14, 0.14, 0.14]
  friction: [1.5, 1.5, 1.5, 0.28, 0.28, 0.28]
  disturbance_amplitude: [3, 3, 3, 0.56, 0.56, 0.56]
model_error: 0.0
