"""Numerical substructure of an RTHS: structures, integrators, ground motions, the node."""
