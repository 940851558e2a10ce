name: unseen_panda_combined
description: "panda held out: rated payload, friction and disturbance 2x, nominal -20 %, two sines per joint (rigid-body torque of the reference at most 0.74 of the effort limit)"
robot: {name: panda}
duration: 10.0
dt: 0.001
initial_state: {position: [0, 0.2422, 0.7529, -1.0398, 1.1828, 2.6558, 1.1066], velocity: [0, 0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 1.217, frequency: 0.5, phase: 0}, {amplitude: 0.348, frequency: 1.15, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 0.741, frequency: 0.6, phase: 0.333}, {amplitude: 0.212, frequency: 1.38, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.217, frequency: 0.625, phase: 0.667}, {amplitude: 0.348, frequency: 1.438, phase: 1}]}
  - {offset: -1.5708, sines: [{amplitude: 0.631, frequency: 0.8, phase: 1}, {amplitude: 0.18, frequency: 1.84, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.217, frequency: 0.75, phase: 1.333}, {amplitude: 0.348, frequency: 1.725, phase: 1}]}
  - {offset: 1.8675, sines: [{amplitude: 0.792, frequency: 1, phase: 1.667}, {amplitude: 0.226, frequency: 2.3, phase: 1}]}
  - {offset: 0, sines: [{amplitude: 1.217, frequency: 0.75, phase: 2}, {amplitude: 0.348, frequency: 1.725, phase: 1}]}
plant:
  payload_mass: 3.0
  payload_com: [0, 0, 0.2104]
  payload_inertia: [0.005, 0.005, 0.005]
  viscous: [0.87, 0.87, 0.87, 0.87, 0.12, 0.12, 0.12]
  friction: [1.74, 1.74, 1.74, 1.74, 0.24, 0.24, 0.24]
  disturbance_amplitude: [3.48, 3.48, 3.48, 3.48, 0.48, 0.48, 0.48]
model_error: -0.2
