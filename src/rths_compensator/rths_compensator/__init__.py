"""Actuator delay compensators for RTHS and the compensator node.

Each algorithm is one module implementing :class:`rths_compensator.base.Compensator`;
:func:`rths_compensator.registry.make_compensator` builds one by name from its parameters.
"""
