# Actuator test for plant identification on the yielding brace rig (plant.specimen bouc_wen,
# its defaults: the benchmark specimen's mass and initial stiffness, yielding at 1 mm):
# band-limited white noise 0-50 Hz, 0.2 mm RMS, no compensation, no structure. At this
# amplitude the brace is nearly elastic (0.4 J dissipated in a run, against 1.3 J at 0.3 mm
# RMS; at 0.1 mm the sensor noise spoiled the fit), so G_m is its initial rig: what the
# fixed feedforward of yielding_frame_el_centro is fitted to.
name: yielding_frame_w50_identification
description: Yielding brace rig (Bouc-Wen, x_y 1 mm), BLWN 0-50 Hz 0.2 mm RMS, uncompensated (identification)
dt: 0.0009765625          # s, 1024 Hz
duration: 20.0
trajectory: {kind: blwn, f_min: 0.0, f_max: 50.0, rms: 0.0002, seed: 3, ramp: 1.0}
plant:
  specimen: bouc_wen
  noise: true
  noise_seed: 2
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator: {algorithm: none}
