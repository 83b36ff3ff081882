"""Records of the validation reports (:class:`Check`, :class:`Erratum`) and how a check compares.

Shared by the engines of ``qm-pin validate``: :mod:`qm_pin.validation.hand_model` (hand model
vs Pinocchio, and the errata), :mod:`qm_pin.validation.mujoco_engine` (vs MuJoCo) and
:mod:`qm_pin.validation.pincasadi_engine` (generated Functions vs Pinocchio).  It depends on
numpy and CasADi only, so each of them can import it without importing the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

#: Default pass tolerance of a check (see :func:`compare`).
TOLERANCE = 1e-9


@dataclass
class Check:
    name: str
    max_abs_error: float
    max_rel_error: float
    tolerance: float
    passed: bool
    unit: str = ""


@dataclass
class Erratum:
    equation: str
    holds_as_printed: bool
    error_as_printed: float | None
    correction: str
    unit: str = ""
    detail: dict[str, float] = field(default_factory=dict)


def compare(name: str, got: np.ndarray, ref: np.ndarray, unit: str = "",
                      tol: float = TOLERANCE) -> Check:
    """Compare per state (first axis): error and reference in the max norm of each state.

    ``max_rel_error`` is the largest ``|got - ref|_inf / |ref|_inf`` over the states; a state
    passes when ``|got - ref|_inf <= tol * max(1, |ref|_inf)`` (absolute for small values,
    relative for large ones, such as the huge accelerations near th2 = +-pi/2).
    """
    got = np.asarray(got, float).reshape(len(ref), -1)
    ref = np.asarray(ref, float).reshape(len(ref), -1)
    err = np.max(np.abs(got - ref), axis=1)
    scale = np.max(np.abs(ref), axis=1)
    rel = err / np.maximum(scale, 1e-300)
    ok = bool(np.all(np.isfinite(err)) and np.all(err <= tol * np.maximum(1.0, scale)))
    return Check(name, float(np.max(err)), float(np.max(rel)), tol, ok, unit)


def columns(fun: ca.Function, *args: np.ndarray) -> np.ndarray:
    """Evaluate ``fun`` on N states at once (args are N x k arrays); returns N x out."""
    n = args[0].shape[0]
    out = fun.map(n)(*[a.T for a in args])
    return np.array(out).T
