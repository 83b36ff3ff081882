"""Studies on Dask: per-run overhead inside a study and throughput with 2 workers vs 1.

Side by side in one run, on the paper scenario (--t-final s simulated per run) under the
default robustness uncertainty (m, I_body, m2, b, Kd relative errors and a payload up to
20 g, all unknown to the controller), --rows rows:

1. ``simulate()``: the mean wall time of single ``qm_pin.sim.simulate`` calls of the first
   --singles rows' configurations (``runner.sim_config``: same plant, nominal controller),
   in this process, warm;
2. ``in-process batch``: every row of the study, one after another, each one
   ``BatchSimulator.run([sample], threads=1)`` in this process (warm): the study's own work
   with no Dask, no chunks, no Parquet; timed before and again after the studies, the mean
   of both is the reference (the load moves between the steps);
3. ``study, 1 worker`` and ``study, 2 workers``: ``run_study`` of the same rows on the
   embedded cluster; compute time = the study's wall time minus the cluster's start and
   stop (measured alone just before, best of 2).  It includes each worker's one-off build
   of its BatchSimulator (reference, compiled loop loaded from ``$QM_PIN_CACHE_DIR``).

Per-run time in the study = compute time x workers / rows; its overhead against (2) is the
price of Dask, chunking, Parquet and each worker's warm-up (goal <= 10 %).  The workers'
time not in a row = 1 - (sum of the rows' wall times) / (workers x compute time); the
scheduling share takes out the warm-up too (a fresh process importing the runner and
building its BatchSimulator, timed alone: best of 2) (goal < 5 %).  These two shares and
the CPU time per row (worker against in-process) are measured inside one study, so the
other users' load moves them little; the wall-time ratios between steps taken at different
moments are only as steady as that load.  Speed-up = compute time (1 worker) / compute
time (2 workers) (goal >= 1.8x; needs two idle cores: the script prints, before each
1-worker / 2-worker pair (--pairs of them) and at the end, the speed-up of two plain busy
loops in two processes, what the machine's other load leaves).

    python benchmarks/bench_studies.py [--rows 3000] [--t-final 7] [--pairs 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from qm_pin.sim import simulate
from qm_pin.sim.batch import batch_simulator
from qm_pin.sim.layout import STATE
from qm_pin.studies import StudyDefinition, default_factors, load_results, run_study
from qm_pin.studies.engine import start_client
from qm_pin.studies.runner import base_config, plant_sample, sim_config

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


def worker_warmup(scenario: dict) -> float:
    """Wall time a fresh process takes to import the study runner and build its
    BatchSimulator (what each Dask worker pays once, on its first chunk), best of 2."""
    import subprocess
    import sys

    code = ("import time; t = time.perf_counter(); from qm_pin.studies.runner import "
            f"simulate_rows; simulate_rows({scenario!r}, []); print(time.perf_counter() - t)")
    return min(float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                    text=True, check=True).stdout.split()[-1])
               for _ in range(2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=3000)
    ap.add_argument("--t-final", type=float, default=7.0)
    ap.add_argument("--singles", type=int, default=3, help="simulate() calls timed")
    ap.add_argument("--pairs", type=int, default=1,
                    help="1-worker / 2-worker study pairs, each after its own control")
    args = ap.parse_args()
    defn = StudyDefinition("robustness", default_factors("robustness"), runs=args.rows,
                           seed=1, scenario={"t_final": args.t_final})
    print(f"machine: {machine()}")
    print(f"control, the machine's own 2-process speed-up now: {machine_parallelism():.2f}x")
    print(f"study: {args.rows} rows, {', '.join(f.text() for f in defn.factors)}, "
          f"t_final {args.t_final} s")
    rows = defn.rows(range(args.rows))

    simulate(sim_config(defn.scenario, rows[0]["values"]))  # warm-up (model, reference)
    tic = time.perf_counter()
    for r in rows[:args.singles]:
        simulate(sim_config(defn.scenario, r["values"]))
    single = (time.perf_counter() - tic) / args.singles

    sim = batch_simulator(base_config(defn.scenario))
    q0 = STATE.part(sim.x0, "q")
    samples = [plant_sample(r["values"], q0) for r in rows]
    sim.run(samples[:1], threads=1)  # warm-up

    def in_process() -> tuple[float, float]:
        """(wall, CPU) s a run of every row, one run([sample]) after another."""
        tic, cpu = time.perf_counter(), time.process_time()
        for s in samples:
            sim.run([s], threads=1)
        return ((time.perf_counter() - tic) / args.rows,
                (time.process_time() - cpu) / args.rows)

    inproc_runs = [in_process()]
    first = sim.run(samples[:args.singles], threads=1)
    loop_ms = ", ".join(f"{1e3 * r['wall_time_s']:.1f}" for r in first)
    print(f"single simulate() of the first {args.singles} rows: {single:.4f} s a call; "
          f"in-process batch runs of all {args.rows} rows: {inproc_runs[0][0] * 1e3:.2f} ms a "
          f"run, CPU {inproc_runs[0][1] * 1e3:.2f} ms (first {args.singles}: {loop_ms} ms in "
          f"the loop)")

    warm = worker_warmup(defn.scenario)
    print(f"a worker's warm-up (imports, BatchSimulator of the scenario): {warm:.2f} s")
    studies = []  # (workers, compute s, rows' wall s, rows' mean CPU s, statuses, control)
    for _ in range(max(1, args.pairs)):
        control = machine_parallelism()
        for workers in (1, 2):
            start = cluster_overhead(workers)
            with tempfile.TemporaryDirectory() as out:
                run = run_study(defn, out, workers=workers, progress=False, figures=False)
                df = load_results(out)
            compute = run.wall_time_s - start
            studies.append((workers, compute, df["wall_time_s"].sum(), df["cpu_time_s"].mean(),
                            df["status"].value_counts().to_dict(), control, start))
    inproc_runs.append(in_process())
    inproc = sum(w for w, _ in inproc_runs) / len(inproc_runs)
    inproc_cpu = sum(c for _, c in inproc_runs) / len(inproc_runs)
    print(f"in-process batch run again after the studies: {inproc_runs[1][0] * 1e3:.2f} ms, "
          f"CPU {inproc_runs[1][1] * 1e3:.2f} ms; the mean of both, "
          f"{inproc * 1e3:.2f} ms (CPU {inproc_cpu * 1e3:.2f} ms), is the reference below")
    for workers, compute, busy_s, row_cpu, counts, _control, start in studies:
        per_run = compute * workers / args.rows
        busy = busy_s / (workers * compute)
        sched = 1 - (busy_s + workers * warm) / (workers * compute)
        print(f"study, {workers} worker(s): compute {compute:.2f} s (cluster start+stop "
              f"{start:.2f} s not counted); per run {per_run * 1e3:.2f} ms: "
              f"{100 * (per_run / inproc - 1):+.1f} % against the in-process batch run, "
              f"{100 * (per_run / single - 1):+.1f} % against simulate(); not in a row "
              f"{100 * (1 - busy):.1f} % of the workers' time, of which scheduling (warm-up "
              f"taken out) {100 * sched:.1f} %; CPU per row in the worker "
              f"{row_cpu * 1e3:.2f} ms ({100 * (row_cpu / inproc_cpu - 1):+.1f} % against "
              f"in-process); statuses {counts}")
    for k in range(0, len(studies), 2):
        (_, c1, *_), (_, c2, *_, control, _) = studies[k], studies[k + 1]
        print(f"throughput 2 workers / 1 worker: {c1 / c2:.2f}x ({args.rows / c1:.1f} vs "
              f"{args.rows / c2:.1f} runs/s; {args.t_final} s simulated per run, at most); "
              f"control just before, the machine's own 2-process speed-up: {control:.2f}x")
    print(f"control, the machine's own 2-process speed-up now: {machine_parallelism():.2f}x")
    print(f"machine after: {machine()}")


if __name__ == "__main__":
    main()
