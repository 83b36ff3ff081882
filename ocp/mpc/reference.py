"""References of the MPC: an optimal trajectory, or an end-effector target alone.

A reference gives, at any time t >= 0, a state x_ref (q, v), a control u_ref and an
end-effector position p_ee_ref (m, in I):

* :class:`TrajectoryReference` (an ``ocp`` optimum or its ``trajectory.npz``): states
  interpolated linearly between the knots (quaternion normalised), controls piecewise
  constant as the OCP holds them, the end effector linearly between the optimal knots (the
  optimal path as a polyline); after the final time the final state at rest, the last
  control, the final end-effector point.
* :class:`RegulationReference`: the start configuration moved so that its end effector is
  at the target, at rest, the hover controls; the end effector at the target.
* :class:`QuinticReference`: the paper's scenario (Section IV, :mod:`qm_pin.sim.trajectory`):
  X, Y, Z, psi, th1, th2 along their quintics, the body level (roll and pitch 0: the MPC
  picks its own attitude, lightly weighted), velocities from the quintics' derivatives,
  the hover controls, and the end effector where the forward kinematics put it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qm_pin.infra.errors import InputError

from ..model import hover
from ..problem import Problem
from ..results import Solution


class TrajectoryReference:
    """An optimal motion as a reference (see module docstring)."""

    kind = "trajectory"
    #: Weight scale of the configuration and control errors after the final time.
    AFTER_SCALE = 0.01

    def __init__(self, t: np.ndarray, X: np.ndarray, U: np.ndarray, ee: np.ndarray,
                 problem: Problem) -> None:
        self.t = np.asarray(t, dtype=float)
        self.X = np.asarray(X, dtype=float).copy()
        quat = self.X[:, 3:7]
        for k in range(1, len(quat)):          # one hemisphere (for the interpolation)
            if quat[k] @ quat[k - 1] < 0:
                quat[k] *= -1
        self.U = np.asarray(U, dtype=float)
        self.ee = np.asarray(ee, dtype=float)
        self.problem = problem
        self.t_end = float(self.t[-1])
        self.knot_dt = float(self.t[1] - self.t[0])
        self.x_final, self.u_final = _rest_at(problem, self.X[-1], self.ee[-1])

    @classmethod
    def from_solution(cls, sol: Solution) -> "TrajectoryReference":
        return cls(sol.t, sol.X, sol.U, sol.ee_position(), sol.problem)

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, u) where an episode starts: the optimum's first state and control."""
        return self.X[0].copy(), self.U[0].copy()

    def scale(self, times: np.ndarray) -> np.ndarray:
        """Weight scale s_k of the configuration and control errors (model.ref_layout)."""
        return np.where(np.asarray(times) >= self.t_end, self.AFTER_SCALE, 1.0)

    def moving(self, times: np.ndarray) -> np.ndarray:
        """True where the reference moves (before its final time), False where it holds."""
        return np.asarray(times) < self.t_end

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_ref (K, nx), u_ref (K, nu), p_ee_ref (K, 3)) at ``times`` (s)."""
        times = np.asarray(times, dtype=float).ravel()
        h, N = self.knot_dt, len(self.U)
        s = np.clip(times / h, 0.0, N)
        k = np.minimum(np.floor(s).astype(int), N - 1)
        a = (s - k)[:, None]
        X = (1 - a) * self.X[k] + a * self.X[k + 1]
        X[:, 3:7] /= np.linalg.norm(X[:, 3:7], axis=1, keepdims=True)
        ee = (1 - a) * self.ee[k] + a * self.ee[k + 1]
        U = self.U[np.minimum(np.floor(times / h + 1e-9).astype(int), N - 1)]
        after = times >= self.t_end
        if np.any(after):
            X[after] = self.x_final
            U[after] = self.u_final
            ee[after] = self.ee[-1]
        return X, U, ee


def _rest_at(pb: Problem, x_end: np.ndarray, ee_end: np.ndarray):
    """A static equilibrium with the end effector at ``ee_end``: level, the final yaw and
    joint angles, at rest, base placed under the end effector; its hover controls."""
    from qm_pin.model.kinematics import R_IB_from_euler
    from qm_pin.model.lie import euler_zyx_deg

    import pinocchio as pin

    veh = pb.vehicle
    x = np.asarray(x_end, dtype=float).copy()
    yaw = np.radians(euler_zyx_deg(x[None, :veh.nq])[0, 2])
    R = np.asarray(R_IB_from_euler(0.0, 0.0, yaw), dtype=float)
    x[3:7] = pin.Quaternion(R).coeffs()
    x[veh.nq:] = 0.0
    ee = np.array(veh.ee_position(x[:veh.nq])).ravel()
    x[0:3] += np.asarray(ee_end) - ee
    return x, hover_at(pb, x[:veh.nq])


def hover_at(pb: Problem, q: np.ndarray) -> np.ndarray:
    """Controls that hold the vehicle at rest at a level configuration q."""
    return pb.actuation.hover(pb.vehicle.gravity(q))


class RegulationReference:
    """Hold the end effector at a target (see module docstring)."""

    kind = "regulation"

    def __init__(self, problem: Problem, target) -> None:
        veh = problem.vehicle
        self.problem = problem
        self.target = np.asarray(target, dtype=float).ravel()
        x = np.asarray(problem.x0, dtype=float).copy()
        x[veh.nq:] = 0.0
        ee0 = np.array(veh.ee_position(x[:veh.nq])).ravel()
        x[0:3] += self.target - ee0
        self.x_goal = x
        self.u_goal = hover(veh, problem.actuation)
        self.t_end = 0.0

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, u) where an episode starts: the problem's x0, hovering."""
        return np.asarray(self.problem.x0, dtype=float).copy(), self.u_goal.copy()

    def scale(self, times: np.ndarray) -> np.ndarray:
        return np.ones(np.asarray(times).size)

    def moving(self, times: np.ndarray) -> np.ndarray:
        return np.zeros(np.asarray(times).size, bool)

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = np.asarray(times).size
        return (np.tile(self.x_goal, (n, 1)), np.tile(self.u_goal, (n, 1)),
                np.tile(self.target, (n, 1)))


