# Fixed nominal feedforward model for the two-story frame rig (base-excited story specimen).
# G_m(s) = b0 / (s^3 + a2 s^2 + a1 s + a0), a listed a0 first. Obtained once by a
# low-frequency-weighted least-squares fit (0.1-30 Hz) of the nominal rig's frequency
# response; an identified model from a recording replaces it (rths identify, issue 3).
/**:
  ros__parameters:
    algorithm: feedforward
    model:
      actuator_1:
        b0: 2907250.37
        a: [2885566.88, 75109.695, 299.66235]
