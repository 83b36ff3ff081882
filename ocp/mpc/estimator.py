"""Offset-free tracking: a constant generalised-force disturbance estimated from prediction error.

Over one control period T the prediction model (:func:`ocp.mpc.model.step_function`, RK4
with ``substeps`` steps) takes the previous measured state, the control applied and the
current estimate d to a predicted state x_hat.  The measured velocity differs from the
predicted one by, to first order, ``dv = T M(q)^-1 (d_true - d)`` (the acceleration is
affine in the generalised force), so

    d <- d + gain * D(q) M(q) (v_meas - v_hat) / T,        D(q) = diag(R_IB, I, I)

(D turns the base force from B into I, where a payload or a mass error is a constant force).
``gain`` in (0, 1] is the fraction of the error corrected per period: a first-order filter
of time constant about T / gain against measurement noise.  With d in the prediction model
a constant unknown force (payload, mass or thrust-constant error) leaves no steady error:
at a steady state the prediction error is zero only when d equals it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from qm_pin.infra.compile import InPlaceCall, compiled

from .. import lie
from ..vehicle import Vehicle
from ..actuation import ThrusterActuation
from . import model as Mo


def _innovation_function(vehicle: Vehicle, act: ThrusterActuation, substeps: int,
                         T: float) -> ca.Function:
    NX, nq, nv = vehicle.nx, vehicle.nq, vehicle.nv
    x_prev, u, d, x_now = (ca.SX.sym("x_prev", NX), ca.SX.sym("u", act.nu),
                           ca.SX.sym("d", Mo.disturbance_size(vehicle)),
                           ca.SX.sym("x_now", NX))
    F = Mo.step_function(vehicle, act, "rk4")
    x = x_prev
    for _ in range(substeps):
        x = F(x, u, d, T / substeps)
    q = x_now[:nq]
    Minv = Mo.mass_matrix_function(vehicle)(q)
    dv = x_now[nq:] - x[nq:]
    force = ca.solve(Minv, dv / T)
    R_IB = lie.quat_to_R(q[3:7])
    out = ca.vertcat(ca.mtimes(R_IB, force[0:3]), force[3:nv])
    return ca.Function("mpc_innovation", [x_prev, u, d, x_now], [out])


class DisturbanceEstimator:
    """d (force in I, moment in B, joint torques) updated once per control period."""

    def __init__(self, vehicle: Vehicle, act: ThrusterActuation, period: float,
                 gain: float = 0.3, substeps: int = 2, compile_c: bool = True) -> None:
        f = _innovation_function(vehicle, act, substeps, period)
        if compile_c:
            f = compiled(f, f"mpc-innovation|{vehicle.key}|{period}", ("-O2",),
                         fallback=True)
        self.gain = float(gain)
        self.d = np.zeros(Mo.disturbance_size(vehicle))
        self._in = [np.zeros(vehicle.nx), np.zeros(act.nu), self.d, np.zeros(vehicle.nx)]
        self._out = np.zeros(Mo.disturbance_size(vehicle))
        self._eval = InPlaceCall(f, self._in, [self._out])

    def update(self, x_prev: np.ndarray, u: np.ndarray, x_now: np.ndarray) -> np.ndarray:
        """One period's correction; returns the new estimate (a view, do not keep)."""
        if np.all(self.gain == 0.0):
            return self.d
        self._in[0][:], self._in[1][:], self._in[3][:] = x_prev, u, x_now
        self._eval()
        if np.all(np.isfinite(self._out)):
            self.d += self.gain * self._out
        return self.d
