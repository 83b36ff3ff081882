"""Benchmark: the constrained Riccati interior point (ocp.csolver) against mim-solvers CSQP,
Crocoddyl BoxFDDP and IPOPT, side by side in one run.

Usage (after ``bash benchmarks/setup_crocoddyl_env.sh`` and ``pip install mim-solvers==0.3.0``
in that venv; the Crocoddyl child gets that venv's ``cmeel.prefix/lib`` as LD_LIBRARY_PATH,
set by ``bench_ocp.Croc`` for it alone)::

    python benchmarks/bench_csolver.py [--knots 25 50 100 200] [--repeats 10] [--json f]
    python benchmarks/bench_csolver.py --random 100      # random reachable targets
    python benchmarks/bench_csolver.py --poor 10         # from scattered guesses

Protocol.  Every solver starts at hover (x_k = x0, u_k = hover thrusts) and runs to its own
stopping rule: ours the KKT certificate of docs/solver.md (ocp.csolver.TOL_*), CSQP its KKT
termination (``termination_tolerance``, merit line search), BoxFDDP ``th_stop``, IPOPT
``tol = 1e-10`` (the reference cost J_ipopt).  Each returned (X, U) is then checked by the same
code (ocp.results: the cost J, the dynamics defect of our model and every bound), so "cost"
and "violation" mean the same for all.  Timing: median wall time of ``--repeats`` solves,
interleaved in blocks, after a warm-up (our compiled code is loaded before timing).
Problems:

* demining, all constraints (thrust box, tilt 30 deg, body floor, end-effector floor): ours
  vs CSQP (same constraints), N in --knots;
* demining, box only: ours vs BoxFDDP vs CSQP (box only);
* demining tightened (--tilt-max 6 deg, --floor -0.74 m): tilt limit and body floor both
  active at the optimum: ours vs CSQP vs IPOPT;
* ``--random K``: K seeded random reachable targets with the demining bounds: ours vs IPOPT;
* ``--poor K``: ours from K seeded scattered guesses (controls uniform in the box, knots
  scattered around x0), forward pass 'auto' (multiple shooting from such a guess) against
  the closed-loop 'nonlinear' one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ocp import DEFAULT_CROC, Croc, check_models, croc_config  # noqa: E402
from machine import machine  # noqa: E402
from ocp import canonical, demining  # noqa: E402
from ocp.csolver import solve_csolver  # noqa: E402
from ocp.results import bound_report, evaluate_cost, max_dynamics_defect  # noqa: E402
from ocp.solvers import build_nlp_solver, solve_nlp  # noqa: E402
from qm_pin.infra.atomic import write_text  # noqa: E402


def box_only(pb):
    return pb.with_(bounds=dataclasses.replace(pb.bounds, tilt_max=None, body_floor=None,
                                               ee_floor=None), name=pb.name + "-box")


def tightened(knots: int = 50):
    """Demining with tilt <= 6 deg and body floor -0.74 m: both active at the optimum
    (the demining optimum tilts 7.4 deg and goes down to -0.7455 m)."""
    pb = demining(knots=knots)
    return pb.with_(bounds=dataclasses.replace(pb.bounds, tilt_max=math.radians(6.0),
                                               body_floor=-0.74), name="demining-tight")


def violation(pb, X, U) -> float:
    """Largest dynamics defect or bound violation of (X, U), measured by ocp.results."""
    X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
    return max(bound_report(pb, X, U)[0], max_dynamics_defect(pb, X, U, pb.horizon))


def csqp_config(pb, constraints: bool = True) -> dict:
    cfg = croc_config(pb)
    b = pb.bounds
    cfg["solver"] = "csqp"
    cfg["constraints"] = ({"ee_floor": b.ee_floor, "body_floor": b.body_floor,
                           "tilt_max": b.tilt_max} if constraints else {})
    return cfg


def time_ours(pb, repeats: int, warmup: int):
    times, sol = [], None
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        sol = solve_csolver(pb)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt)
    return times, sol


def ipopt_reference(pb):
    built = build_nlp_solver(pb, "ipopt", tol=1e-10)
    t0 = time.perf_counter()
    sol = solve_nlp(pb, "ipopt", built=built)
    return sol, time.perf_counter() - t0


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def compare(croc: Croc, pb, repeats: int, warmup: int, blocks: int, others: dict) -> dict:
    """ours vs the Crocoddyl-side solvers of ``others`` ({label: cfg}); IPOPT's cost."""
    ref, t_ip = ipopt_reference(pb)
    J = ref.cost()
    solve_csolver(pb)                      # compile / load before timing
    row = {"problem": pb.name, "N": pb.knots, "J_ipopt": J, "t_ipopt": t_ip,
           "ipopt_status": ref.status, "ours": {"times": []},
           **{k: {"times": []} for k in others}}
    per = max(1, repeats // blocks)
    for _ in range(blocks):
        t, sol = time_ours(pb, per, warmup)
        row["ours"]["times"] += t
        for label, cfg in others.items():
            out = croc.ask({"cmd": "solve", "problem": cfg, "maxiter": 500, "repeats": per,
                            "warmup": warmup})
            row[label]["times"] += out["times_s"]
            row[label]["out"] = out
    s = sol.summary()
    row["ours"].update(t=statistics.median(row["ours"]["times"]), iters=sol.iterations,
                       status=sol.status, cost=s["cost"], rel=rel(s["cost"], J),
                       viol=violation(pb, sol.X, sol.U), kkt=sol.extra["kkt"],
                       active=sorted(sol.extra["active_constraints"]))
    for label in others:
        out = row[label].pop("out")
        J_it = evaluate_cost(pb, np.asarray(out["X"]), np.asarray(out["U"]), pb.horizon)
        row[label].update(t=statistics.median(row[label]["times"]), iters=out["iterations"],
                          cost=J_it, cost_own=out["cost"], rel=rel(J_it, J),
                          viol=violation(pb, out["X"], out["U"]),
                          kkt=out.get("kkt"), qp_iters=out.get("qp_iters"))
    return row


def fmt(row: dict, labels: list[str]) -> str:
    o = row["ours"]
    lines = [f"\n{row['problem']} N = {row['N']}: IPOPT cost {row['J_ipopt']:.10g} "
             f"({row['ipopt_status']}, {1e3 * row['t_ipopt']:.0f} ms, build excluded)",
             "| solver | time (ms) | ratio ours/it | iterations | cost | rel. to IPOPT |"
             " violation |",
             "|---|---:|---:|---:|---:|---:|---:|",
             f"| ours (csolver) | {1e3 * o['t']:.1f} | 1 | {o['iters']} ({o['status']}) | "
             f"{o['cost']:.10g} | {o['rel']:.1e} | {o['viol']:.1e} |"]
    for label in labels:
        r = row[label]
        lines.append(f"| {label} | {1e3 * r['t']:.1f} | {o['t'] / r['t']:.2f} | {r['iters']} |"
                     f" {r['cost']:.10g} | {r['rel']:.1e} | {r['viol']:.1e} |")
    lines.append(f"ours: KKT {o['kkt']['stationarity']:.1e} / "
                 f"{o['kkt']['primal_feasibility']:.1e} / {o['kkt']['complementarity']:.1e}, "
                 f"active {o['active']}")
    return "\n".join(lines)


def random_targets(count: int, seed: int = 0, knots: int = 50) -> list:
    """Seeded targets in the demining workspace: 0.2-0.8 m out, z in [-1.0, -0.4] m."""
    rng = np.random.default_rng(seed)
    pbs = []
    for _ in range(count):
        r, th = rng.uniform(0.2, 0.8), rng.uniform(-math.pi, math.pi)
        target = (r * math.cos(th), r * math.sin(th), rng.uniform(-1.0, -0.4))
        pbs.append(demining(knots=knots, target=target))
    return pbs


def run_random(count: int, seed: int) -> dict:
    rows, fails = [], []
    for i, pb in enumerate(random_targets(count, seed)):
        ref, t_ip = ipopt_reference(pb)
        sol = solve_csolver(pb)
        s = sol.summary()
        ok = (sol.success and ref.success and rel(s["cost"], ref.cost()) <= 1e-5
              and violation(pb, sol.X, sol.U) <= 1e-6)
        rows.append({"i": i, "target": pb.targets[-1].position, "ours_cost": s["cost"],
                     "ipopt_cost": ref.cost(), "ours_status": sol.status,
                     "ipopt_status": ref.status, "iters": sol.iterations,
                     "t_ours": sol.solve_time_s, "t_ipopt": t_ip, "ok": ok})
        if not ok:
            fails.append(rows[-1])
            print(f"  target {i} {np.round(pb.targets[-1].position, 3).tolist()}: ours "
                  f"{sol.status} cost {s['cost']:.8g}, IPOPT {ref.status} {ref.cost():.8g}")
    n_ok = sum(r["ok"] for r in rows)
    print(f"\nrandom targets (seed {seed}): ours converges to IPOPT's optimum (cost 1e-5 rel., "
          f"violation <= 1e-6) on {n_ok} / {count}; median time ours "
          f"{1e3 * statistics.median(r['t_ours'] for r in rows):.1f} ms, IPOPT "
          f"{1e3 * statistics.median(r['t_ipopt'] for r in rows):.0f} ms; median iterations "
          f"{statistics.median(r['iters'] for r in rows)}")
    return {"rows": rows, "ok": n_ok, "count": count}


def scattered_guess(pb, rng) -> tuple[np.ndarray, np.ndarray]:
    """A poor guess: controls uniform in the box, knots scattered around x0 (positions
    0.3 m, velocities 0.5 m/s or rad/s, standard deviations): large shooting gaps."""
    from ocp.csolver.adapter import control_bounds

    lb, ub = control_bounds(pb)
    U = rng.uniform(lb, ub, size=(pb.knots, lb.size))
    X = np.tile(np.asarray(pb.x0, dtype=float), (pb.knots + 1, 1))
    X[1:, 0:3] += rng.normal(scale=0.3, size=(pb.knots, 3))
    X[1:, 9:] += rng.normal(scale=0.5, size=(pb.knots, X.shape[1] - 9))
    return X, U


def run_poor(count: int, seed: int) -> dict:
    """csolver from scattered guesses, forward pass 'auto' (shooting here) vs 'nonlinear'."""
    out = {}
    for name, make in (("demining", demining), ("canonical", canonical)):
        pb = make()
        ref = ipopt_reference(pb)[0].cost()
        rng = np.random.default_rng(seed)
        guesses = [scattered_guess(pb, rng) for _ in range(count)]
        for rollout in ("auto", "nonlinear"):
            solve_csolver(pb, guess=guesses[0], rollout=rollout)        # build before timing
            rows = []
            for X, U in guesses:
                sol = solve_csolver(pb, guess=(X, U), rollout=rollout, max_iter=300)
                ok = sol.success and rel(sol.cost(), ref) <= 1e-6
                rows.append((ok, sol.iterations, sol.solve_time_s))
            n_ok = sum(r[0] for r in rows)
            print(f"{name}, {count} scattered guesses (seed {seed}), rollout {rollout}: "
                  f"{n_ok} / {count} reach IPOPT's cost (1e-6); iterations "
                  f"{[r[1] for r in rows]}; median "
                  f"{1e3 * statistics.median(r[2] for r in rows):.0f} ms")
            out[f"{name}-{rollout}"] = rows
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--knots", nargs="+", type=int, default=[25, 50, 100, 200])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--blocks", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--croc-python", default=DEFAULT_CROC)
    ap.add_argument("--random", type=int, default=0, help="random targets (ours vs IPOPT)")
    ap.add_argument("--poor", type=int, default=0, help="scattered guesses (ours only)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.2f} (other jobs inflate "
          "every column: compare the ratios)")
    results: dict = {"machine": machine()}
    if args.poor:
        results["poor"] = run_poor(args.poor, args.seed)
    elif args.random:
        results["random"] = run_random(args.random, args.seed)
    else:
        croc = Croc(args.croc_python, 1)
        try:
            check_models(croc, canonical())
            results["rows"] = []
            for N in args.knots:
                pb = demining(knots=N)
                row = compare(croc, pb, args.repeats, args.warmup, args.blocks,
                              {"CSQP": csqp_config(pb)})
                print(fmt(row, ["CSQP"]))
                results["rows"].append(row)
            pb = box_only(demining(knots=50))
            cfg = croc_config(pb)
            row = compare(croc, pb, args.repeats, args.warmup, args.blocks,
                          {"BoxFDDP": cfg, "CSQP (box only)": csqp_config(pb, False)})
            print(fmt(row, ["BoxFDDP", "CSQP (box only)"]))
            results["rows"].append(row)
            pb = tightened(50)
            row = compare(croc, pb, args.repeats, args.warmup, args.blocks,
                          {"CSQP": csqp_config(pb)})
            print(fmt(row, ["CSQP"]))
            results["rows"].append(row)
        finally:
            croc.close()
    if args.json:
        write_text(args.json, json.dumps(results, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
