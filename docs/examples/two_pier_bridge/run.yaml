# Two actuators: the deck of structure.yaml numerically, both piers on simulated actuators
# (the benchmark specimen each). From the repository root:
#   rths run docs/examples/two_pier_bridge/run.yaml
# The files it names are next to it (relative paths are looked up in this file's folder).
name: two_pier_bridge
description: Two-span deck (NS, 2 DOFs) on two physical piers, El Centro 1940 NS x0.3, feedforward (nominal model)
dt: 0.0009765625
duration: 20.0
mode: lockstep
actuators: [actuator_1, actuator_2]
numerical:
  structure: structure.yaml
  integrator: cr
ground_motion:
  source: el_centro
  scale: 0.3
plant:
  specimen: spring_mass_damper
  noise: true
  noise_seed: 1
compensator:
  algorithm: feedforward
  parameters: feedforward.yaml
