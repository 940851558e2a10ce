name: unseen_initial_error
description: Initial position error (0.2, -0.15) rad (not in the DDPG training set; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.2, -0.15], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0}
model_error: 0.0
