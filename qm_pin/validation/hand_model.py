"""Cross-validation of the paper's hand-derived model against Pinocchio, and its errata.

:func:`cross_validate` draws ``samples`` random states (seeded): uniform attitude, joint
angles in [-pi, pi], velocities, accelerations and generalised forces in [-2, 2], and
compares the ``exact`` variant of :mod:`qm_pin.model.newton_euler` with Pinocchio's RNEA, CRBA,
non-linear effects and ABA, and the arm's wrench on the quadrotor (eq. 38) with the same
wrench assembled from Pinocchio's joint forces.  It also checks total mass, centre of mass
and hover thrust.  :func:`errata` measures, for each printed equation the tool checks, the
error the equation makes as printed.

Pass criterion of a check, state by state: ``|error|_inf <= tolerance * max(1, |reference|_inf)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..infra import checks as C
from ..model import kinematics as K
from ..model import newton_euler as NE
from ..model.actuation import ROTOR_POSITIONS_D, YAW_SIGNS, mixer_matrix
from .comparison import TOLERANCE, Check, Erratum, columns, compare
from ..model.dynamics import exact_functions, paper_functions
from ..model.params import TABLE_II, Params
from ..model.robot import load_robot, random_state


def _sym(Mq: np.ndarray) -> np.ndarray:
    return np.triu(Mq) + np.triu(Mq, 1).T


#: Ceilings of the cross-validation (docs/reliability.md): random states per run, the seed
#: range of numpy's generator, and the bytes one state costs (its arrays and Pinocchio's
#: and CasADi's results, with headroom) for the memory ceiling.
MAX_SAMPLES = 1_000_000
MAX_SEED = 2 ** 32 - 1
BYTES_PER_SAMPLE = 8192


def check_sampling(samples: Any, seed: Any, params: Any) -> tuple[int, int]:
    """(samples, seed) checked at the boundary of the validation entry points."""
    samples = C.integer("samples", samples, 1, MAX_SAMPLES)
    seed = C.integer("seed", seed, 0, MAX_SEED)
    C.instance("params", params, Params, "a qm_pin.model.params.Params")
    C.check_memory(f"validating at {samples} random states", samples * BYTES_PER_SAMPLE)
    return samples, seed


@dataclass
class States:
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray


def draw_states(samples: int, seed: int, params: Params = TABLE_II) -> States:
    """``samples`` random (q, v, a, tau), seeded (see module docstring)."""
    robot = load_robot(params)
    rng = np.random.default_rng(seed)
    rows = [random_state(robot, rng) for _ in range(samples)]
    tau = rng.uniform(-2, 2, (samples, 8))
    return States(*(np.array([r[i] for r in rows]) for i in range(3)), tau)


def _pinocchio_reference(params: Params, s: States) -> dict[str, np.ndarray]:
    """RNEA, CRBA, NLE, ABA and the arm's wrench on the quadrotor, from Pinocchio."""
    robot = load_robot(params)
    model, data = robot.model, robot.data()
    I_quad = _quadrotor_inertia(params)
    out: dict[str, list] = {k: [] for k in ("rnea", "crba", "nle", "aba", "wrench", "com")}
    # Viscous joint friction (b1, b2), which the hand model includes in its generalised force:
    # Pinocchio reads it from the URDF's <dynamics damping> into model.damping, and its
    # algorithms leave it out, so it is added here (zero for Table II).
    damping = np.asarray(model.damping, dtype=float)
    for q, v, a, tau in zip(s.q, s.v, s.a, s.tau):
        friction = damping * v
        tau_id = pin.rnea(model, data, q, v, a) + friction
        out["rnea"].append(tau_id.copy())
        # The arm's wrench on the quadrotor body alone: the quadrotor's own Newton-Euler
        # wrench (Pinocchio spatial algebra on the accelerations rnea computed, gravity
        # included in a_gf) minus the wrench the rotors must supply (rnea's base part).
        f_quad = I_quad * data.a_gf[1] + data.v[1].cross(I_quad * data.v[1])
        out["wrench"].append(f_quad.vector - tau_id[:6])
        out["crba"].append(_sym(pin.crba(model, data, q)))
        out["nle"].append(pin.nle(model, data, q, v) + friction)
        out["aba"].append(pin.aba(model, data, q, v, tau - friction).copy())
        out["com"].append(pin.centerOfMass(model, data, q).copy())
    return {k: np.array(vals) for k, vals in out.items()}


