"""The row of metrics of one batch run, computed in compiled C (the GIL released).

:func:`qm_pin.sim.batch.run_metrics` is the reference (numpy); :class:`MetricsKernel` computes
the same figures in one pass over the records, called through ``ctypes`` from the thread
that ran the loop, so the threads of a batch do not wait on each other for the GIL (numpy
metrics cost about 0.9 ms a 7 s run, most of it Python under the GIL).  A test checks that
both give the same row (within 1e-12) on seeded runs.

Per run: tracking error max |e| and rms of each channel x, y, z, psi, th1, th2 (t >=
settle: rows ``k0 .. K-1``), end-effector error max and rms (the arm of
docs/conventions.md, the plant's lengths, against the desired end effector), max rotor
speed and the number of saturated steps over rows ``0 .. K-1``.  NaN propagates into a max
as in numpy.  Column offsets come from :data:`qm_pin.sim.layout.RECORD` (no index typed
here); ``q`` is Pinocchio's configuration (p_B, quaternion x y z w, th1, th2).

Without a C compiler the kernel runs :func:`numpy_metrics`, the same formulas in numpy (the
same parenthesisation, no FMA on either side: equal to within 1e-12, tested).
"""

from __future__ import annotations

import ctypes
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..infra.compile import compiled_c_library, compiler, note_no_compiler
from .layout import Layout, RECORD

#: Outputs of the kernel, in order.
OUT = Layout("metrics", (("err_max", 6), ("err_rms", 6), ("ee_err_max", 1), ("ee_err_rms", 1),
                         ("max_rotor_speed", 1), ("saturated_steps", 1)))

_SOURCE = r"""
#include <math.h>

/* max of a run, NaN-propagating like numpy.max */
#define TAKE_MAX(m, nan, x) do { double x_ = (x); if (x_ != x_) nan = 1; \
                                 else if (x_ > m) m = x_; } while (0)

/* col: q, rotor_speed (start), rotor_speed (width), W2_min, W_cmd_max (indices in a record)
   par: L0, L1, L2, W_max, saturation (0/1)
   rec: n_rows x rec_size; desired: rows of 6 (x y z psi th1 th2); ee_des: rows of 3;
   out: err_max (6), err_rms (6), ee_err_max, ee_err_rms, max_rotor_speed, saturated_steps */
int qm_run_metrics(const double *rec, long n_rows, long rec_size, const long *col, long k0,
                   const double *desired, const double *ee_des, const double *par,
                   double *out)
{
    const long iq = col[0], irs = col[1], nrs = col[2], iw2 = col[3], iwc = col[4];
    const double L0 = par[0], L1 = par[1], L2 = par[2], W_max = par[3];
    const int sat = par[4] != 0.0;
    double emax[6] = {0, 0, 0, 0, 0, 0}, esum[6] = {0, 0, 0, 0, 0, 0};
    int enan[6] = {0, 0, 0, 0, 0, 0};
    double eemax = 0, eesum = 0, wmax = -INFINITY;
    int eenan = 0, wnan = 0;
    long n_sat = 0, k, j;
    if (k0 < 0) k0 = 0;
    for (k = 0; k < n_rows; ++k) {
        const double *r = rec + k * rec_size;
        for (j = 0; j < nrs; ++j) TAKE_MAX(wmax, wnan, r[irs + j]);
        if (r[iw2] < 0.0 || (sat && r[iwc] > W_max)) ++n_sat;
        if (k < k0) continue;
        const double *q = r + iq, *d = desired + 6 * k, *ed = ee_des + 3 * k;
        const double qx = q[3], qy = q[4], qz = q[5], qw = q[6];
        const double psi = atan2(2 * (qx * qy + qz * qw), 1 - 2 * (qy * qy + qz * qz));
        const double act[6] = {q[0], q[1], q[2], psi, q[7], q[8]};
        for (j = 0; j < 6; ++j) {
            const double e = act[j] - d[j];
            TAKE_MAX(emax[j], enan[j], fabs(e));
            esum[j] += e * e;
        }
        /* p_ee_B = (0, 0, -L0) + Rx(th1) [(-L1, 0, 0) + Ry(th2) (0, 0, -L2)] */
        const double s1 = sin(q[7]), c1 = cos(q[7]), s2 = sin(q[8]), c2 = cos(q[8]);
        const double a_z = -L2 * c2;
        const double b_x = -L1 - L2 * s2, b_y = -s1 * a_z, b_z = c1 * a_z - L0;
        const double px = q[0] + (((1 - 2 * (qy * qy + qz * qz)) * b_x
                                   + 2 * (qx * qy - qz * qw) * b_y)
                                  + 2 * (qx * qz + qy * qw) * b_z);
        const double py = q[1] + ((2 * (qx * qy + qz * qw) * b_x
                                   + (1 - 2 * (qx * qx + qz * qz)) * b_y)
                                  + 2 * (qy * qz - qx * qw) * b_z);
        const double pz = q[2] + ((2 * (qx * qz - qy * qw) * b_x
                                   + 2 * (qy * qz + qx * qw) * b_y)
                                  + (1 - 2 * (qx * qx + qy * qy)) * b_z);
        const double dx = px - ed[0], dy = py - ed[1], dz = pz - ed[2];
        const double ee = sqrt((dx * dx + dy * dy) + dz * dz);
        TAKE_MAX(eemax, eenan, ee);
        eesum += ee * ee;
    }
    const long n = n_rows > k0 ? n_rows - k0 : 0;
    for (j = 0; j < 6; ++j) {
        out[j] = n ? (enan[j] ? NAN : emax[j]) : NAN;
        out[6 + j] = n ? sqrt(esum[j] / n) : NAN;
    }
    out[12] = n ? (eenan ? NAN : eemax) : NAN;
    out[13] = n ? sqrt(eesum / n) : NAN;
    out[14] = (n_rows && nrs) ? (wnan ? NAN : wmax) : NAN;
    out[15] = (double)n_sat;
    return 0;
}
"""

