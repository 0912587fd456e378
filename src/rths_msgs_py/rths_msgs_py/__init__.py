"""The interface contract of the RTHS graph.

Every node and every offline tool imports topic names, message types, QoS profiles, step
stamping and bag reading from here, so the contract lives in one place:

- :mod:`rths_msgs_py.topics`: topic names and message types;
- :mod:`rths_msgs_py.qos`: QoS profiles for the control loop and for diagnostics;
- :mod:`rths_msgs_py.stamps`: step index <-> header stamp;
- :mod:`rths_msgs_py.signals`: per-step signals as numpy dataclasses (no ROS);
- :mod:`rths_msgs_py.conversions`: messages <-> numpy (needs the ROS message packages);
- :mod:`rths_msgs_py.bag`: the recording schema and a reader returning aligned arrays
  (needs only ``rosbags``, no ROS).
"""