def _quadrotor_inertia(params: Params) -> pin.Inertia:
    """Spatial inertia of the quadrotor body alone (Pinocchio merges rod 0 into the base)."""
    return pin.Inertia(params.m, np.zeros(3), np.diag(params.body_inertia))


def cross_validate(samples: int = 1000, seed: int = 0,
                   params: Params = TABLE_II) -> list[Check]:
    """Compare the exact hand-derived model with Pinocchio at ``samples`` random states."""
    samples, seed = check_sampling(samples, seed, params)
    s = draw_states(samples, seed, params)
    ref = _pinocchio_reference(params, s)
    F = exact_functions(params)
    n = samples
    checks = [
        compare("rnea: inverse dynamics", columns(F["id"], s.q, s.v, s.a), ref["rnea"], "N, N m"),
        compare("crba: mass matrix",
                columns(F["M"], s.q).reshape(n, 8, 8).transpose(0, 2, 1), ref["crba"],
                "kg, kg m, kg m^2"),
        compare("nle: bias forces (Coriolis, centrifugal, gravity)",
                columns(F["b"], s.q, s.v), ref["nle"], "N, N m"),
        compare("aba: forward dynamics", columns(F["fd"], s.q, s.v, s.tau), ref["aba"],
                "m/s^2, rad/s^2"),
        compare("eq. 38: arm wrench on quadrotor", columns(F["wrench"], s.q, s.v, s.a),
                ref["wrench"], "N, N m"),
    ]
    k = min(n, 50)
    numpy_id = np.array([NE.inverse_dynamics_exact(params, *x) for x in zip(s.q[:k], s.v[:k],
                                                                            s.a[:k])])
    checks.append(compare(f"rnea, numpy evaluation ({k} states)", numpy_id, ref["rnea"][:k],
                          "N, N m"))
    checks += _static_checks(params, s, ref["com"])
    return checks


def _static_checks(params: Params, s: States, com_ref: np.ndarray) -> list[Check]:
    robot = load_robot(params)
    model, data = robot.model, robot.data()
    checks = [compare("total mass", np.array([params.total_mass]),
                      np.array([pin.computeTotalMass(model)]), "kg")]
    com = []
    for q in s.q:
        p_I, R_IB, th = NE.split_q(q)
        com.append(p_I + R_IB @ K.com_B(params, th[0], th[1]))
    checks.append(compare("centre of mass", np.array(com), com_ref, "m"))
    q0 = pin.neutral(model)
    z = np.zeros(8)
    hover = NE.inverse_dynamics_exact(params, q0, z, z)
    checks.append(compare("hover wrench (level, arm home)", hover[None],
                          pin.rnea(model, data, q0, z, z)[None],
                          "N, N m"))
    checks.append(compare("hover thrust = total weight", np.array([hover[2]]),
                          np.array([params.total_mass * params.g]), "N"))
    return checks


# ------------------------------------------------------------------------------ errata
def errata(samples: int = 200, seed: int = 0, params: Params = TABLE_II) -> list[Erratum]:
    """Each equation the tool checks: holds as printed?  Its error as printed, corrected."""
    rng = np.random.default_rng(seed + 1)
    s = draw_states(samples, seed, params)
    ref = _pinocchio_reference(params, s)["rnea"]
    out = [_erratum_eq1(rng), _erratum_eq2(rng), _erratum_dh(params, rng)]
    for flag, (eq, correction) in _RNEA_MISPRINTS.items():
        err = np.max(np.abs(_id_with(params, NE.Misprints(**{flag: True}), s) - ref))
        out.append(Erratum(eq, bool(err <= TOLERANCE), float(err), correction, "N, N m"))
    out.append(_erratum_small_angle(params, seed))
    out.append(_erratum_constraints(params, seed))
    out.append(_erratum_mixer(params, rng))
    out += controller_errata()
    return out


