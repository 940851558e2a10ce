name: unseen_uncertain
description: Friction and disturbance 2x, model error -20%, payload 1.2x (not in the DDPG training set; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 1.2, friction: 4.0, disturbance_amplitude: 20.0}
model_error: -0.2
