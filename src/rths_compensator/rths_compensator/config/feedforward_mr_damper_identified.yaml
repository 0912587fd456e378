# Feedforward for the MR damper rig (plant.specimen mr_damper at 2.25 V on the benchmark
# actuator), identified, not fitted to the model: made by
#   rths run mr_damper_w50_identification --backend offline --output RUN
#   rths identify RUN/recording --output feedforward_mr_damper_identified.yaml
# (settings: the defaults, 0.5-50 Hz, order 3). At 0.3 mm RMS it describes the damper's
# pre-yield regime; rths identify warned that G_m misses the measured response by 5.2 %
# (0-10 Hz), 10.0 % (10-20 Hz), 10.0 % (20-30 Hz): a linear G_m of a nonlinear rig.
# G_m(s) = b0 / (s^3 + a2 s^2 + a1 s + a0), a listed a0 first.
/**:
  ros__parameters:
    algorithm: feedforward
    rig:
      name: simulated mr_damper
      actuators:
      - actuator_1
    model:
      actuator_1:
        b0: 1371782.9726875369
        a:
        - 1332854.3563291705
        - 27059.251532603157
        - 238.20148115235182
    delay:
      actuator_1: 0.02030173169642282
    ats:
      actuator_1:
        initial:
        - 0.9716218839762247
        - 0.019725606798858177
        - 0.00017364370741946005
