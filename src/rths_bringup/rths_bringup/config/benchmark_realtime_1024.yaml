# The RTHS benchmark's case 1 (El Centro at 40 %) as a lab runs it in real time: the loop
# (NS, compensator, recording) at 1024 Hz around the servo-controller's 4096 Hz, which ramps
# between loop commands; feedforward compensation from the fixed nominal model.
name: benchmark_realtime_1024
description: RTHS benchmark case 1, El Centro x0.4, real time, 1024 Hz loop, 4096 Hz controller
dt: 0.0009765625          # s, 1024 Hz
duration: 30.0
mode: realtime
processes: separate       # a process per node: each its own core's share (README)
actuators: [actuator_1]
numerical:
  structure: benchmark_case_1
  integrator: cr
ground_motion:
  source: el_centro
  scale: 0.4
plant:
  specimen: spring_mass_damper
  noise: true
  noise_seed: 1
  controller_rate: 4096.0   # Hz
  command_interpolation: linear
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator:
  algorithm: feedforward
  parameters: feedforward_benchmark_nominal.yaml