def load_trajectory(path: str | Path, problem: Problem) -> TrajectoryReference:
    """A ``trajectory.npz`` of ``qm-pin optimize`` as a reference for ``problem``'s vehicle.

    :class:`InputError` (one line) for a missing or unreadable file, a file of another
    vehicle, or arrays of the wrong shape.
    """
    from qm_pin.infra.checks import read_npz

    path = Path(path)
    need = ("t", "q", "v", "thrust", "joint_torque", "ee_position")
    data = read_npz(path, "trajectory file", InputError, numeric=need)
    missing = [k for k in need if k not in data]
    if missing:
        raise InputError(f"{path} is not a trajectory of qm-pin optimize: it lacks "
                         f"{', '.join(missing)}")
    veh, act = problem.vehicle, problem.actuation
    name = str(data.get("vehicle", veh.name))
    sha = str(data.get("urdf_sha256", veh.urdf_sha256))
    if name != veh.name or sha != veh.urdf_sha256:
        raise InputError(f"{path} is a trajectory of vehicle '{name}', not of "
                         f"'{veh.name}' (give the vehicle it was optimised for)")
    t, q, v = data["t"], data["q"], data["v"]
    K = len(t)
    if K < 2 or q.shape != (K, veh.nq) or v.shape != (K, veh.nv) or \
            data["thrust"].shape != (K - 1, act.n_thrusters) or \
            data["joint_torque"].shape != (K - 1, act.n_joints) or \
            data["ee_position"].shape != (K, 3):
        raise InputError(f"{path}: arrays of the wrong shape for vehicle '{veh.name}' (need "
                         f"t (K,), q (K, {veh.nq}), v (K, {veh.nv}), thrust (K-1, "
                         f"{act.n_thrusters}), joint_torque (K-1, {act.n_joints}))")
    arrays = [t, q, v, data["thrust"], data["joint_torque"], data["ee_position"]]
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise InputError(f"{path}: the trajectory has non-finite values")
    dt = np.diff(t)
    if np.any(dt <= 0) or np.ptp(dt) > 1e-9 * max(1.0, t[-1]) or abs(t[0]) > 1e-12:
        raise InputError(f"{path}: the times must start at 0 and be evenly spaced")
    X = np.hstack([q, v])
    U = np.hstack([data["thrust"], data["joint_torque"]])
    return TrajectoryReference(t, X, U, data["ee_position"], problem)


class QuinticReference:
    """The paper's quintic scenario as an MPC reference (see module docstring)."""

    kind = "paper quintics"

    def __init__(self, problem: Problem, duration: float = 5.0) -> None:
        from qm_pin.sim.trajectory import paper_reference

        self.problem = problem
        self.quintics = paper_reference(duration)
        self.t_end = float(self.quintics.t_end)
        self.u_goal = hover(problem.vehicle, problem.actuation)

    def _states(self, times: np.ndarray) -> np.ndarray:
        c = self.quintics.values(times, 0)
        dc = self.quintics.values(times, 1)
        veh = self.problem.vehicle
        X = np.zeros((len(times), veh.nx))
        psi = c[:, 3]
        X[:, 0:3] = c[:, 0:3]
        X[:, 5], X[:, 6] = np.sin(psi / 2), np.cos(psi / 2)      # quaternion (x, y, z, w)
        X[:, 7:9] = c[:, 4:6]
        cos, sin = np.cos(psi), np.sin(psi)                       # v_B = R_z(psi)^T p_dot
        X[:, 9] = cos * dc[:, 0] + sin * dc[:, 1]
        X[:, 10] = -sin * dc[:, 0] + cos * dc[:, 1]
        X[:, 11] = dc[:, 2]
        X[:, 14] = dc[:, 3]                                       # w_B = (0, 0, psi_dot)
        X[:, 15:17] = dc[:, 4:6]
        return X

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        return self._states(np.array([0.0]))[0], self.u_goal.copy()

    def scale(self, times: np.ndarray) -> np.ndarray:
        return np.ones(np.asarray(times).size)

    def moving(self, times: np.ndarray) -> np.ndarray:
        return np.asarray(times) < self.t_end

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        times = np.asarray(times, dtype=float).ravel()
        X = self._states(times)
        f = _ee_map(self.problem, len(times))
        ee = np.array(f(X[:, :self.problem.vehicle.nq].T)).T
        return X, np.tile(self.u_goal, (len(times), 1)), ee


def _ee_map(pb: Problem, n: int):
    import casadi as ca

    q = ca.SX.sym("q", pb.vehicle.nq)
    return ca.Function("p_ee", [q], [pb.vehicle.ee_position(q)]).map(n)