def controller_errata() -> list:
    """Errata of the controller equations (eqs. 56-71) that :mod:`qm_pin.sim.controller`
    implements corrected: stated, not measured (``error_as_printed`` is None)."""
    return [
        Erratum("eqs. 62, 64", False, None,
                "the gyroscopic-coupling terms print 'theta_dot psi' and 'phi_dot psi'; the "
                "model (eqs. 45-46) has theta_dot psi_dot and phi_dot psi_dot",
                "not evaluable as printed (psi is an angle, not a rate)"),
        Erratum("eq. 59", True, None,
                "m is the quadrotor's own mass (Table II's m): the arm enters through F_mq, "
                "evaluated at the commanded accelerations", ""),
        Erratum("eqs. 62, 64, 66", False, None,
                "exact only for small angles (Euler rates taken as body rates, eqs. 45-47); "
                "the exact law uses w_B = J(eta) eta_dot and w_dot = J U_eta + J_dot eta_dot",
                ""),
        Erratum("eqs. 68-71", False, None,
                "N_1, N_2 depend on the joint and base accelerations (eqs. 40-41), an "
                "algebraic loop with T_m1, T_m2 and F_mq, M_mq; solved here by evaluating "
                "them at the commanded accelerations (exact controller: the two unactuated "
                "rows of M a + b = tau give X_dd, Y_dd)", ""),
    ]


_RNEA_MISPRINTS: dict[str, tuple[str, str]] = {
    "eq7_missing_dot": ("eq. 7", "w_dot_0^0 = R_B^0 v_2_dot (the printed v_2 lacks its dot)"),
    "eq12_missing_dot": ("eq. 12", "w_dot_i = R (w_dot_{i-1} + z th_ddot_i + w_{i-1} x th_dot_i z)"
                         " (printed z th_dot_i)"),
    "eq19_gravity_term": ("eq. 19", "drop the term -m_i g^i: a force cannot enter a moment "
                          "balance (gravity acts through f_{i,i-1} of eq. 18)"),
    "eq20_no_rotation": ("eq. 20", "f_{i,i-1}^{i-1} = R_i^{i-1} f_{i,i-1}^i (printed "
                         "R_{i-1}^{i-1}, the identity)"),
    "eq23_sign": ("eq. 23", "r_1^1 = (0, +L1, 0): eq. 4 places O_1 at -L1 z_0 = +L1 y_1"),
    "eq28_gravity_frame": ("eq. 28", "g^I = (0, 0, -g) is the inertial gravity; g^1 = R_I^1 g^I "
                           "(eq. 30)"),
    "eq33_link1_axis": ("eq. 33", "link 1's rod lies along y_1: I_1 = m1 L1^2/12 diag(1, 0, 1) "
                        "(diag(0, 1, 1) holds for link 2 only)"),
    "eq38_sign": ("eq. 38", "[F; M]_mq = -[R_0^B 0; skew(P) R_0^B R_0^B][f_10; n_10]: the arm "
                  "pushes on the quadrotor with the reaction of f_{1,0}"),
    "link0_omitted": ("eqs. 38, 42-47 (link 0)", "add link 0 (m0 = 10 g of Table II, CoM at "
                      "(0, 0, -L0/2)) to the arm's wrench on the quadrotor"),
}


def _id_with(params: Params, mp: NE.Misprints, s: States) -> np.ndarray:
    q, v, a = (ca.SX.sym(n, k) for n, k in (("q", 9), ("v", 8), ("a", 8)))
    f = ca.Function("id_mp", [q, v, a], [NE.inverse_dynamics_exact(params, q, v, a, mp)])
    return columns(f, s.q, s.v, s.a)


