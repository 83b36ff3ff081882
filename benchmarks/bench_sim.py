"""Closed-loop simulation speed: compiled CasADi loop vs a plain Python loop on pin.aba.

Both run the paper scenario (5 s quintics) with the controller in the loop, RK4 at 1 ms,
in this one process.  The compiled loop simulates the full --t-final; the plain loop
(numpy controller + PinocchioPlant: pin.aba, pin.integrate) simulates --plain-span seconds
of the same run, and its real-time factor is per simulated second (wall time scales
linearly with the number of steps).  Wall times cover the time-stepping loop alone (not
the model build, the reference or the compilation), best of --repeat.

    python benchmarks/bench_sim.py [--controller exact] [--t-final 7] [--plain-span 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qm_pin.sim import SimConfig
from qm_pin.sim.api import control_reference, initial_state, time_grid
from qm_pin.sim.closed_loop import LoopSpec, rollout_function
from qm_pin.sim.engines import balanced_chunk, run_casadi, run_pinocchio
from qm_pin.sim.reference import sample_reference

from machine import machine  # benchmarks/machine.py




def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="exact", choices=["exact", "paper"])
    ap.add_argument("--t-final", type=float, default=7.0)
    ap.add_argument("--plain-span", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    cfg = SimConfig(controller=args.controller, t_final=args.t_final)
    t = time_grid(cfg)
    tic = time.perf_counter()
    R = control_reference(cfg, t)
    t_ref = time.perf_counter() - tic
    x0 = initial_state(cfg, sample_reference(cfg.params, cfg.reference(), t[:1],
                                             cfg.controller)[0])
    spec = LoopSpec(cfg.params, cfg.controller_config(), cfg.plant_config(), cfg.dt, 1,
                    balanced_chunk(len(R), cfg.chunk))
    tic = time.perf_counter()
    rollout_function(spec)
    t_build = time.perf_counter() - tic

    fast = min((run_casadi(spec, x0, R, cfg.tilt_min) for _ in range(args.repeat)),
               key=lambda r: r.wall_time_s)
    n_plain = int(round(args.plain_span / cfg.dt))
    plain = min((run_pinocchio(cfg.params, cfg.controller_config(), cfg.plant_config(),
                               cfg.dt, 1, x0, R[:n_plain], cfg.tilt_min)
                 for _ in range(args.repeat)), key=lambda r: r.wall_time_s)
    same = np.max(np.abs(fast.records[:n_plain, :17] - plain.records[:, :17]))

    sim_fast = len(fast.t) * cfg.dt
    sim_plain = len(plain.t) * cfg.dt
    rtf_fast = sim_fast / fast.wall_time_s
    rtf_plain = sim_plain / plain.wall_time_s
    print(f"machine: {machine()}")
    print(f"scenario: paper, {args.controller} controller, RK4 dt = {cfg.dt * 1e3:g} ms, "
          f"controller every step")
    print(f"(reference {t_ref:.2f} s and build/compile-or-load {t_build:.2f} s not timed)")
    print(f"{'loop':<44} {'sim (s)':>8} {'wall (s)':>9} {'us/step':>8} {'x real time':>12}")
    print(f"{'compiled CasADi closed loop (mapaccum)':<44} {sim_fast:8.3f} "
          f"{fast.wall_time_s:9.4f} {fast.wall_time_s / len(fast.t) * 1e6:8.2f} "
          f"{rtf_fast:12.0f}")
    print(f"{'plain Python loop (pin.aba + numpy ctrl)':<44} {sim_plain:8.3f} "
          f"{plain.wall_time_s:9.4f} {plain.wall_time_s / len(plain.t) * 1e6:8.2f} "
          f"{rtf_plain:12.1f}")
    print(f"speed-up: {rtf_fast / rtf_plain:.0f}x   (max |state difference| over the common "
          f"{sim_plain:g} s: {same:.1e})")


if __name__ == "__main__":
    main()
