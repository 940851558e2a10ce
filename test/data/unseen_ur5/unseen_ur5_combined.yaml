name: unseen_ur5_combined
description: "ur5 held out: rated payload, friction and disturbance 2x, nominal -20 %, two sines per joint (rigid-body torque of the reference at most 0.71 of the effort limit)"
robot: {name: ur5}
duration: 10.0
dt: 0.001
initial_state: {position: [0, -1.1892, 1.0043, -0.2659, 1.7493, 1.5913], velocity: [0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 1.75, frequency: 0.5, phase: 0}, {amplitude: 0.5, frequency: 1.15, phase: 1}]}
  - {offset: -1.5708, sines: [{amplitude: 0.98, frequency: 0.6, phase: 0.4}, {amplitude: 0.28, frequency: 1.38, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.4, frequency: 0.7, phase: 0.8}, {amplitude: 0.4, frequency: 1.61, phase: 1}]}
  - {offset: -1.5708, sines: [{amplitude: 1.4, frequency: 0.8, phase: 1.2}, {amplitude: 0.4, frequency: 1.84, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.75, frequency: 0.64, phase: 1.6}, {amplitude: 0.5, frequency: 1.472, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.75, frequency: 0.64, phase: 2}, {amplitude: 0.5, frequency: 1.472, phase: 1}]}
plant:
  payload_mass: 5.0
  payload_com: [0, 0.0823, 0]
  payload_inertia: [0.008333, 0.008333, 0.008333]
  viscous: [1.5, 1.5, 1.5, 0.28, 0.28, 0.28]
  friction: [3, 3, 3, 0.56, 0.56, 0.56]
  disturbance_amplitude: [6, 6, 6, 1.12, 1.12, 1.12]
model_error: -0.2
