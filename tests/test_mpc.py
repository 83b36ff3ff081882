"""Model-predictive control in closed loop on the Pinocchio plant (ocp.mpc, ``qm-pin mpc``).

Short episodes with the semi-implicit Euler prediction model (its C code builds in seconds;
the default RK4 model is measured by benchmarks/bench_mpc.py).  Tolerances from measured
values (in the comments) with headroom.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ocp.canonical import canonical
from ocp.gauss_newton import solve_gn
from ocp.mpc import MpcConfig, Noise, PlantError, run_mpc
from ocp.mpc.reference import TrajectoryReference, load_trajectory
from qm_pin.cli import main
from qm_pin.infra.errors import InfeasibleReferenceError, InputError

FAST = dict(step="euler")            # 25 knots of 20 ms, 1 iteration, 10 ms period
ERROR = PlantError(mass_scale=1.1, payload=0.025)
NOISE = Noise(position=1e-4, attitude=1e-4, joints=1e-4, velocity=1e-3, seed=1)


@pytest.fixture(scope="module")
def optimum():
    return solve_gn(canonical())


@pytest.fixture(scope="module")
def episode(optimum):
    return run_mpc(optimum, config=MpcConfig(**FAST), plant_error=ERROR, noise=NOISE)


def test_tracks_the_optimum_under_model_error_offset_free(optimum, episode):
    s = episode.summary
    assert s["status"] == "ok" and s["solve_time_ms"]["failed_steps"] == 0
    # measured 3.3 mm max over [0, T] with 10 % mass error, 25 g payload, noise
    assert s["ee_error_m"]["max"] < 5e-3
    # offset-free: holding the final point, 0.08 mm after 1 s
    assert s["ee_error_hold_m"]["final"] < 5e-4
    # the estimate found the payload's and the extra mass's weight (force along -Z in I)
    total = optimum.problem.params.total_mass
    expected = -(0.1 * total + 0.025) * optimum.problem.params.g
    assert s["final_disturbance"][2] == pytest.approx(expected, rel=0.15)
    a = episode.arrays
    n = len(a["t"])
    for key in ("q", "v", "rotor_speed", "ee_position", "ee_desired", "desired"):
        assert len(a[key]) == n
    assert a["horizon_ee"].shape[1:] == (26, 3) and len(a["horizon_t"]) >= 3


def test_without_the_estimate_the_payload_leaves_a_steady_error(optimum, episode):
    r = run_mpc(optimum, config=MpcConfig(estimator_gain=0.0, **FAST), plant_error=ERROR,
                noise=NOISE)
    # measured 3.6 mm final without the estimate against 0.08 mm with it
    assert r.summary["ee_error_hold_m"]["final"] > 2e-3
    assert r.summary["ee_error_hold_m"]["final"] > 10 * \
        episode.summary["ee_error_hold_m"]["final"]


def test_floor_is_kept_when_the_target_lies_on_it():
    pb = canonical()
    ee0 = np.array(pb.vehicle.ee_position(np.asarray(pb.x0)[:9])).ravel()
    floor = ee0[2] - 0.05
    pbf = pb.with_(bounds=replace(pb.bounds, ee_floor=floor))
    r = run_mpc((ee0[0] + 0.05, ee0[1], floor), problem=pbf,
                config=MpcConfig(duration=1.0, **FAST), noise=NOISE)
    m = r.summary["constraints"]["ee_floor"]
    # measured: smallest margin 1.7 mm; the end effector settles 2.95 mm above the floor
    # (the MPC's 3 mm back-off) instead of on the target
    assert not m["violated"] and m["min_margin"] > 5e-4
    z_final = r.arrays["ee_position"][-1, 2] - floor
    assert 2e-3 < z_final < 4e-3
    # the same episode without the floor goes onto the target
    free = run_mpc((ee0[0] + 0.05, ee0[1], floor), problem=pb,
                   config=MpcConfig(duration=1.0, **FAST), noise=NOISE)
    assert free.summary["ee_error_m"]["final"] < 5e-4


def test_a_failed_step_is_logged_and_the_previous_plan_applied(optimum, monkeypatch):
    from ocp.riccati import RiccatiSolver

    calls = {"n": 0}
    real = RiccatiSolver.solve

    def flaky(self, stage, term, mu):
        calls["n"] += 1
        return 3 if calls["n"] % 7 == 0 else real(self, stage, term, mu)

    monkeypatch.setattr(RiccatiSolver, "solve", flaky)
    r = run_mpc(optimum, config=MpcConfig(duration=0.5, **FAST))
    s = r.summary
    assert s["status"] == "ok"
    assert s["solve_time_ms"]["failed_steps"] == 50 // 7
    assert "solver step failed" in r.log[0] and "previous plan" in r.log[0]
    assert s["ee_error_m"]["max"] < 5e-3


def test_a_plant_that_cannot_hover_ends_failed_with_partial_files(tmp_path, capsys):
    from qm_pin.model.params import TABLE_II

    out = tmp_path / "m"
    # a body three times heavier (the plant's TOML) and all masses 1.2 x: hover needs more
    # than the rotors' 3.7 N
    TABLE_II.replace(m=3 * TABLE_II.m).to_toml(tmp_path / "heavy.toml")
    rc = main(["mpc", "--target", "0", "0", "-0.2", "--step", "euler", "--plant-params",
               str(tmp_path / "heavy.toml"), "--mass-scale", "1.2", "--t-final", "5",
               "--out", str(out), "--no-html"])
    assert rc == 3  # completed (its results written) but failed its purpose
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the MPC episode diverged: " in err and "at t = " in err
    assert (out / "results.partial.npz").exists() and not (out / "results.npz").exists()
    s = json.loads((out / "summary.partial.json").read_text())
    assert s["status"] == "failed" and s["failure"].startswith("diverged")
    assert s["plant_error"]["base"]["m"] == pytest.approx(3 * TABLE_II.m)


def test_bad_input_one_clear_error(optimum, tmp_path):
    with pytest.raises(InputError, match="period must be at least the plant step"):
        MpcConfig(period=5e-4)
    with pytest.raises(InputError, match="whole number of plant steps"):
        MpcConfig(period=0.0105)
    other = tmp_path / "other.npz"
    np.savez(other, t=np.linspace(0, 1, 3), q=np.zeros((3, 9)), v=np.zeros((3, 8)),
             thrust=np.zeros((2, 6)), joint_torque=np.zeros((2, 2)),
             ee_position=np.zeros((3, 3)), vehicle=np.array("borinot"),
             urdf_sha256=np.array("abc"))
    with pytest.raises(InputError, match="vehicle 'borinot'"):
        load_trajectory(other, canonical())
    ref = TrajectoryReference.from_solution(optimum)
    ref.U = ref.U.copy()
    ref.U[10, 2] = 5.0            # above the rotors' 3.7 N
    with pytest.raises(InfeasibleReferenceError, match="infeasible reference"):
        run_mpc(ref, config=MpcConfig(**FAST))


def test_cli_writes_the_outputs_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "mpc"
    rc = main(["mpc", "--target", "0", "0", "-0.2", "--step", "euler", "--t-final", "0.3",
               "--noise", "1e-4", "1e-4", "1e-4", "1e-3", "--out", str(out),
               "--json", str(tmp_path / "s.json")])
    assert rc == 0
    for name in ("results.npz", "summary.json", "mpc.png", "mpc.svg", "results.html"):
        assert (out / name).exists(), name
    s = json.loads((out / "summary.json").read_text())
    assert s["reference"] == "regulation" and s["solve_time_ms"]["control_steps"] == 30
    assert "controller step: mean" in capsys.readouterr().out
    assert main(["mpc", "--period", "0.0005", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--period must be at least" in err
    assert main(["mpc", "--problem", "demining", "--target", "0", "0", "-1.5",
                 "--out", str(out)]) == 2
    assert "below the floor (-1.000 m): unreachable" in capsys.readouterr().err


def test_cli_tracks_a_trajectory_file_and_compares_with_fl(optimum, tmp_path, capsys):
    from ocp.results import save

    save(optimum, tmp_path / "opt")
    loaded = load_trajectory(tmp_path / "opt" / "trajectory.npz", canonical())
    assert np.allclose(loaded.X, optimum.X) and np.allclose(loaded.U, optimum.U)
    rc = main(["mpc", "--trajectory", str(tmp_path / "opt" / "trajectory.npz"), "--step",
               "euler", "--hold", "0", "--compare-fl", "--no-html", "--out",
               str(tmp_path / "m")])
    assert rc == 0
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    fl, mpc = s["comparison"]
    # measured on the nominal plant: FL 50.6 mm, MPC 2.5 mm (Euler model)
    assert fl["controller"].startswith("FL") and fl["ee_max_mm"] > 20
    assert mpc["ee_max_mm"] < 5 and mpc["ee_max_mm"] < fl["ee_max_mm"] / 5
    assert "side by side" in capsys.readouterr().out


def test_paper_quintics_tracked_with_a_payload(tmp_path):
    out = tmp_path / "q"
    assert main(["mpc", "--quintics", "--step", "euler", "--payload", "0.025", "--hold", "0.5",
                 "--no-html", "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    # measured 0.32 mm max along the quintics, 0.013 mm after the hold (Euler model)
    assert s["reference"] == "paper quintics" and s["ee_error_m"]["max"] < 1.5e-3
    assert s["ee_error_hold_m"]["final"] < 2e-4
    a = np.load(out / "results.npz")
    assert np.allclose(a["ee_desired"][0], [-0.1, 0.0, -0.25], atol=1e-9)
    assert np.linalg.norm(a["ee_position"][-1] - a["ee_desired"][-1]) < 5e-4


def test_optimize_track_mpc(tmp_path, monkeypatch, capsys):
    from qm_pin.commands import optimize

    monkeypatch.setattr(optimize, "track_mpc_config", lambda: MpcConfig(**FAST))
    rc = main(["optimize", "--out", str(tmp_path), "--no-html", "--track", "mpc"])
    assert rc == 0
    s = json.loads((tmp_path / "track_mpc" / "summary.json").read_text())
    assert s["status"] == "ok" and s["ee_error_m"]["max"] < 5e-3
    assert "closed-loop tracking (ok)" in capsys.readouterr().out
