"""Third engine of ``qm-pin validate``: the generated Pinocchio-CasADi Functions.

At ``samples`` seeded random states of each vehicle (the paper's generated URDF and
example-robot-data's Borinot flying arm, both on a free-flyer root): base position uniform in
[-1, 1] m, uniform attitude, joint angles uniform within their limits (at most [-pi, pi]), v,
a, tau uniform in [-2, 2], the Functions are compared with

* the pin Python bindings: aba, rnea, crba, nle, integrate, difference, the end-effector
  frame's placement (p_W, R_WF) and Jacobian (LOCAL_WORLD_ALIGNED);
* the hand-derived model (paper's vehicle only): ``qm_pin.model.dynamics.exact_functions``
  fd, id, M, b;
* the derivatives of aba (CasADi AD of the generated graph: d a / d dq at dq = 0 of
  ``aba(q (+) dq, v, tau)``, d a / d v, d a / d tau) with ``pin.computeABADerivatives``.

Pass criterion per state as in :mod:`qm_pin.validation.hand_model`: ``|err|_inf <= 1e-10 max(1,
|ref|_inf)``. The derivatives of aba involve M(q)^-1, so both sides carry a rounding error of about
``eps cond(M)``; near the paper's singular arm posture (th2 = +-pi/2, where the rods' tiny
axial inertia makes cond(M) reach 1e8 and more) that exceeds 1e-10.  The derivative checks
therefore take the states with ``cond(M) <= 1e5`` at 1e-10, and report the others apart as
``|err|_inf / (cond(M) max(1, |ref|_inf))`` against 1e-14 (about 50 eps).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..model.params import TABLE_II, Params
from .comparison import Check, columns, compare
from .hand_model import check_sampling, format_checks
from ..model.pincasadi import PinFunctions, paper_vehicle_functions, pinocchio_functions

TOLERANCE = 1e-10
#: Condition number of M(q) above which a state counts as near-singular (see docstring).
COND_MAX = 1e5
#: Tolerance of ``|err| / (cond(M) max(1, |ref|))`` at the near-singular states.
COND_TOLERANCE = 1e-14
_DERIVATIVES = ("da_dq", "da_dv", "da_dtau")


def draw_states(model: pin.Model, samples: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random (q, q1, v, a, tau) of a free-flyer model (see module docstring)."""
    lo, hi = np.maximum(model.lowerPositionLimit, -np.pi), np.minimum(model.upperPositionLimit,
                                                                      np.pi)
    lo[:3], hi[:3] = -1.0, 1.0

    def config() -> np.ndarray:
        q = rng.uniform(lo, hi)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        return q

    nv = model.nv
    return {"q": np.array([config() for _ in range(samples)]),
            "q1": np.array([config() for _ in range(samples)]),
            "v": rng.uniform(-2, 2, (samples, nv)), "a": rng.uniform(-2, 2, (samples, nv)),
            "tau": rng.uniform(-2, 2, (samples, nv))}


def _pin_reference(model: pin.Model, s: dict[str, np.ndarray], frame: str) -> dict:
    data, fid = model.createData(), model.getFrameId(frame)
    keys = ("aba", "rnea", "crba", "nle", "integrate", "difference", "p", "R", "J",
            "da_dq", "da_dv", "da_dtau", "cond")
    out: dict[str, list] = {k: [] for k in keys}
    for q, q1, v, a, tau in zip(s["q"], s["q1"], s["v"], s["a"], s["tau"]):
        out["aba"].append(pin.aba(model, data, q, v, tau).copy())
        out["rnea"].append(pin.rnea(model, data, q, v, a).copy())
        M = pin.crba(model, data, q)
        out["crba"].append(np.triu(M) + np.triu(M, 1).T)
        out["cond"].append(np.linalg.cond(out["crba"][-1]))
        out["nle"].append(pin.nle(model, data, q, v).copy())
        out["integrate"].append(pin.integrate(model, q, v))
        out["difference"].append(pin.difference(model, q, q1))
        pin.framesForwardKinematics(model, data, q)
        out["p"].append(data.oMf[fid].translation.copy())
        out["R"].append(data.oMf[fid].rotation.copy())
        out["J"].append(pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED))
        dq, dv, dtau = pin.computeABADerivatives(model, data, q, v, tau)
        out["da_dq"].append(dq.copy())
        out["da_dv"].append(dv.copy())
        out["da_dtau"].append(dtau.copy())
    return {k: np.array(val) for k, val in out.items()}


