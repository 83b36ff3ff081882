"""Studies on Dask: per-run overhead inside a study and throughput with 2 workers vs 1.

Side by side in one run, on the paper scenario (--t-final s simulated per run) with a
plant-only uncertainty (payload, motor lag: the controller's model, and so its reference,
is the same for every row, as on sim-batch's loop):

1. ``single``: the mean wall time of one ``qm_pin.sim.simulate`` call of the same
   configurations, in this process (warm: model and reference cached), one after another;
2. ``study, 1 worker`` and ``study, 2 workers``: ``run_study`` of --rows rows on the
   embedded cluster; the compute time is the study's wall time minus the cluster's start
   and stop (measured alone, just before, best of 2).

Per-run time in the study = compute time x workers / rows; overhead = per-run / single - 1
(goal <= 10 %; it includes each worker's warm-up, so it falls with more rows); the CPU time
per run inside the worker against a single call's CPU time (insensitive to other load);
speed-up = compute time (1 worker) / compute time (2 workers) (goal >= 1.8x;
needs two idle cores: the script prints, before and after, the speed-up of two plain busy
loops in two processes, what the machine's other load leaves).

    python benchmarks/bench_studies.py [--rows 8] [--t-final 7]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from qm_pin.sim import simulate
from qm_pin.studies import StudyDefinition, load_results, parse_factor, run_study
from qm_pin.studies.engine import start_client
from qm_pin.studies.runner import sim_config

from machine import machine  # benchmarks/machine.py


def _busy(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def machine_parallelism(n: int = 10_000_000) -> float:
    """Control: speed-up of two pure-Python busy loops in 2 processes against one after the
    other (2.0 on two idle cores; what the other users of the machine leave)."""
    import multiprocessing as mp

    tic = time.perf_counter()
    _busy(n)
    _busy(n)
    serial = time.perf_counter() - tic
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_busy, [1000, 1000])  # start-up out of the timing
        tic = time.perf_counter()
        pool.map(_busy, [n, n])
        parallel = time.perf_counter() - tic
    return serial / parallel


def cluster_overhead(workers: int) -> float:
    best = float("inf")
    for _ in range(2):
        tic = time.perf_counter()
        client, cluster = start_client(None, workers)
        client.close()
        cluster.close()
        best = min(best, time.perf_counter() - tic)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=8)
    ap.add_argument("--t-final", type=float, default=7.0)
    ap.add_argument("--singles", type=int, default=3, help="simulate() calls timed")
    args = ap.parse_args()
    defn = StudyDefinition("robustness", (parse_factor("payload=uniform(0,0.02)"),
                                          parse_factor("motor_lag=uniform(0.005,0.02)")),
                           runs=args.rows, seed=1, scenario={"t_final": args.t_final})
    print(f"machine: {machine()}")
    print(f"control, the machine's own 2-process speed-up now: {machine_parallelism():.2f}x")
    rows = defn.rows(range(args.rows))
    simulate(sim_config(defn.scenario, rows[0]["values"]))  # warm-up (model, reference)
    tic, cpu = time.perf_counter(), time.process_time()
    for r in rows[:args.singles]:
        simulate(sim_config(defn.scenario, r["values"]))
    single = (time.perf_counter() - tic) / args.singles
    single_cpu = (time.process_time() - cpu) / args.singles
    results = {}
    for workers in (1, 2):
        start = cluster_overhead(workers)
        with tempfile.TemporaryDirectory() as out:
            run = run_study(defn, out, workers=workers, progress=False, figures=False)
            row_cpu = load_results(out)["cpu_time_s"].mean()
        compute = run.wall_time_s - start
        results[workers] = compute
        per_run = compute * workers / args.rows
        print(f"study, {workers} worker(s): {args.rows} rows in {run.wall_time_s:.2f} s "
              f"(cluster start+stop {start:.2f} s, compute {compute:.2f} s); per-run "
              f"{per_run:.3f} s vs single simulate() {single:.3f} s: overhead "
              f"{100 * (per_run / single - 1):+.1f} %; CPU per run in the worker "
              f"{row_cpu:.3f} s vs single {single_cpu:.3f} s: "
              f"{100 * (row_cpu / single_cpu - 1):+.1f} %")
    print(f"throughput 2 workers / 1 worker: {results[1] / results[2]:.2f}x "
          f"({args.rows / results[1]:.3f} vs {args.rows / results[2]:.3f} runs/s; "
          f"{args.t_final} s simulated per run)")
    print(f"control, the machine's own 2-process speed-up now: {machine_parallelism():.2f}x")
    print(f"machine after: {machine()}")


if __name__ == "__main__":
    main()
