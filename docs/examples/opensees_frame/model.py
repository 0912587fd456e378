"""A nonlinear three-story steel frame, one bay, at the benchmark's scale (a 1:10 lab model:
0.4 m stories, a 0.6 m bay, 1000 kg floors), as an OpenSees model: its columns
displacement-based beam-columns on fiber sections of Steel01 (S235: 235 MPa, 200 GPa, 2 %
hardening), so a column yields from its outer fibres at about 2.6 mm of story drift and
spreads plasticity as it goes; its beams elastic and stiff (the floors rigid). The story's
elastic lateral stiffness is about 2.1e6 N/m, the first mode 3.4 Hz, 2 % Rayleigh damping
on the first two modes (of the initial stiffness, so the damping stays linear).

The physical part, an MR damper between floor 1 and the ground on the rig, is the run's
(run.yaml); rths adds the ground motion, the measured force and the analysis (README, "A
structure modelled in OpenSees"). KRAlphaExplicit steps this model with no iterations: a
hybrid test's step is explicit, and a displacement-based element's forces are evaluated
once at a known displacement. It needs a mass on every DOF: the floors' translations
carry theirs, each joint's rotation a small one. Units: SI (m, kg, N, s).
"""
import math

import openseespy.opensees as ops

story, bay, floors = 0.4, 0.6, 3
floor_mass = 1000.0                      # kg, half at each joint
rotary_inertia = 0.05                    # kg m^2 at each joint: KRAlphaExplicit's M_hat must be regular
steel = {'fy': 235e6, 'E': 2.0e11, 'b': 0.02}
column = 0.024                           # m, a solid square section
damping_ratio = 0.02

ops.model('basic', '-ndm', 2, '-ndf', 3)
for level in range(floors + 1):
    for side in (0, 1):
        ops.node(10 * level + side + 1, side * bay, level * story)
ops.fix(1, 1, 1, 1)
ops.fix(2, 1, 1, 1)
for level in range(1, floors + 1):
    for side in (1, 2):
        ops.mass(10 * level + side, floor_mass / 2, floor_mass / 2, rotary_inertia)

ops.uniaxialMaterial('Steel01', 1, steel['fy'], steel['E'], steel['b'])
half = column / 2
ops.section('Fiber', 1)
ops.patch('rect', 1, 8, 2, -half, -half, half, half)
ops.geomTransf('Linear', 1)
ops.beamIntegration('Lobatto', 1, 1, 4)
tag = 1
for level in range(floors):
    for side in (1, 2):
        ops.element('dispBeamColumn', tag, 10 * level + side, 10 * (level + 1) + side, 1, 1)
        tag += 1
for level in range(1, floors + 1):   # the floor beams: elastic, stiff
    ops.element('elasticBeamColumn', tag, 10 * level + 1, 10 * level + 2, 0.01, 2.0e11,
                1.0e-4, 1)
    tag += 1

# Rayleigh damping on modes 1 and 2 of the elastic frame
omega = [math.sqrt(w) for w in ops.eigen(2)]
beta_k = 2 * damping_ratio / (omega[0] + omega[1])
ops.rayleigh(beta_k * omega[0] * omega[1], 0.0, beta_k, 0.0)
ops.wipeAnalysis()

#: what rths needs besides the model
interface = {'actuator_1': (11, 1)}     # floor 1, horizontal: the damper's top
outputs = {'floor_1': (11, 1), 'floor_2': (21, 1), 'floor_3': (31, 1)}
interface_motion = 'relative'          # the damper stands on the lab floor