def aba_derivatives(f: PinFunctions) -> ca.Function:
    """(q, v, tau) -> (d a/d dq, d a/d v, d a/d tau), CasADi AD of the generated aba."""
    q, v, tau = ca.SX.sym("q", f.nq), ca.SX.sym("v", f.nv), ca.SX.sym("tau", f.nv)
    dq = ca.SX.sym("dq", f.nv)
    acc = f.aba(f.integrate(q, dq), v, tau)
    jacs = [ca.substitute(ca.jacobian(acc, x), dq, ca.DM.zeros(f.nv)) for x in (dq, v, tau)]
    return ca.Function("aba_derivatives", [q, v, tau], jacs)


def _matrices(fun: ca.Function, n: int, rows: int, cols: int, *args: np.ndarray,
              out: int = 0) -> np.ndarray:
    """Output ``out`` of ``fun`` at n states as an (n, rows, cols) array (CasADi column-major)."""
    res = fun.map(n)(*[a.T for a in args])
    res = res[out] if isinstance(res, (list, tuple)) else res
    return np.array(res).T.reshape(n, cols, rows).transpose(0, 2, 1)


def pinocchio_checks(f: PinFunctions, frame: str, s: dict[str, np.ndarray],
                     label: str) -> list[Check]:
    """Generated Functions vs the pin Python bindings and computeABADerivatives."""
    ref, n, nv = _pin_reference(f.model, s, frame), len(s["q"]), f.nv
    q, v = s["q"], s["v"]
    fr, der = f.frames[frame], aba_derivatives(f)
    got = {
        "aba": columns(f.aba, q, v, s["tau"]), "rnea": columns(f.rnea, q, v, s["a"]),
        "crba": _matrices(f.crba, n, nv, nv, q), "nle": columns(f.nle, q, v),
        "integrate": columns(f.integrate, q, v), "difference": columns(f.difference, q,
                                                                         s["q1"]),
        "p": _matrices(fr, n, 3, 1, q, out=0)[:, :, 0], "R": _matrices(fr, n, 3, 3, q, out=1),
        "J": _matrices(fr, n, 6, nv, q, out=2),
        **{k: _matrices(der, n, nv, nv, q, v, s["tau"], out=i)
           for i, k in enumerate(("da_dq", "da_dv", "da_dtau"))},
    }
    names = {"aba": ("aba", "m/s^2, rad/s^2"), "rnea": ("rnea", "N, N m"),
             "crba": ("crba", "kg, kg m, kg m^2"), "nle": ("nle", "N, N m"),
             "integrate": ("integrate", ""), "difference": ("difference", ""),
             "p": (f"frame {frame}: position", "m"), "R": (f"frame {frame}: rotation", ""),
             "J": (f"frame {frame}: Jacobian", "m/rad, 1"),
             "da_dq": ("d aba/d q", "1/s^2"), "da_dv": ("d aba/d v", "1/s"),
             "da_dtau": ("d aba/d tau", "1/kg, ...")}
    ok = ref["cond"] <= COND_MAX
    checks = [compare(f"{label}: {names[k][0]} vs pin", got[k], ref[k], names[k][1], TOLERANCE)
              for k in names if k not in _DERIVATIVES]
    for k in _DERIVATIVES:
        checks.append(compare(f"{label}: {names[k][0]} vs pin (cond(M) <= {COND_MAX:.0e})",
                              got[k][ok], ref[k][ok], names[k][1], TOLERANCE))
        if not ok.all():
            checks.append(_conditioned_check(f"{label}: {names[k][0]} vs pin, err/cond(M) "
                                             f"({np.sum(~ok)} states cond(M) > {COND_MAX:.0e})",
                                             got[k][~ok], ref[k][~ok], ref["cond"][~ok]))
    return checks


