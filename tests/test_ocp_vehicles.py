"""One OCP layer for every vehicle: the paper's (hand model and URDF), Borinot, a generated one.

The canonical problem has one optimum whichever way the paper's vehicle is built (hand-derived
model, or its URDF + examples/paper_thrusters.toml through qm_pin.model.multibody) and whichever
solver runs it.  A vehicle unlike the paper's (tests/generated_vehicle.py: six tilted rotors,
a 3-joint arm) goes through the same Problem and solvers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ocp import Bounds, EndEffectorTarget, OcpError, Problem, canonical, solve
from ocp.actuation import ActuationError, ThrusterActuation, actuation_for
from ocp.vehicle import Vehicle
from ocp.vehicles import from_files, vehicle_named
from qm_pin.cli import main
from qm_pin.infra.errors import ModelError
from qm_pin.model.thrusters import Thruster, ThrusterLayout

import generated_vehicle

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "urdf" / "qm_pin.urdf"
LAYOUT = ROOT / "examples" / "paper_thrusters.toml"
#: README figure of the canonical optimum (qm-pin optimize, 6 significant digits).
CANONICAL_COST = 0.0514705


@pytest.fixture(scope="module")
def hand_optimum():
    return solve(canonical(), "ipopt", tol=1e-10)


@pytest.fixture(scope="module")
def urdf_model():
    return from_files(URDF, LAYOUT, "ee")


@pytest.mark.parametrize("solver", ["gn", "ipopt", "fatrop", "csolver"])
def test_canonical_optimum_is_the_same_through_the_paper_urdf(urdf_model, hand_optimum, solver):
    vehicle, actuation = urdf_model
    assert vehicle.params is None and actuation.n_thrusters == 4
    # csolver on CasADi's virtual machine (the same iterates as compiled, no gcc run)
    options = {"compile_c": False} if solver == "csolver" else {}
    sol = solve(canonical(vehicle=vehicle, actuation=actuation), solver, **options)
    assert sol.success, sol.status
    J_ref = hand_optimum.cost()
    assert J_ref == pytest.approx(CANONICAL_COST, rel=1e-6)
    assert sol.cost() == pytest.approx(J_ref, rel=1e-6)
    np.testing.assert_allclose(sol.U, hand_optimum.U, atol=1e-4)


def test_paper_hand_model_and_urdf_share_sizes_and_hover(urdf_model):
    from ocp.model import hover

    hand = vehicle_named("paper")
    for (veh, act) in (hand, urdf_model):
        assert (veh.nq, veh.nv, veh.nx, veh.ndx, act.nu) == (9, 8, 17, 16, 6)
    np.testing.assert_allclose(hover(*urdf_model), hover(*hand), atol=1e-9)
    np.testing.assert_allclose(urdf_model[1].matrix, hand[1].matrix, atol=1e-15)


# --------------------------------------------------------------------- a generated vehicle
@pytest.fixture(scope="module")
def tilthex():
    veh = Vehicle.from_urdf(generated_vehicle.urdf(), "tool", "tilthex")
    return veh, actuation_for(generated_vehicle.layout(), veh)


def _reach(model, f_max: float, step: str = "euler") -> Problem:
    veh, act = model
    return Problem(targets=(EndEffectorTarget((0.2, 0.1, -0.3), time=0.8),
                            EndEffectorTarget((0.4, -0.1, 0.0))),
                   horizon=1.6, knots=16, step=step, vehicle=veh, actuation=act,
                   bounds=Bounds(thrust_max=f_max))


def test_generated_vehicle_dimensions_come_from_its_urdf(tilthex):
    veh, act = tilthex
    assert (veh.nq, veh.nv, veh.n_joints, act.n_thrusters, act.nu) == (10, 9, 3, 6, 9)
    assert veh.torque_max == (2.0, 2.0, 2.0)            # the URDF's effort limits
    A = act.allocation
    assert np.linalg.matrix_rank(A) == 6                # tilted rotors: full wrench
    assert abs(A[0]).max() > 0.1                        # they push sideways too


def _check_point(sol, pb):
    """Every constraint of ``pb`` held at ``sol`` (dynamics, thrust box), targets reached."""
    s = sol.summary()
    assert sol.success, sol.status
    assert s["max_constraint_violation"] < 1e-6 and max(s["ee_target_errors_m"]) < 2e-3
    lb, ub = pb.control_bounds()
    assert np.all(sol.U >= lb - 1e-6) and np.all(sol.U <= ub + 1e-6)
    return s


@pytest.mark.parametrize("step", ["euler", "rk4"])
def test_generated_vehicle_reach_with_active_thrust_bounds(tilthex, step):
    """csolver from hover; IPOPT and fatrop started at csolver's point keep it (same cost to
    1e-6).  From hover IPOPT ends in another, higher local optimum (measured 0.42151 against
    csolver's 0.38637 with Euler, 0.44300 against 0.40182 with RK4): the problem is not
    convex.  csolver on CasADi's virtual machine (the same iterates as compiled, no gcc
    run)."""
    pb = _reach(tilthex, 3.7, step)   # hover needs up to 3.44 N
    cs = solve(pb, "csolver", compile_c=False)
    s = _check_point(cs, pb)
    assert any(n.startswith("thrust_max") for n in cs.extra["active_constraints"])
    assert "thrust_max" in s["active_bounds"]
    assert cs.thrust.shape == (16, 6) and cs.joint_torque.shape == (16, 3)
    for name in ("ipopt", "fatrop"):
        sol = solve(pb, name, warm=cs)
        _check_point(sol, pb)
        assert sol.cost() == pytest.approx(cs.cost(), rel=1e-6), name


def test_generated_vehicle_reach_without_active_bound_csolver(tilthex):
    """csolver on the same reach as gn's below (no bound active, Euler steps): IPOPT started
    at its point keeps it."""
    pb = _reach(tilthex, 6.0, "euler")
    cs = solve(pb, "csolver", compile_c=False)
    _check_point(cs, pb)
    assert cs.summary()["active_bounds"] == []
    check = solve(pb, "ipopt", warm=cs)
    assert check.success and check.cost() == pytest.approx(cs.cost(), rel=1e-6)


def test_generated_vehicle_joint_limits_of_its_three_joints_csolver(tilthex):
    """Joint-angle limits on all three joints (half the free optimum's excursions: every one
    binds, measured): csolver holds them; IPOPT started at its point keeps the cost
    (measured 2.9e-8 relative)."""
    from dataclasses import replace

    veh = tilthex[0]
    pb = _reach(tilthex, 6.0, "euler")
    free = solve(pb, "csolver", compile_c=False)
    J = free.X[:, veh.joint_q]
    jmin, jmax = 0.5 * J.min(axis=0), 0.5 * J.max(axis=0)
    pb = pb.with_(bounds=replace(pb.bounds, joint_min=tuple(jmin), joint_max=tuple(jmax)))
    cs = solve(pb, "csolver", compile_c=False)
    _check_point(cs, pb)
    J = cs.X[:, veh.joint_q]
    assert np.all(J >= jmin - 1e-8) and np.all(J <= jmax + 1e-8)
    assert {f"joint_{s}[{i}]" for s in ("min", "max") for i in (1, 2, 3)} <= set(
        cs.extra["active_constraints"])
    check = solve(pb, "ipopt", warm=cs)
    assert check.success and check.cost() == pytest.approx(cs.cost(), rel=1e-6)


@pytest.mark.parametrize("step", ["euler", "rk4"])   # Euler: converges since the merit's
                                                     # gap weight is 0.1 (was 1e3: it crept)
def test_generated_vehicle_reach_with_gn(tilthex, step):
    """gn (no active bound): converges to a point that IPOPT, started there, keeps (on
    CasADi's virtual machine: the same iterates as compiled, no gcc run)."""
    pb = _reach(tilthex, 6.0, step)
    sol = solve(pb, "gn", compile_c=False, max_iter=300)
    assert sol.success, sol.status
    assert sol.summary()["active_bounds"] == []
    check = solve(pb, "ipopt", warm=sol)
    assert check.success and check.cost() == pytest.approx(sol.cost(), rel=1e-6)


def test_gn_with_active_thrust_bounds_is_not_reported_as_success(tilthex):
    sol = solve(_reach(tilthex, 3.7), "gn", compile_c=False)
    assert not sol.success and sol.status == "control_bound_active"


# --------------------------------------------------------------------- bad vehicles
def _thruster(axis=(0.0, 0.0, 1.0), pos=(0.2, 0.0, 0.0), spin=1):
    return Thruster(pos, axis, spin, 3e-5, 4e-7, 0.0, 10.0)


def test_too_few_thrusters_to_hover_are_named():
    veh = vehicle_named("paper")[0]
    act = ThrusterActuation(ThrusterLayout("two", (_thruster(), _thruster(pos=(-0.2, 0, 0)))),
                            veh.torque_max)
    with pytest.raises(ActuationError, match="2 thrusters of 'two' cannot hold the vehicle"):
        Problem(targets=(EndEffectorTarget((0.6, -0.3, 0.4)),), vehicle=veh, actuation=act)


_ROTOR = ("[[thruster]]\nposition = [{x}, 0, 0]\naxis = [0, 0, {az}]\nspin = {s}\n"
          "c_f = 3e-5\nc_m = 4e-7\nf_min = 0.0\nf_max = 5.0\n")


@pytest.mark.parametrize("case", ["zero_axis", "two_rotors", "no_frame", "two_roots"])
def test_cli_bad_vehicle_files_get_one_line_naming_them(tmp_path, capsys, case):
    urdf, thrusters, ee = URDF, LAYOUT, "ee"
    if case == "zero_axis":
        thrusters = tmp_path / "zero.toml"
        thrusters.write_text(_ROTOR.format(x=0.2, az=0, s=1))
        words = ["zero.toml", "thruster 1", "axis_B must be a unit vector"]
    elif case == "two_rotors":
        thrusters = tmp_path / "two.toml"
        thrusters.write_text(_ROTOR.format(x=0.2, az=1, s=1) + _ROTOR.format(x=-0.2, az=1, s=-1))
        words = ["two.toml", "2 thrusters", "cannot hold the vehicle at hover"]
    elif case == "no_frame":
        ee = "tip"
        words = [str(URDF), "no frame named 'tip'"]
    else:
        urdf = tmp_path / "roots.urdf"
        urdf.write_text('<robot name="x"><link name="a"/><link name="b"/></robot>')
        words = ["roots.urdf", "not a usable URDF", "Two root links"]
    out = tmp_path / "out"
    assert main(["optimize", "--urdf", str(urdf), "--thrusters", str(thrusters), "--ee", ee,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert not out.exists()            # refused before anything is computed


def test_missing_frame_and_bad_joint_are_named(tmp_path):
    with pytest.raises(ModelError, match="no frame named 'hand_tip'"):
        Vehicle.from_urdf(URDF, "hand_tip")
    text = generated_vehicle.urdf().replace('type="revolute"', 'type="floating"', 1)
    with pytest.raises(ModelError, match="joint 'shoulder' is not a one-dof"):
        Vehicle.from_urdf(text, "tool")


def test_actuation_and_vehicle_must_agree():
    veh = vehicle_named("paper")[0]
    act = ThrusterActuation(generated_vehicle.layout(), (1.0, 1.0, 1.0))
    with pytest.raises(OcpError, match="drives 3 joints but vehicle 'paper quadrotor' has 2"):
        Problem(targets=(EndEffectorTarget((0.6, -0.3, 0.4)),), vehicle=veh, actuation=act)


# --------------------------------------------------------------------- the command line
def test_cli_urdf_vehicle_writes_the_common_outputs(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["optimize", "--urdf", str(URDF), "--thrusters", str(LAYOUT), "--ee", "ee",
                 "--via", "1", "0.3", "0", "0.2", "--knots", "20", "--out", str(out),
                 "--no-html"]) == 0
    data = np.load(out / "trajectory.npz")
    assert data["thrust"].shape == (20, 4) and data["joint_torque"].shape == (20, 2)
    assert str(data["vehicle"]) == "qm_pin" and len(str(data["urdf_sha256"])) == 64
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["n_thrusters"] == 4


def test_cli_track_needs_the_paper_vehicle(capsys):
    assert main(["optimize", "--vehicle", "borinot", "--track"]) == 2
    assert "--track needs the paper's vehicle" in capsys.readouterr().err


# --------------------------------------------------------------------- Borinot
def test_borinot_via_point_and_orientation_same_optimum_with_gn_and_ipopt():
    """Borinot (six rotors, layout thrust limits): a via-point and the final end-effector
    orientation of the start; gn and IPOPT reach the same optimum (measured 1.2e-10 relative).
    A body floor is IPOPT's only (gn has no state constraints): inactive here, same cost."""
    from dataclasses import replace

    vehicle, actuation = vehicle_named("borinot")
    R0 = np.array(vehicle.ee_pose(np.asarray(vehicle.q0))[0])
    pb = canonical(vehicle=vehicle, actuation=actuation)
    final = replace(pb.targets[-1], orientation=tuple(map(tuple, R0)))
    pb = pb.with_(targets=(EndEffectorTarget((0.3, 0.0, 0.2), time=1.0), final))
    gn, ipopt = solve(pb, "gn", max_iter=300), solve(pb, "ipopt")
    for sol in (gn, ipopt):
        assert sol.success, sol.status
        assert max(sol.ee_errors()) < 1e-3
        assert sol.thrust.shape == (50, 6) and sol.joint_torque.shape == (50, 2)
    assert gn.cost() == pytest.approx(ipopt.cost(), rel=1e-6)
    floored = solve(pb.with_(bounds=replace(pb.bounds, body_floor=-0.3)), "ipopt")
    assert floored.success and floored.cost() == pytest.approx(ipopt.cost(), rel=1e-6)


# --------------------------------------------------------------------- Borinot, constrained
#: A via-point on an end-effector floor and a thrust cap (both active at the optimum), and
#: the start's end-effector orientation at the final target (0.6, -0.3, 0.4) m.
BORINOT_VIA, BORINOT_FLOOR, BORINOT_THRUST_MAX = (0.8, 0.2, 0.0, -0.36), -0.36, 5.6


def _borinot_constrained(knots: int = 25) -> Problem:
    from dataclasses import replace

    vehicle, actuation = vehicle_named("borinot")
    R0 = np.array(vehicle.ee_pose(np.asarray(vehicle.q0))[0])
    pb = canonical(vehicle=vehicle, actuation=actuation, knots=knots)
    t, *p = BORINOT_VIA
    final = replace(pb.targets[-1], orientation=tuple(map(tuple, R0)))
    return pb.with_(targets=(EndEffectorTarget(tuple(p), time=t), final),
                    bounds=replace(pb.bounds, thrust_max=BORINOT_THRUST_MAX,
                                   ee_floor=BORINOT_FLOOR))


def test_borinot_thrust_cap_and_floor_active_csolver_and_ipopt_agree():
    """csolver from hover, certified, every constraint held (thrust cap, end-effector floor,
    dynamics), both active; IPOPT started at csolver's point keeps it (same cost to 1e-6;
    from hover IPOPT ends in another local optimum, measured 1.83654 against 1.67143).
    csolver on CasADi's virtual machine (the same iterates as compiled, no gcc run)."""
    pb = _borinot_constrained()
    cs = solve(pb, "csolver", compile_c=False)
    assert cs.status == "converged"
    _check_point(cs, pb)
    assert cs.thrust.max() <= BORINOT_THRUST_MAX + 1e-6
    assert cs.ee_position()[:, 2].min() >= BORINOT_FLOOR - 1e-6
    active = cs.extra["active_constraints"]
    assert "ee_floor" in active and any(n.startswith("thrust_max") for n in active)
    ipopt = solve(pb, "ipopt", warm=cs)
    _check_point(ipopt, pb)
    assert ipopt.cost() == pytest.approx(cs.cost(), rel=1e-6)


def test_cli_borinot_constrained_reach_with_auto(tmp_path, capsys, monkeypatch):
    """The same problem from the command line: --solver auto picks csolver (a floor is on)
    and writes the outputs.  The solver runs on CasADi's virtual machine here (the test
    passes compile_c=False through; the command itself would build the compiled code in
    the background for the next run)."""
    import ocp.solvers

    calls = []

    def solve_vm(pb, name, **kw):     # each solver that auto's routing calls
        calls.append(name)
        if name in ("gn", "csolver"):
            kw["compile_c"] = False
        return solve(pb, name, **kw)

    monkeypatch.setattr(ocp.solvers, "solve", solve_vm)
    pb = _borinot_constrained()
    R = np.asarray(pb.targets[-1].orientation)
    rpy = np.degrees([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]),
                      np.arctan2(R[1, 0], R[0, 0])])
    out = tmp_path / "b"
    t, x, y, z = BORINOT_VIA
    argv = ["optimize", "--vehicle", "borinot", "--via", str(t), str(x), str(y), str(z),
            "--orientation", *map(str, rpy), "--thrust-max", str(BORINOT_THRUST_MAX),
            "--ee-floor", str(BORINOT_FLOOR), "--floor", "-1.0", "--knots", "25",
            "--solver", "auto", "--no-html", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert [c for c in calls if c != "auto"] == ["csolver"]   # no gn first: a floor is on
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["solver"] == "csolver"
    assert summary["cost"] == pytest.approx(solve(pb, "csolver", compile_c=False).cost(),
                                            rel=1e-6)
    data = np.load(out / "trajectory.npz")
    assert data["thrust"].shape == (25, 6) and str(data["vehicle"]) == "Borinot"
