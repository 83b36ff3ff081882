"""The plant: Pinocchio forward dynamics driven by the rotors and the joint motors.

State ``(q, v)`` in Pinocchio's free-flyer convention (docs/conventions.md), plus the four rotor
speeds ``W_m`` (rad/s) when a first-order motor lag is on.  Generalised force (8):

    tau = [0, 0, T, Ta + gyro(w_B, Omega), T_m1 - b1 th1_dot, T_m2 - b2 th2_dot]

with ``T, Ta`` of the rotor speeds (b W^2 thrust, Kd W^2 drag torque, eqs. 48-52), the
rotor gyroscopic moment ``(-Ir q Omega, Ir p Omega, 0)`` (eqs. 45-46, 53) and viscous joint
friction b1, b2 (Table II).  Accelerations ``a = aba(q, v, tau)``.

Rotor speeds applied: the controller's command, clipped to [0, W_max] when saturation is on
(always >= 0: the controller already maps a negative W^2 to 0).  Motor lag: ``W_m_dot =
(W_applied - W_m) / lag``.

Integration: classical RK4 in the tangent space at the step's start,
``q+ = integrate(q, dt/6 (k1 + 2 k2 + 2 k3 + k4))`` with stages at
``integrate(q, c dt k)`` (pin.integrate; the free flyer's SE(3) exponential).  The same step
exists twice: :class:`PinocchioPlant` (pin.aba, the reference) and :func:`casadi_step`
(CasADi: any ``fd(q, v, tau)``; the compiled loop passes :mod:`qm_pin.model.aba`, Pinocchio's ABA
ported to CasADi, and an SE(3) exponential), which a test proves equal to 1e-9.

The compiled closed loop uses :func:`runtime_step`: the same RK4 with the plant's
parameters, payload, motor lag and saturation as a runtime input vector ``theta``
(:data:`qm_pin.sim.layout.PLANT`, packed by :func:`plant_inputs`), so one compiled
function serves every perturbed plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from functools import lru_cache
from types import SimpleNamespace

from ..model import _math as M
from ..infra import checks as C
from ..model import lie
from ..model.aba import aba, bodies_from_params
from ..model.actuation import generalized_force
from ..infra.errors import QmPinError
from ..model.params import Params
from ..model.robot import load_robot
from .layout import PLANT, PLANT_PARAMS


@dataclass(frozen=True)
class PlantConfig:
    """Plant options.

    Attributes:
        saturation: clip rotor speeds to [0, W_max] (Params.W_max), rad/s.
        motor_lag: time constant of a first-order rotor-speed lag, s (None: no lag).
        payload: point mass at the end effector, kg, unknown to the controller.
    """

    saturation: bool = False
    motor_lag: float | None = None
    payload: float = 0.0

    def __post_init__(self) -> None:
        C.flag("saturation", self.saturation)
        if self.motor_lag is not None:
            C.number("motor_lag", self.motor_lag, 0.0, 10.0, lo_open=True, unit="s")
        C.number("payload", self.payload, 0.0, 100.0, unit="kg")

    @property
    def n_motor(self) -> int:
        """Number of rotor-speed states (4 with a motor lag, else 0)."""
        return 4 if self.motor_lag is not None else 0


def applied_speeds(p: Params, cfg: PlantConfig, W_cmd):
    """Rotor speeds the motors are driven to (rad/s): clipped to [0, W_max] if saturating."""
    if not cfg.saturation:
        return W_cmd
    if M.is_symbolic(W_cmd):
        return ca.fmin(ca.fmax(W_cmd, 0.0), p.W_max)
    return np.clip(W_cmd, 0.0, p.W_max)


def generalized_input(p: Params, v, W, tau_joint):
    """Generalised force (8) of rotor speeds W (rad/s), joint torques and friction."""
    tau = generalized_force(p, M.concat(v[3], v[4], v[5]), W, tau_joint)
    friction = M.concat(0, 0, 0, 0, 0, 0, p.b1 * v[6], p.b2 * v[7])
    return tau - friction


def plant_model(p: Params, payload: float = 0.0) -> pin.Model:
    """Pinocchio model of ``load_robot(p)`` with a point mass ``payload`` (kg) at the EE,
    and gravity (0, 0, -p.g) (set here too, whatever ``load_robot`` puts in the model)."""
    robot = load_robot(p)
    gravity = np.array([0.0, 0.0, -p.g])
    if payload == 0.0 and np.array_equal(robot.model.gravity.linear, gravity):
        return robot.model
    model = pin.Model(robot.model)
    model.gravity = pin.Motion(gravity, np.zeros(3))
    if payload != 0.0:
        frame = model.frames[robot.frame_id("ee")]
        joint = frame.parentJoint
        model.inertias[joint] = model.inertias[joint] + pin.Inertia(
            payload, frame.placement.translation, np.zeros((3, 3)))
    return model


class PinocchioPlant:
    """The reference plant: RK4 on pin.aba and pin.integrate (numpy)."""

    def __init__(self, p: Params, cfg: PlantConfig = PlantConfig()) -> None:
        self.p, self.cfg = p, cfg
        self.model = plant_model(p, cfg.payload)
        self.data = self.model.createData()

    def rhs(self, q: np.ndarray, v: np.ndarray, W_m: np.ndarray, W_target: np.ndarray,
            tau_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a (8), W_m_dot (4 or 0)) at one stage."""
        W = W_m if self.cfg.motor_lag is not None else W_target
        tau = generalized_input(self.p, v, W, tau_joint)
        a = pin.aba(self.model, self.data, q, v, tau)
        if self.cfg.motor_lag is None:
            return a, W_m
        return a, (W_target - W_m) / self.cfg.motor_lag

    def step(self, q: np.ndarray, v: np.ndarray, W_m: np.ndarray, W_cmd: np.ndarray,
             tau_joint: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One RK4 step of length dt (s) with the commands held: (q+, v+, W_m+)."""
        W_t = applied_speeds(self.p, self.cfg, W_cmd)
        return rk4_step(lambda qs, vs, Ws: self.rhs(qs, vs, Ws, W_t, tau_joint),
                    lambda dq: pin.integrate(self.model, q, dq), q, v, W_m, dt)


def rk4_step(rhs, integ, q, v, W_m, dt: float):
    """One classical RK4 step in the tangent space at q (``integ(dq) = q (+) dq``):
    ``rhs(q, v, W_m) -> (a, W_m_dot)``.  Returns (q+, v+, W_m+)."""
    a1, w1 = rhs(q, v, W_m)
    v2, W2 = v + 0.5 * dt * a1, W_m + 0.5 * dt * w1
    a2, w2 = rhs(integ(0.5 * dt * v), v2, W2)
    v3, W3 = v + 0.5 * dt * a2, W_m + 0.5 * dt * w2
    a3, w3 = rhs(integ(0.5 * dt * v2), v3, W3)
    v4, W4 = v + dt * a3, W_m + dt * w3
    a4, w4 = rhs(integ(dt * v3), v4, W4)
    q_next = integ(dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4))
    v_next = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    W_next = W_m + dt / 6.0 * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
    return q_next, v_next, W_next


# ----------------------------------------------------------------------------- CasADi
#: pin.integrate of the free flyer + joints in CasADi: one home, :mod:`qm_pin.model.lie`.
integrate_casadi = lie.integrate_pinocchio


def casadi_step(p: Params, cfg: PlantConfig, fd: ca.Function, q, v, W_m, W_cmd, tau_joint,
                dt: float):
    """Symbolic twin of :meth:`PinocchioPlant.step` (same stages, ``fd`` for pin.aba)."""
    if cfg.payload != 0.0:
        raise QmPinError("casadi_step has no payload: use runtime_step (plant as an input)")
    W_t = applied_speeds(p, cfg, W_cmd)

    def rhs(qs, vs, Ws):
        W = Ws if cfg.motor_lag is not None else W_t
        a = fd(qs, vs, generalized_input(p, vs, W, tau_joint))
        if cfg.motor_lag is None:
            return a, Ws
        return a, (W_t - Ws) / cfg.motor_lag

    return rk4_step(rhs, lambda dq: integrate_casadi(q, dq), q, v, W_m, dt)


def plant_inputs(p: Params, cfg: PlantConfig = PlantConfig()) -> np.ndarray:
    """The plant input vector (:data:`qm_pin.sim.layout.PLANT`) of parameters ``p`` and
    options ``cfg`` (gravity p.g, payload, motor lag, saturation at p.W_max)."""
    lag = cfg.motor_lag
    return PLANT.pack(**{n: getattr(p, n) for n in PLANT_PARAMS}, payload=cfg.payload,
                      lag_on=0.0 if lag is None else 1.0,
                      motor_lag=1.0 if lag is None else lag,
                      W_sat=p.W_max if cfg.saturation else np.inf)


def symbolic_plant(theta) -> SimpleNamespace:
    """Attribute view (``.m``, ``.g``, ``.payload``, ...) of a PLANT input vector."""
    return SimpleNamespace(**{name: PLANT.part(theta, name) for name, _ in PLANT.parts})


@lru_cache(maxsize=1)
def runtime_aba_function() -> ca.Function:
    """``(q, v, tau, theta) -> a``: Pinocchio's ABA (:mod:`qm_pin.model.aba`) on the bodies of
    the plant parameters ``theta`` (PLANT layout, payload at the end effector, gravity
    (0, 0, -g)); equal to ``pin.aba`` of :func:`plant_model` of those parameters."""
    q, v, tau = ca.SX.sym("q", 9), ca.SX.sym("v", 8), ca.SX.sym("tau", 8)
    theta = ca.SX.sym("theta", PLANT.size)
    P = symbolic_plant(theta)
    a = aba(bodies_from_params(P, P.payload), [0.0, 0.0, -P.g], q, v, tau)
    return ca.Function("aba_runtime", [q, v, tau, theta], [a], ["q", "v", "tau", "theta"],
                       ["a"])


def runtime_applied_speeds(theta, W_cmd):
    """Rotor speeds the motors are driven to: W_cmd clipped to [0, W_sat] (W_sat = inf:
    no saturation; W_cmd >= 0 already, so then the command itself)."""
    return ca.fmin(ca.fmax(W_cmd, 0.0), PLANT.part(theta, "W_sat"))


def runtime_step(theta, q, v, W_m, W_cmd, tau_joint, dt: float):
    """:meth:`PinocchioPlant.step` with the plant as the input vector ``theta``.

    The motor-lag state ``W_m`` (4) always exists: with ``lag_on = 0`` it is carried
    unchanged and the applied speeds act directly.
    """
    P = symbolic_plant(theta)
    fd = runtime_aba_function()
    W_t = runtime_applied_speeds(theta, W_cmd)
    zero = ca.DM.zeros(4)

    def rhs(qs, vs, Ws):
        W = ca.if_else(P.lag_on, Ws, W_t)
        a = fd(qs, vs, generalized_input(P, vs, W, tau_joint), theta)
        return a, ca.if_else(P.lag_on, (W_t - Ws) / P.motor_lag, zero)

    return rk4_step(rhs, lambda dq: integrate_casadi(q, dq), q, v, W_m, dt)
