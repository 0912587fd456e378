"""The paper's two-story frame (Zhou et al., section 5), its numerical lower story as an
OpenSees model: 600 kg on a 213 kN/m story with 2 % damping (3.0 Hz). The physical upper
story stands on floor 1, so the actuator imposes floor 1's absolute displacement.

rths runs this file in a fresh OpenSees domain for every run and adds the ground motion,
the measured force at the interface and the analysis (README, "A structure modelled in
OpenSees"). Units: SI (m, kg, N, s).
"""
import math

import openseespy.opensees as ops

mass, stiffness, damping_ratio = 600.0, 2.13e5, 0.02
damping = 2 * damping_ratio * math.sqrt(stiffness * mass)   # N s/m

ops.model('basic', '-ndm', 1, '-ndf', 1)
ops.node(1, 0.0)                # the ground
ops.node(2, 0.0)                # floor 1
ops.fix(1, 1)
ops.mass(2, mass)
# the story: a spring with a dashpot beside it (Elastic's eta: force = k x + eta v)
ops.uniaxialMaterial('Elastic', 1, stiffness, damping)
ops.element('zeroLength', 1, 1, 2, '-mat', 1, '-dir', 1)

#: what rths needs besides the model: the actuator's interface (node, DOF), the recorded
#: DOFs and how the actuator moves the physical part
interface = {'actuator_1': (2, 1)}
outputs = {'floor_1': (2, 1)}
interface_motion = 'absolute'
