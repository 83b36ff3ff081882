"""MPC against the paper's FL controller, side by side in one run on the same plant errors.

For each plant (nominal; 10 % mass error; 25 g end-effector payload; both; thrust constant
b -5 %; a 20 ms motor lag; and with measurement noise), on the canonical optimum
(``qm-pin optimize``, 2 s, 50 knots of 40 ms):

* FL: the paper's controller (``--track fl``) on the Pinocchio plant with the same errors;
* MPC: ``qm-pin mpc``'s defaults (25 knots of 20 ms = 0.5 s horizon, RK4 on the first 6,
  1 Gauss-Newton iteration per 10 ms control step, disturbance estimate, end-effector weight
  1e5 along the motion and 1e4 holding), then 1 s holding the final point; and rows with
  other options (the end-effector weight 1e4 throughout, noise, 2 iterations, Euler).

Both end-effector errors against the optimal path (linear between the knots) at every 1 ms
plant step of [0, T]; "hold final" is the error after the 1 s hold (offset-free tracking).
Controller step time: wall time of everything the controller does per period (estimate,
shift, reference window, iteration), and its thread CPU time (what the machine's load does
not inflate).  Then the demining optimum (csolver; thrust 1.0-1.8 N planned, tilt <= 30 deg,
body and end-effector floors): the smallest margin of every bound over the plant's motion.

Then, per URDF vehicle (``--vehicles``, default Borinot and the tilted hexarotor of
benchmarks/hextilt_thrusters.toml on example-robot-data's hextilt_flying_arm_5, the vehicle of
bench_cold_start.py): a reach with a via-point (the canonical problem on that vehicle, the end
effector at VIA at t = 1 s and at the canonical target at T = 2 s; solver auto), tracked by
``qm-pin mpc --vehicle ...``'s defaults (the URDF vehicles' weights,
``MpcWeights.for_vehicle``) on the plant of the same URDF and thruster file, nominal and with
every mass +10 % (``--mass-scale 1.1``); for the hexarotor also a shorter horizon (12 knots
of 40 ms, RK4 on the first 3: ``--prediction-knots 12 --prediction-horizon 0.48
--fine-knots 3``).  ``--skip-paper`` leaves out the paper's rows.

    python benchmarks/bench_mpc.py [--json FILE] [--quick] [--skip-paper]
                                   [--vehicles borinot hextilt]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import machine  # noqa: E402  (benchmarks/machine.py)

from ocp.canonical import canonical, demining  # noqa: E402
from ocp.csolver import solve_csolver  # noqa: E402
from ocp.gauss_newton import solve_gn  # noqa: E402
from ocp.mpc import MpcConfig, Noise, PlantError, run_mpc  # noqa: E402
from ocp.mpc.compare import run_fl  # noqa: E402
from ocp.problem import EndEffectorTarget  # noqa: E402
from ocp.vehicles import from_files, vehicle_named  # noqa: E402

PLANTS = {
    "nominal": PlantError(),
    "mass +10 %": PlantError(mass_scale=1.1),
    "payload 25 g": PlantError(payload=0.025),
    "mass +10 % & payload 25 g": PlantError(mass_scale=1.1, payload=0.025),
    "b -5 %": PlantError(b_scale=0.95),
    "motor lag 20 ms": PlantError(motor_lag=0.02),
}
NOISE = Noise(position=2e-4, attitude=2e-4, joints=2e-4, velocity=2e-3, seed=0)
#: The via-point of the URDF vehicles' reach (m in I, at t = 1 s of the 2 s canonical reach).
VIA = (0.3, 0.0, 0.2)
ROOT = Path(__file__).resolve().parents[1]
#: Options other than the defaults measured per vehicle: (label, MpcConfig fields).
OTHER_CONFIGS = {"hextilt": (("12 knots of 40 ms, RK4 on 3",
                              dict(knots=12, horizon=0.48, fine_knots=3)),)}


def vehicle(name: str):
    """(vehicle, actuation) of a case: 'borinot' or 'hextilt' (as bench_cold_start.py)."""
    if name == "borinot":
        return vehicle_named("borinot")
    from bench_cold_start import _hextilt_urdf

    return from_files(_hextilt_urdf(), ROOT / "benchmarks" / "hextilt_thrusters.toml",
                      "flying_arm_5__gripper")


def vehicle_rows(names) -> list[dict]:
    """The via-point reach of each vehicle tracked by the MPC, nominal and mass +10 %."""
    from ocp import solve

    rows = []
    for name in names:
        veh, act = vehicle(name)
        pb = canonical(vehicle=veh, actuation=act)
        pb = pb.with_(targets=(EndEffectorTarget(VIA, time=1.0),) + pb.targets)
        sol = solve(pb, "auto")
        for label, fields in (("", {}),) + OTHER_CONFIGS.get(name, ()):
            run_mpc(sol, config=MpcConfig(duration=0.05, **fields))   # build / load the C code
            for plant, err in (("nominal", PlantError()),
                               ("mass +10 %", PlantError(mass_scale=1.1))):
                r = row(f"{name}, {plant}" + (f", {label}" if label else ""), None,
                        run_mpc(sol, config=MpcConfig(**fields), plant_error=err))
                r.update(vehicle=veh.name, reference=f"{sol.solver} {sol.status}",
                         nq=veh.nq, thrusters=act.n_thrusters, config=fields)
                rows.append(r)
    return rows


def mm(x):
    return f"{x * 1e3:.2f}" if x is not None else "-"


def row(name, fl, r):
    s = r.summary
    st = s["solve_time_ms"]
    return {"plant": name,
            "fl_status": None if fl is None else fl["status"],
            "fl_ee_max_mm": None if fl is None else fl["ee_error_m"]["max"] * 1e3,
            "fl_ee_at_T_mm": None if fl is None else fl["ee_error_m"]["final"] * 1e3,
            "mpc_status": s["status"],
            "mpc_ee_max_mm": s["ee_error_m"]["max"] * 1e3,
            "mpc_ee_rms_mm": s["ee_error_m"]["rms"] * 1e3,
            "mpc_ee_at_T_mm": s["ee_error_m"]["final"] * 1e3,
            "mpc_hold_final_mm": s["ee_error_hold_m"]["final"] * 1e3,
            "step_mean_ms": st["mean"], "step_p99_ms": st["p99"], "step_max_ms": st["max"],
            "cpu_mean_ms": st["cpu_mean"], "cpu_p99_ms": st["cpu_p99"],
            "deadline_misses": st["deadline_misses"], "steps": st["control_steps"],
            "failed_steps": st["failed_steps"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the rows as JSON")
    ap.add_argument("--quick", action="store_true", help="nominal and mass & payload only")
    ap.add_argument("--skip-paper", action="store_true", help="the URDF vehicles' rows only")
    ap.add_argument("--vehicles", nargs="*", default=["borinot", "hextilt"],
                    choices=("borinot", "hextilt"), help="URDF vehicles' via-point reaches")
    args = ap.parse_args()
    head = machine()
    print(f"machine: {head}")
    veh_rows = vehicle_rows(args.vehicles)
    if veh_rows:
        print(f"\nvia-point reach (via {VIA} m at 1 s, canonical target at 2 s), end-effector "
              f"error against the optimal path over [0, T] (mm); controller step (ms, 10 ms "
              f"period)\n")
        print("| vehicle, plant | reference | MPC max | MPC rms | MPC at T | hold final | "
              "step mean | step p99 | step max | CPU mean | misses |")
        print("|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
        for r in veh_rows:
            print(f"| {r['plant']} | {r['reference']} | {r['mpc_ee_max_mm']:.2f} | "
                  f"{r['mpc_ee_rms_mm']:.2f} | {r['mpc_ee_at_T_mm']:.2f} | "
                  f"{r['mpc_hold_final_mm']:.3f} | {r['step_mean_ms']:.3f} | "
                  f"{r['step_p99_ms']:.3f} | {r['step_max_ms']:.2f} | {r['cpu_mean_ms']:.3f} | "
                  f"{r['deadline_misses']}/{r['steps']} |")
    if args.skip_paper:
        if args.json:
            from qm_pin.infra.atomic import save_json

            save_json(args.json, {"machine": head, "vehicles": veh_rows})
        return 0
    sol = solve_gn(canonical())
    cfg = MpcConfig()
    run_mpc(sol, config=MpcConfig(duration=0.05))          # build / load the C code
    rows = []
    plants = PLANTS if not args.quick else {k: PLANTS[k] for k in
                                            ("nominal", "mass +10 % & payload 25 g")}
    for name, err in plants.items():
        fl = run_fl(sol, err)
        rows.append(row(name, fl, run_mpc(sol, config=cfg, plant_error=err)))
    from ocp.mpc import MpcWeights

    soft = MpcConfig(weights=MpcWeights(ee=1e4, ee_terminal=1e5))
    rows.append(row("motor lag 20 ms, ee weight 1e4", None,
                    run_mpc(sol, config=soft, plant_error=PLANTS["motor lag 20 ms"])))
    err = PLANTS["mass +10 % & payload 25 g"]
    rows.append(row("mass & payload, ee weight 1e4", None,
                    run_mpc(sol, config=soft, plant_error=err)))
    rows.append(row("mass & payload, noise", None,
                    run_mpc(sol, config=cfg, plant_error=err, noise=NOISE)))
    rows.append(row("mass & payload, 2 iterations", None,
                    run_mpc(sol, config=MpcConfig(iterations=2), plant_error=err)))
    rows.append(row("mass & payload, Euler model", None,
                    run_mpc(sol, config=MpcConfig(step="euler"), plant_error=err)))
    print("\ncanonical optimum, end-effector error against the optimal path over [0, T] "
          "(mm); controller step (ms, 10 ms period)\n")
    print("| plant | FL max | FL at T | MPC max | MPC rms | MPC at T | MPC hold final | "
          "step mean | step p99 | step max | CPU mean | misses |")
    print("|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
    for r in rows:
        fl_max = "-" if r["fl_ee_max_mm"] is None else f"{r['fl_ee_max_mm']:.1f}"
        fl_T = "-" if r["fl_ee_at_T_mm"] is None else f"{r['fl_ee_at_T_mm']:.1f}"
        print(f"| {r['plant']} | {fl_max} | {fl_T} | {r['mpc_ee_max_mm']:.2f} | "
              f"{r['mpc_ee_rms_mm']:.2f} | {r['mpc_ee_at_T_mm']:.2f} | "
              f"{r['mpc_hold_final_mm']:.3f} | {r['step_mean_ms']:.3f} | "
              f"{r['step_p99_ms']:.3f} | {r['step_max_ms']:.2f} | {r['cpu_mean_ms']:.3f} | "
              f"{r['deadline_misses']}/{r['steps']} |")
    dem = solve_csolver(demining())
    print(f"\ndemining optimum ({dem.solver}, {dem.status}): smallest margin over the "
          f"plant's motion (floors in m, tilt in cos units: cos(tilt) - cos(30 deg))\n")
    print("| plant | ee max (mm) | ee at T (mm) | ee floor | body floor | tilt | step mean "
          "(ms) | step p99 (ms) |")
    print("|---|--:|--:|--:|--:|--:|--:|--:|")
    dem_rows = []
    for name in ("nominal", "mass +10 % & payload 25 g"):
        r = run_mpc(dem, config=cfg, plant_error=PLANTS[name])
        s = r.summary
        c = s["constraints"]
        dem_rows.append({"plant": name, "status": s["status"], "constraints": c,
                         "ee_error_m": s["ee_error_m"], "solve_time_ms": s["solve_time_ms"]})
        print(f"| {name} | {mm(s['ee_error_m']['max'])} | {mm(s['ee_error_m']['final'])} | "
              f"{c['ee_floor']['min_margin']:.4f} | {c['body_floor']['min_margin']:.4f} | "
              f"{c['tilt_max']['min_margin']:.4f} | {s['solve_time_ms']['mean']:.3f} | "
              f"{s['solve_time_ms']['p99']:.3f} |")
    if args.json:
        from qm_pin.infra.atomic import save_json

        save_json(args.json, {"machine": head, "canonical": rows, "demining": dem_rows,
                              "vehicles": veh_rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
