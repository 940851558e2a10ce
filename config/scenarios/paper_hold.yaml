# The paper's arm holding its start position for 5 minutes: a graph to send trajectories to
# (README tour, `nnftsmc send`; doc/trajectories.md).  Same plant and dt as paper_default; the
# one waypoint is the start position, so the arm holds q = 0 against gravity until a
# trajectory on /controller/joint_trajectory replaces the hold.
name: paper_hold
duration: 300.0           # s
dt: 0.001                 # s
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
trajectory:
  joint_names: [joint1, joint2]
  points:                 # rad, s from the start
    - {positions: [0.0, 0.0], time_from_start: 0.5}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0,
        torque_limit: [400.0, 200.0]}
model_error: 0.0
