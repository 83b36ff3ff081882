"""Cold start of `qm-pin optimize` on URDF vehicles: from an empty cache to the answer.

Each case runs the whole command as a fresh process with its own empty ``QM_PIN_CACHE_DIR``:

* **first run** -- wall time of the command (interpreter start, imports, model, graphs,
  every build it waits for, the solve, the outputs) and its peak RSS (``wait4``: the
  command and the compilers it waited for);
* **background** -- when the libraries that the first run left to detached builders
  (:class:`qm_pin.infra.compile.Background`) are all built (s after the first run started), and
  the peak of the summed RSS of every process the command started, builders and their
  compilers included (``/proc`` sampled every 20 ms);
* **second run** -- the same command again on that cache: wall, RSS, and the command's own
  ``solve_time_s``;
* **waiting** (``--waiting``) -- the first run as it was before the background builds: the
  same command with ``compile_c=True`` (it waits for gcc).

``--fd`` adds, per vehicle, the forward dynamics by the ABA against CRBA + LDL^T
(:mod:`qm_pin.model.multibody`): SX operations of fd and of gn's stage block, gcc time of gn's step
(``qm_pin.infra.compile.EXACT_FLAGS``) and its evaluation time, compiled and on the virtual machine.
``--flags`` compares EXACT_FLAGS with the flags used before (gn: -O2 -march=native, csolver:
-O3 -march=native): gcc time, the solve time (median of ``--repeats`` interleaved solves) of
the canonical problem (gn) and of the demining problem (csolver), and whether the solve is
bit for bit the one on the virtual machine.  ``--skip-cold`` leaves out the cold starts.

    python benchmarks/bench_cold_start.py [--cases borinot hextilt] [--waiting] [--fd]
                                          [--flags] [--repeats 20] [--skip-cold]
                                          [--json out.json]

Cases: ``borinot`` (``--vehicle borinot``), ``hextilt`` (example-robot-data's
hextilt_flying_arm_5 with benchmarks/hextilt_thrusters.toml, a URDF and thruster file no cache
has seen), ``paper`` (the paper's vehicle, for reference).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import machine  # noqa: E402  (benchmarks/machine.py)

HEXTILT = "hextilt_description/urdf/hextilt_flying_arm_5.urdf"
#: Bound on the wait for the background builds of one case (s).
BUILD_WAIT_S = 900.0
_WAITING = ("import sys, functools, ocp.run as R; "
            "R.optimize = functools.partial(R.optimize, compile_c=True); "
            "from qm_pin.cli import main; sys.exit(main(sys.argv[1:]))")


def _hextilt_urdf() -> str:
    from qm_pin.model.robot import package_dirs

    for share in package_dirs():
        path = Path(share) / "example-robot-data" / "robots" / HEXTILT
        if path.is_file():
            return str(path)
    raise SystemExit("example-robot-data's hextilt URDF is not installed")


def case_args(name: str) -> list[str]:
    if name == "borinot":
        return ["--vehicle", "borinot"]
    if name == "hextilt":
        return ["--urdf", _hextilt_urdf(), "--thrusters",
                str(ROOT / "benchmarks" / "hextilt_thrusters.toml"), "--ee",
                "flying_arm_5__gripper"]
    if name == "paper":
        return []
    raise SystemExit(f"unknown case {name!r}")


def _tree_rss_mb(token: str) -> tuple[float, int]:
    """(summed RSS in MB, number) of the live processes whose environment holds ``token``."""
    needle = f"QM_PIN_BENCH_TOKEN={token}".encode()
    total, n = 0, 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            for line in (entry / "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
                    n += 1
        except OSError:
            continue
    return total / 1024.0, n


class Sampler(threading.Thread):
    """Peak of the summed RSS of the token's processes, sampled until stopped."""

    def __init__(self, token: str) -> None:
        super().__init__(daemon=True)
        self.token, self.peak_mb, self.alive = token, 0.0, True
        self._done = threading.Event()

    def run(self) -> None:
        while not self._done.is_set():
            mb, n = _tree_rss_mb(self.token)
            self.peak_mb, self.alive = max(self.peak_mb, mb), n > 0
            time.sleep(0.02)

    def stop(self) -> None:
        self._done.set()
        self.join()


def run_command(argv: list[str], env: dict, waiting: bool = False) -> dict:
    """Wall time, peak RSS (wait4) and summary of one command run."""
    code = _WAITING if waiting else "import sys; from qm_pin.cli import main; " \
                                    "sys.exit(main(sys.argv[1:]))"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", code, "optimize", *argv], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"qm-pin optimize {' '.join(argv)} failed:\n{err.decode()[-2000:]}")
    out = Path(argv[argv.index("--out") + 1])
    summary = json.loads((out / "summary.json").read_text())
    return {"wall_s": wall, "rss_mb": usage.ru_maxrss / 1024.0, "t0": t0,
            "solver": summary["solver"], "iterations": summary["iterations"],
            "cost": summary["cost"], "solve_time_s": summary["solve_time_s"]}


