"""The plant of the MPC episodes over one control period: :func:`make_plant`.

The paper's vehicle (:class:`Plant`): the Pinocchio plant of :mod:`qm_pin.sim`.  The
controller's thrusts F_j become rotor speeds with the controller's *nominal* rotor
constant, ``W_j = sqrt(F_j / b)``, held over the control period (zero-order hold) together
with the joint torques; the plant integrates ``period / dt`` RK4 steps of
:func:`qm_pin.sim.plant.runtime_step` (pin.aba's CasADi port, gyroscopic and drag terms,
joint friction) with its own parameters, payload, motor lag and saturation as the runtime
vector theta (:data:`qm_pin.sim.layout.PLANT`).  One compiled function per (period, dt).

A URDF vehicle (:class:`UrdfPlant`): built from the same URDF and thruster file as the
controller's model, but computed independently of it: RK4 steps of ``dt`` on Pinocchio's own
``pin.aba`` and ``pin.integrate`` on the URDF's Pinocchio model (the controller's model is
:mod:`qm_pin.model.multibody`'s CasADi ABA), with per thruster j the rotor speed
``W_j = sqrt(F_j / c_f,j)`` of the nominal thrust constant, saturation of W_j at
``[sqrt(f_min,j / c_f,j), sqrt(f_max,j / c_f,j)]``, an optional first-order lag
``W_m_dot = (W - W_m) / lag``, and the body wrench of
:func:`qm_pin.model.thrusters.allocation_matrix` with the plant's thrust constants (``[F_B; M_B] = A
diag(c_f) W_m^2``).  No joint friction and no rotor gyroscopic term (a thruster file has no rotor
inertia).

Model error (:class:`PlantError`), unknown to the controller: masses and inertias scaled,
an end-effector point mass, the rotor constant b (every c_f) scaled, a first-order motor lag;
and measurement noise on the state the controller sees.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from qm_pin.infra import checks as C
from qm_pin.infra.compile import InPlaceCall, compiled
from qm_pin.infra.errors import InputError
from qm_pin.model.params import Params
from qm_pin.sim.layout import PLANT
from qm_pin.sim.plant import PlantConfig, plant_inputs, rk4_step, runtime_step
from qm_pin.model.thrusters import ThrusterLayout, allocation_matrix, rotor_speeds

#: Plant state of an episode of the paper's vehicle: q (9), v (8), rotor speeds W_m (4).
NS = 21


@dataclass(frozen=True)
class PlantError:
    """What the plant has and the controller does not know.

    mass_scale: every mass (body and links) times this; inertia_scale: every inertia
    (body, and the links through their masses) times this; payload: kg at the end effector;
    b_scale: the rotor thrust constant (of every thruster) times this (drag constant
    unchanged); motor_lag: s (first-order rotor-speed lag) or None; saturation: rotor speeds
    clipped to their limits; base: the paper's vehicle only, the plant's parameters before
    the scales (``--plant-params TOML``, as ``qm-pin simulate``'s), default the controller's.
    """

    base: Params | None = None   #: the plant's own parameters (None: the controller's)
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    payload: float = 0.0
    b_scale: float = 1.0
    motor_lag: float | None = None
    saturation: bool = True

    def __post_init__(self) -> None:
        if self.base is not None:
            C.instance("base", self.base, Params, "a qm_pin.model.params.Params")
        C.number("mass_scale", self.mass_scale, 0.1, 10.0)
        C.number("inertia_scale", self.inertia_scale, 0.1, 10.0)
        C.number("payload", self.payload, 0.0, 10.0, unit="kg")
        C.number("b_scale", self.b_scale, 0.1, 10.0)
        if self.motor_lag is not None:
            C.number("motor_lag", self.motor_lag, 0.0, 1.0, lo_open=True, unit="s")
        C.flag("saturation", self.saturation)

    def params(self, p: Params) -> Params:
        """The plant's parameters from the controller's ``p`` (or ``base``)."""
        p = p if self.base is None else self.base
        s, i = self.mass_scale, self.inertia_scale
        return p.replace(m=p.m * s, m0=p.m0 * s, m1=p.m1 * s, m2=p.m2 * s,
                         Ix=p.Ix * s * i, Iy=p.Iy * s * i, Iz=p.Iz * s * i, b=p.b * self.b_scale)

    def as_dict(self) -> dict:
        return {"base": None if self.base is None else self.base.as_dict(),
                "mass_scale": self.mass_scale, "inertia_scale": self.inertia_scale,
                "payload_kg": self.payload, "b_scale": self.b_scale,
                "motor_lag_s": self.motor_lag, "saturation": self.saturation}


@dataclass(frozen=True)
class Noise:
    """Gaussian measurement noise (standard deviations) on the state the controller sees."""

    position: float = 0.0   #: m, each axis of p_I
    attitude: float = 0.0   #: rad, rotation vector in B
    joints: float = 0.0     #: rad
    velocity: float = 0.0   #: m/s and rad/s, every entry of v
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position", "attitude", "joints", "velocity"):
            C.number(name, getattr(self, name), 0.0, 1.0)
        C.integer("seed", self.seed, 0, 2 ** 32 - 1)

    @property
    def on(self) -> bool:
        return any(getattr(self, n) > 0 for n in ("position", "attitude", "joints",
                                                  "velocity"))

    def as_dict(self) -> dict:
        return {"position_m": self.position, "attitude_rad": self.attitude,
                "joints_rad": self.joints, "velocity": self.velocity, "seed": self.seed}


def _period_function(n_sub: int, dt: float) -> ca.Function:
    s, W = ca.SX.sym("s", NS), ca.SX.sym("W", 4)
    tau, theta = ca.SX.sym("tau", 2), ca.SX.sym("theta", PLANT.size)
    q, v, W_m = runtime_step(theta, s[0:9], s[9:17], s[17:21], W, tau, dt)
    one = ca.Function("plant_step", [s, W, tau, theta], [ca.vertcat(q, v, W_m)])
    acc = one.mapaccum("plant_acc", n_sub)
    s0, Wm, taum = ca.MX.sym("s0", NS), ca.MX.sym("W", 4), ca.MX.sym("tau", 2)
    th = ca.MX.sym("theta", PLANT.size)
    traj = acc(s0, ca.repmat(Wm, 1, n_sub), ca.repmat(taum, 1, n_sub),
               ca.repmat(th, 1, n_sub))
    return ca.Function(f"mpc_plant_{n_sub}", [s0, Wm, taum, th], [traj])


class Plant:
    """The plant over one control period: ``advance(W, tau)`` returns the states at the
    ends of its ``n_sub`` RK4 steps (n_sub x 21) and keeps the last."""

    def __init__(self, p_ctrl: Params, error: PlantError, n_sub: int, dt: float,
                 compile_c: bool = True) -> None:
        self.params = error.params(p_ctrl)
        cfg = PlantConfig(saturation=error.saturation, motor_lag=error.motor_lag,
                          payload=error.payload)
        self.theta = plant_inputs(self.params, cfg)
        f = _period_function(n_sub, dt)
        if compile_c:
            f = compiled(f, "mpc-plant", ("-O2",), fallback=True)
        self.s = np.zeros(NS)
        self.W, self.tau = np.zeros(4), np.zeros(2)
        self.traj = np.zeros((n_sub, NS))
        self._eval = InPlaceCall(f, [self.s, self.W, self.tau, self.theta], [self.traj])
        self.W_max = self.params.W_max if error.saturation else np.inf
        self.b_nominal = p_ctrl.b
        self.rotors = slice(17, NS)          #: the rotor speeds W_m in the state

    def speeds(self, F: np.ndarray) -> np.ndarray:
        """Rotor speed commands of thrusts F with the controller's rotor constant."""
        return np.sqrt(np.maximum(F, 0.0) / self.b_nominal)

    def reset(self, q: np.ndarray, v: np.ndarray, W: np.ndarray) -> None:
        self.s[:] = np.r_[q, v, W]

    def advance(self, W: np.ndarray, tau: np.ndarray) -> np.ndarray:
        self.W[:], self.tau[:] = W, tau
        self._eval()
        self.s[:] = self.traj[-1]
        return self.traj


def urdf_plant_model(model, ee_frame: str, error: PlantError):
    """A copy of the Pinocchio ``model`` with the plant's masses, inertias and payload."""
    import pinocchio as pin

    m = pin.Model(model)
    s, i = error.mass_scale, error.inertia_scale
    for j in range(1, m.njoints):
        body = m.inertias[j]
        m.inertias[j] = pin.Inertia(body.mass * s, body.lever, body.inertia * s * i)
    if error.payload > 0.0:
        frame = m.frames[m.getFrameId(ee_frame)]
        m.inertias[frame.parentJoint] = m.inertias[frame.parentJoint] + pin.Inertia(
            error.payload, np.array(frame.placement.translation), np.zeros((3, 3)))
    return m


class UrdfPlant:
    """The plant of a URDF vehicle over one control period (see module docstring); the same
    interface as :class:`Plant`: state s = (q, v, W_m), ``advance(W, tau)``."""

    def __init__(self, vehicle, layout: ThrusterLayout, error: PlantError, n_sub: int,
                 dt: float) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = urdf_plant_model(vehicle.pin_model, vehicle.ee_frame, error)
        self.data = self.model.createData()
        self.layout, self.n_sub, self.dt = layout, n_sub, dt
        self.lag = error.motor_lag
        c_f = np.array([t.c_f for t in layout.thrusters])
        true = ThrusterLayout(layout.name, tuple(replace(t, c_f=t.c_f * error.b_scale)
                                                 for t in layout.thrusters))
        self.A_W = allocation_matrix(true) * (c_f * error.b_scale)[None, :]   # per W^2
        n, nq, nv = layout.n, self.model.nq, self.model.nv
        self.nq, self.nv = nq, nv
        self.W_min = rotor_speeds(layout, layout.f_min) if error.saturation else np.zeros(n)
        self.W_max = rotor_speeds(layout, layout.f_max) if error.saturation else \
            np.full(n, np.inf)
        self.s = np.zeros(nq + nv + n)
        self.traj = np.zeros((n_sub, self.s.size))
        self.rotors = slice(nq + nv, nq + nv + n)

    def speeds(self, F: np.ndarray) -> np.ndarray:
        """Rotor speed commands of thrusts F with the controller's (nominal) c_f."""
        return rotor_speeds(self.layout, F)

    def reset(self, q: np.ndarray, v: np.ndarray, W: np.ndarray) -> None:
        self.s[:] = np.r_[q, v, W]

    def _rhs(self, q, v, W_m, W_t, tau_j):
        W = W_t if self.lag is None else W_m
        tau = np.r_[self.A_W @ (W * W), tau_j]
        a = self._pin.aba(self.model, self.data, q, v, tau)
        return a, (np.zeros_like(W_m) if self.lag is None else (W_t - W_m) / self.lag)

    def advance(self, W: np.ndarray, tau: np.ndarray) -> np.ndarray:
        W_t = np.clip(W, self.W_min, self.W_max)
        tau = np.asarray(tau, dtype=float)
        nq, nv = self.nq, self.nv
        q, v, W_m = self.s[:nq].copy(), self.s[nq:nq + nv].copy(), self.s[self.rotors].copy()
        if self.lag is None:
            W_m = W_t
        integrate, model = self._pin.integrate, self.model
        rhs = lambda qs, vs, Ws: self._rhs(qs, vs, Ws, W_t, tau)    # noqa: E731
        for k in range(self.n_sub):
            q, v, W_m = rk4_step(rhs, lambda dq, q0=q: integrate(model, q0, dq), q, v, W_m,
                                 self.dt)
            self.traj[k] = np.r_[q, v, W_m]
        self.s[:] = self.traj[-1]
        return self.traj


def check_plant(problem, error: PlantError) -> None:
    """InputError (one line) if ``problem``'s vehicle has no plant with ``error``."""
    veh = problem.vehicle
    if veh.params is not None:
        return
    if veh.pin_model is None:
        raise InputError(f"vehicle '{veh.name}' has neither the paper's parameters nor a "
                         f"Pinocchio model: no plant for it")
    if error.base is not None:
        raise InputError("plant parameters (--plant-params) are the paper's vehicle's: a URDF "
                         "vehicle's plant is its URDF and thruster file (use the scales)")


def make_plant(problem, error: PlantError, n_sub: int, dt: float, compile_c: bool = True):
    """The plant of ``problem``'s vehicle: :class:`Plant` for the paper's (hand-derived
    model), :class:`UrdfPlant` for a URDF vehicle."""
    check_plant(problem, error)
    veh = problem.vehicle
    if veh.params is not None:
        return Plant(veh.params, error, n_sub, dt, compile_c)
    return UrdfPlant(veh, problem.actuation.layout, error, n_sub, dt)
