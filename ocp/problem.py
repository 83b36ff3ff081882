"""What the user asks for: end-effector tasks, costs and bounds of the whole-system OCP.

One :class:`Problem` for every aerial manipulator: a vehicle (:mod:`ocp.vehicle`, default the
paper's hand-derived model of ``params``) and its thruster actuation (:mod:`ocp.actuation`,
default the paper's "+" rotors).  State x = (q, v) (Pinocchio free flyer,
docs/conventions.md), controls u = (F_1..F_n [N], tau_1..tau_nj [N m]).  The objective over N
steps of dt = T / N is

    J = sum_k dt ( w_F ||F_k - F_h||^2 + w_tau ||tau_k - tau_h||^2 + w_v ||v_k||^2
                   + w_a ||a_k||^2 )                                 (effort, smoothness)
        + sum_targets ( w_p ||p_ee(x_k) - p*||^2 + w_R ||R_ee(x_k) - R*||_F^2 )
        + w_vN ||v_N||^2  (+ w_T T for a free final time)

with F_h, tau_h the static hover equilibrium (:func:`ocp.model.hover`) and a_k the
generalised acceleration (the smoothness term: stage-wise, so every solver keeps the stage
structure).  Bounds: F_min <= F_j <= F_max per thruster (default: the layout's, for the
paper 0 <= W_j <= W_max: F_max = b W_max^2), |tau_i| <= tau_max (default: the vehicle's
joint limits), joint angles, tilt (angle between z_B and Z), body height above a floor
(the end effector may go lower, down to ``ee_floor``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from qm_pin.infra import checks as C
from qm_pin.infra.errors import InputTypeError, QmPinError
from qm_pin.model.params import TABLE_II, Params
from qm_pin.model.thrusters import paper_layout

from .actuation import ThrusterActuation
from .lie import BASE_NV
from .model import hover
from .vehicle import Vehicle


#: Ceilings of a problem (docs/reliability.md, "Bad input"), defined in qm_pin.infra.checks.
MAX_KNOTS, MAX_HORIZON, MAX_LENGTH, MAX_FORCE = (C.MAX_KNOTS, C.MAX_HORIZON, C.MAX_LENGTH,
                                                 C.MAX_FORCE)
STEPS = ("euler", "rk4")


class OcpError(QmPinError):
    """An optimal control problem is ill-posed or its target cannot be reached."""


@dataclass(frozen=True)
class EndEffectorTarget:
    """End-effector position p* (m, in I) and optional orientation R* (R_I_ee) at a time.

    ``time`` (s) of None means the final time; otherwise the nearest knot is used.
    """

    position: tuple[float, float, float]
    time: float | None = None
    orientation: tuple[tuple[float, ...], ...] | None = None
    weight_position: float = 1e4
    weight_orientation: float = 1e2

    def knot(self, horizon: float, knots: int) -> int:
        """Knot index of this target on a grid of ``knots`` steps over ``horizon`` s."""
        if self.time is None:
            return knots
        return int(round(self.time / horizon * knots))


@dataclass(frozen=True)
class Weights:
    """Weights of the running and terminal costs (see the module docstring)."""

    thrust: float = 1.0            #: w_F, 1 / N^2 / s
    torque: float = 10.0           #: w_tau, 1 / (N m)^2 / s
    velocity: float = 0.01         #: w_v, on the whole v (m/s, rad/s)
    acceleration: float = 0.0      #: w_a, smoothness (m/s^2, rad/s^2)
    final_velocity: float = 100.0  #: w_vN
    time: float = 1.0              #: w_T, only with a free final time


@dataclass(frozen=True)
class Bounds:
    """Box and path bounds; None switches a path bound off.  Thrust and torque limits left
    None are the actuation's (per thruster from the layout, per joint from the vehicle):
    :class:`Problem` fills them in, so ``problem.bounds`` always holds the limits in use."""

    thrust_min: float | tuple[float, ...] | None = None  #: N, all rotors or one per rotor
    thrust_max: float | tuple[float, ...] | None = None  #: N
    torque_max: float | tuple[float, ...] | None = None  #: N m, all joints or one per joint
    joint_min: tuple[float, ...] | None = None  #: rad, one per joint
    joint_max: tuple[float, ...] | None = None  #: rad
    tilt_max: float | None = None             #: rad, angle between z_B and Z
    body_floor: float | None = None           #: m, lowest height of B's origin
    ee_floor: float | None = None             #: m, lowest height of the end effector

    @staticmethod
    def thrust_from_rotor_speed(p: Params, W_max: float | None = None) -> float:
        """F_max = b W_max^2 (N) for a rotor-speed limit (rad/s; default p.W_max)."""
        W = p.W_max if W_max is None else W_max
        return p.b * W * W


@dataclass(frozen=True)
class Problem:
    """A whole-system optimal control problem on the foundation's model."""

    targets: tuple[EndEffectorTarget, ...]
    horizon: float = 2.0                      #: T, s (initial guess if free_time)
    knots: int = 50                           #: N
    params: Params = TABLE_II
    x0: tuple[float, ...] | None = None       #: default: the vehicle at rest at its q0
    weights: Weights = Weights()
    bounds: Bounds = Bounds()
    step: str = "euler"                       #: 'euler' (semi-implicit) or 'rk4'
    stationary_final: bool = False            #: impose v_N = 0
    free_time: bool = False                   #: optimise T within time_bounds
    time_bounds: tuple[float, float] = (0.2, 10.0)
    name: str = "custom"
    vehicle: Vehicle | None = None            #: default: Vehicle.from_params(params)
    actuation: ThrusterActuation | None = None  #: default: the paper's rotors and arm

    def __post_init__(self) -> None:
        # types first, so that a wrong one fails here and not deep inside the vehicle models
        C.instance("params", self.params, Params, "a qm_pin.model.params.Params")
        if self.vehicle is not None:
            C.instance("vehicle", self.vehicle, Vehicle, "an ocp.vehicle.Vehicle")
        if self.actuation is not None:
            C.instance("actuation", self.actuation, ThrusterActuation,
                       "an ocp.actuation.ThrusterActuation")
        C.instance("bounds", self.bounds, Bounds)
        C.instance("weights", self.weights, Weights)
        C.integer("knots", self.knots, 2, MAX_KNOTS)
        C.number("horizon", self.horizon, 0.0, MAX_HORIZON, lo_open=True, unit="s")
        paper = Vehicle.from_params(self.params)
        if self.vehicle is None or (self.vehicle.params is not None
                                    and self.vehicle.params != self.params):
            # the paper's vehicle (re-derived when params change), with the paper's rotors
            old = self.actuation
            object.__setattr__(self, "vehicle", paper)
            if old is None or old.layout.name == paper_layout(self.params).name:
                tmax = paper.torque_max if old is None else old.torque_max
                object.__setattr__(self, "actuation",
                                   ThrusterActuation(paper_layout(self.params), tmax))
        if self.actuation is None and self.vehicle.params is not None:
            object.__setattr__(self, "actuation", ThrusterActuation(
                paper_layout(self.vehicle.params), self.vehicle.torque_max))
        if self.actuation is None:
            raise OcpError(f"vehicle '{self.vehicle.name}' needs its thruster actuation "
                           f"(Problem(actuation=...))")
        object.__setattr__(self, "bounds", _resolved(self.bounds, self.actuation))
        if self.x0 is None:
            object.__setattr__(self, "x0", tuple(self.vehicle.neutral_state()))
        else:
            object.__setattr__(self, "x0", tuple(float(v) for v in np.ravel(self.x0)))
        validate(self)

    @property
    def dt(self) -> float:
        return self.horizon / self.knots

    @property
    def nx(self) -> int:
        return self.vehicle.nx

    @property
    def nu(self) -> int:
        return self.actuation.nu

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub) on u: the bounds' overrides, else the actuation's limits."""
        b = self.bounds
        return self.actuation.bounds(b.thrust_min, b.thrust_max, b.torque_max)

    def with_(self, **changes) -> "Problem":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def validate(pb: Problem) -> None:
    """Clear one-line errors for a malformed problem (before any solver runs)."""
    _validate_types(pb)
    if pb.knots < 2:
        raise OcpError(f"the number of knots must be >= 2, got {pb.knots}")
    if not (math.isfinite(pb.horizon) and pb.horizon > 0):
        raise OcpError(f"the horizon must be a positive number of seconds, got {pb.horizon}")
    veh, act = pb.vehicle, pb.actuation
    if act.nv != veh.nv:
        raise OcpError(f"the actuation drives {act.n_joints} joints but vehicle '{veh.name}' "
                       f"has {veh.n_joints}")
    if len(pb.x0) != veh.nx or not np.all(np.isfinite(pb.x0)):
        raise OcpError(f"the initial state must be {veh.nx} finite numbers (q, v)")
    if not pb.targets:
        raise OcpError("the problem has no end-effector target")
    hover(veh, act)          # ActuationError when the thrusters cannot hold the vehicle
    b = pb.bounds
    try:
        lb, ub = pb.control_bounds()
    except ValueError:
        raise OcpError(f"thrust bounds need one value or {act.n_thrusters} (one per "
                       f"thruster), torque bounds one or {act.n_joints}") from None
    f_lo, f_hi = lb[act.thrust], ub[act.thrust]
    if np.any(f_hi <= f_lo) or np.any(f_lo < 0) or not np.all(np.isfinite(np.r_[lb, ub])):
        raise OcpError(f"thrust bounds must satisfy 0 <= min < max, got "
                       f"[{_fmt(f_lo)}, {_fmt(f_hi)}] N")
    if np.any(ub[act.torque] <= 0):
        raise OcpError(f"joint torque bounds must be positive, got {_fmt(ub[act.torque])} N m")
    for name, lim in (("joint_min", b.joint_min), ("joint_max", b.joint_max)):
        if lim is not None and len(lim) != veh.n_joints:
            raise OcpError(f"{name} needs {veh.n_joints} angles (one per joint), got {len(lim)}")
    for t in pb.targets:
        _validate_target(t, pb)


def _validate_types(pb: Problem) -> None:
    """Types and ranges of every field (InputError / InputTypeError naming the field)."""
    C.integer("knots", pb.knots, 2, MAX_KNOTS)
    C.number("horizon", pb.horizon, 0.0, MAX_HORIZON, lo_open=True, unit="s")
    C.instance("params", pb.params, Params, "a qm_pin.model.params.Params")
    C.vector("x0", pb.x0, pb.vehicle.nx)
    C.instance("weights", pb.weights, Weights)
    C.instance("bounds", pb.bounds, Bounds)
    C.choice("step", pb.step, STEPS)
    C.flag("stationary_final", pb.stationary_final)
    C.flag("free_time", pb.free_time)
    lo, hi = C.vector("time_bounds", pb.time_bounds, 2)
    C.number("time_bounds[0]", lo, 0.0, MAX_HORIZON, lo_open=True, unit="s")
    C.number("time_bounds[1]", hi, lo, MAX_HORIZON, lo_open=True, unit="s")
    if not isinstance(pb.targets, (tuple, list)):
        raise InputTypeError(f"targets must be a tuple of EndEffectorTarget, got "
                             f"{type(pb.targets).__name__}")
    for t in pb.targets:
        C.instance("targets[...]", t, EndEffectorTarget)
        if t.time is not None:
            C.number("target time", t.time, 0.0, MAX_HORIZON, unit="s")
        C.number("weight_position", t.weight_position, 0.0, 1e12)
        C.number("weight_orientation", t.weight_orientation, 0.0, 1e12)
    for f in fields(Weights):
        C.number(f"weights.{f.name}", getattr(pb.weights, f.name), 0.0, 1e12)
    b = pb.bounds
    for name, lo, lo_open in (("thrust_min", -MAX_FORCE, False),
                              ("thrust_max", -MAX_FORCE, False), ("torque_max", 0.0, True)):
        value = getattr(b, name)
        values = value if isinstance(value, (tuple, list, np.ndarray)) else (value,)
        for i, v in enumerate(values):
            label = f"bounds.{name}" + (f"[{i}]" if len(values) > 1 else "")
            C.number(label, v, lo, MAX_FORCE, lo_open=lo_open,
                     unit="N m" if name == "torque_max" else "N")
    if b.tilt_max is not None:
        C.number("bounds.tilt_max", b.tilt_max, 0.0, math.pi, lo_open=True, unit="rad")
    for name in ("body_floor", "ee_floor"):
        if getattr(b, name) is not None:
            C.number(f"bounds.{name}", getattr(b, name), -MAX_LENGTH, MAX_LENGTH, unit="m")
    for name in ("joint_min", "joint_max"):
        if getattr(b, name) is not None:
            C.vector(f"bounds.{name}", getattr(b, name), pb.vehicle.n_joints)


def _validate_target(t: EndEffectorTarget, pb: Problem) -> None:
    try:
        p = np.asarray(t.position, dtype=float)
        R = None if t.orientation is None else np.asarray(t.orientation, dtype=float)
    except (TypeError, ValueError):
        raise OcpError(f"end-effector target must be 3 numbers (m) and an optional 3x3 "
                       f"rotation, got {t.position!r}, {t.orientation!r}") from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OcpError(f"end-effector target must be 3 finite numbers (m), got {t.position}")
    if np.max(np.abs(p)) > MAX_LENGTH:
        raise OcpError(f"end-effector target must lie within {MAX_LENGTH:g} m of the origin "
                       f"on each axis, got {t.position}")
    if t.time is not None and not (0 < t.time <= pb.horizon):
        raise OcpError(f"via-point time {t.time} s is outside the horizon (0, {pb.horizon}] s")
    if pb.bounds.ee_floor is not None and p[2] < pb.bounds.ee_floor - 1e-9:
        raise OcpError(f"end-effector target z = {p[2]:.3f} m is below the floor "
                       f"({pb.bounds.ee_floor:.3f} m): unreachable")
    if R is not None:
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise OcpError("end-effector orientation must be a 3x3 rotation matrix")
    _check_reach(t, p, pb)


def _check_reach(t: EndEffectorTarget, p: np.ndarray, pb: Problem) -> None:
    """Refuse a target that no motion within the thrust limits reaches in time (a bound,
    not a guess).  With m the total mass, F = sum of the thrusters' upper limits, g the
    gravity acceleration and R = r_body + r_ee (:meth:`ocp.vehicle.Vehicle.extent`) a bound
    on |p_ee - p_com|, the centre of mass obeys m a_com = f_thrust + m g_I with
    |f_thrust| <= F (joint torques are internal), so at time t

        |p_ee(t) - p_ee(0) - g_I t^2 / 2| <= F t^2 / (2 m) + |v_com(0)| t + 2 R,

    with |v_com(0)| <= |v_B| + (|w_B| + sum |dq_j|) R at the start.  Not applied when the
    thrusts cannot carry the weight (F < m g): then every target falls out of reach, and the
    solver's report of the violated constraint says more (tests/test_csolver.py)."""
    veh, act = pb.vehicle, pb.actuation
    if t.time is not None:
        time = t.knot(pb.horizon, pb.knots) * pb.dt
    else:
        time = pb.time_bounds[1] if pb.free_time else pb.horizon
    m, r_body, r_ee = veh.extent()
    R = r_body + r_ee
    x0 = np.asarray(pb.x0, dtype=float)
    q0, v0 = x0[:veh.nq], x0[veh.nq:]
    weight = float(np.linalg.norm(veh.gravity(q0)[0:3]))      # m g, N
    F = float(np.sum(pb.control_bounds()[1][act.thrust]))
    if F < weight:
        return
    v_com = float(np.linalg.norm(v0[0:3]) + (np.linalg.norm(v0[3:BASE_NV])
                                             + np.abs(v0[BASE_NV:]).sum()) * R)
    fall = np.array([0.0, 0.0, -0.5 * weight / m * time ** 2])   # Z up (docs/conventions.md)
    p_ee0 = np.array(veh.ee_position(q0)).ravel()
    d = float(np.linalg.norm(p - p_ee0 - fall))
    reach = 0.5 * F / m * time ** 2 + v_com * time + 2 * R
    if d > reach:
        raise OcpError(
            f"end-effector target {tuple(float(f'{c:.4g}') for c in p)} m at t = {time:.3g} s "
            f"is outside the workspace: {d:.3g} m from where the end effector falls to by "
            f"then, while {F:.3g} N of thrust on {m:.3g} kg and {R:.3g} m of vehicle reach "
            f"at most {reach:.3g} m (|p - p_fall| <= F t^2 / (2 m) + |v0| t + 2 R)")


def _resolved(b: Bounds, act: ThrusterActuation) -> Bounds:
    """``b`` with thrust and torque limits left None filled from the actuation (a number when
    every thruster or joint has the same limit, else one per thruster or joint)."""
    lb, ub = act.bounds()

    def value(a: np.ndarray):
        return float(a[0]) if np.all(a == a[0]) else tuple(float(v) for v in a)

    changes = {}
    if b.thrust_min is None:
        changes["thrust_min"] = value(lb[act.thrust])
    if b.thrust_max is None:
        changes["thrust_max"] = value(ub[act.thrust])
    if b.torque_max is None:
        changes["torque_max"] = value(ub[act.torque])
    return replace(b, **changes) if changes else b


def _fmt(a: np.ndarray) -> str:
    """One number when all entries agree, else the list."""
    a = np.atleast_1d(a)
    return f"{a[0]:g}" if np.all(a == a[0]) else str([float(f"{v:.4g}") for v in a])


def rotation_from_rpy_deg(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) from ZYX angles in degrees."""
    from qm_pin.model.kinematics import R_IB_from_euler

    return np.asarray(R_IB_from_euler(*np.radians([roll, pitch, yaw])), dtype=float)