def _random_euler(rng: np.random.Generator, n: int, max_tilt: float = math.pi / 2) -> np.ndarray:
    tilt = rng.uniform(-max_tilt, max_tilt, (n, 2))
    return np.column_stack([tilt, rng.uniform(-math.pi, math.pi, n)])


def _erratum_eq1(rng: np.random.Generator) -> Erratum:
    err = max(np.max(np.abs(K.R_BI_as_printed(*e) - K.R_BI_from_euler(*e)))
              for e in _random_euler(rng, 200))
    return Erratum("eq. 1", False, float(err),
                   "entry (3,1) is S(psi)S(phi) + C(psi)S(theta)C(phi) (the '+' is missing); "
                   "R_I^B is the transpose of R_B^I = Rz(psi) Ry(theta) Rx(phi)")


def _erratum_eq2(rng: np.random.Generator) -> Erratum:
    err = max(np.max(np.abs(K.euler_rate_jacobian_as_printed(e[0], e[1])
                            - K.euler_rate_jacobian(e[0], e[1])))
              for e in _random_euler(rng, 200))
    return Erratum("eq. 2", False, float(err), "entry (3,2) is -S(phi), not -S(theta)")


def _erratum_dh(params: Params, rng: np.random.Generator) -> Erratum:
    err = 0.0
    for th1, th2 in rng.uniform(-math.pi, math.pi, (200, 2)):
        _, p_right = K.ee_pose_B(params, th1, th2)
        _, p_printed = K.compose(K.compose(K.A_0B(params), K.A_10(params, th1)),
                                 K.A_21(params, th2))
        err = max(err, float(np.linalg.norm(p_printed - p_right)))
    return Erratum("eqs. 3-5, Table I", False, err,
                   "the DH angle of joint 1 is th1 - pi/2 (Table I's theta column is garbled): "
                   "with th1 as printed, th1 = th2 = 0 does not give the hanging home pose",
                   "m (end-effector position)")


def _euler_state(params: Params, rng: np.random.Generator, tilt: float, rate: float = 1.0):
    """A random state of tilt |phi| = |theta| = tilt, Euler rates in [-rate, rate] rad/s,
    in the paper's terms (x, xd) and Pinocchio's (q, v)."""
    eta = np.array([tilt * rng.choice([-1, 1]), tilt * rng.choice([-1, 1]),
                    rng.uniform(-math.pi, math.pi)])
    x = np.concatenate([rng.uniform(-1, 1, 3), eta, rng.uniform(-1.5, 1.5, 2)])
    xd = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-rate, rate, 3),
                         rng.uniform(-1, 1, 2)])
    R_IB = K.R_IB_from_euler(*eta)
    J = K.euler_rate_jacobian(eta[0], eta[1])
    q = np.concatenate([x[:3], pin.Quaternion(R_IB).coeffs(), x[6:]])
    w_B = J @ xd[3:6]
    v = np.concatenate([R_IB.T @ xd[:3], w_B, xd[6:]])
    return x, xd, q, v, R_IB, J


def small_angle_error(params: Params, tilt_deg: float, samples: int = 100,
                      seed: int = 0, rate: float = 1.0) -> tuple[float, float]:
    """Error of eqs. (45-47) (the paper variant) in Euler accelerations, at a given tilt.

    Same physical state and inputs for both models: hover thrust, random body moments
    (|Ta| <= 0.05 N m) and joint torques (|T_m| <= 0.05 N m), Euler rates in
    [-rate, rate] rad/s (rate = 0: at rest, the error then comes from J(eta) != I alone).
    Returns (max abs error in rad/s^2, max of |error| / |eta_ddot|).
    """
    rng = np.random.default_rng(seed)
    F_exact, F_paper = exact_functions(params), paper_functions(params)
    worst_abs = worst_rel = 0.0
    for _ in range(samples):
        x, xd, q, v, R_IB, J = _euler_state(params, rng, math.radians(tilt_deg), rate)
        u = np.concatenate([[_nominal_thrust(params)], rng.uniform(-0.05, 0.05, 5)])
        a = np.array(F_exact["fd_u"](q, v, u)).ravel()
        Jd = K.euler_rate_jacobian_dot(x[3], x[4], xd[3], xd[4])
        eta_dd_true = np.linalg.solve(J, a[3:6] - Jd @ xd[3:6])
        eta_dd_paper = np.array(F_paper["fd_u"](x, xd, u)).ravel()[3:6]
        e = float(np.max(np.abs(eta_dd_paper - eta_dd_true)))
        worst_abs = max(worst_abs, e)
        worst_rel = max(worst_rel, e / max(float(np.linalg.norm(eta_dd_true)), 1e-12))
    return worst_abs, worst_rel


