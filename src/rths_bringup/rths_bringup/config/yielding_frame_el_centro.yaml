# A yielding frame (issue 24): a three-story shear frame at the benchmark's scale whose every
# story yields (rths_numerical.structure.yielding_frame: Bouc-Wen stories, integrated
# explicitly by CR), a yielding brace beside its first story the physical part (the
# bouc_wen specimen, x_y 1 mm) on the simulated benchmark actuator, El Centro at 40 %,
# 1024 Hz, with the feedforward identified on the brace's rig
# (yielding_frame_w50_identification, rths identify). Scored against a reference structure
# that holds every story's law and the brace's.
name: yielding_frame_el_centro
description: Yielding three-story frame with a yielding brace under floor 1, El Centro x0.4, feedforward identified on the brace rig
dt: 0.0009765625          # s, 1024 Hz
duration: 30.0
mode: lockstep
actuators: [actuator_1]
numerical:
  structure: yielding_frame
  integrator: cr
ground_motion:
  source: el_centro
  scale: 0.4
plant:
  specimen: bouc_wen
  noise: true
  noise_seed: 1
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator:
  algorithm: feedforward
  parameters: feedforward_yielding_brace_identified.yaml
