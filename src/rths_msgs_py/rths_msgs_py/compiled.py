"""Steps compiled with numba, and the stage protocol that composes them.

Every algorithm's per-step arithmetic is written once, as a plain Python function over the
arrays of its state (a kernel). Where numba is installed (it is pinned) :func:`kernel`
compiles it (IEEE arithmetic as written: no fastmath, no fused multiply-add); with
``RTHS_COMPILED=0`` the same function runs uncompiled, for debugging (slowly: it is loops
over channels).

**Stages.** A stepping object keeps its whole state in a :class:`typing.NamedTuple` of
arrays (its ``state``: scalars as one-element arrays, nested objects' states as fields), and
its step is a kernel that updates that state in place. The kinds of step a loop composes
are :func:`stage_function` objects (a compensator's ``compensate``, ``limited`` and
``observe``, for instance); each class registers its kernel for its own state class. A
caller, Python or compiled, calls the stage function with any registered state; inside a
compiled loop the kernel is chosen by the state's type when the loop compiles, so a loop
over ``numba.literal_unroll(states)`` steps any number of objects of any classes, each with
its own code, in one compiled call: :mod:`rths_bringup.batch_loop`. Because the arrays are
the object's own, an object stepped inside such a loop reads as if it had stepped itself.

**No allocation, no reference counts.** Kernels compile without numba's runtime (NRT): a
kernel allocates nothing (its buffers are arrays of its state, or its caller's; an array
assignment is :func:`copy_into`, as numba's own may copy the source first), so a real-time
step never calls the allocator and no array it reads costs a reference count. With NRT,
every array taken out of a state was counted in and out, and numba stopped pruning the
counts of a tuple of 36 arrays or more (a loop over such a state: 5 ns a pass at 35, 0.7 us
at 36); the adaptive two-stage compensator's state has 39, and its batch took 2.4 us a step
more than the same arithmetic over plain arguments. An allocation in a kernel is a compile
error ("NRT required but not enabled").

Kernels are compiled on first use and cached on disk (numba's cache) in a folder named by a
digest of every kernel's source (:func:`source_digest`): numba checks only the file of the
function it caches, and a loop compiled over another module's kernel would otherwise keep
the old kernel's code after that module changed. An object that uses a kernel calls it once
when it is built, and passes every array through :func:`kernel_array`, so that a real-time
loop never compiles in a step (numba compiles again for each new argument type: a strided
view or a read-only buffer is one; in a real-time loop's thread, at real-time priority, that
took a core for a second and starved the recorder).
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

try:
    import numba
    from numba.extending import overload
except ImportError:  # the functions run as Python
    numba = None

#: kernels are compiled (numba imports and RTHS_COMPILED is not 0)
ENABLED = numba is not None and os.environ.get('RTHS_COMPILED', '1') != '0'

#: the packages whose sources hold kernels (the cache's digest covers them all)
KERNEL_PACKAGES = ('rths_msgs_py', 'rths_numerical', 'rths_actuator_sim', 'rths_compensator',
                   'rths_bringup')


def source_digest(packages: tuple[str, ...] = KERNEL_PACKAGES) -> str:
    """A digest of the Python sources of ``packages`` as installed (found, not imported)."""
    digest = hashlib.sha256()
    for name in packages:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            continue
        folder = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(folder.rglob('*.py')):
            digest.update(path.relative_to(folder.parent).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


#: the digest of this version's sources (a sweep's fingerprints carry it too)
SOURCES = source_digest()
#: where this version's kernels are cached (numba's own choice if NUMBA_CACHE_DIR is set)
CACHE = Path(__file__).parent / '__pycache__' / f'kernels-{SOURCES}'
if ENABLED and not os.environ.get('NUMBA_CACHE_DIR'):
    numba.config.CACHE_DIR = str(CACHE)


def remove_other_caches() -> list[Path]:
    """Remove the kernel caches of other versions of the sources (setup calls it after a
    rebuild: each version's folder is some megabytes); returns what it removed."""
    removed = []
    for folder in CACHE.parent.glob('kernels-*'):
        if folder != CACHE and folder.is_dir():
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


#: how every kernel compiles: releasing the GIL, dividing by zero as numpy does (inf or
#: NaN, not an exception), and without numba's runtime (NRT; see the module docstring)
JIT_OPTIONS = {'nogil': True, 'error_model': 'numpy', '_nrt': False}


def kernel(function: Callable) -> Callable:
    """``function`` compiled (cached, with :data:`JIT_OPTIONS`), or ``function`` itself
    where kernels are off."""
    if not ENABLED:
        return function
    return numba.njit(cache=True, **JIT_OPTIONS)(function)


def _copy_into(destination: np.ndarray, source: np.ndarray) -> None:
    """``destination[...] = source`` for contiguous arrays of one size, element by element
    (numba's array assignment allocates a copy of the source where the two might overlap)."""
    into, values = destination.reshape(destination.size), source.reshape(source.size)
    for i in range(values.shape[0]):
        into[i] = values[i]


copy_into = kernel(_copy_into)


def kernel_array(values: object) -> np.ndarray:
    """``values`` as the type every kernel is compiled for: a writable C-contiguous float64
    array (copied only if it is not one)."""
    array = np.asarray(values, dtype=float)
    if not (array.flags.c_contiguous and array.flags.writeable):
        array = array.copy()
    return array


def flags(*values: int) -> np.ndarray:
    """Integers of a state (counters, switches) as the int64 array a kernel updates."""
    return np.array(values, dtype=np.int64)


def stage_function(name: str, doc: str) -> Callable:
    """One kind of step, ``name(state, *arguments)``, implemented by each state class that
    registers a kernel for it with ``name.register(state_class, function)`` (see the module
    docstring). Called from Python it runs the kernel of ``type(state)``; called from a
    kernel it compiles to that kernel."""
    kernels: dict[type, Callable] = {}

    def dispatch(state, *arguments):
        return kernels[type(state)](state, *arguments)

    def register(state_class: type, function: Callable) -> Callable:
        """``function`` (compiled) as this step of ``state_class``'s states; returns it."""
        kernels[state_class] = compiled = kernel(function)
        return compiled

    dispatch.__name__ = dispatch.__qualname__ = name
    dispatch.__doc__ = doc
    dispatch.register, dispatch.kernels = register, kernels
    if ENABLED:
        # not cached itself: it compiles into the (cached) kernel that calls it
        def typed(state, *arguments):
            chosen = kernels[state.instance_class]

            def implementation(state, *arguments):
                return chosen(state, *arguments)
            return implementation
        overload(dispatch, jit_options=JIT_OPTIONS)(typed)
    return dispatch
