"""CasADi Functions of the hand-derived model (:mod:`qm_pin.model.newton_euler`), for later use.

Built once per parameter set and variant (memoised), from SX symbols, so they can be
differentiated, mapped over many states, embedded in an optimal control problem or compiled.

``exact`` variant (Pinocchio's coordinates, q (9), v (8), a (8), tau (8)):

* ``id(q, v, a) -> tau``               inverse dynamics (= pinocchio.rnea)
* ``M(q) -> M``                         mass matrix, 8x8 (= pinocchio.crba)
* ``b(q, v) -> b``                      bias forces incl. gravity (= pinocchio.nle)
* ``fd(q, v, tau) -> a``                forward dynamics (= pinocchio.aba)
* ``fd_u(q, v, u) -> a``                forward dynamics from u = [T, Ta1, Ta2, Ta3, T_m1, T_m2]
* ``wrench(q, v, a) -> [F_mq_B, M_mq_B]`` arm's wrench on the quadrotor (eq. 38)

``paper`` variant (the paper's coordinates x = [X Y Z phi theta psi th1 th2], xd, xdd):

* ``id(x, xd, xdd) -> [F_I, M_B, T_m]``, ``M(x) -> M``, ``b(x, xd) -> b``
* ``fd_u(x, xd, u) -> xdd`` with the rotor force ``T R_IB e_z`` and moment ``Ta``.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from . import _math as M
from . import newton_euler as NE
from .kinematics import R_IB_from_euler
from ..infra.checks import choice, instance
from .params import TABLE_II, Params

__all__ = ["exact_functions", "functions", "paper_functions"]

NQ, NV = 9, 8


def exact_functions(p: Params = TABLE_II) -> dict[str, ca.Function]:
    """CasADi Functions of the exact variant (see module docstring)."""
    return _exact_functions(instance("p", p, Params, "a qm_pin.model.params.Params"))


@lru_cache(maxsize=16)
def _exact_functions(p: Params) -> dict[str, ca.Function]:
    q, v, a, tau = (ca.SX.sym(n, k) for n, k in (("q", NQ), ("v", NV), ("a", NV), ("tau", NV)))
    u = ca.SX.sym("u", 6)
    id_expr = NE.inverse_dynamics_exact(p, q, v, a)
    Mq = ca.jacobian(id_expr, a)  # id is affine in a: exact mass matrix
    b_expr = ca.substitute(id_expr, a, ca.DM.zeros(NV))
    Mq = ca.substitute(Mq, a, ca.DM.zeros(NV))
    Mq = ca.substitute(Mq, v, ca.DM.zeros(NV))
    acc = M.spd_solve(Mq, tau - b_expr)  # Cholesky: M is SPD
    tau_u = ca.vertcat(0, 0, u[0], u[1], u[2], u[3], u[4], u[5])
    f = {
        "id": ca.Function("id_exact", [q, v, a], [id_expr], ["q", "v", "a"], ["tau"]),
        "M": ca.Function("M_exact", [q], [Mq], ["q"], ["M"]),
        "b": ca.Function("b_exact", [q, v], [b_expr], ["q", "v"], ["b"]),
        "fd": ca.Function("fd_exact", [q, v, tau], [acc], ["q", "v", "tau"], ["a"]),
        "wrench": ca.Function("wrench_exact", [q, v, a],
                              [NE.interaction_wrench_exact(p, q, v, a)], ["q", "v", "a"],
                              ["wrench"]),
    }
    f["fd_u"] = ca.Function("fd_u_exact", [q, v, u], [f["fd"](q, v, tau_u)],
                            ["q", "v", "u"], ["a"])
    return f


def paper_functions(p: Params = TABLE_II,
                    mp: NE.Misprints = NE.CORRECTED) -> dict[str, ca.Function]:
    """CasADi Functions of the paper variant (see module docstring)."""
    return _paper_functions(instance("p", p, Params, "a qm_pin.model.params.Params"),
                            instance("mp", mp, NE.Misprints, "a Misprints"))


@lru_cache(maxsize=16)
def _paper_functions(p: Params, mp: NE.Misprints) -> dict[str, ca.Function]:
    x, xd, xdd = (ca.SX.sym(n, NV) for n in ("x", "xd", "xdd"))
    u = ca.SX.sym("u", 6)
    id_expr = NE.inverse_dynamics_paper(p, x, xd, xdd, mp)
    Mx = ca.substitute(ca.jacobian(id_expr, xdd), ca.vertcat(xd, xdd), ca.DM.zeros(2 * NV))
    b_expr = ca.substitute(id_expr, xdd, ca.DM.zeros(NV))
    R_IB = R_IB_from_euler(x[3], x[4], x[5])
    F_I = ca.mtimes(R_IB, ca.vertcat(0, 0, u[0]))
    gen = ca.vertcat(F_I, u[1], u[2], u[3], u[4], u[5])
    acc = ca.solve(Mx, gen - b_expr)  # symbolic QR: the paper's M(x) need not be symmetric
    return {
        "id": ca.Function("id_paper", [x, xd, xdd], [id_expr], ["x", "xd", "xdd"], ["tau"]),
        "M": ca.Function("M_paper", [x], [Mx], ["x"], ["M"]),
        "b": ca.Function("b_paper", [x, xd], [b_expr], ["x", "xd"], ["b"]),
        "fd_u": ca.Function("fd_u_paper", [x, xd, u], [acc], ["x", "xd", "u"], ["xdd"]),
        "wrench": ca.Function("wrench_paper", [x, xd, xdd],
                              [NE.interaction_wrench_paper(p, x, xd, xdd)],
                              ["x", "xd", "xdd"], ["wrench"]),
    }


exact_functions.cache_clear = _exact_functions.cache_clear  # type: ignore[attr-defined]
paper_functions.cache_clear = _paper_functions.cache_clear  # type: ignore[attr-defined]


def functions(variant: str = "exact", p: Params = TABLE_II) -> dict[str, ca.Function]:
    """The Functions of ``variant`` ('exact' or 'paper')."""
    choice("variant", variant, ("exact", "paper"))
    return exact_functions(p) if variant == "exact" else paper_functions(p)
