"""One compiled closed loop for every plant: the plant's parameters, payload, motor lag,
saturation and gravity are runtime inputs; the loop equals the Pinocchio Python loop on
perturbed plants; batches of runs equal single runs; named layouts."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from qm_pin.infra.errors import QmPinError
from qm_pin.model.params import PID, TABLE_II, TABLE_III
from qm_pin.model.robot import load_robot, random_state
from qm_pin.sim import SimConfig, simulate
from qm_pin.sim.batch import (METRICS, BatchSimulator, compute_scenario_arrays,
                              ee_positions_fast, run_metrics, scenario_arrays, simulate_batch,
                              yaw_from_quaternions)
from qm_pin.sim.engines import Rollout, compiled_loop
from qm_pin.infra.compile import cache_dir
from qm_pin.sim.layout import PLANT, RECORD, REF, STATE
from qm_pin.sim.reference import COORDS, N_REF, ref_index
from qm_pin.sim.outputs import ee_positions
from qm_pin.sim.plant import PlantConfig, plant_inputs, plant_model, runtime_aba_function

SHORT = dict(t_final=0.3, duration=2.0, chunk=100)
#: A plant a few percent off Table II everywhere, on another planet.
PERTURBED = TABLE_II.replace(m=0.51, Ix=4.0e-3, Iy=3.7e-3, Iz=7.6e-3, L0=0.055, L1=0.11,
                             L2=0.19, m0=0.012, m1=0.037, m2=0.075, b=3.05e-5, Kd=3.1e-7,
                             Ir=3.0e-5, d=0.24, b1=2e-4, b2=1e-4, g=9.6)


@pytest.mark.parametrize("params, payload", [(TABLE_II, 0.0), (PERTURBED, 0.04),
                                             (TABLE_II.replace(g=3.7, L2=0.3), 0.1)])
def test_runtime_aba_equals_pinocchio_of_the_urdf(params, payload, rng):
    """The ABA with symbolic inertias/placements = pin.aba of the URDF built from the same
    parameters (with the payload at the ee frame and gravity (0, 0, -g))."""
    model = plant_model(params, payload)
    data = model.createData()
    assert np.allclose(model.gravity.linear, [0, 0, -params.g])
    f = runtime_aba_function()
    theta = plant_inputs(params, PlantConfig(payload=payload))
    for _ in range(30):
        q, v, _ = random_state(load_robot(params), rng)
        tau = rng.uniform(-2, 2, 8)
        ref = pin.aba(model, data, q, v, tau)
        got = np.asarray(f(q, v, tau, theta)).ravel()
        np.testing.assert_allclose(got, ref, atol=1e-12 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("controller, kwargs", [
    ("paper", dict(plant_params=PERTURBED, payload=0.03)),
    ("paper", dict(plant_params=PERTURBED.replace(g=10.1), motor_lag=0.02, payload=0.05)),
    ("exact", dict(plant_params=PERTURBED, motor_lag=0.015, payload=0.02)),
    # rotor limits a little above what the first 0.3 s need: 13 ms at W_max, status ok
    ("exact", dict(params=TABLE_II.replace(W_max=260.0), saturation=True,
                   plant_params=PERTURBED.replace(W_max=257.0), motor_lag=0.01)),
])
def test_compiled_loop_equals_pinocchio_loop_on_perturbed_plants(controller, kwargs):
    """Perturbed plant (unknown to the controller), payload, motor lag, gravity != 9.81,
    saturation: the compiled loop and the Python pin.aba loop give the same run."""
    fast = simulate(SimConfig(controller=controller, **SHORT, **kwargs))
    ref = simulate(SimConfig(controller=controller, engine="pinocchio", **SHORT, **kwargs))
    assert fast.summary["status"] == ref.summary["status"] == "ok"
    assert len(fast.arrays["t"]) == len(ref.arrays["t"]) == 301
    for key in ("q", "v", "rotor_speed", "joint_torque"):
        assert np.allclose(fast.arrays[key], ref.arrays[key], rtol=0, atol=1e-9), key
    assert fast.summary["saturated_time_s"] == ref.summary["saturated_time_s"]
    if kwargs.get("saturation"):
        assert fast.summary["saturated_time_s"] > 0  # the case tests the clip
    # the payload and the lag do change the run (the inputs are not ignored)
    nominal = simulate(SimConfig(controller=controller, **SHORT))
    assert np.max(np.abs(nominal.arrays["q"] - fast.arrays["q"])) > 1e-4


def test_one_library_serves_every_plant_and_gain_set():
    """Different plants, payloads, lags, saturation and gains: no new compiled library."""
    base = SimConfig(controller="paper", **SHORT)
    simulate(base)
    before = sorted(cache_dir().glob("qm_closed_loop_*.so"))
    gains = TABLE_III.__class__(z=PID(20.0, 2.0, 4.0), psi=PID(50.0, 5.0, 1.0))
    runs = {}
    for name, kwargs in (("payload", dict(payload=0.05)), ("lag", dict(motor_lag=0.02)),
                         ("sat", dict(saturation=True)), ("plant", dict(plant_params=PERTURBED)),
                         ("gains", dict(gains=gains))):
        runs[name] = simulate(SimConfig(controller="paper", **SHORT, **kwargs))
        assert runs[name].summary["status"] == "ok"
    assert sorted(cache_dir().glob("qm_closed_loop_*.so")) == before
    ref = simulate(SimConfig(controller="paper", engine="pinocchio", gains=gains, **SHORT))
    assert np.allclose(runs["gains"].arrays["q"], ref.arrays["q"], rtol=0, atol=1e-9)


def test_batch_rows_equal_single_runs():
    base = SimConfig(controller="paper", **SHORT)
    samples = [{}, {"m": 0.5, "payload": 0.05}, {"motor_lag": 0.02, "g": 9.7, "Kd": 3.5e-7},
               {"dq0": [0.01, 0, 0, 0, 0.02, 0, 0, 0], "dv0": [0, 0.1, 0, 0, 0, 0, 0, 0]}]
    rows2 = simulate_batch(base, samples, threads=2)
    rows1 = simulate_batch(base, samples, threads=1)
    assert len(rows2) == len(samples)
    for r1, r2 in zip(rows1, rows2):
        assert set(r2) == set(METRICS)
        assert {k: v for k, v in r1.items() if k != "wall_time_s"} == \
               {k: v for k, v in r2.items() if k != "wall_time_s"}
    for sample, row in zip(samples[:3], rows2):
        plant = {k: v for k, v in sample.items() if k not in ("payload", "motor_lag")}
        single = simulate(SimConfig(controller="paper", **SHORT,
                                    plant_params=TABLE_II.replace(**plant),
                                    payload=sample.get("payload", 0.0),
                                    motor_lag=sample.get("motor_lag")))
        tr = single.summary["tracking"]
        for c in ("x", "y", "z", "psi", "th1", "th2"):
            assert row[f"err_{c}_max"] == pytest.approx(tr[c]["max"], rel=1e-9, abs=1e-15)
            assert row[f"err_{c}_rms"] == pytest.approx(tr[c]["rms"], rel=1e-9, abs=1e-15)
        assert row["max_rotor_speed"] == pytest.approx(single.summary["max_rotor_speed"])
        ee = np.linalg.norm(single.arrays["ee_position"] - single.arrays["ee_desired"], axis=1)
        keep = single.arrays["t"] >= base.settle
        assert row["ee_err_max"] == pytest.approx(ee[keep].max(), rel=1e-9)
        assert row["status"] == "ok" and row["sim_time_s"] == pytest.approx(0.301)
    # the initial-state error changes the run; the payload raises the rotor speeds
    assert rows2[3]["err_x_max"] != rows2[0]["err_x_max"]
    assert rows2[1]["max_rotor_speed"] > rows2[0]["max_rotor_speed"]


def test_batch_gain_samples_equal_single_runs():
    base = SimConfig(controller="paper", **SHORT)
    rows = simulate_batch(base, [{"phi_Kp": 50.0, "phi_Kd": 12.0}, {"z_Ki": 4.0}], threads=2)
    for row, pid in zip(rows, ({"phi": PID(50.0, 12.0, 1.0)}, {"z": PID(16.0, 1.0, 4.0)})):
        single = simulate(SimConfig(controller="paper", gains=TABLE_III.__class__(**{
            **{c: getattr(TABLE_III, c) for c in ("z", "phi", "theta", "psi", "th1", "th2")},
            **pid}), **SHORT))
        for c in ("x", "y", "z", "psi", "th1", "th2"):
            assert row[f"err_{c}_max"] == pytest.approx(single.summary["tracking"][c]["max"],
                                                        rel=1e-9, abs=1e-15)
    nominal = simulate_batch(base, [{}])[0]
    assert rows[0]["err_y_max"] != nominal["err_y_max"]


def test_batch_diverged_run_is_a_row():
    base = SimConfig(controller="paper", **SHORT)
    rows = simulate_batch(base, [{"dq0": [0, 0, 0, 1.56, 0, 0, 0, 0]}, {}], threads=2)
    assert rows[0]["status"] == "diverged" and "cos(phi)cos(theta)" in rows[0]["reason"]
    assert rows[1]["status"] == "ok"


@pytest.mark.parametrize("sample, match", [({"mass": 1.0}, "unknown sample key"),
                                           ({"m": -1.0}, "'m' must be > 0"),
                                           ({"payload": -0.1}, "payload"),
                                           ({"motor_lag": 0.0}, "motor_lag"),
                                           ({"dq0": [0, 1]}, "dq0 must be 8"),
                                           ({"z_Kp": "a"}, "z_Kp must be a finite")])
def test_bad_samples_are_refused_before_any_run(sample, match):
    sim = BatchSimulator(SimConfig(controller="paper", **SHORT))
    with pytest.raises(QmPinError, match=match):
        sim.run([{}, sample])


def test_vectorised_metrics_equal_pinocchio(rng):
    robot = load_robot(PERTURBED)
    q = np.array([random_state(robot, rng)[0] for _ in range(50)])
    np.testing.assert_allclose(ee_positions_fast(PERTURBED, q), ee_positions(robot, q),
                               atol=1e-14)
    psi = [np.arctan2(*pin.Quaternion(qq[6], *qq[3:6]).toRotationMatrix()[[1, 0], 0])
           for qq in q]
    np.testing.assert_allclose(yaw_from_quaternions(q), psi, atol=1e-14)


def _same_row(new: dict, old: dict) -> None:
    """Rows equal: strings and integers-as-floats exactly, the rest within 1e-12 (relative,
    summation order), NaN where NaN."""
    assert set(new) == set(old)
    for k, v in old.items():
        if isinstance(v, str) or k in ("saturated_time_s", "sim_time_s", "wall_time_s"):
            assert new[k] == v, k
        elif np.isnan(v):
            assert np.isnan(new[k]), k
        else:
            assert new[k] == pytest.approx(v, rel=1e-12, abs=1e-300), k


def test_compiled_metrics_equal_the_numpy_ones():
    """The metrics computed in C after each run (the batch's path) equal run_metrics (the
    numpy reference) on seeded runs: ok, saturated, diverged, with and without motor lag,
    payload, initial-state error; and on records with a NaN, empty or all before settle."""
    sim = BatchSimulator(SimConfig(controller="exact", params=TABLE_II.replace(W_max=215.0),
                                   **SHORT))
    rng = np.random.default_rng(7)
    p = TABLE_II
    samples = [{"m": p.m * (1 + 0.05 * rng.standard_normal()), "L2": p.L2 * (1 + 0.03 * rng.
                standard_normal()), "payload": 0.02 * rng.random(),
                "motor_lag": [None, 0.01][i % 2], "saturation": i % 3 == 0,
                "W_max": 212.0 + 4 * rng.random(),
                "dq0": 0.01 * rng.standard_normal(8)} for i in range(6)]
    samples.append({"dq0": [0, 0, 0, 1.56, 0, 0, 0, 0]})  # diverges
    statuses = set()
    for sample in samples:
        cfg, x0 = sim.plant_of(sample)
        loop = compiled_loop(sim.spec)
        ro = loop.run(cfg.plant_inputs(), x0, sim.reference_of(cfg), cfg.tilt_min)
        old = run_metrics(cfg, ro, sim.desired, sim.ee_desired)
        _same_row(sim.metrics(cfg, ro), old)
        statuses.add(old["status"])
        if len(ro.t) < 100:  # diverged at once: the run is already empty
            continue
        # the same records with a NaN, cut to nothing, or all before settle
        rec = ro.records.copy()
        rec[len(rec) // 2, [0, RECORD.slices["rotor_speed"].start]] = np.nan
        for cut in (Rollout(ro.t, rec, 0.0), Rollout(ro.t[:0], rec[:0], 0.0),
                    Rollout(ro.t[:50], np.ascontiguousarray(rec[:50]), 0.0)):
            _same_row(sim.metrics(cfg, cut), run_metrics(cfg, cut, sim.desired,
                                                         sim.ee_desired))
    assert statuses == {"ok", "saturated", "diverged"}  # every path of the status is tried
    rows2, rows1 = sim.run(samples, threads=2), sim.run(samples, threads=1)
    assert all(_rows_equal_but_wall(a, b) for a, b in zip(rows1, rows2))


def _rows_equal_but_wall(a: dict, b: dict) -> bool:
    """Equal rows (NaN equal to NaN) but for the wall time."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and np.isnan(a[k]) and np.isnan(b[k]))
        for k in a if k != "wall_time_s")


