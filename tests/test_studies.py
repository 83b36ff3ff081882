"""qm_pin.studies: definitions, seeds, Dask fault tolerance, resume, loopback sockets."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qm_pin.cli import main
from qm_pin.studies import (StudyDefinition, StudyError, done_rows, load_results,
                            parse_factor, run_study, wilson_interval)
from qm_pin.studies.runner import run_chunk

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
DASK = str(Path(PY).with_name("dask"))
#: A tiny robustness study: plant-only factors (no per-row model rebuild), 150 ms runs.
SMALL = dict(kind="robustness", runs=16, seed=7, scenario={"t_final": 0.15},
             factors=(parse_factor("payload=uniform(0,0.02)"),
                      parse_factor("motor_lag=uniform(0.005,0.02)")))
SMALL_ARGS = ["study", "robustness", "--runs", "16", "--seed", "7", "--t-final", "0.15",
              "--vary", "payload=uniform(0,0.02)", "--vary", "motor_lag=uniform(0.005,0.02)",
              "--no-figures", "--no-progress"]
#: Columns that depend on where and when a row ran, not on the study.
VOLATILE = ["worker", "wall_time_s", "cpu_time_s"]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    return env


def _stable(df):
    return df.drop(columns=VOLATILE).sort_values("row").reset_index(drop=True)


@pytest.fixture(scope="module")
def reference_table(tmp_path_factory):
    """SMALL on the embedded cluster with one worker."""
    out = tmp_path_factory.mktemp("ref")
    run_study(StudyDefinition(**SMALL), out, workers=1, chunk=2, progress=False)
    df = load_results(out)
    import json

    meta = json.loads((out / "study.json").read_text())
    assert meta["status"] == "complete" and meta["rows_written"] == 16
    assert meta["definition"]["seed"] == 7 and meta["versions"]["dask"]
    n_ok = int((df["status"] == "ok").sum())
    assert meta["totals"]["failure_rate"] == pytest.approx(1 - n_ok / 16)
    assert meta["totals"]["failure_rate_ci95_wilson"] == list(wilson_interval(16 - n_ok, 16))
    assert meta["figures"] == ["histograms.png"] and (out / "histograms.png").stat().st_size
    assert (df["ee_error_max"] > 0).all() and (df["max_rotor_speed"] > 200).all()
    assert list(df["row"]) == list(range(16))
    assert set(df["status"]) <= {"ok", "saturated"}
    assert set(df["study_id"]) == {StudyDefinition(**SMALL).study_id}
    assert list(df.columns[:5]) == ["study_id", "row", "seed", "payload", "motor_lag"]
    return _stable(df)


# ----------------------------------------------------------------------------- definitions
def test_row_values_depend_on_seed_and_index_only():
    d = StudyDefinition(**SMALL)
    a = [d.row_values(i) for i in range(16)]
    b = [d.row_values(i) for i in reversed(range(16))][::-1]
    assert a == b
    assert len({d.row_seed(i) for i in range(16)}) == 16
    other = StudyDefinition(**{**SMALL, "seed": 8})
    assert other.row_values(3) != d.row_values(3)
    pay = np.array([v["payload"] for v in a])
    assert 0 <= pay.min() and pay.max() <= 0.02 and pay.std() > 0.002


def test_grid_rows_in_c_order_times_runs():
    d = StudyDefinition("reach-map", (parse_factor("x=grid(0,1,3)"),
                                      parse_factor("z=values(-1,-0.5)")), runs=1)
    assert d.n_rows == 6
    assert [(d.row_values(i)["x"], d.row_values(i)["z"]) for i in (0, 1, 5)] == \
        [(0.0, -1.0), (0.0, -0.5), (1.0, -0.5)]


def test_wilson_interval_known_values():
    # Wilson (1927) score interval, z = 1.96: 5/10 -> (0.2366, 0.7634), 0/10 -> (0, 0.2775)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)


@pytest.mark.parametrize("vary, message", [
    ("mass=normal(0,0.05)", "unknown parameter 'mass'"),
    ("m=normal(0,-0.05)", "standard deviation must be >= 0"),
    ("payload=values()", "empty grid"),
    ("x0_position=grid(0,0.01,3)", "is a vector (x0_position.x"),
    ("m=gauss(0,1)", "unknown distribution 'gauss'"),
    ("m=normal(0)", "normal takes 2 numbers"),
    ("payload=uniform(-1,0)", "payload"),
])
def test_bad_definitions_exit_2_with_one_line(vary, message, capsys, tmp_path):
    rc = main(["study", "robustness", "--vary", vary, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "o").exists()


def test_bad_study_file_and_grid(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('kind = "reach-map"\n[factors]\nx = {grid = [0, 1, 0]}\n')
    assert main(["study", "reach-map", "--file", str(f)]) == 2
    assert "grid(LO,HI,N)" in capsys.readouterr().err
    f.write_text('kind = "robustness"\n[scenario]\nt_finl = 1\n')
    assert main(["study", "robustness", "--file", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "unknown scenario option(s) t_finl" in capsys.readouterr().err
    with pytest.raises(StudyError, match="runs must be"):
        StudyDefinition("gains", (), runs=0)


def test_failed_run_is_a_row_not_a_crash():
    d = StudyDefinition("robustness", (parse_factor("Ix=fixed(-0.5)"),), runs=1,
                        scenario={"t_final": 0.05})
    (rec,) = run_chunk(d.kind, d.scenario, d.rows([0]))
    assert rec["status"] == "error" and "triangle inequality" in rec["status_detail"]
    assert np.isnan(rec["ee_error_max"]) and rec["row"] == 0


def test_gains_row_beyond_the_sampled_derivative_limit_diverges(tmp_path):
    # phi's derivative gain with a 1 ms zero-order hold: Kd dt = 3 > 2 is unstable in
    # discrete time (the Table III Kd = 16 gives Kd dt = 0.016)
    d = StudyDefinition("gains", (parse_factor("phi.Kd=values(16,3000)"),),
                        scenario={"t_final": 0.1})
    ok, bad = run_chunk(d.kind, d.scenario, d.rows([0, 1]))
    assert ok["status"] == "ok" and ok["ee_error_max"] < 1e-4 and ok["phi.Kd"] == 16.0
    assert bad["status"] == "diverged" and "non-finite" in bad["status_detail"]
    assert bad["sim_time_s"] < 0.05
    import pandas as pd

    from qm_pin.studies.report import summarise, write_figures

    df = pd.DataFrame([ok, bad])
    assert [p.name for p in write_figures(d, df, tmp_path)] == ["histograms.png",
                                                               "stability.png"]
    totals = summarise(d, df)
    assert totals["status_counts"] == {"ok": 1, "diverged": 1}
    assert totals["failure_rate"] == 0.5


def test_reach_rows_report_success_bounds_and_failure(tmp_path):
    d = StudyDefinition("reach-map", (parse_factor("x=fixed(0.5)"), parse_factor("y=fixed(0.2)"),
                                      parse_factor("z=values(-1.0,-1.5)")),
                        scenario={"problem": "demining", "knots": 10})
    ground, below = run_chunk(d.kind, d.scenario, d.rows([0, 1]))
    assert ground["success"] and ground["status"] == "ok" and ground["solver"] == "csolver"
    assert ground["ee_final_error_m"] < 1e-3 and ground["cost"] > 0
    assert "ee_floor" in ground["active_bounds"].split(",")
    assert ground["iterations"] > 0 and ground["solve_time_s"] > 0
    assert not below["success"] and below["status"] == "failed"
    assert "below the floor" in below["status_detail"]
    import pandas as pd

    from qm_pin.studies.report import write_figures

    paths = write_figures(d, pd.DataFrame([ground, below]), tmp_path)
    assert [p.name for p in paths] == ["reach_slices.png", "reach_map.html"]
    import base64
    import re

    import umsgpack

    page = (tmp_path / "reach_map.html").read_text()
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in
            re.findall(r'"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', page)]
    (cloud,) = [c for c in cmds if c.get("path") == "/meshcat/study/targets"]
    geometry = cloud["object"]["geometries"][0]["data"]["attributes"]
    pos = np.frombuffer(geometry["position"]["array"].data, np.float32).reshape(-1, 3)
    col = np.frombuffer(geometry["color"]["array"].data, np.float32).reshape(-1, 3)
    assert np.allclose(pos, [[0.5, 0.2, -1.0], [0.5, 0.2, -1.5]])
    assert np.allclose(col[1], [1, 0, 0]) and not np.allclose(col[0], [1, 0, 0])


# ----------------------------------------------------------------------------- Dask
def _wait_for(predicate, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _chunks(out: Path) -> list[Path]:
    return sorted((out / "rows").glob("chunk-*.parquet"))


def test_worker_killed_mid_study_loses_and_duplicates_nothing(tmp_path, reference_table):
    env = _env()
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(sched_file.exists, 30, "the scheduler file")
        time.sleep(0.2)
        import json

        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [subprocess.Popen([DASK, "worker", address, "--nthreads", "1",
                                     "--no-nanny", "--host", "127.0.0.1", "--no-dashboard",
                                     "--name", f"w{i}"], env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for i in range(2)]
        procs += workers
        out = tmp_path / "remote"
        client = subprocess.Popen([PY, "-m", "qm_pin.cli", *SMALL_ARGS, "--chunk", "2",
                                   "--scheduler", address, "--out", str(out)], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(client)
        _wait_for(lambda: len(_chunks(out)) >= 1, 90, "the first chunk")
        workers[1].send_signal(signal.SIGKILL)
        assert len(_chunks(out)) < 8, "the study ended before the kill"
        workers[1].wait(10)
        stdout, stderr = client.communicate(timeout=120)
        assert client.returncode == 0, stderr[-2000:]
        df = load_results(out)
        assert sorted(df["row"]) == list(range(16))  # every row, exactly once
        assert len(_chunks(out)) == 8
        assert len(done_rows(out)) == 16
        import pandas.testing as pdt

        pdt.assert_frame_equal(_stable(df), reference_table)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)


def test_sigint_then_resume_gives_the_uninterrupted_table(tmp_path, reference_table):
    out = tmp_path / "interrupted"
    args = [PY, "-m", "qm_pin.cli", *SMALL_ARGS, "--chunk", "1", "--workers", "1",
            "--out", str(out)]
    # its own process group, default SIGINT disposition: killpg is what Ctrl-C does
    proc = subprocess.Popen(args, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(lambda: len(_chunks(out)) >= 1, 90, "the first chunk")
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr[-2000:]
    assert "qm-pin: interrupted by SIGINT: the finished rows are kept in" in stderr and \
        "Traceback" not in stderr, stderr[-2000:]
    partial = done_rows(out)
    assert 1 <= len(partial) < 16
    res = subprocess.run(args + ["--resume"], env=_env(), capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"{16 - len(partial)} computed now" in res.stdout
    df = load_results(out)
    assert sorted(df["row"]) == list(range(16))
    import pandas.testing as pdt

    pdt.assert_frame_equal(_stable(df), reference_table)
    # resuming a complete study computes nothing; another definition is refused
    res = subprocess.run(args + ["--resume"], env=_env(), capture_output=True, text=True)
    assert res.returncode == 0 and "0 computed now" in res.stdout
    res = subprocess.run([*args[:-2], "--seed", "8", "--out", str(out), "--resume"],
                         env=_env(), capture_output=True, text=True)
    assert res.returncode == 2 and "holds another study" in res.stderr


def test_embedded_cluster_listens_on_loopback_only():
    import psutil

    from qm_pin.studies.engine import start_client

    client, cluster = start_client(None, 1)
    try:
        procs = [psutil.Process()] + psutil.Process().children(recursive=True)
        listening = [c.laddr for p in procs for c in p.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        # scheduler, its dashboard, the nanny, the worker (and their dashboards)
        assert len(listening) >= 4, listening
        assert {a.ip for a in listening} == {"127.0.0.1"}, listening
        assert client.dashboard_link.startswith("http://127.0.0.1:")
    finally:
        client.close()
        cluster.close()


def test_example_study_file_and_command_line_overrides():
    import argparse

    from qm_pin.commands.study import definition

    ns = dict(kind="robustness", file=str(REPO / "examples" / "study_robustness.toml"),
              vary=["b=normal(0,0.01)"], runs=None, seed=None, controller=None, t_final=3.0,
              duration=None, dt=None, saturation=None, motor_lag=None, payload=None,
              problem=None, knots=None, horizon=None, max_iter=None, params=None)
    d = definition(argparse.Namespace(**ns))
    assert d.runs == 200 and d.seed == 1 and d.scenario == {"t_final": 3.0,
                                                            "controller": "exact"}
    assert [f.text() for f in d.factors] == [
        "m=normal(0,0.05)", "I_body=normal(0,0.05)", "b=normal(0,0.01)",
        "payload=uniform(0,0.02)", "motor_lag=uniform(0.01,0.03)"]
    g = definition(argparse.Namespace(**{**ns, "kind": "gains", "file": None, "t_final": None,
                                         "vary": ["theta.Kp=grid(20,200,8)",
                                                  "theta.Kd=grid(0,16,8)"]}))
    assert g.n_rows == 64 and g.row_values(63) == {"theta.Kp": 200.0, "theta.Kd": 16.0}


# ----------------------------------------------------------------------------- batch adapter
def test_sampled_parameters_reach_the_plant_only():
    """A row equals simulate() with the sample as plant_params (controller on Table II), and
    differs from a controller that knows the plant: the parameters are unknown to it (this
    changed on purpose: the former adapter gave them to the controller's model too)."""
    from dataclasses import replace

    from qm_pin.model.params import TABLE_II
    from qm_pin.sim import simulate
    from qm_pin.studies.runner import sim_config

    d = StudyDefinition("robustness", (parse_factor("m=fixed(0.1)"), parse_factor("b=fixed(-0.05)"),
                                       parse_factor("payload=fixed(0.01)")),
                        scenario={"t_final": 0.5})
    (rec,) = run_chunk(d.kind, d.scenario, d.rows([0]))
    cfg = sim_config(d.scenario, d.row_values(0))
    assert cfg.params == TABLE_II and cfg.plant.m == pytest.approx(1.1 * TABLE_II.m)
    assert cfg.plant.b == pytest.approx(0.95 * TABLE_II.b) and cfg.payload == 0.01
    res = simulate(cfg)
    assert rec["track_z_max"] == pytest.approx(res.summary["tracking"]["z"]["max"], rel=1e-9)
    assert rec["max_rotor_speed"] == pytest.approx(res.summary["max_rotor_speed"], rel=1e-9)
    known = simulate(replace(cfg, params=cfg.plant, plant_params=None))
    # measured: max z error 0.106 m with m, b unknown, 0.0094 m with them known (the payload
    # unknown in both)
    assert rec["track_z_max"] > 5 * known.summary["tracking"]["z"]["max"]


def test_initial_state_error_offsets_the_plant_exactly():
    import pinocchio as pin

    from qm_pin.sim.batch import batch_simulator
    from qm_pin.sim.layout import STATE
    from qm_pin.studies.runner import base_config, plant_sample

    d = StudyDefinition("robustness", (parse_factor("x0_position=normal(0,0.02)"),
                                       parse_factor("x0_velocity=normal(0,0.1)"),
                                       parse_factor("x0_attitude=normal(0,0.05)"),
                                       parse_factor("x0_arm=uniform(-0.1,0.1)")),
                        runs=3, seed=5, scenario={"t_final": 0.3})
    v = d.row_values(2)
    assert list(v) == [f"x0_{n}.{c}" for n in ("position", "velocity", "attitude")
                       for c in "xyz"] + ["x0_arm.th1", "x0_arm.th2"]
    sim = batch_simulator(base_config(d.scenario))
    s0 = STATE.unpack(sim.x0)
    _, x0 = sim.plant_of(plant_sample(v, s0["q"]))
    s = STATE.unpack(x0)
    R0 = pin.Quaternion(s0["q"][3:7]).matrix()
    R = pin.Quaternion(s["q"][3:7]).matrix()
    vec = lambda n, cs="xyz": np.array([v[f"x0_{n}.{c}"] for c in cs])  # noqa: E731
    assert np.allclose(s["q"][:3] - s0["q"][:3], vec("position"), atol=1e-12)
    assert np.allclose(pin.log3(R0.T @ R), vec("attitude"), atol=1e-12)
    assert np.allclose(s["q"][7:] - s0["q"][7:], vec("arm", ("th1", "th2")), atol=1e-12)
    assert np.allclose(R @ s["v"][:3] - R0 @ s0["v"][:3], vec("velocity"), atol=1e-12)
    assert np.allclose(s["v"][3:], s0["v"][3:]) and np.allclose(s["v_prev"], s["v"])
    # the run starts off the reference: the position error at t = 0 is the offset
    rows = run_chunk(d.kind, d.scenario, d.rows([0, 1, 2]))
    assert {r["status"] for r in rows} == {"ok"}
    assert rows[2]["track_x_max"] >= abs(v["x0_position.x"]) - 1e-9
    none = StudyDefinition("robustness", (), scenario={"t_final": 0.3})
    (ref,) = run_chunk(none.kind, none.scenario, none.rows([0]))
    assert min(r["ee_error_max"] for r in rows) > 10 * ref["ee_error_max"]


def test_rows_identical_whatever_the_chunking():
    d = StudyDefinition("robustness", (parse_factor("I_body=normal(0,0.05)"),
                                       parse_factor("x0_attitude=normal(0,0.02)")),
                        runs=4, seed=2, scenario={"t_final": 0.2})
    whole = run_chunk(d.kind, d.scenario, d.rows(range(4)))
    parts = run_chunk(d.kind, d.scenario, d.rows([2, 3])) + run_chunk(d.kind, d.scenario,
                                                                       d.rows([0, 1]))
    key = lambda recs: sorted(  # noqa: E731
        [{k: v for k, v in r.items() if k not in VOLATILE} for r in recs],
        key=lambda r: r["row"])
    assert key(whole) == key(parts)


def test_chunk_size_aims_at_ten_seconds_and_splits_the_tail():
    from qm_pin.studies.engine import CHUNK_SECONDS, MAX_CHUNK, TAIL_SPLIT, chunk_size

    assert chunk_size(None) == 1 and chunk_size(0.0, 100, 4) == 1
    assert chunk_size(0.01, 10**6, 4) == int(CHUNK_SECONDS / 0.01)
    assert chunk_size(1e-6, 10**8, 4) == MAX_CHUNK
    assert chunk_size(0.01, 800, 4) == 800 // (TAIL_SPLIT * 4)
    assert chunk_size(0.01, 3, 4) == 1
    from qm_pin.studies.engine import RAMP_SECONDS, chunk_seconds

    assert chunk_seconds(0) == RAMP_SECONDS and chunk_seconds(1) == 2 * RAMP_SECONDS
    assert chunk_seconds(100) == CHUNK_SECONDS
    assert chunk_size(0.01, 10**6, 4, chunk_seconds(0)) == int(RAMP_SECONDS / 0.01)