#: No FMA contraction: the same roundings as numpy's separate multiplies and adds.
FLAGS = ("-O2", "-ffp-contract=off")


def numpy_metrics(records: np.ndarray, k0: int, desired: np.ndarray, ee_desired: np.ndarray,
                  L0: float, L1: float, L2: float, W_max: float, saturation: bool) -> np.ndarray:
    """:data:`OUT` of ``records`` (K x RECORD.size) in numpy: ``qm_run_metrics`` of the C
    source above, line for line (NaN propagating into the maxima, NaN for empty ranges)."""
    n_rows = records.shape[0]
    k0 = max(int(k0), 0)
    n = max(n_rows - k0, 0)
    nan1 = np.full(1, np.nan)
    out = {"err_max": np.full(6, np.nan), "err_rms": np.full(6, np.nan), "ee_err_max": nan1,
           "ee_err_rms": nan1, "max_rotor_speed": nan1}
    rs = records[:, RECORD.slices["rotor_speed"]]
    if n_rows and rs.shape[1]:
        out["max_rotor_speed"] = np.max(rs, keepdims=True).ravel()
    saturated = records[:, RECORD.index("W2_min")] < 0.0
    if saturation:
        saturated = saturated | (records[:, RECORD.index("W_cmd_max")] > W_max)
    out["saturated_steps"] = float(np.count_nonzero(saturated))
    if n == 0:
        return OUT.pack(**out)
    q = records[k0:, RECORD.slices["q"]]
    d, ed = desired[k0:n_rows], ee_desired[k0:n_rows]
    qx, qy, qz, qw = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    psi = np.arctan2(2 * (qx * qy + qz * qw), 1 - 2 * (qy * qy + qz * qz))
    e = np.column_stack((q[:, 0], q[:, 1], q[:, 2], psi, q[:, 7], q[:, 8])) - d
    out["err_max"] = np.max(np.abs(e), axis=0)
    out["err_rms"] = np.sqrt(np.sum(e * e, axis=0) / n)
    # p_ee_B = (0, 0, -L0) + Rx(th1) [(-L1, 0, 0) + Ry(th2) (0, 0, -L2)], p_ee_I = p_B + R_IB p_ee_B
    s1, c1, s2, c2 = np.sin(q[:, 7]), np.cos(q[:, 7]), np.sin(q[:, 8]), np.cos(q[:, 8])
    a_z = -L2 * c2
    b_x, b_y, b_z = -L1 - L2 * s2, -s1 * a_z, c1 * a_z - L0
    px = q[:, 0] + (((1 - 2 * (qy * qy + qz * qz)) * b_x + 2 * (qx * qy - qz * qw) * b_y)
                    + 2 * (qx * qz + qy * qw) * b_z)
    py = q[:, 1] + ((2 * (qx * qy + qz * qw) * b_x + (1 - 2 * (qx * qx + qz * qz)) * b_y)
                    + 2 * (qy * qz - qx * qw) * b_z)
    pz = q[:, 2] + ((2 * (qx * qz - qy * qw) * b_x + 2 * (qy * qz + qx * qw) * b_y)
                    + (1 - 2 * (qx * qx + qy * qy)) * b_z)
    dx, dy, dz = px - ed[:, 0], py - ed[:, 1], pz - ed[:, 2]
    ee = np.sqrt((dx * dx + dy * dy) + dz * dz)
    out["ee_err_max"] = np.max(ee, keepdims=True)
    out["ee_err_rms"] = np.sqrt(np.sum(ee * ee, keepdims=True) / n)
    return OUT.pack(**out)


