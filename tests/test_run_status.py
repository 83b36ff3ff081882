"""The status of a run from its physics (qm_pin.infra.status; docs/reliability.md, "Run status"):
ok, saturated, diverged, did not track, in summary.json and in the exit status (3 for a run
that completed but failed its purpose, 2 for a request refused up front)."""

from __future__ import annotations

import json
import math

import pytest

from qm_pin.cli import main
from qm_pin.infra.errors import InputError
from qm_pin.model.params import TABLE_II
from qm_pin.sim import SimConfig, save_results, simulate
from qm_pin.infra.status import (ANGLE_ERROR_MAX, POSITION_ERROR_MAX, SATURATED_FRACTION,
                                 hover_speed, run_status)


def test_the_classifier_checks_in_order_and_at_its_thresholds():
    assert run_status(None, 0.0, 7.0, 1e-4, 1e-4) == ("ok", "")
    assert run_status(None, 0.0, 0.05) == ("ok", "")  # shorter than the settling time
    assert run_status("tilt past eq. 59", 7.0, 7.0, 50.0, 3.0)[0] == "diverged"
    assert run_status(None, SATURATED_FRACTION * 7.0, 7.0, 50.0)[0] == "saturated"
    assert run_status(None, 0.99 * SATURATED_FRACTION * 7.0, 7.0, 1e-3)[0] == "ok"
    assert run_status(None, 0.0, 7.0, POSITION_ERROR_MAX)[0] == "ok"
    assert run_status(None, 0.0, 7.0, 1.01 * POSITION_ERROR_MAX)[0] == "did not track"
    assert run_status(None, 0.0, 7.0, 1e-3, 1.01 * ANGLE_ERROR_MAX)[0] == "did not track"
    assert run_status(None, 0.0, 7.0, math.nan)[0] == "did not track"


def test_hover_speed_carries_the_vehicle():
    W = hover_speed(TABLE_II, 0.1)   # eqs. 48-49: 4 b W^2 = (M + payload) g
    assert 4 * TABLE_II.b * W ** 2 == pytest.approx((TABLE_II.total_mass + 0.1) * TABLE_II.g)


def test_a_vehicle_that_cannot_hover_with_saturation_is_refused_up_front(tmp_path, capsys):
    """W_max = 1e-3 rad/s: the vehicle can only fall, saturated all along."""
    weak = TABLE_II.replace(W_max=1e-3)
    weak.to_toml(tmp_path / "weak.toml")
    for option in ("--params", "--plant-params"):
        assert main(["simulate", "--saturation", option, str(tmp_path / "weak.toml"),
                     "--out", str(tmp_path / "o"), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "cannot hover" in err[0] and "W_max = 0.001" in err[0] \
            and "223.2 rad/s" in err[0], err
    assert not (tmp_path / "o").exists()
    with pytest.raises(InputError, match="with the 0.5 kg payload"):
        simulate(SimConfig(saturation=True, payload=0.5,
                           plant_params=TABLE_II.replace(W_max=230.0)))
    # without saturation W_max is not used: it runs
    assert simulate(SimConfig(plant_params=weak, t_final=0.2)).summary["status"] == "ok"


@pytest.mark.parametrize("case,kwargs,status", [
    # measured: 1.57 of 2.0 s at W_max (78 %), the climb needs more than 238 rad/s
    ("saturated", dict(saturation=True, t_final=2.0,
                       plant_params=TABLE_II.replace(W_max=238.0)), "saturated"),
    # an unknown 50 g payload with the paper's open-loop x, y: 3.2 m off in 3 s
    ("did not track", dict(payload=0.05, t_final=3.0), "did not track"),
    # a 50 ms rotor lag unknown to the controller: tilt past eq. 59's limit at 1.5 s
    ("diverged", dict(motor_lag=0.05, t_final=2.0), "diverged"),
])
def test_runs_that_fail_their_purpose_say_so(tmp_path, case, kwargs, status):
    good = simulate(SimConfig(t_final=0.3, duration=2.0))
    assert good.summary["status"] == "ok" and good.summary["status_reason"] == ""
    save_results(good, tmp_path, html=False)
    before = (tmp_path / "results.npz").read_bytes()
    res = simulate(SimConfig(**kwargs))
    assert res.summary["status"] == status and res.summary["status_reason"]
    save_results(res, tmp_path, html=False)
    partial = json.loads((tmp_path / "summary.partial.json").read_text())
    assert partial["status"] == "failed" and partial["failure"].startswith(f"{status}: ")
    assert (tmp_path / "results.npz").read_bytes() == before  # the good result stays


def test_the_cli_exits_3_for_a_run_that_did_not_track(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["simulate", "--payload", "0.05", "--t-final", "3", "--out", str(out),
               "--no-html", "--no-progress", "--json", str(tmp_path / "s.json")])
    captured = capsys.readouterr()
    assert rc == 3
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("qm-pin: error: simulation did not track: "
                                               "position error"), err
    assert "status: did not track (position error" in captured.out
    assert json.loads((tmp_path / "s.json").read_text())["status"] == "did not track"
    assert sorted(p.name for p in out.iterdir()) == [
        "fig7.partial.png", "fig7.partial.svg", "results.partial.npz", "summary.partial.json"]


@pytest.mark.parametrize("control_every,t_final", [(1, 0.0005), (4, 0.003)])
def test_a_run_shorter_than_one_control_step_runs_one_step(tmp_path, control_every,
                                                           t_final):
    """The control instants are those at or before t_final, each held for a whole period,
    so t_final < one period is one step (its compiled loop must export the loop's symbol,
    qm_closed_loop, although CasADi names a one-step mapaccum after the step)."""
    cfg = SimConfig(t_final=t_final, control_every=control_every)
    res = simulate(cfg)
    period = cfg.dt * control_every
    assert res.summary["status"] == "ok"
    assert len(res.arrays["t"]) == control_every
    assert res.summary["sim_time_s"] == pytest.approx(period)
    assert main(["simulate", "--t-final", str(t_final), "--control-every", str(control_every),
                 "--out", str(tmp_path / "o"), "--no-progress", "-q"]) == 0
    assert (tmp_path / "o" / "summary.json").exists()


def test_a_mapaccum_of_one_step_keeps_its_name():
    import casadi as ca

    from qm_pin.infra.compile import named_mapaccum

    x = ca.SX.sym("x")
    step = ca.Function("step", [x], [2 * x])
    for n in (1, 3):
        F = named_mapaccum(step, "acc", n)
        assert F.name() == "acc" and float(F(1.0)[-1]) == 2.0 ** n
