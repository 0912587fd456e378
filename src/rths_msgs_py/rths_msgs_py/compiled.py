"""Inner loops compiled with numba, where it is installed.

A step of a batch run is many small numpy operations per algorithm object, each costing a
few microseconds of interpreter and dispatch whatever the number of rows; a kernel does one
object's step in one compiled call. Each kernel is plain Python over numpy arrays, written
in the operation order of the numpy code it stands in for (and numba compiles IEEE
arithmetic as written: no fastmath, no fused multiply-add), so both paths give the same
numbers; the tests hold them to bit equality. The numpy code stays as the reference and
runs where numba is missing or ``RTHS_COMPILED=0`` is set.

Kernels are compiled on first use and cached on disk beside their module (numba's cache):
an object that uses one calls it once when it is built, and passes every array through
:func:`kernel_array`, so that a real-time loop never compiles in a step (numba compiles
again for each new argument type: a strided view or a read-only buffer is one; in a
real-time loop's thread, at real-time priority, that took a core for a second and starved
the recorder).
"""
from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

try:
    import numba
except ImportError:  # the numpy path
    numba = None

#: kernels are used (numba imports and RTHS_COMPILED is not 0)
ENABLED = numba is not None and os.environ.get('RTHS_COMPILED', '1') != '0'


def kernel(function: Callable) -> Callable | None:
    """``function`` compiled (cached, releasing the GIL, dividing by zero as numpy does:
    inf or NaN, not an exception), or None where kernels are not used: the caller then runs
    its numpy code."""
    if not ENABLED:
        return None
    return numba.njit(cache=True, nogil=True, error_model='numpy')(function)


def kernel_array(values: object) -> np.ndarray:
    """``values`` as the type every kernel is compiled for: a writable C-contiguous float64
    array (copied only if it is not one)."""
    array = np.asarray(values, dtype=float)
    if not (array.flags.c_contiguous and array.flags.writeable):
        array = array.copy()
    return array
