name: unseen_out_of_range_uncertain
description: Out of the training range - payload 1.9x, friction 5 and disturbance 25 N m (2.5x), model error -30 % (trained +-20 %), two-term multi-sines with offsets; torque limit 400 N m on both joints, stated here (never trained on; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.1, -0.2], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.1, sines: [{amplitude: 0.6, frequency: 1.3, phase: 0.0}, {amplitude: 0.3, frequency: 2.7, phase: 0.0}]}
  - {offset: -0.2, sines: [{amplitude: 0.8, frequency: 0.7, phase: 0.0}, {amplitude: 0.2, frequency: 3.1, phase: 0.0}]}
plant: {payload_scale: 1.9, friction: 5.0, disturbance_amplitude: 25.0, torque_limit: 400.0}
model_error: -0.3
