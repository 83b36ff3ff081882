"""Closed-loop simulation: CasADi plant step = Pinocchio step, compiled loop = Python loop,
outputs written, divergence reported with partial results, bad options refused."""

import json

import casadi as ca
import numpy as np
import pytest

from qm_pin.cli import main
from qm_pin.model.dynamics import exact_functions
from qm_pin.infra.errors import QmPinError
from qm_pin.model.params import PID, TABLE_II, TABLE_III
from qm_pin.model.robot import load_robot, random_state
from qm_pin.sim import SimConfig, save_results, simulate
from qm_pin.sim.plant import PinocchioPlant, PlantConfig, casadi_step

SHORT = dict(t_final=0.3, duration=2.0, chunk=100)


@pytest.mark.parametrize("cfg", [PlantConfig(), PlantConfig(saturation=True, motor_lag=0.02)])
def test_casadi_plant_step_equals_pinocchio_step(cfg, tmp_path):
    """One RK4 step (1 ms) of the CasADi twin matches pin.aba + pin.integrate to 1e-9."""
    rng = np.random.default_rng(7)
    plant = PinocchioPlant(TABLE_II, cfg)
    q, v = ca.SX.sym("q", 9), ca.SX.sym("v", 8)
    Wm, Wc, tj = ca.SX.sym("Wm", cfg.n_motor), ca.SX.sym("Wc", 4), ca.SX.sym("tj", 2)
    f = ca.Function("step", [q, v, Wm, Wc, tj],
                    list(casadi_step(TABLE_II, cfg, exact_functions(TABLE_II)["fd"],
                                     q, v, Wm, Wc, tj, 1e-3)))
    for _ in range(30):
        q0, v0, _ = random_state(load_robot(TABLE_II), rng, max_tilt=1.0, speed=3.0)
        W_cmd, tau = rng.uniform(100, 400, 4), rng.uniform(-0.2, 0.2, 2)
        W_m = rng.uniform(150, 300, cfg.n_motor)
        ref = plant.step(q0, v0, W_m, W_cmd, tau, 1e-3)
        got = [np.array(x).ravel() for x in f(q0, v0, W_m, W_cmd, tau)]
        for a, b in zip(ref, got):
            assert np.max(np.abs(a - b), initial=0.0) <= 1e-9 * max(1.0, np.abs(a).max(initial=0))


def test_compiled_loop_equals_pinocchio_loop():
    """The whole closed loop: compiled CasADi and Python pin.aba give the same run."""
    fast = simulate(SimConfig(controller="paper", **SHORT))
    ref = simulate(SimConfig(controller="paper", engine="pinocchio", **SHORT))
    assert fast.summary["status"] == ref.summary["status"] == "ok"
    for key in ("q", "v", "rotor_speed", "joint_torque"):
        assert np.allclose(fast.arrays[key], ref.arrays[key], rtol=0, atol=1e-9), key


def test_exact_controller_tracks_z_psi_joints():
    """On the exact plant, Z, psi, th1, th2 follow their quintics (the Fig. 7 channels)."""
    res = simulate(SimConfig(controller="exact", t_final=1.0, duration=2.0, chunk=100))
    tr = res.summary["tracking"]
    for name in ("z", "psi", "th1", "th2"):
        assert tr[name]["max"] < 1e-3, name
    assert res.summary["status"] == "ok"
    assert res.arrays["q"].shape == (len(res.arrays["t"]), 9)


def test_adaptive_integrator_agrees_with_rk4():
    rk4 = simulate(SimConfig(controller="exact", engine="pinocchio", **SHORT))
    ada = simulate(SimConfig(controller="exact", engine="pinocchio", integrator="adaptive",
                             adaptive_tol=1e-11, **SHORT))
    assert np.allclose(ada.arrays["q"][-1], rk4.arrays["q"][-1], atol=1e-8)


def test_outputs_are_written(tmp_path):
    res = simulate(SimConfig(controller="exact", **SHORT))
    paths = save_results(res, tmp_path, html=False)
    data = np.load(paths["results"])
    K = len(data["t"])
    for key, width in (("q", 9), ("v", 8), ("rotor_speed", 4), ("joint_torque", 2),
                       ("desired", 6), ("ee_position", 3), ("ee_desired", 3)):
        assert data[key].shape == (K, width), key
    summary = json.loads(paths["summary"].read_text())
    assert set(summary["tracking"]) == {"x", "y", "z", "psi", "th1", "th2"}
    for key in ("sim_time_s", "wall_time_s", "max_rotor_speed", "max_joint_torque",
                "saturated_time_s", "status"):
        assert key in summary
    assert paths["png"].stat().st_size > 0 and paths["svg"].stat().st_size > 0


def test_saturation_is_counted():
    # above the hover speed (223.2 rad/s), below what the 2 s quintics' climb needs
    low = TABLE_II.replace(W_max=238.0)
    res = simulate(SimConfig(controller="exact", saturation=True, params=low, **SHORT))
    assert res.summary["saturated_time_s"] > 0
    assert res.arrays["rotor_speed"].max() <= 238.0 + 1e-9


def test_diverging_run_stops_cleanly(tmp_path, capsys):
    """Destabilising gains: status 'diverged', results up to then saved."""
    bad = TABLE_III.__class__(phi=PID(-64.0, -16.0, 0.0))
    res = simulate(SimConfig(controller="exact", gains=bad, t_final=5.0, duration=1.0,
                             chunk=100))
    assert res.summary["status"].startswith("diverged")
    assert 0 < len(res.arrays["t"]) < 5000
    assert np.all(np.isfinite(res.arrays["q"]))
    save_results(res, tmp_path, html=False)
    # a failed run's results go under their own names (docs/reliability.md, "Outputs")
    assert (tmp_path / "results.partial.npz").exists()
    assert not (tmp_path / "results.npz").exists()
    assert json.loads((tmp_path / "summary.partial.json").read_text())["status"] == "failed"


def test_cli_writes_results_and_rejects_bad_options(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--controller", "paper", "--t-final", "0.2", "--duration", "2",
                 "--out", str(out), "--no-html", "--no-progress"]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "ok"
    assert main(["simulate", "--dt", "-0.001", "--out", str(out), "--no-html"]) == 2
    assert "dt must be" in capsys.readouterr().err


@pytest.mark.parametrize("kwargs", [{"dt": 0.0}, {"control_every": 0}, {"engine": "ode"},
                                    {"payload": -0.05}, {"t_final": float("nan")},
                                    {"integrator": "adaptive"}])
def test_bad_simulation_options(kwargs):
    with pytest.raises(QmPinError):
        SimConfig(**kwargs)
