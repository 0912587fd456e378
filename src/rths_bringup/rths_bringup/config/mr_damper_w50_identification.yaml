# Actuator test for plant identification on the MR damper rig (plant.specimen mr_damper,
# passive-on at 2.25 V): band-limited white noise 0-50 Hz, 0.3 mm RMS, no compensation, no
# structure. The damper is nonlinear: at this small amplitude G_m describes its pre-yield
# (stiff) regime, which is what the fixed feedforward of mr_damper_el_centro is fitted to.
name: mr_damper_w50_identification
description: MR damper rig at 2.25 V, BLWN 0-50 Hz 0.3 mm RMS, uncompensated (identification)
dt: 0.0009765625          # s, 1024 Hz
duration: 20.0
trajectory: {kind: blwn, f_min: 0.0, f_max: 50.0, rms: 0.0003, seed: 3, ramp: 1.0}
plant:
  specimen: mr_damper
  specimen_properties: {voltage: 2.25}
  noise: true
  noise_seed: 2
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator: {algorithm: none}
