"""The MPC on URDF vehicles (ocp.mpc): every size from the vehicle, the loop closed on the
plant of the same URDF and thruster file (pin.aba, ocp.mpc.plant.UrdfPlant, independent of the
controller's qm_pin.model.multibody model), and ``qm-pin mpc``'s vehicle options.

The vehicle is the tests' generated tilted hexarotor with a 3-joint arm
(tests/generated_vehicle.py).  Episodes are short, seeded, on CasADi's virtual machine
(``compile_c=False``: no C build) with a short Euler horizon.  Tolerances from measured values
(in the comments) with headroom.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import generated_vehicle as G
from ocp.canonical import canonical
from ocp.mpc import MpcConfig, MpcWeights, Noise, PlantError, run_mpc
from ocp.mpc.plant import UrdfPlant, make_plant, urdf_plant_model
from ocp.mpc.reference import load_trajectory
from ocp.vehicles import from_files
from qm_pin.cli import main
from qm_pin.infra.errors import InputError
from qm_pin.model.thrusters import layout_to_toml, rotor_speeds

#: 10 knots of 20 ms, Euler, one iteration per 10 ms period, on the virtual machine
VM = dict(step="euler", knots=10, horizon=0.2, compile_c=False)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tilthex")
    urdf, toml = d / "tilthex.urdf", d / "tilthex.toml"
    urdf.write_text(G.urdf())
    toml.write_text(layout_to_toml(G.layout()))
    return urdf, toml


@pytest.fixture(scope="module")
def vehicle(files):
    return from_files(files[0], files[1], "tool")


def test_urdf_plant_is_the_controllers_model_and_carries_the_plant_errors(vehicle):
    veh, act = vehicle
    pb = canonical(vehicle=veh, actuation=act)
    plant = make_plant(pb, PlantError(), 10, 1e-3)
    assert isinstance(plant, UrdfPlant) and plant.s.size == veh.nx + act.n_thrusters
    rng = np.random.default_rng(3)
    S = act.matrix
    for _ in range(5):
        q = np.asarray(veh.q0, dtype=float).copy()
        q[3:7] = rng.standard_normal(4)
        q[3:7] /= np.linalg.norm(q[3:7])
        q[7:] = rng.uniform(-1, 1, veh.n_joints)
        v = rng.standard_normal(veh.nv)
        F = rng.uniform(1.0, 5.0, act.n_thrusters)
        tau_j = rng.uniform(-0.5, 0.5, act.n_joints)
        W = plant.speeds(F)
        a_plant, _ = plant._rhs(q, v, W, W, tau_j)
        a_model = np.array(veh.fd(q, v, S @ np.r_[F, tau_j])).ravel()
        # pin.aba on the URDF against qm_pin.model.multibody's ABA: 2e-16 relative, measured
        assert np.max(np.abs(a_plant - a_model)) < 1e-12 * max(1.0, np.abs(a_model).max())
    # the plant's own masses: +10 % everywhere and 50 g at the end effector
    import pinocchio as pin

    m = pin.computeTotalMass(veh.pin_model)
    heavy = urdf_plant_model(veh.pin_model, "tool", PlantError(mass_scale=1.1, payload=0.05))
    assert pin.computeTotalMass(heavy) == pytest.approx(1.1 * m + 0.05, rel=1e-12)
    # b -5 %: every rotor's thrust 5 % lower at a speed, its drag moment unchanged
    weak = make_plant(pb, PlantError(b_scale=0.95), 10, 1e-3)
    drag = plant.A_W[3:] - np.cross(np.array([t.position_B for t in act.layout.thrusters]),
                                    plant.A_W[:3].T).T
    assert np.allclose(weak.A_W[:3], 0.95 * plant.A_W[:3], rtol=1e-12, atol=0)
    assert np.allclose(weak.A_W[3:], 0.95 * (plant.A_W[3:] - drag) + drag, rtol=1e-12,
                       atol=1e-18)
    # saturation at each rotor's own speed limit
    assert np.allclose(plant.W_max, rotor_speeds(act.layout, act.layout.f_max))


def test_mpc_closes_the_loop_on_a_urdf_vehicle_with_the_vehicles_sizes(vehicle):
    veh, act = vehicle
    pb = canonical(vehicle=veh, actuation=act)
    ee0 = np.array(veh.ee_position(np.asarray(veh.q0, dtype=float))).ravel()
    target = ee0 + np.array([0.04, -0.03, 0.05])
    err = PlantError(mass_scale=1.1, motor_lag=0.01)
    noise = Noise(position=1e-4, attitude=1e-4, joints=1e-4, velocity=1e-3, seed=2)
    r = run_mpc(tuple(target), problem=pb, config=MpcConfig(duration=0.8, **VM),
                plant_error=err, noise=noise)
    a, s = r.arrays, r.summary
    n, K = 800, 80
    assert a["q"].shape == (n, veh.nq) and a["v"].shape == (n, veh.nv)
    assert a["rotor_speed"].shape == (n, act.n_thrusters)
    assert a["joint_torque"].shape == (n, act.n_joints)
    assert a["control"].shape == (K, act.nu) and a["disturbance"].shape == (K, veh.nv)
    assert a["desired"].shape == (n, 4 + veh.n_joints)
    assert list(s["tracking"]) == ["x", "y", "z", "psi", "shoulder", "elbow", "wrist"]
    assert "urdf_xml" in a and a["thruster_axis_B"].shape == (act.n_thrusters, 3)
    assert s["status"] == "ok" and s["solve_time_ms"]["failed_steps"] == 0
    e = np.linalg.norm(a["ee_position"] - a["ee_desired"], axis=1)
    # 71 mm at the start; 0.8 s later 2.6 mm (measured), heavier plant and a 10 ms motor lag
    assert e[0] > 0.07 and e[-1] < 4e-3
    # offset-free: the estimate finds the unmodelled 10 % of the weight (force in I, N)
    weight = float(np.linalg.norm(veh.gravity(np.asarray(veh.q0, dtype=float))[0:3]))
    assert s["final_disturbance"][2] == pytest.approx(-0.1 * weight, rel=0.15)


def test_without_the_estimate_the_heavier_plant_sags(vehicle):
    veh, act = vehicle
    pb = canonical(vehicle=veh, actuation=act)
    ee0 = np.array(veh.ee_position(np.asarray(veh.q0, dtype=float))).ravel()
    r = run_mpc(tuple(ee0), problem=pb, config=MpcConfig(duration=0.8, estimator_gain=0.0, **VM),
                plant_error=PlantError(mass_scale=1.1))
    e = r.arrays["ee_position"] - r.arrays["ee_desired"]
    # the end effector ends below its target (measured -3.5 mm): no integral action
    assert e[-1, 2] < -2e-3


def test_trajectory_files_belong_to_their_vehicle(vehicle, tmp_path):
    veh, act = vehicle
    pb = canonical(vehicle=veh, actuation=act, knots=4, horizon=0.2)
    K = 5
    q = np.tile(np.asarray(veh.q0, dtype=float), (K, 1))
    ee = np.tile(np.array(veh.ee_position(q[0])).ravel(), (K, 1))
    hover = act.hover(veh.gravity(q[0]))
    path = tmp_path / "trajectory.npz"
    np.savez(path, t=np.linspace(0, 0.2, K), q=q, v=np.zeros((K, veh.nv)),
             thrust=np.tile(hover[act.thrust], (K - 1, 1)),
             joint_torque=np.tile(hover[act.torque], (K - 1, 1)), ee_position=ee,
             vehicle=np.array(veh.name), urdf_sha256=np.array(veh.urdf_sha256),
             urdf_xml=np.array(veh.urdf_xml))
    ref = load_trajectory(path, pb)
    assert ref.X.shape == (K, veh.nx) and ref.U.shape == (K - 1, act.nu)
    with pytest.raises(InputError, match=f"vehicle '{veh.name}', not of 'paper quadrotor'"):
        load_trajectory(path, canonical())


def test_paper_only_inputs_are_refused_for_a_urdf_vehicle(vehicle):
    veh, act = vehicle
    pb = canonical(vehicle=veh, actuation=act)
    from qm_pin.model.params import TABLE_II

    with pytest.raises(InputError, match="--plant-params"):
        run_mpc((0.0, 0.0, 0.0), problem=pb, config=MpcConfig(**VM),
                plant_error=PlantError(base=TABLE_II))
    from ocp.mpc.reference import QuinticReference

    with pytest.raises(InputError, match="quintic scenario"):
        run_mpc(QuinticReference(canonical()), problem=pb, config=MpcConfig(**VM))


def test_default_weights_are_the_vehicles(vehicle):
    assert MpcWeights.for_vehicle(canonical().vehicle) == MpcWeights()
    w = MpcWeights.for_vehicle(vehicle[0])
    assert (w.ee, w.ee_terminal, w.thrust) == (1e6, 1e7, 0.1)


@pytest.fixture
def no_build(monkeypatch):
    """Any CasADi build of a vehicle's dynamics fails as a bug (exit 1, not 2)."""
    from ocp.vehicle import Vehicle

    def built(self):
        raise AssertionError(f"the dynamics of {self.name} were built")

    monkeypatch.setattr(Vehicle, "_built", built)


