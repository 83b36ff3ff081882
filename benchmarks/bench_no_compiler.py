"""The default commands with and without a C compiler: wall time, figures, slow-down.

Modes: ``gcc`` (PATH as given, the usual cache folder: its libraries already built, or
``--cold``: a new empty cache folder, so the first run compiles) and ``none`` (PATH an empty
folder, CC and CXX unset, a new empty cache folder: everything runs in numpy and on
CasADi's virtual machine).  Each command runs ``--repeat`` times per mode in a fresh
process, one process at a time; printed per command and mode: the wall time of each
process, the figure the command reports (the loop's wall time, solve_time_s, the MPC
controller step), and the result both modes must share (tracking error, cost, end-effector
error, the study's mean row), with the relative difference between the modes.

    python benchmarks/bench_no_compiler.py [--cold] [--repeat 2] [--only simulate mpc ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine

REPO = Path(__file__).resolve().parents[1]

#: name -> (arguments, figure of speed, shared result), read from the command's JSON.
COMMANDS = {
    "validate": (["validate", "--json", "-"], None, None),
    "simulate": (["simulate", "--out", "{out}", "--json", "-"],
                 ("loop wall s", lambda s: s["wall_time_s"]),
                 ("x max", lambda s: s["tracking"]["x"]["max"])),
    "optimize": (["optimize", "--out", "{out}", "--json", "-"],
                 ("solve_time_s", lambda s: s["solve_time_s"]), ("cost", lambda s: s["cost"])),
    "demining": (["optimize", "--problem", "demining", "--out", "{out}", "--json", "-"],
                 ("solve_time_s", lambda s: s["solve_time_s"]), ("cost", lambda s: s["cost"])),
    "mpc": (["mpc", "--out", "{out}", "--json", "-"],
            ("step mean ms", lambda s: s["solve_time_ms"]["mean"]),
            ("ee max m", lambda s: s["ee_error_m"]["max"])),
    "study": (["study", "robustness", "--runs", "20", "--workers", "1", "--no-figures",
               "--no-progress", "--out", "{out}"],
              ("rows wall s", None), ("mean ee max m", None)),
}


def _study_figures(out: Path) -> dict:
    import pandas as pd

    meta = json.loads((out / "study.json").read_text())
    rows = pd.concat(pd.read_parquet(p) for p in sorted((out / "rows").glob("*.parquet")))
    return {"speed": float(rows["wall_time_s"].sum()),
            "result": float(rows["ee_error_max"].mean()), "wall": meta["wall_time_s"]}


def _env(mode: str, cache: Path | None, tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("QM_PIN_", "DASK_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    if mode == "none":
        (tmp / "bin").mkdir(exist_ok=True)
        env.pop("CC", None)
        env.pop("CXX", None)
        env["PATH"] = str(tmp / "bin")
    if cache is not None:
        env["QM_PIN_CACHE_DIR"] = str(cache)
    return env


def run(name: str, env: dict, out: Path) -> dict:
    args, speed, result = COMMANDS[name]
    cmd = [sys.executable, "-m", "qm_pin.cli", *[a.format(out=out) for a in args]]
    tic = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - tic
    if res.returncode:
        raise SystemExit(f"{name} failed ({res.returncode}): {res.stderr.strip()[-500:]}")
    row = {"process_s": wall}
    if name == "study":
        f = _study_figures(out)
        row.update(speed=f["speed"], result=f["result"])
    elif speed is not None:
        s = json.loads(res.stdout)
        row.update(speed=speed[1](s), result=result[1](s))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cold", action="store_true",
                    help="gcc mode in a new empty cache folder (the first run compiles)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--only", nargs="+", choices=list(COMMANDS), default=list(COMMANDS))
    a = ap.parse_args()
    print(f"# {machine()}")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        results: dict = {}
        for mode in ("gcc", "none"):
            cache = None
            if mode == "none" or a.cold:
                cache = tmp / f"cache-{mode}"
                cache.mkdir()
            env = _env(mode, cache, tmp)
            for name in a.only:
                rows = [run(name, env, tmp / f"out-{mode}-{name}-{i}")
                        for i in range(a.repeat)]
                results[(mode, name)] = rows
                times = ", ".join(f"{r['process_s']:.1f}" for r in rows)
                line = f"{mode:4s} {name:9s} process wall s: {times}"
                if "speed" in rows[-1]:
                    label = COMMANDS[name][1][0]
                    line += f"; {label}: " + ", ".join(f"{r['speed']:.4g}" for r in rows)
                print(line, flush=True)
        print("\ncommand   result          gcc              none             rel. diff  "
              "slow-down (last runs: process, figure)")
        for name in a.only:
            g, n = results[("gcc", name)][-1], results[("none", name)][-1]
            text = f"{name:9s}"
            if "result" in g:
                rel = abs(g["result"] - n["result"]) / abs(g["result"])
                text += (f" {COMMANDS[name][2][0]:14s} {g['result']:<16.10g} "
                         f"{n['result']:<16.10g} {rel:<10.1e}")
                text += f" {n['process_s'] / g['process_s']:.1f}x, {n['speed'] / g['speed']:.1f}x"
            else:
                text += f" {'':14s} {'':16s} {'':16s} {'':10s}"
                text += f" {n['process_s'] / g['process_s']:.1f}x"
            print(text)


if __name__ == "__main__":
    main()
