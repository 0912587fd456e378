# Fixed nominal compensator parameters for the two-story frame rig (base-excited story
# specimen, 150 kg at 4.0 Hz, on the benchmark actuator). G_m(s) = b0 / (s^3 + a2 s^2 + a1 s
# + a0), a listed a0 first: rths_compensator.model_fit.fit_all_pole of the nominal rig's
# exact transfer function at 300 points over 0.1-30 Hz, static gain fixed. An identified
# model from a recording replaces it (rths identify).
# delay (polynomial, inverse) = a1 / a0; ats initial = [a0, a1, a2] / b0 (see
# rths_compensator.identification.peer_parameters).
/**:
  ros__parameters:
    algorithm: feedforward
    rig:    # a run on another rig, or with other actuators, refuses this file
      name: simulated base_excited_story
      actuators: [actuator_1]
    model:
      actuator_1:
        b0: 2828347.50
        a: [2807479.36, 71322.929, 274.91449]
    delay:
      actuator_1: 0.0254046
    ats:
      actuator_1:
        initial: [0.992622, 0.0252172, 9.71997e-05]
