name: unseen_out_of_range_heavy
description: Out of the training range - payload 2.0x (trained 0.5-1.5), friction 5 and disturbance 25 N m (2.5x; trained up to 4 and 20), model error +30 % (trained +-20 %); torque limit 400 N m on both joints, stated here (never trained on; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 2.0, friction: 5.0, disturbance_amplitude: 25.0, torque_limit: 400.0}
model_error: 0.3
