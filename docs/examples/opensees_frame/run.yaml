# A nonlinear OpenSees frame (model.py: three stories of Steel01 fiber-section columns) with
# an MR damper (Spencer et al. 1997, passive-on at 2.25 V) between floor 1 and the ground on
# the simulated benchmark actuator, El Centro at 40 %, 1024 Hz, the feedforward identified
# on the damper rig: `rths run docs/examples/opensees_frame/run.yaml`. Scored against the
# model with the damper's law inside it, one OpenSees analysis at a quarter of the step.
name: opensees_frame
description: Nonlinear OpenSees frame (Steel01 fiber columns) with an MR damper (2.25 V) under floor 1, El Centro x0.4, feedforward identified on the damper rig
dt: 0.0009765625          # s, 1024 Hz
duration: 30.0            # s
mode: lockstep
actuators: [actuator_1]
numerical:
  engine: opensees
  model: model.py         # looked up beside this file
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
