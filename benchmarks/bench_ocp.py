"""Benchmark: our OCP solvers against Crocoddyl's BoxFDDP on the README's problems.

Usage (after ``bash benchmarks/setup_crocoddyl_env.sh``)::

    /tmp/venv/bin/python benchmarks/bench_ocp.py [--knots 25 50 100 200] [--repeats 20]
        [--croc-python /tmp/qm-pin-croc/bin/python] [--json out.json]

Protocol, all in one run, interleaved per horizon N:

1. Model check: Crocoddyl's forward dynamics and ours (ocp.model) must give the same
   acceleration at hover and at seeded random states (else the run stops).
2. One stopping rule (the one ``qm-pin optimize`` and the API use, ocp.gauss_newton): our
   gn runs ``solve_gn(pb)`` as the command line does and stops at its KKT certificate
   (stationarity <= 1e-6, gaps <= 1e-8, docs/solver.md).  Crocoddyl BoxFDDP, from the same
   start (X = x0 at every knot, U = hover; our rollout of hover is that same X), is run
   long once with its iterates recorded; the same certificate (ocp.gauss_newton.certificate,
   valid since the two models are equal) is evaluated at each of them, and Crocoddyl is
   timed for exactly the first iteration count that passes it (its own th_stop off: it
   never stops before).  Equal accuracy therefore means the same KKT residual bound; the
   costs' distance to the better optimum J* is printed beside it.  Crocoddyl is also timed
   with its own stopping rule (th_stop 1e-9), a second ratio.
3. Timing: after a warm-up, the median of ``--repeats`` solves of each, both in this run,
   alternating in ``--blocks`` blocks (Crocoddyl in its own venv via
   benchmarks/crocoddyl_problem.py, single-threaded like ours unless --croc-threads).
   Ours is ``solve_time_s`` of the Solution (the figure summary.json reports); our
   compiled code is built (or loaded from the cache) before timing.
4. The command line (``--cli N...``, default 50): ``python -m qm_pin.cli optimize --knots N``
   in fresh subprocesses (``--cli-runs`` per block), its summary.json's ``solve_time_s``
   beside the in-process median (same rule, so the same iteration count).

Printed: the machine (CPU model, cores), a table per problem (time, iterations, cost, final
end-effector error) and the time ratio ours / Crocoddyl.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocp import canonical, demining  # noqa: E402
from ocp.model import acceleration, hover  # noqa: E402

from machine import machine  # noqa: E402  (benchmarks/machine.py)

ACCURACY = 1e-6
#: Crocoddyl iterations recorded to find the first one that passes our certificate.
RECORD_ITERS = 300
#: Crocoddyl's own stopping rule where it is timed by it (th_stop on the squared gradient).
CROC_TH_STOP = 1e-9
#: Cap on our iterations (the command line's default --max-iter).
MAX_ITER = 300
#: Threads of Crocoddyl's ShootingProblem (set from --croc-threads).
CROC_THREADS = [1]
DEFAULT_CROC = os.environ.get("QM_PIN_CROC_PYTHON", "/tmp/qm-pin-croc/bin/python")




def croc_config(pb) -> dict:
    """The problem as crocoddyl_problem.py reads it."""
    w, act = pb.weights, pb.actuation
    tg = pb.targets[-1]
    lb, ub = pb.control_bounds()
    return {"knots": pb.knots, "horizon": pb.horizon, "x0": list(pb.x0),
            "u_hover": hover(pb.vehicle, act).tolist(), "target": list(tg.position),
            "weight_position": tg.weight_position,
            "weights": {"thrust": w.thrust, "torque": w.torque, "velocity": w.velocity,
                        "final_velocity": w.final_velocity},
            "thrust_min": lb[act.thrust].tolist(), "thrust_max": ub[act.thrust].tolist(),
            "torque_max": ub[act.torque].tolist(), **urdf_config(pb.vehicle),
            **rotor_config(pb.actuation.layout), "threads": CROC_THREADS[0]}


def urdf_config(vehicle) -> dict:
    """The URDF Crocoddyl loads (the committed one for the paper's hand model; else the
    vehicle's own text, written once under the temp folder by its hash) and the EE frame."""
    if vehicle.params is not None:
        return {"ee_frame": vehicle.ee_frame}
    import tempfile

    path = Path(tempfile.gettempdir()) / f"qm_pin_bench_{vehicle.urdf_sha256[:16]}.urdf"
    if not path.exists():
        from qm_pin.infra.atomic import write_text  # temp name, fsync, rename: never half a file

        write_text(path, vehicle.urdf_xml)
    return {"urdf": str(path), "ee_frame": vehicle.ee_frame}


def rotor_config(layout) -> dict:
    """Rotor positions (m, in B), yaw signs (-spin) and c_m / c_f of a thruster layout (all
    thrust axes +z_B: what crocoddyl_problem.py's Thrusters take)."""
    for t in layout.thrusters:
        if tuple(t.axis_B) != (0.0, 0.0, 1.0):
            raise SystemExit(f"bench_ocp: Crocoddyl's thrusters here push along +z_B; "
                             f"'{layout.name}' has a tilted rotor")
    ratios = {t.c_m / t.c_f for t in layout.thrusters}
    if len(ratios) != 1:
        raise SystemExit(f"bench_ocp: '{layout.name}' has rotors with different c_m / c_f")
    return {"rotor_positions": [list(t.position_B) for t in layout.thrusters],
            "yaw_signs": [-float(t.spin) for t in layout.thrusters],
            "ctorque": ratios.pop()}


class Croc:
    """The Crocoddyl subprocess (JSON lines)."""

    def __init__(self, python: str, threads: int = 1) -> None:
        if not Path(python).exists():
            raise SystemExit(f"no Crocoddyl environment at {python}: run "
                             "bash benchmarks/setup_crocoddyl_env.sh")
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        # mim-solvers' extension finds its boost only through the venv's cmeel lib folder; set
        # for this child alone (in the parent it clashes with our own Pinocchio's libraries)
        libs = sorted(Path(python).resolve().parents[1].glob(
            "lib/python3*/site-packages/cmeel.prefix/lib"))
        if libs:
            env["LD_LIBRARY_PATH"] = os.pathsep.join(
                [str(libs[0])] + [p for p in [os.environ.get("LD_LIBRARY_PATH")] if p])
        self.proc = subprocess.Popen([python, str(ROOT / "benchmarks" / "crocoddyl_problem.py")],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     env=env)

    def ask(self, msg: dict) -> dict:
        assert self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit("the Crocoddyl process died (see its error above)")
        return json.loads(line)

    def close(self) -> None:
        try:
            self.ask({"cmd": "quit"})
        except (SystemExit, BrokenPipeError):
            pass
        self.proc.wait(timeout=10)


def check_models(croc: Croc, pb, seed: int = 0) -> float:
    """Largest |a_croc - a_ours| over hover and seeded random states; stops if > 1e-8."""
    rng = np.random.default_rng(seed)
    veh, act = pb.vehicle, pb.actuation
    lb, ub = pb.control_bounds()
    xs, us = [np.asarray(pb.x0)], [hover(veh, act)]
    for _ in range(5):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        x = np.r_[rng.uniform(-1, 1, 3), quat, rng.uniform(-np.pi, np.pi, veh.n_joints),
                  rng.uniform(-2, 2, veh.nv)]
        xs.append(x)
        us.append(rng.uniform(lb, ub))
    out = croc.ask({"cmd": "check", "problem": croc_config(pb), "x": [x.tolist() for x in xs],
                    "u": [u.tolist() for u in us]})
    acc, nq = acceleration(veh, act), veh.nq
    ours = [np.array(acc(x[:nq], x[nq:], u)).ravel() for x, u in zip(xs, us, strict=True)]
    err = max(float(np.abs(np.asarray(a) - o).max()) for a, o in zip(out["a"], ours,
                                                                    strict=True))
    hover_acc = float(np.abs(ours[0]).max())
    print(f"model check: max |a_crocoddyl - a_ours| = {err:.2e} over hover + 5 random "
          f"states (|a| at hover = {hover_acc:.1e}); {out['versions']}")
    if err > 1e-8:
        raise SystemExit("the two models disagree: not timing")
    return err


def iterations_to_accuracy(costs: list[float], J_star: float) -> int | None:
    """First iteration (1-based) whose cost lies within ACCURACY relative of J_star."""
    for k, J in enumerate(costs, start=1):
        if abs(J - J_star) <= ACCURACY * abs(J_star):
            return k
    return None


def time_ours(pb, repeats: int, warmup: int) -> tuple[list[float], object]:
    """``solve_gn(pb)`` with its one stopping rule: solve_time_s of each repeat."""
    from ocp.gauss_newton import gn_functions, solve_gn

    fns = gn_functions(pb)
    times, sol, iters = [], None, set()
    for i in range(warmup + repeats):
        sol = solve_gn(pb, fns=fns, max_iter=MAX_ITER)
        iters.add(sol.iterations)
        if i >= warmup:
            times.append(sol.solve_time_s)
    if len(iters) != 1 or sol.status != "converged":
        raise SystemExit(f"gn is not deterministic here: iterations {iters}, {sol.status}")
    return times, sol


def croc_certified(pb, rec: dict) -> tuple[int | None, list[float]]:
    """First Crocoddyl iteration (1-based) whose iterate passes our certificate, and the
    stationarity of every recorded iterate."""
    from ocp.gauss_newton import certificate, gn_functions

    fns, first, stat = gn_functions(pb), None, []
    for k, it in enumerate(rec["iterates"], start=1):
        kkt, _ = certificate(pb, np.asarray(it["X"]), np.asarray(it["U"]), fns)
        stat.append(kkt.stationarity)
        if first is None and kkt.ok():
            first = k
    return first, stat


def time_cli(N: int, out: Path) -> dict:
    """One ``python -m qm_pin.cli optimize --knots N`` in a fresh interpreter: summary.json."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH",
                                                                              ""))
    subprocess.run([sys.executable, "-m", "qm_pin.cli", "optimize", "--knots", str(N),
                    "--out", str(out), "--no-html", "--quiet"], check=True, env=env,
                   cwd=ROOT)
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


def time_ipopt(pb, repeats: int, warmup: int) -> tuple[list[float], object]:
    """IPOPT (exact Hessian, built once) solved to tol 1e-10 from hover, repeatedly."""
    from ocp.solvers import build_nlp_solver, solve_nlp

    built = build_nlp_solver(pb, "ipopt", tol=1e-10)
    times, sol = [], None
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        sol = solve_nlp(pb, "ipopt", built=built)
        elapsed = time.perf_counter() - t0
        if i >= warmup:
            times.append(elapsed)
    return times, sol


def bench_problem(croc: Croc, pb, repeats: int, warmup: int, blocks: int,
                  ours: str = "gn", cli: int = 0) -> dict:
    """Both solvers on one problem, one stopping rule, interleaved timing blocks.

    ``ours = 'gn'``: the certificate of ocp.gauss_newton for both (module docstring);
    ``ours = 'ipopt'``: IPOPT solved to tol 1e-10, Crocoddyl timed to the first iteration
    within ACCURACY of the better cost.  ``cli``: also the command line's solve_time_s, that
    many fresh processes per block.
    """
    import tempfile

    cfg = dict(croc_config(pb), th_stop=1e-300)   # Crocoddyl's own stop: never first
    rec = croc.ask({"cmd": "solve", "problem": cfg, "maxiter": RECORD_ITERS, "repeats": 0,
                    "warmup": 0, "record": True, "iterates": ours == "gn"})
    row = {"N": pb.knots, "solver": ours, "times_ours": [], "times_croc": [],
           "times_cli": [], "iters_cli": [], "costs_cli": []}
    if ours == "gn":
        _, ref = time_ours(pb, 1, 0)
        k_croc, stat_croc = croc_certified(pb, rec)
        row.update(rule="KKT certificate (stationarity <= 1e-6, gaps <= 1e-8)",
                   iters_ours=ref.iterations, stationarity_croc=stat_croc)
        if k_croc is None:
            row["note"] = (f"Crocoddyl does not pass the certificate in {RECORD_ITERS} "
                           f"iterations (best stationarity {min(stat_croc):.2g}, cost "
                           f"{rec['costs'][-1]:.7g}; ours {ref.cost():.7g} certified in "
                           f"{ref.iterations})")
            return row
    else:
        _, ref = time_ipopt(pb, 1, 0)
        J_star = min(ref.cost(), min(rec["costs"]))
        k_croc = iterations_to_accuracy(rec["costs"], J_star)
        row.update(rule=f"cost within {ACCURACY:g} of the better one",
                   iters_ours=ref.iterations)
        if k_croc is None:
            row["note"] = (f"no common accuracy: ours {ref.cost():.7g}, Crocoddyl "
                           f"{min(rec['costs']):.7g}")
            return row
    J_star = min(ref.cost(), min(rec["costs"]))
    row.update(J_star=J_star, iters_croc=k_croc)
    per_block = max(1, repeats // blocks)
    croc_out = sol = None
    with tempfile.TemporaryDirectory(prefix="qm_pin_bench_cli_") as tmp:
        for _ in range(blocks):
            if ours == "gn":
                t, sol = time_ours(pb, per_block, warmup)
            else:
                t, sol = time_ipopt(pb, per_block, warmup)
            row["times_ours"] += t
            croc_out = croc.ask({"cmd": "solve", "problem": cfg, "maxiter": k_croc,
                                 "repeats": per_block, "warmup": warmup})
            row["times_croc"] += croc_out["times_s"]
            if croc_out["iterations"] != k_croc:
                raise SystemExit(f"Crocoddyl stopped after {croc_out['iterations']} "
                                 f"iterations, not {k_croc}")
            if ours == "gn":               # Crocoddyl with its own stopping rule too
                own = croc.ask({"cmd": "solve", "problem": dict(cfg, th_stop=CROC_TH_STOP),
                                "maxiter": RECORD_ITERS, "repeats": per_block,
                                "warmup": warmup})
                row.setdefault("times_croc_own", []).extend(own["times_s"])
                row.update(iters_croc_own=own["iterations"], cost_croc_own=own["cost"])
            for _ in range(cli):
                s = time_cli(pb.knots, Path(tmp))
                row["times_cli"].append(s["solve_time_s"])
                row["iters_cli"].append(s["iterations"])
                row["costs_cli"].append(s["cost"])
    s = sol.summary()
    row.update(iters_ours=s["iterations"], cost_ours=s["cost"], cost_croc=croc_out["cost"],
               ee_ours=s["ee_final_error_m"], ee_croc=croc_out["ee_final_error_m"],
               defect_ours=s["max_dynamics_defect"], active_ours=s["active_bounds"],
               active_croc=_active_croc(pb, np.asarray(croc_out["U"])),
               acc_ours=abs(s["cost"] - J_star) / J_star,
               acc_croc=abs(croc_out["cost"] - J_star) / J_star)
    if ours == "gn":
        row["stat_ours"] = s["kkt"]["stationarity"]
        row["stat_croc"] = row["stationarity_croc"][k_croc - 1]
        if abs(s["cost"] - croc_out["cost"]) > ACCURACY * J_star:
            row["note"] = (f"different local optima (ours {s['cost']:.7g}, Crocoddyl "
                           f"{croc_out['cost']:.7g}): each certified at its own")
    row["t_ours"] = statistics.median(row["times_ours"])
    row["t_croc"] = statistics.median(row["times_croc"])
    if row.get("times_croc_own"):
        row["t_croc_own"] = statistics.median(row["times_croc_own"])
    if row["times_cli"]:
        row["t_cli"] = statistics.median(row["times_cli"])
    return row


def _active_croc(pb, U: np.ndarray) -> list[str]:
    act, names = pb.actuation, []
    lb, ub = pb.control_bounds()
    f, tau = U[:, act.thrust], U[:, act.torque]
    if np.any(f <= lb[act.thrust] + 1e-4):
        names.append("thrust_min")
    if np.any(f >= ub[act.thrust] - 1e-4):
        names.append("thrust_max")
    if np.any(np.abs(tau) >= ub[act.torque] - 1e-4):
        names.append("torque_max")
    return names


def format_rows(title: str, rows: list[dict]) -> str:
    head = (f"\n{title}\n"
            "|   N | ours (ms) | Crocoddyl BoxFDDP (ms) | ratio | iterations ours / croc |"
            " cost ours | cost croc | cost - J* ours / croc (rel.) | stationarity ours / croc |"
            " EE error ours / croc (m) |\n"
            "|----:|----------:|-----------------------:|------:|:----------------------:|"
            "----------:|----------:|:----------------------------:|:------------------------:|"
            ":------------------------:|")
    lines = [head]
    for r in rows:
        name = r.get("label", f"{r['N']:3d}")
        if "t_ours" not in r:
            lines.append(f"| {name} | {r.get('note', 'n/a')} |")
            continue
        if "note" in r:
            lines.append(f"| {name} | {r['note']} |")
        stat = (f"{r['stat_ours']:.1e} / {r['stat_croc']:.1e}" if "stat_ours" in r
                else "n/a")
        lines.append(
            f"| {name} | {1e3 * r['t_ours']:9.2f} | {1e3 * r['t_croc']:22.2f} | "
            f"{r['t_ours'] / r['t_croc']:5.2f} | {r['iters_ours']:>10d} / {r['iters_croc']:<9d} |"
            f" {r['cost_ours']:.7g} | {r['cost_croc']:.7g} | "
            f"{r['acc_ours']:.1e} / {r['acc_croc']:.1e} | {stat} | "
            f"{r['ee_ours']:.2e} / {r['ee_croc']:.2e} |")
    return "\n".join(lines)


def format_own(rows: list[dict]) -> str:
    """Ours (certificate) against Crocoddyl stopped by its own rule (th_stop)."""
    lines = [f"\nours (KKT certificate) against Crocoddyl BoxFDDP with its own stop (th_stop "
             f"{CROC_TH_STOP:g}), medians\n"
             "|   N | ours (ms) | BoxFDDP own stop (ms) | ratio | iterations ours / croc |"
             " cost ours | cost croc |\n"
             "|----:|----------:|----------------------:|------:|:----------------------:|"
             "----------:|----------:|"]
    for r in rows:
        if "t_croc_own" not in r:
            continue
        lines.append(f"| {r['N']:3d} | {1e3 * r['t_ours']:9.2f} | {1e3 * r['t_croc_own']:21.2f} |"
                     f" {r['t_ours'] / r['t_croc_own']:5.2f} | {r['iters_ours']:>10d} / "
                     f"{r['iters_croc_own']:<9d} | {r['cost_ours']:.7g} | "
                     f"{r['cost_croc_own']:.7g} |")
    return "\n".join(lines)


def format_cli(rows: list[dict]) -> str:
    """The command line's solve_time_s beside the in-process figure (same rule)."""
    lines = ["\nqm-pin optimize (python -m qm_pin.cli optimize --knots N, a fresh process per "
             "run) against the in-process solve_gn: solve_time_s, medians\n"
             "|   N | CLI (ms) | runs | in-process (ms) | CLI / in-process | CLI / BoxFDDP |"
             " iterations CLI / in-process | cost CLI |\n"
             "|----:|---------:|-----:|----------------:|-----------------:|--------------:|"
             ":---------------------------:|---------:|"]
    for r in rows:
        if "t_cli" not in r:
            continue
        iters = "/".join(str(i) for i in sorted(set(r["iters_cli"])))
        costs = sorted(set(f"{c:.10g}" for c in r["costs_cli"]))
        lines.append(f"| {r['N']:3d} | {1e3 * r['t_cli']:8.2f} | {len(r['times_cli']):4d} | "
                     f"{1e3 * r['t_ours']:15.2f} | {r['t_cli'] / r['t_ours']:16.2f} | "
                     f"{r['t_cli'] / r['t_croc']:13.2f} | {iters:>13} / {r['iters_ours']:<13d} |"
                     f" {', '.join(costs)} |")
    return "\n".join(lines)


def growth(rows: list[dict], key: str) -> str:
    """Log-log slope of time against N (1 = linear)."""
    pts = [(r["N"], r[key]) for r in rows if key in r]
    if len(pts) < 2:
        return "n/a"
    n, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return f"{np.polyfit(n, t, 1)[0]:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--knots", nargs="+", type=int, default=[25, 50, 100, 200])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--blocks", type=int, default=4, help="interleaved timing blocks")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--croc-python", default=DEFAULT_CROC)
    ap.add_argument("--croc-threads", type=int, default=1,
                    help="OMP_NUM_THREADS of the Crocoddyl process (ours is single-threaded)")
    ap.add_argument("--skip-box", action="store_true", help="skip the active-bounds problem")
    ap.add_argument("--skip-canonical", action="store_true", help="skip the canonical problem")
    ap.add_argument("--borinot", nargs="*", type=int, metavar="N",
                    help="also Borinot (six rotors): the reaches of BORINOT_TARGETS at these "
                         "N (default 50; builds the Pinocchio-CasADi generator on first use)")
    ap.add_argument("--cli", nargs="*", type=int, default=[50], metavar="N",
                    help="canonical N at which to time `python -m qm_pin.cli optimize` too "
                         "(default 50; none: --cli with no N)")
    ap.add_argument("--cli-runs", type=int, default=3,
                    help="command-line runs per timing block (default 3)")
    ap.add_argument("--json", help="also write every figure as JSON")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    print(f"Crocoddyl: {args.croc_threads} thread(s) (ShootingProblem.nthreads, "
          f"OMP_NUM_THREADS); load average before the "
          f"run: {os.getloadavg()[0]:.2f} (other jobs on the machine inflate both columns)")
    CROC_THREADS[0] = args.croc_threads
    croc = Croc(args.croc_python, args.croc_threads)
    try:
        results = {"machine": machine(), "canonical": [], "box": [], "borinot": []}
        if args.borinot is not None:
            bench_borinot(croc, args, results)
        if args.skip_canonical:
            args.knots = []
        else:
            check_models(croc, canonical())
        for N in args.knots:
            results["canonical"].append(bench_problem(croc, canonical(knots=N), args.repeats,
                                                      args.warmup, args.blocks,
                                                      cli=args.cli_runs * (N in args.cli)))
        if args.knots:
            print(format_rows("canonical problem (README): median time of a solve, both "
                              "stopped by the same KKT certificate (stationarity <= 1e-6, "
                              "gaps <= 1e-8)", results["canonical"]))
            print(format_own(results["canonical"]))
            print(format_cli(results["canonical"]))
        rows = results["canonical"]
        if rows:
            print(f"time growth exponent in N (1 = linear): ours gn {growth(rows, 't_ours')}, "
              f"Crocoddyl {growth(rows, 't_croc')}")
        if not args.skip_box:
            pb = box_reach(knots=50)
            results["box"].append(bench_problem(croc, pb, max(2, args.repeats // 4),
                                                args.warmup, min(2, args.blocks), "ipopt"))
            print(format_rows("active-bounds problem (demining reach, control box only), ours "
                              "= IPOPT to tol 1e-10, Crocoddyl to the first cost within 1e-6 "
                              "of the better (csolver: bench_csolver.py)", results["box"]))
            r = results["box"][0]
            print(f"active bounds: ours {r.get('active_ours')}, Crocoddyl {r.get('active_croc')}")
    finally:
        croc.close()
    if args.json:
        from qm_pin.infra.atomic import write_text  # atomic: never a half-written report

        write_text(args.json, json.dumps(results, indent=2, default=float) + "\n")
    return 0


#: Borinot reaches of the benchmark: the canonical target and five more spread over the
#: workspace, fixed before any timing (from the start, the end effector is at
#: (0.065, -0.059, -0.341) m).  Every one is reported; a row is timed only where both solvers
#: pass the certificate at the same optimum (cost within 1e-6), else it says why not.
BORINOT_TARGETS = ((0.6, -0.3, 0.4), (0.3, 0.0, 0.2), (0.6, 0.0, 0.0), (0.0, 0.0, 0.5),
                   (0.3, -0.3, 0.0), (-0.3, 0.3, 0.3))


def bench_borinot(croc: Croc, args, results: dict) -> None:
    """gn against BoxFDDP on Borinot's reaches (same Problem as the paper's, other target)."""
    from ocp.gauss_newton import solve_gn
    from ocp.vehicles import vehicle_named

    vehicle, actuation = vehicle_named("borinot")
    check_models(croc, canonical(vehicle=vehicle, actuation=actuation))
    for N in args.borinot or [50]:
        for target in BORINOT_TARGETS:
            pb = canonical(knots=N, vehicle=vehicle, actuation=actuation, target=target)
            label = f"{N} {target}"
            ref = solve_gn(pb, max_iter=MAX_ITER)
            if ref.status != "converged":
                results["borinot"].append({"N": N, "label": label, "note": (
                    f"gn does not pass its certificate in {MAX_ITER} iterations "
                    f"({ref.status}, stationarity {ref.extra['kkt']['stationarity']:.1e}, "
                    f"cost {ref.cost():.7g})")})
                continue
            row = bench_problem(croc, pb, args.repeats, args.warmup, args.blocks)
            row["label"] = label
            if "t_ours" in row and abs(row["cost_ours"] - row["cost_croc"]) > (
                    ACCURACY * row["J_star"]):
                row.pop("t_ours")            # different optima: no common accuracy
            results["borinot"].append(row)
    print(format_rows("Borinot reaches (six rotors, 2-joint arm; N and target in m): median "
                      "time, both stopped by the same KKT certificate", results["borinot"]))


def box_reach(knots: int = 50):
    """The demining reach with only its control bounds (BoxFDDP has no state constraints)."""
    from dataclasses import replace

    pb = demining(knots=knots)
    return pb.with_(bounds=replace(pb.bounds, tilt_max=None, body_floor=None, ee_floor=None),
                    name="demining-box")


if __name__ == "__main__":
    sys.exit(main())
