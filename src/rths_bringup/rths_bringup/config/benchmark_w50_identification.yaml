# Actuator test for plant identification on the RTHS benchmark rig: band-limited white
# noise 0-50 Hz (the paper's identification test), no compensation, no structure.
# Amplitude small enough that the 300 mm/s velocity limit never clips (a clipped
# recording is refused by rths identify).
name: benchmark_w50_identification
description: Benchmark rig, BLWN 0-50 Hz 0.3 mm RMS, uncompensated (identification)
dt: 0.000244140625        # s, 4096 Hz
duration: 20.0
trajectory: {kind: blwn, f_min: 0.0, f_max: 50.0, rms: 0.0003, seed: 3, ramp: 1.0}
plant: {specimen: spring_mass_damper, noise: true, noise_seed: 2}
limits: {stroke: 0.007, velocity: 0.3, force: 8900.0}
compensator: {algorithm: none}
