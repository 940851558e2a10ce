name: unseen_light
description: Payload 0.5x, model error -20% (not in the DDPG training set; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 0.5, friction: 2.0, disturbance_amplitude: 10.0}
model_error: -0.2