def cold_start(name: str, waiting: bool) -> dict:
    argv = case_args(name)
    work = Path(tempfile.mkdtemp(prefix="qm-pin-cold-"))
    token = uuid.uuid4().hex
    env = dict(os.environ, QM_PIN_CACHE_DIR=str(work / "cache"), QM_PIN_BENCH_TOKEN=token,
               MPLBACKEND="Agg")
    sampler = Sampler(token)
    sampler.start()
    first = run_command([*argv, "--out", str(work / "first"), "--no-html"], env)
    deadline = time.monotonic() + BUILD_WAIT_S
    while _tree_rss_mb(token)[1] and time.monotonic() < deadline:
        time.sleep(0.1)
    built = time.perf_counter() - first["t0"]
    sampler.stop()
    second = run_command([*argv, "--out", str(work / "second"), "--no-html"], env)
    row = {"case": name, "first": first, "background_done_s": built,
           "peak_all_processes_mb": sampler.peak_mb, "second": second}
    if waiting:
        env_w = dict(env, QM_PIN_CACHE_DIR=str(work / "cache-waiting"))
        row["waiting"] = run_command([*argv, "--out", str(work / "waiting"), "--no-html"],
                                     env_w, waiting=True)
    for r in (first, second, row.get("waiting", {})):
        r.pop("t0", None)
    return row


# ---------------------------------------------------------------------- ABA against CRBA
def _per_call(f, ins, budget_s: float = 1.0) -> float:
    """Mean wall time (s) of one call of ``f`` on ``ins`` over ``budget_s``."""
    f(*ins)
    t0, n = time.perf_counter(), 0
    while time.perf_counter() - t0 < budget_s:
        f(*ins)
        n += 1
    return (time.perf_counter() - t0) / n


def fd_comparison(name: str) -> list[dict]:
    """gn's stage data with the ABA and with CRBA + LDL^T (in this process, own cache)."""
    import dataclasses

    os.environ["QM_PIN_CACHE_DIR"] = tempfile.mkdtemp(prefix="qm-pin-fd-")
    import casadi as ca
    import numpy as np

    from ocp import canonical, costs
    from ocp import gauss_newton as G
    from ocp.stage import lq_function
    from ocp.model import hover
    from ocp.vehicles import from_files, vehicle_named
    from qm_pin.infra.compile import EXACT_FLAGS, compiled
    from qm_pin.model.multibody import Multibody

    if name == "hextilt":
        args = case_args(name)
        veh, act = from_files(args[1], args[3], args[5])
    else:
        veh, act = vehicle_named(name)
    rows = []
    for forward in ("aba", "crba"):
        body = Multibody(veh.pin_model) if veh.pin_model is not None else None
        if body is None:
            continue
        fun = body.functions(frames=(veh.ee_frame,), forward=forward)
        q = ca.SX.sym("q", veh.nq)
        R, p = fun[f"frame_{veh.ee_frame}"](q)
        ee = ca.Function("ee_pose", [q], [R, p], ["q"], ["R_I_ee", "p_ee_I"])
        built = (fun["fd"], fun["nle"], ee)
        v = dataclasses.replace(veh, functions=lambda b=built: b, key=f"{veh.key}|{forward}")
        pb = canonical(vehicle=v, actuation=act)
        t = time.perf_counter()
        step = G._step(pb)
        t_graph = time.perf_counter() - t
        t = time.perf_counter()
        lib = compiled(step, forward, EXACT_FLAGS)
        t_gcc = time.perf_counter() - t
        N, nu = pb.knots, act.nu
        U = np.tile(hover(v, act), (N, 1)).T
        X = np.tile(np.asarray(v.neutral_state())[:, None], (1, N + 1))
        ins = [X, U, np.zeros((v.ndx, N + 1)), np.zeros((nu, N)), 1.0, pb.dt,
               costs.knot_parameters(pb).T, -1e3 * np.ones(nu), 1e3 * np.ones(nu)]

        rows.append({"case": name, "forward": forward, "fd_ops": fun["fd"].n_instructions(),
                     "gn_block_ops": lq_function(G._model(pb), 1 + costs.NP).n_instructions(),
                     "graph_s": t_graph, "gcc_s": t_gcc, "eval_ms": 1e3 * _per_call(lib, ins),
                     "vm_eval_ms": 1e3 * _per_call(step, ins)})
    return rows


