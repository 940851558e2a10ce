name: unseen_far_both_moving
description: Both joints start far off a multi-sine reference (errors 0.7, -0.9 rad) and moving (dq(0) = 1.5, -1.0 rad/s), payload 1.2x, model error +10 %; torque limit 400 N m on both joints, stated here (never trained on; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.6, -0.9], velocity: [1.5, -1.0]}
reference:
  - {offset: -0.1, sines: [{amplitude: 0.7, frequency: 1.1, phase: 0.0}, {amplitude: 0.2, frequency: 2.3, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 0.6, frequency: 0.8, phase: 0.0}, {amplitude: 0.3, frequency: 1.9, phase: 0.0}]}
plant: {payload_scale: 1.2, friction: 2.0, disturbance_amplitude: 10.0, torque_limit: 400.0}
model_error: 0.1