def _nominal_thrust(params: Params) -> float:
    """Thrust of the errata's samples, N: the hover thrust, or in free space (g = 0, where
    hover needs none and eqs. 56-57 have no attitude to recover) the same system's weight
    at Table II's gravity."""
    return params.total_mass * (params.g if params.g > 0.0 else TABLE_II.g)


def _erratum_small_angle(params: Params, seed: int) -> Erratum:
    detail = {}
    for tilt in (0, 10, 20, 30):
        e_abs, e_rel = small_angle_error(params, tilt, seed=seed)
        detail[f"{tilt}deg_abs"] = e_abs
        detail[f"{tilt}deg_rel"] = e_rel
        if tilt:
            detail[f"{tilt}deg_at_rest_rel"] = small_angle_error(params, tilt, samples=30,
                                                                 seed=seed, rate=0.0)[1]
    return Erratum("eqs. 45-47", False, detail["30deg_abs"],
                   "exact: I_f w_dot + w x I_f w = Ta + gyro + M_mq in body rates w = J(eta) "
                   "eta_dot (eq. 2), eta_ddot = J^-1 (w_dot - J_dot eta_dot); the printed "
                   "equations take Euler rates for body rates (small-angle assumption)",
                   "rad/s^2 (Euler accelerations at 30 deg tilt, rates <= 1 rad/s; detail: "
                   "max abs and relative error at 0-30 deg, and at rest)", detail)


def _erratum_constraints(params: Params, seed: int) -> Erratum:
    """Eqs. (56)-(57): attitude from the translational accelerations and F_mq."""
    rng = np.random.default_rng(seed + 2)
    F = exact_functions(params)
    worst_printed = worst_fixed = 0.0
    for _ in range(100):
        x, xd, q, v, R_IB, J = _euler_state(params, rng, rng.uniform(0, math.radians(40)))
        u = np.concatenate([[_nominal_thrust(params) * rng.uniform(0.8, 1.2)],
                            rng.uniform(-0.05, 0.05, 5)])
        a = np.array(F["fd_u"](q, v, u)).ravel()
        acc_I = R_IB @ (a[:3] + np.cross(v[3:6], v[:3]))
        F_mq_I = R_IB @ np.array(F["wrench"](q, v, a)).ravel()[:3]
        for divide, store in ((True, "fixed"), (False, "printed")):
            Fm = F_mq_I / params.m if divide else F_mq_I
            phi, theta = _attitude_from_constraints(acc_I, Fm, x[5], params.g)
            e = max(abs(phi - x[3]), abs(theta - x[4]))
            if store == "fixed":
                worst_fixed = max(worst_fixed, e)
            else:
                worst_printed = max(worst_printed, e)
    return Erratum("eqs. 56-57", False, worst_printed,
                   "divide the interaction force by the quadrotor mass: use (x_dd - F_mq_x^I/m) "
                   "etc. (the printed form subtracts a force from an acceleration); the "
                   f"corrected form recovers phi, theta to {worst_fixed:.1e} rad",
                   "rad (phi, theta)", {"corrected_max_error_rad": worst_fixed})


def _attitude_from_constraints(acc_I, F_over_m, psi, g) -> tuple[float, float]:
    """phi, theta from eqs. (56)-(57) with u = acc - F/m + g e_z."""
    ux, uy, uz = acc_I[0] - F_over_m[0], acc_I[1] - F_over_m[1], acc_I[2] + g - F_over_m[2]
    phi = math.asin((ux * math.sin(psi) - uy * math.cos(psi)) / math.sqrt(ux**2 + uy**2 + uz**2))
    theta = math.atan2(ux * math.cos(psi) + uy * math.sin(psi), uz)
    return phi, theta