def flags_comparison(repeats: int) -> list[dict]:
    """EXACT_FLAGS against the former flags on gn (canonical) and csolver (demining)."""
    import statistics

    os.environ["QM_PIN_CACHE_DIR"] = tempfile.mkdtemp(prefix="qm-pin-flags-")
    import numpy as np

    from ocp import canonical, demining, solve
    from ocp import gauss_newton as G
    from ocp.csolver import functions as core
    from qm_pin.infra.compile import EXACT_FLAGS

    variants = {"exact": EXACT_FLAGS, "gn before": ("-O2", "-march=native"),
                "csolver before": ("-O3", "-march=native")}
    rows = []
    for solver, pb, before in (("gn", canonical(), "gn before"),
                               ("csolver", demining(), "csolver before")):
        built, times = {}, {}
        vm = solve(pb, solver, compile_c=False)
        for name in ("exact", before):
            G._FLAGS = core._CASADI_FLAGS = variants[name]
            G._FUNCTIONS.clear()
            core._CACHE.clear()
            t = time.perf_counter()
            sol = solve(pb, solver)
            built[name] = (time.perf_counter() - t, G._FUNCTIONS.items(), core._CACHE.items(),
                           sol)
            times[name] = []
        for _ in range(repeats):
            for name in times:
                G._FUNCTIONS.clear()
                G._FUNCTIONS.update(built[name][1])
                core._CACHE.clear()
                core._CACHE.update(built[name][2])
                times[name].append(solve(pb, solver).solve_time_s)
        for name in times:
            sol = built[name][3]
            rows.append({"solver": solver, "flags": " ".join(variants[name]),
                         "first_solve_s": built[name][0],
                         "solve_ms_median": 1e3 * statistics.median(times[name]),
                         "solve_ms_min": 1e3 * min(times[name]),
                         "iterations": sol.iterations, "cost": sol.cost(),
                         "bitwise_vm": bool(np.array_equal(sol.X, vm.X)
                                            and np.array_equal(sol.U, vm.U))})
        G._FLAGS = core._CASADI_FLAGS = EXACT_FLAGS
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["borinot", "hextilt"])
    ap.add_argument("--waiting", action="store_true",
                    help="also the first run that waits for gcc (compile_c=True)")
    ap.add_argument("--fd", action="store_true", help="also ABA against CRBA + LDL^T")
    ap.add_argument("--flags", action="store_true", help="also EXACT_FLAGS against the "
                    "former gcc flags")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    rows = [] if args.skip_cold else [cold_start(c, args.waiting) for c in args.cases]
    print("| case | first run (s) | peak RSS (MB) | builds done (s) | peak RSS, all "
          "processes (MB) | second run (s) | second RSS (MB) | solve_time_s | solver, "
          "iterations, cost |" + (" waiting first run (s) / RSS (MB) |" if args.waiting
                                   else ""))
    print("|---|---|---|---|---|---|---|---|---|" + ("---|" if args.waiting else ""))
    for r in rows:
        f, s = r["first"], r["second"]
        line = (f"| {r['case']} | {f['wall_s']:.1f} | {f['rss_mb']:.0f} | "
                f"{r['background_done_s']:.0f} | {r['peak_all_processes_mb']:.0f} | "
                f"{s['wall_s']:.1f} | {s['rss_mb']:.0f} | {s['solve_time_s']:.3f} | "
                f"{s['solver']}, {s['iterations']}, {s['cost']:.9g} |")
        if "waiting" in r:
            line += f" {r['waiting']['wall_s']:.1f} / {r['waiting']['rss_mb']:.0f} |"
        print(line)
        same = f["cost"] == s["cost"] and f["iterations"] == s["iterations"]
        print(f"  first and second run: {'the same cost and iterations' if same else 'DIFFER'}"
              f" ({f['cost']!r}, {f['iterations']} / {s['cost']!r}, {s['iterations']})")
    fd_rows = []
    if args.fd:
        for c in args.cases:
            if c != "paper":
                fd_rows += fd_comparison(c)
        print("\n| case | forward dynamics | fd ops | gn block ops | graph (s) | gcc (s) | "
              "gn step compiled (ms) | on the VM (ms) |")
        print("|---|---|---|---|---|---|---|---|")
        for r in fd_rows:
            print(f"| {r['case']} | {r['forward']} | {r['fd_ops']} | {r['gn_block_ops']} | "
                  f"{r['graph_s']:.2f} | {r['gcc_s']:.1f} | {r['eval_ms']:.2f} | "
                  f"{r['vm_eval_ms']:.1f} |")
    flag_rows = flags_comparison(args.repeats) if args.flags else []
    if flag_rows:
        print(f"\n| solver | gcc flags | first solve incl. build (s) | solve median / min (ms, "
              f"{args.repeats} interleaved) | iterations | cost | bit for bit the VM's |")
        print("|---|---|---|---|---|---|---|")
        for r in flag_rows:
            print(f"| {r['solver']} | {r['flags']} | {r['first_solve_s']:.1f} | "
                  f"{r['solve_ms_median']:.1f} / {r['solve_ms_min']:.1f} | {r['iterations']} | "
                  f"{r['cost']!r} | {'yes' if r['bitwise_vm'] else 'no'} |")
    print(f"machine after: {machine()}")
    if args.json:
        from qm_pin.infra.atomic import write_text

        write_text(args.json, json.dumps({"machine": machine(), "cold_start": rows,
                                          "forward_dynamics": fd_rows, "flags": flag_rows},
                                         indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
