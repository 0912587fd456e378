# Fixed nominal feedforward model for the RTHS benchmark rig (spring-mass-damper specimen).
# G_m(s) = b0 / (s^3 + a2 s^2 + a1 s + a0), a listed a0 first. Obtained once by a
# low-frequency-weighted least-squares fit (0.1-30 Hz) of the nominal rig's frequency
# response; an identified model from a recording replaces it (rths identify, issue 3).
# delay (polynomial, inverse) = a1 / a0; ats initial = [a0, a1, a2] / b0 (see
# rths_compensator.identification.peer_parameters).
/**:
  ros__parameters:
    algorithm: feedforward
    rig:    # a run on another rig, or with other actuators, refuses this file
      name: simulated spring_mass_damper
      actuators: [actuator_1]
    model:
      actuator_1:
        b0: 2953207.83
        a: [2931181.57, 72688.412, 275.53627]
    delay:
      actuator_1: 0.0247983
    ats:
      actuator_1:
        initial: [0.992542, 0.0246134, 9.33007e-05]
