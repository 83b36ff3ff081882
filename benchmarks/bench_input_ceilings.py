"""Measure what the input ceilings of docs/reliability.md ("Bad input") rest on.

* memory per plant step of ``qm-pin simulate`` (peak RSS of two runs of different lengths,
  each in a fresh process) against ``qm_pin.sim.api``'s estimate used by its memory ceiling;
* memory per random state of ``qm-pin validate`` against
  ``qm_pin.validation.hand_model.BYTES_PER_SAMPLE``;
* loop time per plant step (compiled CasADi engine), i.e. how long ``MAX_PLANT_STEPS`` takes;
* build time of the compiled loop against ``--control-every`` (it unrolls that many plant
  steps per control sample, which is why ``MAX_CONTROL_EVERY`` exists).

Run:  PYTHONPATH=. python benchmarks/bench_input_ceilings.py  (a few minutes; measure on a
quiet machine for the timing figures).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile

CHILD_SIM = """
import json, resource, sys
from qm_pin.sim import SimConfig, simulate
r = simulate(SimConfig(t_final=float(sys.argv[1])))
print(json.dumps({"rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                  "steps": len(r.arrays["t"]), "loop_s": r.summary["wall_time_s"],
                  "status": r.summary["status"]}))
"""

CHILD_VALIDATE = """
import json, resource, sys
from qm_pin.validation.hand_model import cross_validate
cross_validate(int(sys.argv[1]), 0)
print(json.dumps({"rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""

CHILD_CONTROL_EVERY = """
import json, sys, time
from dataclasses import replace
from qm_pin.model.params import TABLE_II
from qm_pin.sim import SimConfig
from qm_pin.sim.closed_loop import LoopSpec, rollout_function
from qm_pin.sim.engines import balanced_chunk
k, dt = int(sys.argv[1]), 5e-4
cfg = SimConfig(dt=dt, t_final=0.5)  # the loop of --control-every k, built below SimConfig's
ctrl = replace(cfg.controller_config(), period=dt * k)  # ceiling so that k > 20 is measured
spec = LoopSpec(TABLE_II, ctrl, cfg.plant_config(), dt, k,
                balanced_chunk(int(0.5 / (dt * k)) + 1, cfg.chunk))
t0 = time.perf_counter()
rollout_function(spec)
print(json.dumps({"build_s": time.perf_counter() - t0}))
"""


def child(code: str, *args: str, env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    import os

    from qm_pin.sim import api
    from qm_pin.validation.hand_model import BYTES_PER_SAMPLE

    short, long_ = child(CHILD_SIM, "2"), child(CHILD_SIM, "42")
    per_step = (long_["rss"] - short["rss"]) / (long_["steps"] - short["steps"])
    estimate = api.BYTES_PER_STEP
    print(f"simulate: {per_step:.0f} B per plant step measured (peak RSS, {short['steps']} "
          f"vs {long_['steps']} steps); ceiling estimate {estimate:.0f} B")
    loop = long_["loop_s"] / long_["steps"]
    print(f"simulate: {loop * 1e6:.2f} us per plant step (casadi loop): MAX_PLANT_STEPS = "
          f"{api.MAX_PLANT_STEPS:.0e} steps take ~{api.MAX_PLANT_STEPS * loop / 60:.0f} min")

    small, big = child(CHILD_VALIDATE, "500"), child(CHILD_VALIDATE, "10500")
    per_sample = (big["rss"] - small["rss"]) / 10000
    print(f"validate: {per_sample:.0f} B per random state measured; ceiling estimate "
          f"{BYTES_PER_SAMPLE} B")

    with tempfile.TemporaryDirectory() as cache:  # a cold compile cache for every k
        env = dict(os.environ, QM_PIN_CACHE_DIR=cache)
        for k in (1, 10, 20, 100):
            r = child(CHILD_CONTROL_EVERY, str(k), env=env)
            print(f"simulate --control-every {k}: compiled loop built in {r['build_s']:.1f} s "
                  "(cold cache)")


if __name__ == "__main__":
    main()
