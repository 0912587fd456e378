# The RTHS benchmark (Silva et al. 2020), partition case 1, El Centro at 40 %, 4096 Hz,
# with feedforward compensation from a fixed nominal model.
name: benchmark_el_centro
description: RTHS benchmark case 1, El Centro x0.4, feedforward (nominal model)
dt: 0.000244140625        # s, 4096 Hz
duration: 30.0
mode: lockstep
actuators: [actuator_1]
numerical:
  structure: benchmark_case_1
  integrator: cr
  force_delay_steps: 1     # the benchmark feeds the measured force back one sample late
ground_motion:
  source: el_centro
  scale: 0.4
plant:
  specimen: spring_mass_damper
  noise: true
  noise_seed: 1
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator:
  algorithm: feedforward
  parameters: feedforward_benchmark_nominal.yaml
