"""``qm-pin optimize``: files, their contents, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qm_pin.cli import main


def test_optimize_writes_trajectory_summary_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["optimize", "--knots", "10", "--out", str(out), "--no-html"])
    assert rc == 0
    data = np.load(out / "trajectory.npz")
    N = 10
    shapes = {"t": (N + 1,), "q": (N + 1, 9), "v": (N + 1, 8), "thrust": (N, 4),
              "joint_torque": (N, 2), "ee_position": (N + 1, 3)}
    for key, shape in shapes.items():
        assert data[key].shape == shape, key
    summary = json.loads((out / "summary.json").read_text())
    for key in ("status", "success", "iterations", "solve_time_s", "cost", "ee_final_error_m",
                "max_constraint_violation", "active_bounds"):
        assert key in summary
    assert summary["success"] and summary["ee_final_error_m"] < 1e-3
    assert np.linalg.norm(data["ee_position"][-1] - [0.6, -0.3, 0.4]) < 1e-3
    assert (out / "trajectory.png").stat().st_size > 10_000
    assert "end-effector error" in capsys.readouterr().out


def test_optimize_unreachable_target_exits_with_one_line(tmp_path, capsys):
    # 40 m in 2 s passes the workspace bound (50 m at most) but is not reached
    rc = main(["optimize", "--knots", "10", "--target", "40", "0", "0", "--out",
               str(tmp_path), "--no-html"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("qm-pin: error: target not reached"), err
    assert (tmp_path / "summary.partial.json").exists()


def test_optimize_refuses_bad_options(tmp_path, capsys):
    assert main(["optimize", "--knots", "1", "--out", str(tmp_path)]) == 2
    assert main(["optimize", "--horizon", "-1", "--out", str(tmp_path)]) == 2
    assert main(["optimize", "--solver", "gn", "--problem", "demining",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "knots" in err and "horizon" in err and "ipopt" in err


def test_optimize_track_reports_closed_loop_end_effector_error(tmp_path, capsys):
    rc = main(["optimize", "--knots", "20", "--out", str(tmp_path), "--no-html", "--track"])
    out = capsys.readouterr().out
    assert rc == 0, out
    report = json.loads((tmp_path / "track" / "tracking.json").read_text())
    assert report["status"] == "ok"
    # the paper's controller (open-loop X/Y) follows the optimal motion to within 0.2 m
    assert 0.0 < report["ee_error_max_m"] < 0.2
    assert "closed-loop tracking" in out
    assert (tmp_path / "track" / "results.npz").exists()


def test_command_line_api_and_benchmark_share_one_stopping_rule(tmp_path):
    """`qm-pin optimize`, ocp.solve(..., "gn") and benchmarks/bench_ocp.py's timed solve stop
    at the same iterate of the canonical problem: the first that passes the KKT certificate
    (stationarity <= 1e-6, gaps <= 1e-8), with the README's cost 0.0514705."""
    import sys
    from pathlib import Path

    from ocp import canonical, solve
    from ocp.csolver import TOL_FEASIBILITY, TOL_STATIONARITY

    assert main(["optimize", "--out", str(tmp_path), "--no-html", "--quiet"]) == 0
    cli = json.loads((tmp_path / "summary.json").read_text())
    api = solve(canonical(), "gn", max_iter=300)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import bench_ocp
    finally:
        sys.path.pop(0)
    _, bench = bench_ocp.time_ours(canonical(), 1, 0)
    assert cli["solver"] == "gn" and cli["status"] == "converged" and api.success
    assert cli["iterations"] == api.iterations == bench.iterations
    assert cli["cost"] == api.cost() == bench.cost()
    assert abs(cli["cost"] - 0.0514705) < 5e-8                  # the README's figure
    kkt = cli["kkt"]
    assert kkt["stationarity"] <= TOL_STATIONARITY and kkt["primal_feasibility"] <= TOL_FEASIBILITY
    # a certificate, not a fixed count: the iterate before the last one did not pass it
    assert api.extra["stationarity_history"][-2] > TOL_STATIONARITY


@pytest.mark.parametrize("vehicle, x", [([], "50"), (["--vehicle", "borinot"], "100")])
def test_target_outside_the_workspace_is_refused_before_solving(tmp_path, capsys, monkeypatch,
                                                               request, vehicle, x):
    """A physics bound (thrust limits, mass, vehicle size, horizon), not a guess: in 2 s the
    paper's vehicle (4 x 3.7 N on 0.606 kg) reaches at most 50.0 m, Borinot (6 x 19.2 N on
    2.91 kg) 80.8 m.  Refused before anything is built: neither the Pinocchio-CasADi
    generator nor any compiled code is asked for, whatever the cache holds."""
    import qm_pin.infra.compile
    import qm_pin.model.pincasadi
    from ocp.vehicle import _urdf_vehicle

    def no_build(*args, **kwargs):
        raise AssertionError("a build was started before the target was checked")

    _urdf_vehicle.cache_clear()      # a vehicle built by an earlier test must not hide a build
    request.addfinalizer(_urdf_vehicle.cache_clear)   # nor one built here serve later tests
    for module, name in ((qm_pin.model.pincasadi, "pinocchio_functions"),
                         (qm_pin.model.pincasadi, "generator"),
                         (qm_pin.infra.compile, "_library")):
        monkeypatch.setattr(module, name, no_build)
    out = tmp_path / "o"
    rc = main(["optimize", *vehicle, "--target", x, "0", "0", "--out", str(out),
               "--no-html"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    for words in (f"({x}.0, 0.0, 0.0) m at t = 2 s is outside the workspace", "N of thrust",
                  "reach at most"):
        assert words in err, err
    assert not out.exists()


@pytest.mark.parametrize("option, name", [(["--tilt-max", "20"], "tilt_max (--tilt-max)"),
                                          (["--floor", "-0.5"], "body_floor (--floor)"),
                                          (["--ee-floor", "-0.5"], "ee_floor (--ee-floor)"),
                                          (["--stationary"], "stationary_final")])
def test_gn_refuses_state_bounds_naming_them_and_csolver(tmp_path, capsys, option, name):
    out = tmp_path / "o"
    assert main(["optimize", "--solver", "gn", *option, "--out", str(out), "--no-html"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and name in err and "--solver csolver or auto" in err
    assert not out.exists()
