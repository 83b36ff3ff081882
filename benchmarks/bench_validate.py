"""Wall time of `qm-pin validate` (1000 states): the foundation's target is under 2 s.

Runs the whole command (interpreter start, imports, checks, errata) ``--repeat`` times as a
fresh process and prints the median and the spread, with the machine it ran on.

    python benchmarks/bench_validate.py [--samples 1000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from machine import machine  # benchmarks/machine.py




def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cmd = [sys.executable, "-m", "qm_pin.cli", "validate", "--samples", str(args.samples)]
    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        if done.returncode != 0:
            print(done.stdout[-2000:], done.stderr[-2000:])
            return 1
    last = done.stdout.strip().splitlines()[-1]
    print(f"machine: {machine()}")
    print(f"qm-pin validate --samples {args.samples}: median {statistics.median(walls):.2f} s "
          f"(min {min(walls):.2f}, max {max(walls):.2f}, {args.repeat} runs, whole process)")
    print(f"tool's own timing: {last}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
