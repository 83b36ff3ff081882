"""Every parameter reaches every model built from it (a custom gravity that never reached
the physics is the kind of fault it catches).

For each field of :class:`~qm_pin.model.params.Params` the test perturbs it and evaluates each model
built from the parameter set at fixed seeded states: the URDF text, the Pinocchio model
(``pin.rnea`` and its gravity), the hand-derived Newton-Euler model, the mixer of eq. 55, the
plant (the Pinocchio reference plant and the CasADi plant of the compiled loop), the
controller (both internal models), the attitude reference of eqs. 56-57 and the OCP's step.

Two kinds of assertion:
* *dependence*: a model changes if and only if the physics says it depends on the field
  (the table ``DEPENDS`` below is written from the equations, not from observation: e.g. the
  rotor arm ``d`` moves the rotors, so the mixer, the plant, the controller and the OCP change,
  but not the rigid-body dynamics of Pinocchio or of the hand model);
* *agreement*: at the perturbed parameter set, independent models agree (Pinocchio = hand
  model, Pinocchio plant = CasADi plant, Pinocchio gravity = (0, 0, -g)), so the value that
  reached each model is the right one, not just a different one.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ocp.model import hover_controls, step_function
from qm_pin.model import newton_euler as NE
from qm_pin.model.actuation import mixer_matrix
from qm_pin.model.params import PID, TABLE_II, TABLE_III, Gains, Params
from qm_pin.model.robot import load_robot
from qm_pin.sim.controller import ControllerConfig, casadi_mass_bias, control
from qm_pin.sim.plant import (PinocchioPlant, PlantConfig, plant_inputs, runtime_aba_function,
                              runtime_step)
from qm_pin.sim.reference import sample_reference
from qm_pin.sim.trajectory import paper_reference
from qm_pin.model.urdf import generate_urdf

RNG_SEED = 7
DT = 1e-3

# Models by name; what each field must reach (from the equations; see the module docstring).
PLANT = {"plant", "saturation"}      # the plant without and with rotor saturation
RIGID = {"urdf", "pinocchio", "hand", "controller", "reference", "ocp"} | PLANT
ROTORS = {"mixer", "controller", "ocp"} | PLANT
DEPENDS: dict[str, set[str]] = {
    **{f: RIGID for f in ("m", "L0", "L1", "L2", "m0", "m1", "m2")},
    # rotational inertias: not in the attitude reference, which needs only the arm's force
    # on the body (eqs. 56-57 with F_mq / m), set by masses and lengths
    **{f: RIGID - {"reference"} for f in ("Ix", "Iy", "Iz", "rod_axial_inertia")},
    "g": RIGID - {"urdf"},             # a URDF has no gravity: the model built from it does
    "b": ROTORS,                       # F = b W^2 (the OCP: drag torque Kd/b per newton)
    "Kd": ROTORS,                      # yaw torque Kd W^2
    "d": ROTORS | {"urdf"},            # rotor arm (the URDF's mesh is scaled to it)
    # rotor gyroscopic moment (eqs. 45-46, 53); the OCP, whose controls are thrusts,
    # neglects it (docs/conventions.md: a rotor speed sqrt(F/b) has no derivative at F = 0)
    "Ir": {"controller"} | PLANT,
    # viscous joint friction: URDF <dynamics damping> (Pinocchio's model.damping), the hand
    # model's joint torques (eqs. 35-36), the plant, the controller and the optimiser
    **{f: {"urdf", "pinocchio", "hand", "controller", "ocp"} | PLANT for f in ("b1", "b2")},
    "W_max": {"saturation"},           # only a saturating plant sees the rotor limit
}
MODELS = ("urdf", "pinocchio", "hand", "mixer", "plant", "saturation", "controller",
          "reference", "ocp")


def _states(n: int = 3):
    rng = np.random.default_rng(RNG_SEED)
    robot = load_robot(TABLE_II)
    out = []
    for _ in range(n):
        q = pin.randomConfiguration(robot.model, -np.ones(9), np.ones(9))
        q[7:9] = rng.uniform(-1.5, 1.5, 2)
        out.append((q, rng.uniform(-1, 1, 8), rng.uniform(-1, 1, 8)))
    return out


STATES = _states()
W_CMD = np.array([300.0, 290.0, 310.0, 305.0])   # rad/s (hover ~ 225)
TAU_J = np.array([0.02, -0.01])


def _plant_pin(p: Params, cfg: PlantConfig) -> np.ndarray:
    plant = PinocchioPlant(p, cfg)
    return np.concatenate([np.concatenate(plant.step(q, v, np.zeros(0), W_CMD, TAU_J, DT)[:2])
                           for q, v, _ in STATES])


def _plant_casadi(p: Params, cfg: PlantConfig) -> np.ndarray:
    """The compiled loop's plant step, its parameters a runtime input (plant_inputs)."""
    theta = ca.DM(plant_inputs(p, cfg))
    out = []
    for q, v, _ in STATES:
        qn, vn, _ = runtime_step(theta, ca.DM(q), ca.DM(v), ca.DM.zeros(4), ca.DM(W_CMD),
                                 ca.DM(TAU_J), DT)
        out.append(np.concatenate([np.array(ca.evalf(qn)).ravel(),
                                   np.array(ca.evalf(vn)).ravel()]))
    return np.concatenate(out)


