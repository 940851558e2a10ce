name: bag_varied
description: Training runs for train_from_bags (doc/train_from_bags.md); not a benchmark scenario
duration: 10.0
dt: 0.001
initial_state: {position: [0.2, -0.2], velocity: [0.0, 0.0]}
reference:
  - {offset: 0.2, sines: [{amplitude: 0.6, frequency: 1.5, phase: 0.5}, {amplitude: 0.3, frequency: 0.7, phase: 0.0}]}
  - {offset: -0.3, sines: [{amplitude: 0.8, frequency: 2.0, phase: 1.0}]}
plant: {payload_scale: 1.2, friction: 3.0, disturbance_amplitude: 15.0}
model_error: 0.1
