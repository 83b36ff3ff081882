"""Thruster actuation of the OCP (as Crocoddyl's ``ActuationModelFloatingBaseThrusters``).

Controls ``u = [f (n_thrusters), tau_j (n_joints)]``: thruster forces (N) and pass-through
joint torques (N m).  The generalised force on v is

    tau(u) = S u,   S = [[A, 0], [0, I]],

with A (6 x n_thrusters) the allocation matrix of the layout
(:func:`qm_pin.model.thrusters.allocation_matrix`: the body wrench [F_B; M_B] about B's origin,
in B, which is exactly the free flyer's generalised force).  For the paper's "+" layout
this is eqs. 48-52 with ``F_j = b W_j^2`` (no rotor gyroscopic term: with thrusts as
controls the rotor speeds' signs are not modelled).  Per-thruster limits come from the
layout, per-joint torque limits from the vehicle (or given).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from qm_pin.infra.errors import QmPinError
from qm_pin.model.params import TABLE_II, Params
from qm_pin.model.thrusters import ThrusterLayout, allocation_matrix, paper_layout

from .lie import BASE_NV


class ActuationError(QmPinError, ValueError):
    """The actuation cannot drive the vehicle (sizes, limits, or it cannot hover)."""


@dataclass(frozen=True)
class ThrusterActuation:
    """Thrusters on the base plus one torque per joint (see module docstring)."""

    layout: ThrusterLayout
    torque_max: tuple[float, ...]       #: N m per joint, |tau_i| <= torque_max[i]

    def __post_init__(self) -> None:
        if self.layout.n < 1:
            raise ActuationError("the thruster layout has no thruster")
        if any(not (np.isfinite(t) and t > 0) for t in self.torque_max):
            raise ActuationError(f"joint torque limits must be positive, got {self.torque_max}")

    @property
    def n_thrusters(self) -> int:
        return self.layout.n

    @property
    def n_joints(self) -> int:
        return len(self.torque_max)

    @property
    def nu(self) -> int:
        return self.n_thrusters + self.n_joints

    @property
    def nv(self) -> int:
        return BASE_NV + self.n_joints

    @property
    def thrust(self) -> slice:
        """Slice of the thruster forces in u."""
        return slice(0, self.n_thrusters)

    @property
    def torque(self) -> slice:
        """Slice of the joint torques in u."""
        return slice(self.n_thrusters, self.nu)

    @property
    def allocation(self) -> np.ndarray:
        """A (6 x n_thrusters): base wrench [F_B; M_B] = A f."""
        return allocation_matrix(self.layout)

    @property
    def matrix(self) -> np.ndarray:
        """S (nv x nu) with tau = S u."""
        S = np.zeros((self.nv, self.nu))
        S[:BASE_NV, self.thrust] = self.allocation
        S[BASE_NV:, self.torque] = np.eye(self.n_joints)
        return S

    def bounds(self, thrust_min=None, thrust_max=None, torque_max=None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub) on u: the layout's and joints' limits, each overridable (scalar or array)."""
        f_lo = self.layout.f_min if thrust_min is None else np.broadcast_to(
            np.asarray(thrust_min, dtype=float), (self.n_thrusters,))
        f_hi = self.layout.f_max if thrust_max is None else np.broadcast_to(
            np.asarray(thrust_max, dtype=float), (self.n_thrusters,))
        t_hi = np.asarray(self.torque_max, dtype=float) if torque_max is None else \
            np.broadcast_to(np.asarray(torque_max, dtype=float), (self.n_joints,))
        return np.r_[f_lo, -t_hi], np.r_[f_hi, t_hi]

    def hover(self, gravity: np.ndarray) -> np.ndarray:
        """u_h with S u_h = g (the generalised gravity at the start): least-norm thrusts.

        Raises :class:`ActuationError` when no thrust vector holds the base (e.g. fewer
        than four independent thrust directions and moments).
        """
        g = np.asarray(gravity, dtype=float).ravel()
        if g.size != self.nv:
            raise ActuationError(f"the actuation drives {self.n_joints} joints but the vehicle "
                                 f"has {g.size - BASE_NV}")
        A = self.allocation
        rows = np.flatnonzero(np.any(A != 0.0, axis=1))   # wrench axes the thrusters reach
        A_r, g_r = A[rows], g[:BASE_NV][rows]
        if A_r.shape[0] == A_r.shape[1] and np.linalg.matrix_rank(A_r) == A_r.shape[0]:
            f_h = np.linalg.solve(A_r, g_r)               # square (the paper's quadrotor)
        else:
            f_h = np.linalg.lstsq(A_r, g_r, rcond=None)[0]
        residual = np.max(np.abs(A @ f_h - g[:BASE_NV]))
        if residual > 1e-9 * max(1.0, np.abs(g).max()):
            raise ActuationError(
                f"the {self.n_thrusters} thrusters of '{self.layout.name}' cannot hold the "
                f"vehicle at hover (wrench residual {residual:.3g}; need thrust along and "
                f"moments about every axis that gravity loads)")
        return np.r_[f_h, g[BASE_NV:]]


@lru_cache(maxsize=8)
def paper_actuation(p: Params = TABLE_II, torque_max: float | None = None
                    ) -> ThrusterActuation:
    """The paper's four rotors ("+" layout, :func:`qm_pin.model.thrusters.paper_layout`) and arm."""
    from .vehicle import Vehicle

    veh = Vehicle.from_params(p)
    tmax = veh.torque_max if torque_max is None else (float(torque_max),) * veh.n_joints
    return ThrusterActuation(paper_layout(p), tmax)


def actuation_for(layout: ThrusterLayout, vehicle, torque_max=None) -> ThrusterActuation:
    """The thruster actuation of ``layout`` on ``vehicle`` (its joints' effort limits)."""
    tmax = vehicle.torque_max if torque_max is None else tuple(
        np.broadcast_to(np.asarray(torque_max, dtype=float), (vehicle.n_joints,)))
    return ThrusterActuation(layout, tuple(float(t) for t in tmax))
