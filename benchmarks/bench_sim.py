"""Closed-loop simulation speed, side by side in one run: single runs and batches.

Paper scenario (5 s quintics), controller in the loop at every step, RK4 at 1 ms, all in
this one process:

* plain Python loop (numpy controller + PinocchioPlant: pin.aba, pin.integrate) over
  --plain-span seconds of the run (its real-time factor is per simulated second);
* the compiled closed loop called as a ``casadi.external`` Function, each reference block
  converted to a CasADi DM per call (the previous engine);
* the compiled closed loop called through ctypes on numpy buffers (``run_casadi``, what
  ``simulate`` runs now);
* a batch of --runs perturbed plants (``BatchSimulator.run``: metrics rows, computed in C
  in each thread) on 1 thread and on --threads threads, interleaved --batch-repeat times:
  simulated seconds per wall second (best and median), the speed-up of each repeat, and
  beside it the control: the speed-up two plain busy loops get in two processes
  (``bench_studies.machine_parallelism``; 2.0 on two idle cores), before and after.

Wall times cover the time stepping (not the model build, the reference or the
compilation); each single-run figure is the best of --repeat.  Thread CPU time is printed beside the
wall time: on a loaded machine wall time includes waiting for a core, CPU time does not.

    python benchmarks/bench_sim.py [--controller exact] [--t-final 7] [--plain-span 1]
                                   [--repeat 5] [--runs 40] [--threads 2] [--batch-repeat 5]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from qm_pin.sim import SimConfig
from qm_pin.sim.api import control_reference, initial_state, time_grid
from qm_pin.sim.batch import BatchSimulator
from qm_pin.sim.closed_loop import RECORD_SIZE, gain_inputs, rollout_function
from qm_pin.sim.engines import compiled_loop, run_pinocchio
from qm_pin.sim.reference import sample_reference

from bench_studies import machine_parallelism  # benchmarks/bench_studies.py
from machine import machine  # benchmarks/machine.py


def best(fn, repeat: int):
    """(result of the fastest call, its wall s, its thread CPU s, median wall s)."""
    out = []
    for _ in range(repeat):
        c, t = time.thread_time(), time.perf_counter()
        res = fn()
        out.append((time.perf_counter() - t, time.thread_time() - c, res))
    walls = sorted(w for w, _, _ in out)
    w, c, res = min(out, key=lambda o: o[0])
    return res, w, c, walls[len(walls) // 2]


def dm_engine(spec, theta, x0, R):
    """The previous engine: casadi.external called per block with numpy -> DM conversion."""
    F = rollout_function(spec)
    k = gain_inputs(spec.controller.gains)
    chunk = spec.chunk
    x, blocks = x0, []
    for start in range(0, len(R), chunk):
        block = R[start:start + chunk]
        pad = chunk - len(block)
        if pad:
            block = np.vstack([block, np.repeat(block[-1:], pad, axis=0)])
        X, rec = F(x, block.T, theta, k)
        blocks.append(np.asarray(rec).T.reshape(-1, RECORD_SIZE)[:chunk - pad])
        x = np.asarray(X)[:, -1]
    return np.vstack(blocks)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="exact", choices=["exact", "paper"])
    ap.add_argument("--t-final", type=float, default=7.0)
    ap.add_argument("--plain-span", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch-repeat", type=int, default=5,
                    help="batches timed per thread count (interleaved)")
    args = ap.parse_args()

    print(f"machine at start: {machine()}")
    cfg = SimConfig(controller=args.controller, t_final=args.t_final)
    t = time_grid(cfg)
    R = np.ascontiguousarray(control_reference(cfg, t))
    x0 = initial_state(cfg, sample_reference(cfg.params, cfg.reference(), t[:1],
                                             cfg.controller)[0])
    spec, theta = cfg.loop_spec(len(R)), cfg.plant_inputs()
    tic = time.perf_counter()
    loop = compiled_loop(spec)
    rollout_function(spec)
    t_build = time.perf_counter() - tic
    n_steps = len(R) * cfg.control_every
    sim = n_steps * cfg.dt

    rows = []  # (name, sim s, wall s, cpu s, median wall s)
    n_plain = int(round(args.plain_span / cfg.dt))
    plain, w, c, med = best(lambda: run_pinocchio(cfg.params, cfg.controller_config(),
                                                  cfg.plant_config(), cfg.dt, 1, x0,
                                                  R[:n_plain], cfg.tilt_min), args.repeat)
    rows.append(("plain Python loop (pin.aba + numpy ctrl)", len(plain.t) * cfg.dt, w, c, med))
    rec_dm, w, c, med = best(lambda: dm_engine(spec, theta, x0, R), args.repeat)
    rows.append(("same function, casadi.external + DM per call", sim, w, c, med))
    fast, w, c, med = best(lambda: loop.run(theta, x0, R, cfg.tilt_min), args.repeat)
    rows.append(("compiled loop, ctypes (simulate now)", sim, w, c, med))

    # batch: perturbed plants (a few % on masses, lengths, rotor constants; 0-10 g payload)
    rng = np.random.default_rng(2026)
    p = cfg.params
    samples = [{"m": p.m * (1 + 0.03 * rng.standard_normal()),
                "m2": p.m2 * (1 + 0.05 * rng.standard_normal()),
                "L2": p.L2 * (1 + 0.02 * rng.standard_normal()),
                "b": p.b * (1 + 0.02 * rng.standard_normal()),
                "Kd": p.Kd * (1 + 0.05 * rng.standard_normal()),
                "payload": 0.01 * rng.random()} for _ in range(args.runs)]
    batch = BatchSimulator(cfg)
    batch.run(samples[:2], threads=1)  # warm-up: per-thread loops, pages
    batch.run(samples[:2 * args.threads], threads=args.threads)
    control = [machine_parallelism()]
    counts = sorted({1, args.threads})
    batch_rows: dict[int, list] = {n: [] for n in counts}  # (wall s, CPU s, rows) per repeat
    for _ in range(max(1, args.batch_repeat)):
        for threads in counts:  # interleaved: each repeat sees the same load on both
            c, tw = time.process_time(), time.perf_counter()
            out = batch.run(samples, threads=threads)
            batch_rows[threads].append((time.perf_counter() - tw, time.process_time() - c, out))
    control.append(machine_parallelism())

    print(f"machine at end:   {machine()}")
    print(f"scenario: paper, {args.controller} controller, RK4 dt = {cfg.dt * 1e3:g} ms, "
          f"controller every step, {sim:g} s simulated; best of {args.repeat}")
    print(f"(reference, build and compile-or-load {t_build:.2f} s not timed)")
    print(f"{'single run':<42} {'sim (s)':>7} {'wall (s)':>9} {'us/step':>8} "
          f"{'x real time':>11} {'(median)':>9} {'x (CPU time)':>12}")
    for name, s, w, c, med in rows:
        print(f"{name:<42} {s:7.3f} {w:9.4f} {w / s * cfg.dt * 1e6:8.2f} {s / w:11.1f} "
              f"{s / med:9.1f} {s / c if c > 0 else float('nan'):12.1f}")
    base = rows[0][1] / rows[0][2]
    print(f"speed-up of the ctypes loop over the plain loop: {rows[2][1] / rows[2][2] / base:.0f}x,"
          f" over the DM engine: {rows[1][2] / rows[2][2]:.2f}x")
    print(f"max |record difference| ctypes vs DM engine: "
          f"{np.max(np.abs(fast.records - rec_dm[:len(fast.records)])):.1e}; "
          f"vs plain loop over {rows[0][1]:g} s: "
          f"{np.max(np.abs(fast.records[:len(plain.t), :17] - plain.records[:, :17])):.1e}")
    print(f"{'batch of ' + str(args.runs) + ' perturbed plants':<42} {'threads':>7} "
          f"{'wall (s)':>9} {'sim s / wall s':>15} {'(median)':>9} {'sim s / CPU s':>14}"
          f"  statuses")
    for threads, reps in batch_rows.items():
        w, c, out = min(reps, key=lambda r: r[0])
        s = sum(r["sim_time_s"] for r in out)
        med = sorted(r[0] for r in reps)[len(reps) // 2]
        status = {k: sum(r["status"] == k for r in out) for k in ("ok", "saturated",
                                                                   "diverged")}
        print(f"{'':<42} {threads:7d} {w:9.3f} {s / w:15.0f} {s / med:9.0f} {s / c:14.0f}  "
              f"{status}")
    if len(counts) > 1:
        ratios = sorted(a[0] / b[0] for a, b in zip(batch_rows[1], batch_rows[counts[-1]]))
        print(f"batch speed-up {counts[-1]} threads / 1 thread, per repeat: median "
              f"{ratios[len(ratios) // 2]:.2f}x (range {ratios[0]:.2f}-{ratios[-1]:.2f}x; "
              f"{args.batch_repeat} repeats); control, the machine's 2-process speed-up "
              f"before / after: {control[0]:.2f}x / {control[1]:.2f}x")

if __name__ == "__main__":
    main()