@lru_cache(maxsize=1)
def _library() -> ctypes.CDLL:
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "qm_run_metrics.c"
        source.write_text(_SOURCE)
        lib = compiled_c_library(source, FLAGS)
    fn = lib.qm_run_metrics
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_void_p,
                   ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                   ctypes.c_void_p]
    return lib


class MetricsKernel:
    """The compiled metrics of runs against one desired trajectory (built once, reused;
    thread-safe: each call has its own output buffer); :func:`numpy_metrics` without a C
    compiler (``native=False``: always)."""

    def __init__(self, desired: np.ndarray, ee_desired: np.ndarray,
                 native: bool = True) -> None:
        if native and compiler() is None:
            note_no_compiler()
            native = False
        self._fn = _library().qm_run_metrics if native else None
        self.desired = np.ascontiguousarray(desired, dtype=float)
        self.ee_desired = np.ascontiguousarray(ee_desired, dtype=float)
        if self.desired.shape[1:] != (6,) or self.ee_desired.shape != (len(self.desired), 3):
            raise ValueError(f"desired must be (K, 6) and ee_desired (K, 3), got "
                             f"{self.desired.shape} and {self.ee_desired.shape}")
        rs = RECORD.slices["rotor_speed"]
        self._col = np.array([RECORD.slices["q"].start, rs.start, rs.stop - rs.start,
                              RECORD.index("W2_min"), RECORD.index("W_cmd_max")],
                             dtype=np.int64)
        if ctypes.sizeof(ctypes.c_long) != 8:  # the C side reads longs
            self._col = self._col.astype(np.dtype(f"i{ctypes.sizeof(ctypes.c_long)}"))

    def __call__(self, records: np.ndarray, k0: int, L0: float, L1: float, L2: float,
                 W_max: float, saturation: bool) -> np.ndarray:
        """:data:`OUT` of the runs' records (K x RECORD.size, C order, K <= len(desired))."""
        if records.ndim != 2 or records.shape[1] != RECORD.size \
                or not records.flags.c_contiguous or records.dtype != np.float64:
            raise ValueError(f"records must be a C-ordered float array (K, {RECORD.size}), "
                             f"got {records.shape} {records.dtype}")
        n = records.shape[0]
        if n > len(self.desired):
            raise ValueError(f"{n} records but a desired trajectory of {len(self.desired)}")
        if self._fn is None:
            return numpy_metrics(records, k0, self.desired, self.ee_desired, L0, L1, L2,
                                 W_max, saturation)
        par = np.array([L0, L1, L2, W_max, 1.0 if saturation else 0.0])
        out = np.empty(OUT.size)
        self._fn(records.ctypes.data, n, RECORD.size, self._col.ctypes.data, int(k0),
                 self.desired.ctypes.data, self.ee_desired.ctypes.data, par.ctypes.data,
                 out.ctypes.data)
        return out
