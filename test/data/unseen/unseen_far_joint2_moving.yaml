name: unseen_far_joint2_moving
description: Joint 2 starts 0.6 rad off the reference and moving away from it (dq2(0) = -2.0 rad/s), joint 1 on it (q_d = sin t); torque limit 400 N m on both joints, stated here (never trained on; see doc/ddpg.md)
duration: 10.0
dt: 0.001
initial_state: {position: [0.0, -0.6], velocity: [1.0, -2.0]}
reference:
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0, torque_limit: 400.0}
model_error: 0.0
