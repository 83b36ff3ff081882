"""The plant: Pinocchio forward dynamics driven by the rotors and the joint motors.

State ``(q, v)`` in Pinocchio's free-flyer convention (geometry.md), plus the four rotor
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
(CasADi: any ``fd(q, v, tau)``; the compiled loop passes :mod:`qm_pin.aba`, Pinocchio's ABA
ported to CasADi, and an SE(3) exponential), which a test proves equal to 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from .. import _math as M
from .. import lie
from ..actuation import generalized_force
from ..errors import QmPinError
from ..params import Params
from ..robot import load_robot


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
        if self.motor_lag is not None and not self.motor_lag > 0.0:
            raise QmPinError(f"motor lag must be > 0 s, got {self.motor_lag!r}")
        if not (self.payload >= 0.0 and np.isfinite(self.payload)):
            raise QmPinError(f"payload must be a mass >= 0 kg, got {self.payload!r}")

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
    """Pinocchio model of ``load_robot(p)`` with a point mass ``payload`` (kg) at the EE."""
    robot = load_robot(p)
    if payload == 0.0:
        return robot.model
    model = pin.Model(robot.model)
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
        integ = lambda dq: pin.integrate(self.model, q, dq)
        a1, w1 = self.rhs(q, v, W_m, W_t, tau_joint)
        v2, W2 = v + 0.5 * dt * a1, W_m + 0.5 * dt * w1
        a2, w2 = self.rhs(integ(0.5 * dt * v), v2, W2, W_t, tau_joint)
        v3, W3 = v + 0.5 * dt * a2, W_m + 0.5 * dt * w2
        a3, w3 = self.rhs(integ(0.5 * dt * v2), v3, W3, W_t, tau_joint)
        v4, W4 = v + dt * a3, W_m + dt * w3
        a4, w4 = self.rhs(integ(dt * v3), v4, W4, W_t, tau_joint)
        q_next = integ(dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4))
        v_next = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        W_next = W_m + dt / 6.0 * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
        return q_next, v_next, W_next


# ----------------------------------------------------------------------------- CasADi
#: pin.integrate of the free flyer + joints in CasADi: one home, :mod:`qm_pin.lie`.
integrate_casadi = lie.integrate_pinocchio


def casadi_step(p: Params, cfg: PlantConfig, fd: ca.Function, q, v, W_m, W_cmd, tau_joint,
                dt: float):
    """Symbolic twin of :meth:`PinocchioPlant.step` (same stages, ``fd`` for pin.aba)."""
    if cfg.payload != 0.0:
        raise QmPinError("a payload needs the Pinocchio plant (engine 'pinocchio')")
    W_t = applied_speeds(p, cfg, W_cmd)

    def rhs(qs, vs, Ws):
        W = Ws if cfg.motor_lag is not None else W_t
        a = fd(qs, vs, generalized_input(p, vs, W, tau_joint))
        if cfg.motor_lag is None:
            return a, Ws
        return a, (W_t - Ws) / cfg.motor_lag

    a1, w1 = rhs(q, v, W_m)
    v2, W2 = v + 0.5 * dt * a1, W_m + 0.5 * dt * w1
    a2, w2 = rhs(integrate_casadi(q, 0.5 * dt * v), v2, W2)
    v3, W3 = v + 0.5 * dt * a2, W_m + 0.5 * dt * w2
    a3, w3 = rhs(integrate_casadi(q, 0.5 * dt * v2), v3, W3)
    v4, W4 = v + dt * a3, W_m + dt * w3
    a4, w4 = rhs(integrate_casadi(q, dt * v3), v4, W4)
    q_next = integrate_casadi(q, dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4))
    v_next = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    W_next = W_m + dt / 6.0 * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
    return q_next, v_next, W_next
