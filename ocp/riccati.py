"""Python binding (ctypes) of riccati.c: the Gauss-Newton LQ solve of :mod:`ocp.gauss_newton`.

The C code is compiled once with gcc -O3 -march=native (reassociating) and cached on disk
(:mod:`qm_pin.infra.compile`).  Without a C compiler the same recursion runs in numpy
(:mod:`ocp.riccati_numpy`: the same results up to rounding, slower).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from qm_pin.infra.compile import compiled_c_library, compiler, note_no_compiler

from . import riccati_numpy

_SOURCE = Path(__file__).with_name("riccati.c")
#: Reassociation lets gcc vectorise the dot products.  Not -ffast-math: a shared library
#: built with it links crtfastmath.o, which switches the whole process to flush-to-zero
#: arithmetic when the library loads (denormals then vanish in numpy too).
_FLAGS = ("-O3", "-march=native", "-fassociative-math", "-fno-signed-zeros",
          "-fno-trapping-math", "-fno-math-errno")
_DOUBLE_P = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


def stage_length(nx: int, nu: int) -> int:
    """Doubles per stage block: A, B, f, Q, S, R, qx, qu, l."""
    return 2 * nx * nx + 2 * nx * nu + nu * nu + 2 * nx + nu + 1


@lru_cache(maxsize=1)
def _library():
    """(gn_riccati, gn_stationarity): riccati.c's, or their numpy counterparts without a C
    compiler."""
    if compiler() is None:
        note_no_compiler()
        return riccati_numpy.gn_riccati, riccati_numpy.gn_stationarity
    lib = compiled_c_library(_SOURCE, _FLAGS)
    fn = lib.gn_riccati
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, _DOUBLE_P, _DOUBLE_P,
                   ctypes.c_double, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P]
    st = lib.gn_stationarity
    st.restype = None
    st.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, _DOUBLE_P, _DOUBLE_P,
                   _DOUBLE_P, _DOUBLE_P]
    return fn, st


class RiccatiSolver:
    """Preallocated buffers for one (N, nx, nu)."""

    def __init__(self, N: int, nx: int, nu: int) -> None:
        self.N, self.nx, self.nu = N, nx, nu
        self.dX = np.zeros((N + 1, nx))
        self.dU = np.zeros((N, nu))
        self.work = np.zeros(N * (nu * nx + nu) + 4 * nx * nx + 4 * nx * nu + 2 * nu * nu
                             + 8 * nx)
        self._fn, self._stationarity = _library()
        self.ru = np.zeros((N, nu))          #: control rows of the Lagrangian gradient
        self.costates = np.zeros((N, nx))    #: multipliers of the N gaps

    def solve(self, stage: np.ndarray, term: np.ndarray, mu: float) -> int:
        """Fill dX, dU; returns 0 or k+1 if Q_uu of stage k is not positive definite."""
        return int(self._fn(self.N, self.nx, self.nu, stage, term, mu, self.dX, self.dU,
                            self.work))

    def stationarity(self, stage: np.ndarray, term: np.ndarray) -> np.ndarray:
        """Fill and return ``ru`` (N x nu): the control rows of the Lagrangian gradient at
        the linearisation point, with the costates that zero its state rows."""
        self._stationarity(self.N, self.nx, self.nu, stage, term, self.ru, self.costates)
        return self.ru