def test_batch_simulator_reused_from_several_threads():
    """Calls from several threads at once on one (memoised) simulator: each run has its own
    compiled loop and record buffer, the rows equal those of one call alone."""
    from concurrent.futures import ThreadPoolExecutor

    sim = BatchSimulator(SimConfig(controller="paper", **SHORT))
    samples = [{"m": 0.45 + 0.01 * i, "payload": 0.005 * i} for i in range(8)]
    alone = sim.run(samples, threads=1)
    with ThreadPoolExecutor(3) as pool:
        together = list(pool.map(lambda s: sim.run([s], threads=1)[0], samples * 2))
    again = sim.run(samples, threads=2)
    for a, b in zip(alone * 2, together):
        assert _rows_equal_but_wall(a, b)
    assert all(_rows_equal_but_wall(a, b) for a, b in zip(alone, again))
    assert len({r["err_x_max"] for r in alone}) == len(samples)  # the samples differ


def test_scenario_arrays_cached_on_disk(tmp_path, monkeypatch, capsys):
    """The scenario's shared arrays are computed once, then loaded (the same bits) from
    $QM_PIN_CACHE_DIR; a corrupt copy is recomputed; another scenario has its own entry."""
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(tmp_path / "cache"))
    base = SimConfig(controller="paper", **SHORT)
    first = scenario_arrays(base)
    second = scenario_arrays(base)
    assert (first.pop("loaded"), second.pop("loaded")) == (False, True)
    ref = compute_scenario_arrays(base)
    for k, v in ref.items():
        assert first[k].tobytes() == second[k].tobytes() == v.tobytes(), k
    (npz,) = (tmp_path / "cache" / "scenarios").glob("batch-*.npz")
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    capsys.readouterr()
    third = scenario_arrays(base)
    assert third.pop("loaded") is False
    assert "unusable (content differs" in capsys.readouterr().err
    assert all(third[k].tobytes() == v.tobytes() for k, v in ref.items())
    assert scenario_arrays(base)["loaded"] is True
    other = scenario_arrays(SimConfig(controller="paper", **{**SHORT, "t_final": 0.2}))
    assert other["loaded"] is False and len(other["desired"]) == 201  # t = 0 .. 0.2 s
    assert len(list((tmp_path / "cache" / "scenarios").glob("batch-*.npz"))) == 2