def _erratum_mixer(params: Params, rng: np.random.Generator) -> Erratum:
    """Eq. (55): G against the wrench summed rotor by rotor (r_j x F_j, drag torques)."""
    G = mixer_matrix(params)
    err = 0.0
    for _ in range(50):
        W2 = rng.uniform(0, 400**2, 4)
        F_j = params.b * W2
        moment = sum(np.cross(params.d * np.array(r), [0, 0, f])
                     for r, f in zip(ROTOR_POSITIONS_D, F_j))
        moment[2] += sum(s * params.Kd * w for s, w in zip(YAW_SIGNS, W2))
        err = max(err, float(np.max(np.abs(G @ W2 - np.concatenate([[F_j.sum()], moment])))))
    return Erratum("eq. 55", False, None,
                   "rows 2-3 of G are printed garbled; from eqs. 48-52 G = [[b, b, b, b], "
                   "[0, -db, 0, db], [-db, 0, db, 0], [-Kd, Kd, -Kd, Kd]] (this G matches the "
                   f"rotor-by-rotor wrench to {err:.1e} N, N m); invert it, do not transpose",
                   "not evaluable as printed")


# ------------------------------------------------------------------------------ report
def run(samples: int = 1000, seed: int = 0, params: Params = TABLE_II) -> dict[str, Any]:
    """Checks and errata as the JSON-ready dictionary that ``--json`` writes."""
    samples, seed = check_sampling(samples, seed, params)
    t0 = time.perf_counter()
    checks = cross_validate(samples, seed, params)
    t1 = time.perf_counter()
    errs = errata(min(samples, 200), seed, params)
    t2 = time.perf_counter()
    return {"samples": samples, "seed": seed,
            "checks": [asdict(c) for c in checks],
            "errata": [asdict(e) for e in errs],
            "timing_s": {"checks": t1 - t0, "errata": t2 - t1},
            "passed": all(c.passed for c in checks)}


def format_checks(checks: list[dict[str, Any]]) -> list[str]:
    """Lines of the table of checks: quantity, max abs and rel error, tolerance, result."""
    w = max(len(c["name"]) for c in checks)
    lines = [f"{'quantity':<{w}}  {'max abs err':>11}  {'max rel err':>11}  {'tol':>7}  result"]
    for c in checks:
        lines.append(f"{c['name']:<{w}}  {c['max_abs_error']:11.3e}  {c['max_rel_error']:11.3e}  "
                     f"{c['tolerance']:7.0e}  {'pass' if c['passed'] else 'FAIL'}")
    return lines


def format_report(report: dict[str, Any]) -> str:
    """Readable tables of checks and errata."""
    lines = [f"Cross-validation: exact Newton-Euler model vs Pinocchio "
             f"({report['samples']} random states, seed {report['seed']})", ""]
    lines += format_checks(report["checks"])
    lines += ["", "Errata: printed equations checked against Pinocchio / the corrected model", ""]
    for e in report["errata"]:
        err = "n/a" if e["error_as_printed"] is None else f"{e['error_as_printed']:.3e}"
        held = "holds" if e["holds_as_printed"] else "WRONG"
        lines.append(f"{e['equation']:<24} {held:<5}  error as printed: {err} {e['unit']}")
        lines.append(f"{'':<24} fix: {e['correction']}")
        if e["detail"]:
            detail = ", ".join(f"{k} {v:.3g}" for k, v in e["detail"].items())
            lines.append(f"{'':<24} detail: {detail}")
    status = "PASS" if report["passed"] else "FAIL"
    lines += ["", f"{status}: exact model vs Pinocchio within tolerance "
              f"(checks {report['timing_s']['checks']:.2f} s, errata "
              f"{report['timing_s']['errata']:.2f} s)"]
    return "\n".join(lines)
