name: unseen_ur5_payload_rated
description: "ur5 held out: rated payload 5 kg at the tool point (rigid-body torque of the reference at most 0.68 of the effort limit)"
robot: {name: ur5}
duration: 10.0
dt: 0.001
initial_state: {position: [0, -1.5708, 0, -1.5708, 0, 0], velocity: [0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 2.5, frequency: 0.5, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 1.4, frequency: 0.6, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2, frequency: 0.7, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 2, frequency: 0.8, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.5, frequency: 0.64, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 2.5, frequency: 0.64, phase: 0}]}
plant:
  payload_mass: 5.0
  payload_com: [0, 0.0823, 0]
  payload_inertia: [0.008333, 0.008333, 0.008333]
  viscous: [0.75, 0.75, 0.75, 0.14, 0.14, 0.14]
  friction: [1.5, 1.5, 1.5, 0.28, 0.28, 0.28]
  disturbance_amplitude: [3, 3, 3, 0.56, 0.56, 0.56]
model_error: 0.0
