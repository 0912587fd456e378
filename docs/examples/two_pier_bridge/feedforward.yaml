# Fixed nominal feedforward model of each pier's actuator: the benchmark rig's, as in
# rths_compensator/config/feedforward_benchmark_nominal.yaml (one entry per actuator name).
/**:
  ros__parameters:
    algorithm: feedforward
    model:
      actuator_1:
        b0: 2953207.83
        a: [2931181.57, 72688.412, 275.53627]
      actuator_2:
        b0: 2953207.83
        a: [2931181.57, 72688.412, 275.53627]
