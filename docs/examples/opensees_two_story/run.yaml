# The built-in two_story_el_centro run with its numerical lower story modelled in OpenSees
# (model.py): `rths run docs/examples/opensees_two_story/run.yaml`.
name: opensees_two_story
description: Two-story frame in OpenSees (3.0 Hz NS lower story, 4.0 Hz PS upper story), El Centro 1940 NS x0.2, feedforward (nominal model)
dt: 0.0009765625          # s, 1024 Hz
duration: 20.0            # s
mode: lockstep
actuators: [actuator_1]
numerical:
  engine: opensees
  model: model.py         # looked up beside this file
ground_motion:
  source: el_centro
  scale: 0.2
  highpass: 0.3           # Hz: the actuator imposes absolute displacement, so remove drift
plant:
  specimen: base_excited_story
  noise: true
  noise_seed: 1
limits:
  stroke: 0.025           # m, the two-story rig's actuator
  velocity: 0.3           # m/s
  force: 8900.0           # N
compensator:
  algorithm: feedforward
  parameters: feedforward_two_story_nominal.yaml
