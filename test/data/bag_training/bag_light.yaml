name: bag_light
description: Training runs for train_from_bags (doc/train_from_bags.md); a lighter arm, nominal model heavier than the arm; not a benchmark scenario
duration: 10.0
dt: 0.001
initial_state: {position: [-0.1, 0.1], velocity: [0.0, 0.0]}
reference:
  - {offset: -0.2, sines: [{amplitude: 0.7, frequency: 1.2, phase: 0.3}]}
  - {offset: 0.1, sines: [{amplitude: 0.5, frequency: 1.8, phase: 0.0}, {amplitude: 0.3, frequency: 0.5, phase: 1.0}]}
plant: {payload_scale: 0.7, friction: 1.0, disturbance_amplitude: 5.0}
model_error: -0.15
