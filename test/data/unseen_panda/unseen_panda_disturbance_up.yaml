name: unseen_panda_disturbance_up
description: "panda held out: disturbance 3x (6 % of the effort limits) (rigid-body torque of the reference at most 0.61 of the effort limit)"
robot: {name: panda}
duration: 10.0
dt: 0.001
initial_state: {position: [0, 0, 0, -1.5708, 0, 1.8675, 0], velocity: [0, 0, 0, 0, 0, 0, 0]}
reference:    # per joint, in URDF order
  - {offset: 0, sines: [{amplitude: 1.738, frequency: 0.5, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 1.058, frequency: 0.6, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 1.738, frequency: 0.625, phase: 0}]}
  - {offset: -1.5708, sines: [{amplitude: 0.901, frequency: 0.8, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 1.738, frequency: 0.75, phase: 0}]}
  - {offset: 1.8675, sines: [{amplitude: 1.131, frequency: 1, phase: 0}]}
  - {offset: 0, sines: [{amplitude: 1.738, frequency: 0.75, phase: 0}]}
plant:
  payload_mass: 1.0
  payload_com: [0, 0, 0.2104]
  payload_inertia: [0.001667, 0.001667, 0.001667]
  viscous: [0.435, 0.435, 0.435, 0.435, 0.06, 0.06, 0.06]
  friction: [0.87, 0.87, 0.87, 0.87, 0.12, 0.12, 0.12]
  disturbance_amplitude: [5.22, 5.22, 5.22, 5.22, 0.72, 0.72, 0.72]
model_error: 0.0
