name: unseen_combined
description: Phased multi-sines with offsets (initial error 0.63, -0.12 rad), payload 1.3x, friction 3, disturbance 15, model error +10% (not in the DDPG training set; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.2, sines: [{amplitude: 0.6, frequency: 1.3, phase: 0.3}, {amplitude: 0.3, frequency: 2.7, phase: 1.0}]}
  - {offset: -0.3, sines: [{amplitude: 0.8, frequency: 0.7, phase: 0.0}, {amplitude: 0.2, frequency: 3.1, phase: 2.0}]}
plant: {payload_scale: 1.3, friction: 3.0, disturbance_amplitude: 15.0}
model_error: 0.1
