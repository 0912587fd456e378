# Feedforward for the yielding brace rig (plant.specimen bouc_wen, its defaults, on the
# benchmark actuator), identified, not fitted to the model: made by
#   rths run yielding_frame_w50_identification --backend offline --output RUN
#   rths identify RUN/recording --output feedforward_yielding_brace_identified.yaml
# (settings: the defaults, 0.5-50 Hz, order 3). At 0.2 mm RMS the brace is nearly elastic
# (x_y 1 mm): G_m describes its initial stiffness, not its yielded one.
# G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0), a listed a0 first
# actuator_1 0-10 Hz: magnitude error 2.18 %, phase error 3.16 deg
# actuator_1 10-20 Hz: magnitude error 3.19 %, phase error 6.17 deg
# actuator_1 20-30 Hz: magnitude error 3.42 %, phase error 9.09 deg
# actuator_1 30-40 Hz: magnitude error 12.33 %, phase error 6.34 deg
# actuator_1 40-50 Hz: magnitude error 37.98 %, phase error 12.93 deg
# actuator_1: delay 23.80 ms (a1 / a0)
/**:
  ros__parameters:
    algorithm: feedforward
    rig:
      name: simulated bouc_wen
      actuators:
      - actuator_1
    model:
      actuator_1:
        b0: 4082246.1169147836
        a:
        - 4024352.3089537495
        - 95763.59711225166
        - 294.01970787652596
    delay:
      actuator_1: 0.023796027226340992
    ats:
      actuator_1:
        initial:
        - 0.9858181485625889
        - 0.023458555503416433
        - 7.202400331970568e-05
