# Two actuators: the deck of structure.yaml numerically, both piers on simulated actuators
# (the benchmark specimen each). Run from the repository root:
#   rths run docs/examples/two_pier_bridge/run.yaml
name: two_pier_bridge
description: Two-span deck (NS, 2 DOFs) on two physical piers, El Centro 1940 NS x0.3, feedforward (nominal model)
dt: 0.0009765625
duration: 20.0
mode: lockstep
actuators: [actuator_1, actuator_2]
numerical:
  structure: docs/examples/two_pier_bridge/structure.yaml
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
  parameters: docs/examples/two_pier_bridge/feedforward.yaml
