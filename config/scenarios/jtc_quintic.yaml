# JTC-style waypoints on the paper's arm (doc/trajectories.md): a quintic trajectory
# (positions, velocities, accelerations at every point) from rest at the origin, then
# the hold of the last point.  Same plant, dt and duration as paper_default.
name: jtc_quintic
duration: 10.0            # s
dt: 0.001                 # s
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
trajectory:
  joint_names: [joint1, joint2]
  points:                 # rad, rad/s, rad/s^2, s from the start
    - {positions: [0.8, -0.6], velocities: [0.6, -0.4], accelerations: [0.0, 0.0],
       time_from_start: 1.5}
    - {positions: [1.2, 0.4], velocities: [0.0, 0.5], accelerations: [-0.5, 0.0],
       time_from_start: 3.0}
    - {positions: [-0.5, 0.9], velocities: [-0.6, 0.0], accelerations: [0.0, -0.5],
       time_from_start: 5.0}
    - {positions: [0.3, -0.2], velocities: [0.0, 0.0], accelerations: [0.0, 0.0],
       time_from_start: 7.0}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0,
        torque_limit: [400.0, 200.0]}
model_error: 0.0