def _controller(p: Params, gains: Gains = TABLE_III) -> np.ndarray:
    ref = sample_reference(p, paper_reference(), np.array([1.3]))[0]
    out = []
    for model in ("exact", "paper"):
        cfg = ControllerConfig(model=model, gains=gains)
        for q, v, _ in STATES[:2]:
            u = control(p, cfg, ca.DM(q), ca.DM(v), ca.DM([0.01, -0.02, 0.03, 0.015, 0.01, 0.02]),
                        ca.DM(ref), casadi_mass_bias(p))
            out.append(np.concatenate([np.array(u["W"]).ravel(),
                                       np.array(u["tau_joint"]).ravel()]))
    return np.concatenate(out)


def evaluate(p: Params) -> dict[str, np.ndarray | str]:
    """Each model built from ``p``, evaluated at the fixed states."""
    robot = load_robot(p)
    data = robot.model.createData()
    F = step_function(p, "euler")
    x = np.concatenate([STATES[0][0], STATES[0][1]])
    # unequal thrusts: equal spin-pair sums would hide the drag torque (Kd / b)
    u = np.concatenate([hover_controls(p)[:4] * [1.1, 0.95, 1.05, 1.0], [0.03, -0.02]])
    return {
        "urdf": generate_urdf(p),
        "pinocchio": np.concatenate([pin.rnea(robot.model, data, q, v, a) for q, v, a in STATES]
                                    + [robot.model.gravity.linear, robot.model.damping]),
        "hand": np.concatenate([NE.inverse_dynamics_exact(p, q, v, a) for q, v, a in STATES]),
        "mixer": mixer_matrix(p).ravel(),
        "plant": _plant_pin(p, PlantConfig()),
        "saturation": _plant_pin(p, PlantConfig(saturation=True)),
        "controller": _controller(p),
        "reference": sample_reference(p, paper_reference(), np.array([0.7, 1.3, 2.9])).ravel(),
        "ocp": np.concatenate([np.array(F(x, u, 0.04)).ravel(), hover_controls(p)]),
    }


def _perturbed(name: str) -> Params:
    value = getattr(TABLE_II, name)
    if name in ("Ix", "Iy", "Iz"):  # keep the triangle inequality (Iz = Ix + Iy in Table II)
        return TABLE_II.replace(**{name: value * (0.95 if name == "Iz" else 1.1)})
    if name == "rod_axial_inertia":  # 1e-9 kg m^2: a 10 % change is below round-off here
        return TABLE_II.replace(rod_axial_inertia=value * 1e3)
    if name == "W_max":            # low enough that the saturating plant clips W_CMD
        return TABLE_II.replace(W_max=295.0)
    new = value * 1.1 if value != 0.0 else 0.01
    return TABLE_II.replace(**{name: new})


BASE = None


def _base():
    global BASE
    if BASE is None:
        BASE = evaluate(TABLE_II)
    return BASE


def _changed(a, b) -> bool:
    if isinstance(a, str):
        return a != b
    return not np.allclose(a, b, rtol=1e-12, atol=1e-14)


def test_every_field_is_in_the_table():
    names = {f.name for f in dataclasses.fields(Params)}
    assert names == set(DEPENDS), names ^ set(DEPENDS)


@pytest.mark.parametrize("name", sorted(DEPENDS))
def test_field_reaches_exactly_the_models_that_depend_on_it(name):
    base, new = _base(), evaluate(_perturbed(name))
    changed = {m for m in MODELS if _changed(base[m], new[m])}
    assert changed == DEPENDS[name], (
        f"{name}: missing {sorted(DEPENDS[name] - changed)}, "
        f"unexpected {sorted(changed - DEPENDS[name])}")