def test_layouts_pack_and_unpack():
    x = np.arange(STATE.size, dtype=float)
    parts = STATE.unpack(x)
    assert [len(parts[n]) for n, _ in STATE.parts] == [9, 8, 6, 4, 8]
    np.testing.assert_array_equal(STATE.pack(**parts), x)
    xs = ca.SX.sym("x", STATE.size)
    assert ca.is_equal(STATE.pack(**STATE.unpack(xs)), xs, 1)
    assert RECORD.index("tilt_cos") == 23 and RECORD.size == 26
    rows = np.zeros((3, RECORD.size))
    assert RECORD.part(rows, "q").shape == (3, 9)
    theta = plant_inputs(TABLE_II, PlantConfig())
    assert PLANT.part(theta, "g") == 9.81 and PLANT.part(theta, "W_sat") == np.inf
    with pytest.raises(ValueError, match="width"):
        STATE.pack(**{**parts, "xi": np.zeros(5)})
    for c in COORDS:  # the reference layout is reference.ref_index's
        for order, suffix in enumerate(("", "_d", "_dd")):
            assert REF.index(c + suffix) == ref_index(c, order)
    assert REF.slices["F_mq_over_m"] == slice(24, 27) and REF.size == N_REF


def test_virtual_machine_fallback_equals_compiled_loop():
    """Without a C compiler the same function runs on CasADi's VM: the same records."""
    from qm_pin.sim.api import time_grid, control_reference, initial_state
    from qm_pin.sim.engines import run_casadi
    from qm_pin.sim.reference import sample_reference

    cfg = SimConfig(controller="paper", plant_params=PERTURBED, payload=0.02, motor_lag=0.02,
                    gains=TABLE_III.__class__(z=PID(20.0, 2.0, 4.0)), **SHORT)
    t = time_grid(cfg)
    R = control_reference(cfg, t)
    x0 = initial_state(cfg, sample_reference(cfg.params, cfg.reference(), t[:1], "paper")[0])
    spec = cfg.loop_spec(len(R))
    fast = run_casadi(spec, cfg.plant_inputs(), x0, R, cfg.tilt_min)
    vm = run_casadi(spec, cfg.plant_inputs(), x0, R, cfg.tilt_min, native=False)
    assert fast.records.shape == vm.records.shape == (301, RECORD.size)
    np.testing.assert_allclose(vm.records, fast.records, rtol=0, atol=1e-9)


def test_cli_plant_params(tmp_path, capsys):
    import json

    from qm_pin.cli import main

    plant = tmp_path / "plant.toml"
    PERTURBED.to_toml(plant)
    out = tmp_path / "run"
    assert main(["simulate", "--controller", "paper", "--t-final", "0.3", "--duration", "2",
                 "--plant-params", str(plant), "--payload", "0.02", "--out", str(out),
                 "--no-html", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["config"]["plant_params"]["g"] == 9.6
    bad = tmp_path / "bad.toml"
    bad.write_text("m = -1\n")
    assert main(["simulate", "--plant-params", str(bad), "--out", str(out), "--no-html"]) == 2
    assert "'m' must be > 0" in capsys.readouterr().err