def _conditioned_check(name: str, got: np.ndarray, ref: np.ndarray, cond: np.ndarray) -> Check:
    """Errors relative to ``cond(M) max(1, |ref|)`` (rounding of an M^-1 product)."""
    n = len(ref)
    err = np.abs(got - ref).reshape(n, -1).max(axis=1)
    scale = np.maximum(1.0, np.abs(ref).reshape(n, -1).max(axis=1))
    rel = err / (cond * scale)
    ok = bool(np.all(np.isfinite(rel)) and np.all(rel <= COND_TOLERANCE))
    return Check(name, float(err.max()), float(rel.max()), COND_TOLERANCE, ok, "")


def hand_model_checks(f: PinFunctions, s: dict[str, np.ndarray], p: Params) -> list[Check]:
    """Generated Functions vs the hand-derived model of the paper's vehicle."""
    from ..model.dynamics import exact_functions

    F, n, q, v = exact_functions(p), len(s["q"]), s["q"], s["v"]
    pairs = [("aba vs hand fd", f.aba, F["fd"], (q, v, s["tau"]), "m/s^2, rad/s^2"),
             ("rnea vs hand id", f.rnea, F["id"], (q, v, s["a"]), "N, N m"),
             ("nle vs hand b", f.nle, F["b"], (q, v), "N, N m")]
    out = [compare(f"paper: {name}", columns(g, *args), columns(h, *args), unit, TOLERANCE)
           for name, g, h, args, unit in pairs]
    out.append(compare("paper: crba vs hand M", _matrices(f.crba, n, 8, 8, q),
                       _matrices(F["M"], n, 8, 8, q), "kg, kg m, kg m^2", TOLERANCE))
    return out


def run(samples: int = 200, seed: int = 0, params: Params = TABLE_II) -> dict[str, Any]:
    """Checks of both vehicles as a JSON-ready dictionary (same layout as
    qm_pin.validation.hand_model)."""
    from ..model.pincasadi.vehicles import BORINOT_EE, borinot_urdf

    samples, seed = check_sampling(samples, seed, params)
    t0 = time.perf_counter()
    paper = paper_vehicle_functions(params, ("ee",))
    borinot = pinocchio_functions(borinot_urdf(), "free-flyer", (BORINOT_EE,))
    t1 = time.perf_counter()
    rng = np.random.default_rng(seed)
    s_paper, s_bor = draw_states(paper.model, samples, rng), draw_states(borinot.model,
                                                                         samples, rng)
    checks = (pinocchio_checks(paper, "ee", s_paper, "paper")
              + hand_model_checks(paper, s_paper, params)
              + pinocchio_checks(borinot, BORINOT_EE, s_bor, "Borinot"))
    t2 = time.perf_counter()
    return {"engine": "pinocchio-casadi", "samples": samples, "seed": seed,
            "checks": [asdict(c) for c in checks],
            "timing_s": {"functions": t1 - t0, "checks": t2 - t1},
            "passed": all(c.passed for c in checks)}


def format_report(report: dict[str, Any]) -> str:
    """Readable table of the checks."""
    lines = [f"Cross-validation: Pinocchio-CasADi Functions vs pin and the hand-derived model "
             f"({report['samples']} random states per vehicle, seed {report['seed']})", ""]
    lines += format_checks(report["checks"])
    status = "PASS" if report["passed"] else "FAIL"
    t = report["timing_s"]
    lines += ["", f"{status}: Pinocchio-CasADi Functions within tolerance (loading/generating "
              f"{t['functions']:.2f} s, checks {t['checks']:.2f} s)"]
    return "\n".join(lines)
