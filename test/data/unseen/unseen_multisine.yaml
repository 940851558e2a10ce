name: unseen_multisine
description: Two-term multi-sines on both joints, from rest at 0 (not in the DDPG training set; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 0.6, frequency: 1.3, phase: 0.0}, {amplitude: 0.3, frequency: 2.7, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 0.8, frequency: 0.7, phase: 0.0}, {amplitude: 0.2, frequency: 3.1, phase: 0.0}]}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0}
model_error: 0.0
