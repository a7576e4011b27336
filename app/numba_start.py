"""numba's start in a flightnav command, without the import of ``scipy.linalg`` it does not use.

The first call of any compiled kernel, cached or not, makes numba load its implementation
registries. One of them (``numba.np.arraymath``) probes for BLAS by importing
``scipy.linalg.cython_blas``, which imports the whole ``scipy.linalg`` package first: 0.12 to
0.14 s here, over a tenth of what a one-hour ``flightnav run`` costs beyond bare JSBSim, for
a flight that never calls BLAS. :func:`preload_cython_blas` loads that one extension module by
itself, under its own name, before numba looks: numba's probe then finds it, and numba's BLAS
calls use it as before. A later ``import scipy.linalg`` (a replay's filter) imports the package
as usual, and scipy's own Cython modules use the same ``cython_blas``
(``tests/test_numba_start.py``).

The command line calls it before a command runs; ``import flightnav`` as a library never does,
so a user's own process is left as it is.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys

#: The one module numba's BLAS probe imports.
CYTHON_BLAS = "scipy.linalg.cython_blas"


def preload_cython_blas() -> bool:
    """Load :data:`CYTHON_BLAS` alone, unless ``scipy.linalg`` is loaded already; True if it
    was. Anything unexpected (no scipy, another layout) leaves everything as it was."""
    if "scipy.linalg" in sys.modules or CYTHON_BLAS in sys.modules:
        return False
    try:
        scipy = importlib.util.find_spec("scipy")  # finds the package without importing it
        if scipy is None or not scipy.submodule_search_locations:
            return False
        dirs = [os.path.join(p, "linalg") for p in scipy.submodule_search_locations]
        spec = importlib.machinery.PathFinder.find_spec(CYTHON_BLAS, dirs)
        if spec is None or spec.loader is None:
            return False
        module = importlib.util.module_from_spec(spec)
        sys.modules[CYTHON_BLAS] = module
        spec.loader.exec_module(module)
    except Exception:
        sys.modules.pop(CYTHON_BLAS, None)
        return False
    return True
