# The project's default scenario: Liu's usual one (the paper does not state its own).
name: paper_default
duration: 10.0            # s, at most 3600
dt: 0.001                 # s, integration and control period, 1e-5 .. 0.1
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
reference:                # per joint: q_d = offset + sum amplitude sin(frequency t + phase)
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
# torque_limit: N m per joint [joint1, joint2] (or one number for both; null: none); absent:
# the default [400, 200], the compensator's design bounds a_max (like ros2_control's effort
# limits): commands beyond it are clamped.
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0,
        torque_limit: [400.0, 200.0]}
model_error: 0.0          # nominal rho^ = (1 + model_error) rho