@pytest.mark.parametrize("name", sorted(DEPENDS))
def test_independent_models_agree_at_the_perturbed_parameters(name):
    p = _perturbed(name)
    robot = load_robot(p)
    data = robot.model.createData()
    assert np.allclose(robot.model.gravity.linear, [0.0, 0.0, -p.g], rtol=0, atol=0)
    for q, v, a in STATES:
        # the hand model includes viscous joint friction; Pinocchio has it as model.damping
        tau_pin = pin.rnea(robot.model, data, q, v, a) + robot.model.damping * v
        tau_hand = NE.inverse_dynamics_exact(p, q, v, a)
        assert np.max(np.abs(tau_pin - tau_hand)) < 1e-12 * max(1.0, np.max(np.abs(tau_pin)))
    # the compiled loop's CasADi plant (qm_pin.model.aba, parameters as inputs) against the
    # reference Pinocchio plant, without and with rotor saturation
    for cfg in (PlantConfig(), PlantConfig(saturation=True)):
        assert np.max(np.abs(_plant_casadi(p, cfg) - _plant_pin(p, cfg))) < 1e-9


@pytest.mark.parametrize("g", [0.0, 1.62, 5.0, 9.81, 24.79])
def test_gravity_reaches_the_plant(g):
    """Free fall: zero rotor speeds and joint torques, the base accelerates at (0, 0, -g) in I,
    in the Pinocchio model, the compiled plant's ABA and the hand model (g = 0: free space)."""
    p = TABLE_II.replace(g=g)
    robot = load_robot(p)
    q = pin.neutral(robot.model)
    v = np.zeros(8)
    for fd in (lambda: pin.aba(robot.model, robot.model.createData(), q, v, np.zeros(8)),
               lambda: np.array(runtime_aba_function()(q, v, np.zeros(8),
                                                       plant_inputs(p))).ravel()):
        a = fd()
        assert np.allclose(a[:3], [0, 0, -g], atol=1e-12) and np.allclose(a[3:], 0, atol=1e-12)
    hover = NE.inverse_dynamics_exact(p, q, v, np.zeros(8))
    assert hover[2] == pytest.approx(p.total_mass * g, abs=1e-12)


def _gains_with(channel: str, gain: str) -> Gains:
    pid = getattr(TABLE_III, channel)
    new = dataclasses.replace(pid, **{gain: getattr(pid, gain) * 1.5 + 0.5})
    return dataclasses.replace(TABLE_III, **{channel: new})


@pytest.mark.parametrize("channel", [f.name for f in dataclasses.fields(Gains)])
@pytest.mark.parametrize("gain", [f.name for f in dataclasses.fields(PID)])
def test_every_gain_reaches_the_controller(channel, gain):
    assert _changed(_controller(TABLE_II), _controller(TABLE_II, _gains_with(channel, gain)))


@pytest.mark.parametrize("changes", [{"g": 0.0}, {"g": 5.0}, {"b1": 0.01, "b2": 0.02},
                                     {"m": 0.8, "m2": 0.1, "L2": 0.3}])
def test_validate_passes_for_other_parameter_sets(changes):
    """`qm-pin validate --params` checks the hand model against Pinocchio built from the same
    parameters (with g = 0 it reported FAIL: Pinocchio kept g = 9.81)."""
    from qm_pin.validation.hand_model import cross_validate

    checks = cross_validate(samples=40, seed=3, params=TABLE_II.replace(**changes))
    failed = [c.name for c in checks if not c.passed]
    assert not failed, failed


@pytest.mark.parametrize("changes", [{"g": 5.0}, {"m": 0.8, "m2": 0.1}])
def test_simulate_tracks_with_other_parameters(changes):
    """The paper's scenario with another g or other masses: the plant and the controller are
    built from the same parameters, so Z tracks as with Table II (it missed by 0.46 m).
    Measured over 2 s: Z 4e-8 m, the joints 7e-7 rad (Table II: 4e-8, 6e-7)."""
    from qm_pin.sim import SimConfig, simulate

    res = simulate(SimConfig(params=TABLE_II.replace(**changes), t_final=2.0))
    assert res.summary["status"] == "ok"
    tr = res.summary["tracking"]
    assert tr["z"]["max"] < 1e-6 and tr["th1"]["max"] < 1e-5 and tr["th2"]["max"] < 1e-5


def test_free_space_paper_scenario_is_refused_before_the_run():
    """g = 0: at rest the thrust must vanish and eqs. 56-57 give no attitude; one clear
    error before any step (it diverged at t = 0)."""
    from qm_pin.infra.errors import InfeasibleReferenceError
    from qm_pin.sim import SimConfig, simulate

    with pytest.raises(InfeasibleReferenceError, match="free space"):
        simulate(SimConfig(params=TABLE_II.replace(g=0.0), t_final=1.0))
