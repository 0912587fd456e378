# A frame whose first story holds an MR damper (issue 24): the benchmark's whole three-story
# frame numerical, the damper (Spencer et al. 1997, passive-on at 2.25 V) between floor 1
# and the ground on the simulated benchmark actuator, El Centro at 40 %, 1024 Hz, with the
# feedforward identified on this rig (mr_damper_w50_identification, rths identify). Scored
# against a reference structure that holds the damper's law.
name: mr_damper_el_centro
description: Benchmark frame with an MR damper (2.25 V) under floor 1, El Centro x0.4, feedforward identified on the damper rig
dt: 0.0009765625          # s, 1024 Hz
duration: 30.0
mode: lockstep
actuators: [actuator_1]
numerical:
  structure: benchmark_frame
  integrator: cr
ground_motion:
  source: el_centro
  scale: 0.4
plant:
  specimen: mr_damper
  specimen_properties: {voltage: 2.25}
  noise: true
  noise_seed: 1
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator:
  algorithm: feedforward
  parameters: feedforward_mr_damper_identified.yaml