@pytest.mark.parametrize("extra,words", [
    (["--vehicle", "borinot", "--ee", "tool"], "either --vehicle or --urdf"),
    (["--urdf", "{urdf}"], "--urdf FILE, --thrusters TOML and --ee FRAME"),
    (["--urdf", "{urdf}", "--thrusters", "{toml}", "--ee", "nope"], "no frame named 'nope'"),
    (["--urdf", "{urdf}", "--thrusters", "{bad}", "--ee", "tool"], "axis_B must be a unit"),
    (["--vehicle", "borinot", "--target", "0", "0", "500"], "outside the workspace"),
    (["--vehicle", "borinot", "--target", "0", "0", "1e9"], "--target Z must be"),
    (["--vehicle", "borinot", "--quintics"], "--quintics is the paper's vehicle's"),
    (["--vehicle", "borinot", "--compare-fl"], "--compare-fl is the paper's vehicle's"),
    (["--vehicle", "borinot", "--plant-params", "{toml}"], "--plant-params is the paper's"),
    (["--vehicle", "borinot", "--params", "{toml}"], "--params sets the paper's vehicle"),
    (["--vehicle", "borinot", "--mass-scale", "20"], "--mass-scale"),
    (["--vehicle", "borinot", "--ee-weight", "-1"], "ee"),
])
def test_cli_bad_vehicle_input_one_line_before_any_build(files, tmp_path, capsys, no_build,
                                                         extra, words):
    text = layout_to_toml(G.layout())           # the first rotor's axis not a unit vector
    first = text.index("axis = [")
    bad = tmp_path / "bad.toml"
    bad.write_text(text[:first] + "axis = [0, 0, 2" + text[text.index("]", first):])
    argv = [a.format(urdf=files[0], toml=files[1], bad=bad) for a in extra]
    assert main(["mpc", *argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "out").exists()


def test_cli_runs_a_urdf_vehicle(files, tmp_path, capsys, monkeypatch):
    import qm_pin.commands.mpc as cmd

    config = cmd._config

    def on_the_vm(args, vehicle=None):        # no C build in the test suite
        cfg, err, noise = config(args, vehicle)
        return replace(cfg, compile_c=False), err, noise

    monkeypatch.setattr(cmd, "_config", on_the_vm)
    out = tmp_path / "mpc"
    veh, _ = from_files(files[0], files[1], "tool")
    ee0 = np.array(veh.ee_position(np.asarray(veh.q0, dtype=float))).ravel()
    target = [str(c) for c in ee0 + np.array([0.02, 0.0, 0.02])]
    rc = main(["mpc", "--urdf", str(files[0]), "--thrusters", str(files[1]), "--ee", "tool",
               "--target", *target, "--step", "euler", "--prediction-knots", "10",
               "--prediction-horizon", "0.2", "--t-final", "0.3", "--mass-scale", "1.1",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["weights"]["ee"] == 1e6 and s["plant_error"]["mass_scale"] == 1.1
    assert s["solve_time_ms"]["control_steps"] == 30
    data = np.load(out / "results.npz")
    assert data["rotor_speed"].shape[1] == 6 and data["q"].shape[1] == veh.nq
    for name in ("mpc.png", "results.html"):
        assert (out / name).exists(), name
