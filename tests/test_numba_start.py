"""app.numba_start: numba's BLAS probe finds scipy's cython_blas loaded alone, BLAS works in
compiled code as with the whole scipy.linalg, and scipy.linalg imported afterwards works."""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import json, sys
import numpy as np
from flightnav.app.numba_start import preload_cython_blas
first = preload_cython_blas()
again = preload_cython_blas()
from numba import njit

@njit
def matmul(a, b):
    return np.dot(a, b)  # BLAS dgemm through numba, found via cython_blas

rng = np.random.default_rng(3)
a, b = rng.normal(size=(7, 5)), rng.normal(size=(5, 4))
c = matmul(a, b)
linalg_loaded_by_numba = "scipy.linalg" in sys.modules
import scipy.linalg
q, r = scipy.linalg.qr(a)
u, v = rng.normal(size=7), rng.normal(size=5)
q1, r1 = scipy.linalg.qr_update(q, r, u, v)  # scipy's Cython BLAS user
import scipy.linalg.cython_blas as cb
print(json.dumps({"first": first, "again": again, "linalg_loaded_by_numba": linalg_loaded_by_numba,
                  "dot_err": float(np.max(np.abs(c - a @ b))), "qr_update_err": float(np.max(np.abs(q1 @ r1 - (a + np.outer(u, v))))),
                  "same_module": cb is sys.modules["scipy.linalg.cython_blas"]}))
"""


def _child(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_numba_blas_and_scipy_linalg_after_the_preload():
    d = _child(CHILD)
    assert d["first"] is True and d["again"] is False  # loaded once; a second call leaves it
    assert d["linalg_loaded_by_numba"] is False  # numba's probe took the preloaded module alone
    assert d["dot_err"] < 1e-12 and d["qr_update_err"] < 1e-12
    assert d["same_module"]


def test_no_preload_once_scipy_linalg_is_loaded():
    d = _child("import json, scipy.linalg\nfrom flightnav.app.numba_start import preload_cython_blas\n"
               "print(json.dumps({'first': preload_cython_blas()}))")
    assert d["first"] is False
