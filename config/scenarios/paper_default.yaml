# The project's default scenario: Liu's usual one (the paper does not state its own).
name: paper_default
duration: 10.0            # s
dt: 0.001                 # s, integration and control period
initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
reference:                # per joint: q_d = offset + sum amplitude sin(frequency t + phase)
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
  - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0}
model_error: 0.0          # nominal rho^ = (1 + model_error) rho
