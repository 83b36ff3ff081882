"""One closed-loop MPC episode on the Pinocchio plant: :func:`run_mpc` (what ``qm-pin mpc`` runs).

Any vehicle of :mod:`ocp.vehicles` (the paper's, Borinot, a URDF and thruster file): every
size (nq, nv, thrusters, joints, the tracking channels) is the problem's vehicle's, and the
plant is built from the same model (:func:`ocp.mpc.plant.make_plant`).

Every control period: measure the plant's state (plus seeded noise), update the disturbance
estimate (:mod:`ocp.mpc.estimator`), shift the plan, one or two Gauss-Newton Riccati
iterations (:class:`ocp.mpc.solver.RecedingHorizon`), apply u_0 to the plant as rotor speeds
held over the period (:mod:`ocp.mpc.plant`).  The wall time of each controller step (all of
it: estimate, shift, reference window, iterations) is recorded; a step slower than the period
is a deadline miss.  A failed step is logged and the previous plan's control is applied.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from qm_pin.infra import checks as C
from qm_pin.infra.errors import InfeasibleReferenceError, InputError
from qm_pin.model.lie import euler_zyx_deg
from qm_pin.infra.status import run_status

from ..problem import Problem
from . import model as Mo
from .estimator import DisturbanceEstimator
from .plant import Noise, PlantError, check_plant, make_plant
from .reference import QuinticReference, RegulationReference, TrajectoryReference
from .solver import RecedingHorizon

#: Finest plant step and coarsest control period (s).
MIN_PLANT_DT, MAX_PERIOD = 1e-4, 0.1
#: Instants (fractions of the episode) whose predicted end-effector horizons are saved.
SNAPSHOTS = (0.0, 0.25, 0.5, 0.75)
CONTROL_BOXES = ("actuator", "problem")
#: A plant state beyond this (m, m/s, rad/s) counts as diverged.
BLOWUP = 1e3
#: An end effector this far (m) from its reference counts as lost (checked every 10 steps).
LOST = 1.0


@dataclass(frozen=True)
class MpcWeights:
    """Tracking weights (per knot; the terminal ones on x_N).  State error e = (p_I, R, th,
    v_B, w_B, th_dot) of :func:`ocp.mpc.model.state_error`."""

    position: float = 1e2
    attitude: float = 10.0
    joints: float = 10.0
    linear_velocity: float = 1.0
    angular_velocity: float = 0.1
    joint_velocity: float = 0.1
    thrust: float = 1.0
    torque: float = 10.0
    ee: float = 1e5                #: along a motion, 1/m^2 per knot
    terminal_scale: float = 10.0   #: terminal state weights = this x the running ones
    ee_terminal: float = 1e6       #: along a motion, at x_N
    ee_hold: float = 1e4           #: holding a point (after a motion, regulation)

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            C.number(f, getattr(self, f), 0.0, 1e9)

    @staticmethod
    def for_vehicle(vehicle) -> "MpcWeights":
        """The default weights of ``vehicle``: the paper's vehicle the class defaults; a URDF
        vehicle a 10x stiffer end effector (1e6 along the motion, 1e7 at x_N) and a 10x
        lighter thrust weight (0.1 per N^2: Borinot's rotors carry 4-6 N each and the tilted
        hexarotor's about 3 N against the paper's 1.3-1.7 N at hover, so the paper's weight
        holds their thrusts to the reference several times harder).  Tuned on those two
        vehicles' via-point reaches of benchmarks/bench_mpc.py (docs/mpc.md)."""
        if vehicle.params is not None:
            return MpcWeights()
        return MpcWeights(ee=1e6, ee_terminal=1e7, thrust=0.1)

    def state_vector(self, n_joints: int) -> np.ndarray:
        return np.r_[[self.position] * 3, [self.attitude] * 3, [self.joints] * n_joints,
                     [self.linear_velocity] * 3, [self.angular_velocity] * 3,
                     [self.joint_velocity] * n_joints]


@dataclass(frozen=True)
class MpcConfig:
    """Options of an episode (times in s).

    period: control period; horizon, knots: the prediction horizon and its knots; step,
    substeps: the prediction model's integrator per knot ('euler' or 'rk4');
    fine_knots: with step 'rk4', the first knots on RK4 and the rest on semi-implicit Euler
    (None: all RK4); iterations: Gauss-Newton iterations per control step;
    duration: simulated time (None: the reference's final time + ``hold``); plant_dt: the
    plant's RK4 step; estimator_gain: fraction of the prediction error fed to the
    disturbance estimate per period (0: off);
    barrier_mu, barrier_delta: the relaxed log barrier; floor_margin: the MPC keeps the end
    effector (and the body) this far above their floors; control_box: 'actuator' (the
    thrusters' and joints' own limits, what the plant saturates at) or 'problem' (the
    reference problem's bounds, e.g. the demining problem's 1.0-1.8 N planning box).
    """

    period: float = 0.01
    horizon: float = 0.5
    knots: int = 25
    step: str = "rk4"
    substeps: int = 1
    fine_knots: int | None = 6
    iterations: int = 1
    duration: float | None = None
    hold: float = 1.0
    plant_dt: float = 1e-3
    estimator_gain: float = 0.3
    barrier_mu: float = 1e-3
    barrier_delta: float = 0.005
    floor_margin: float = 0.003
    control_box: str = "actuator"
    #: None: :meth:`MpcWeights.for_vehicle` of the problem's vehicle
    weights: MpcWeights | None = None
    compile_c: bool = True

    def __post_init__(self) -> None:
        C.number("plant_dt", self.plant_dt, MIN_PLANT_DT, 0.01, unit="s")
        if not (isinstance(self.period, (int, float)) and self.period >= self.plant_dt - 1e-12):
            raise InputError(f"period must be at least the plant step {self.plant_dt:g} s, "
                             f"got {self.period}")
        C.number("period", self.period, self.plant_dt, MAX_PERIOD, unit="s")
        n_sub = self.period / self.plant_dt
        if abs(n_sub - round(n_sub)) > 1e-6:
            raise InputError(f"period must be a whole number of plant steps of "
                             f"{self.plant_dt:g} s, got {self.period:g} s")
        C.integer("knots", self.knots, 2, 400)
        C.number("horizon", self.horizon, 0.0, 10.0, lo_open=True, unit="s")
        if self.horizon / self.knots < self.period - 1e-12:
            raise InputError(f"the knot step horizon/knots = {self.horizon / self.knots:g} s "
                             f"must be at least the period {self.period:g} s")
        C.choice("step", self.step, ("euler", "rk4"))
        C.integer("iterations", self.iterations, 1, 20)
        C.integer("substeps", self.substeps, 1, 10)
        if self.fine_knots is not None:
            C.integer("fine_knots", self.fine_knots, 1, self.knots)
        if self.duration is not None:
            C.number("duration", self.duration, 0.0, 600.0, lo_open=True, unit="s")
        C.number("hold", self.hold, 0.0, 600.0, unit="s")
        C.number("estimator_gain", self.estimator_gain, 0.0, 1.0)
        C.number("barrier_mu", self.barrier_mu, 0.0, 1e3, lo_open=True)
        C.number("barrier_delta", self.barrier_delta, 0.0, 1.0, lo_open=True)
        C.number("floor_margin", self.floor_margin, 0.0, 1.0, unit="m")
        if self.weights is not None:
            C.instance("weights", self.weights, MpcWeights)
        C.choice("control_box", self.control_box, CONTROL_BOXES)

    @property
    def knot_dt(self) -> float:
        return self.horizon / self.knots

    @property
    def n_sub(self) -> int:
        return int(round(self.period / self.plant_dt))

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("compile_c")
        return d


@dataclass
class MpcResult:
    """One episode: ``arrays`` (results.npz), ``summary`` (summary.json), ``log`` (one line
    per failed controller step)."""

    arrays: dict
    summary: dict
    log: list[str]


def _kinds(pb: Problem) -> tuple[str, ...]:
    return tuple(k for k in Mo.PATH_KINDS if getattr(pb.bounds, k) is not None)


def control_box(cfg: MpcConfig, pb: Problem) -> tuple[np.ndarray, np.ndarray]:
    """(u_min, u_max) of the MPC (see MpcConfig.control_box)."""
    return pb.actuation.bounds() if cfg.control_box == "actuator" else pb.control_bounds()


def _global(cfg: MpcConfig, pb: Problem, kinds) -> np.ndarray:
    veh, act = pb.vehicle, pb.actuation
    GL = Mo.global_layout(veh, act, kinds)
    w = cfg.weights
    lb, ub = control_box(cfg, pb)
    b = pb.bounds
    beta = {"tilt_max": None if b.tilt_max is None else math.cos(b.tilt_max),
            "body_floor": None if b.body_floor is None else b.body_floor + cfg.floor_margin,
            "ee_floor": None if b.ee_floor is None else b.ee_floor + cfg.floor_margin}
    wx = w.state_vector(veh.n_joints)
    wu = np.r_[[w.thrust] * act.n_thrusters, [w.torque] * act.n_joints]
    return GL.pack(dt=cfg.knot_dt, d=np.zeros(Mo.disturbance_size(veh)), w_x=wx, w_u=wu,
                   w_ee=w.ee, w_x_N=wx * w.terminal_scale, w_ee_N=w.ee_terminal,
                   u_min=lb, u_max=ub, beta=np.array([beta[k] for k in kinds]),
                   mu=cfg.barrier_mu, delta=cfg.barrier_delta)


def check_reference(reference, pb: Problem, kinds, G: np.ndarray, st,
                    box: tuple[np.ndarray, np.ndarray]) -> None:
    """Refuse a reference the controller cannot follow: controls outside the box, a start
    or a path that violates the problem's tilt or floors (one line, before the run)."""
    if isinstance(reference, QuinticReference):
        return
    if isinstance(reference, RegulationReference):
        b = pb.bounds
        if b.ee_floor is not None and reference.target[2] < b.ee_floor:
            raise InfeasibleReferenceError(
                f"end-effector target z = {reference.target[2]:.3f} m is below the floor "
                f"{b.ee_floor:.3f} m: infeasible reference")
        return
    lb, ub = box
    tol = 1e-6
    bad = np.argwhere((reference.U < lb - tol) | (reference.U > ub + tol))
    if bad.size:
        k, j = bad[0]
        raise InfeasibleReferenceError(
            f"reference control {j + 1} = {reference.U[k, j]:.4g} at t = "
            f"{reference.t[k]:.3f} s is outside the actuator box [{lb[j]:.4g}, {ub[j]:.4g}]: "
            f"infeasible reference")
    if kinds:
        rows = Mo.rows_function(st)
        G0 = G.copy()
        GL = Mo.global_layout(pb.vehicle, pb.actuation, kinds)
        b = pb.bounds
        G0[GL.slices["beta"]] = [math.cos(b.tilt_max) if k == "tilt_max" else getattr(b, k)
                                 for k in kinds]
        for k, x in enumerate(reference.X):
            g = np.array(rows(x, G0)).ravel()
            if np.any(g < -1e-6):
                j = int(np.argmin(g))
                raise InfeasibleReferenceError(
                    f"the reference violates {kinds[j]} by {-g[j]:.3g} at t = "
                    f"{reference.t[k]:.3f} s: infeasible reference")


def run_mpc(reference, problem: Problem | None = None, config: MpcConfig | None = None,
            plant_error: PlantError | None = None, noise: Noise | None = None,
            progress=None) -> MpcResult:
    """Run one episode (see module docstring).

    ``reference``: a :class:`TrajectoryReference`, a :class:`RegulationReference`, an
    ``ocp`` :class:`~ocp.results.Solution`, or an end-effector target (3 numbers, m, in I:
    regulation).  ``problem``: the vehicle and the bounds (thrust box, tilt, floors);
    default the reference's problem (the canonical problem for a target).
    """
    from ..canonical import canonical
    from ..results import Solution

    config = MpcConfig() if config is None else config
    plant_error = PlantError() if plant_error is None else plant_error
    noise = Noise() if noise is None else noise
    C.instance("config", config, MpcConfig)
    C.instance("plant_error", plant_error, PlantError)
    C.instance("noise", noise, Noise)
    if isinstance(reference, Solution):
        reference = TrajectoryReference.from_solution(reference)
    if not isinstance(reference, (TrajectoryReference, RegulationReference,
                                  QuinticReference)):
        target = C.vector("reference", reference, 3)
        reference = RegulationReference(problem or canonical(), target)
    pb = problem or reference.problem
    if isinstance(reference, QuinticReference) and pb.vehicle.params is None:
        raise InputError(f"the paper's quintic scenario drives the paper's vehicle's two "
                         f"joints; '{pb.vehicle.name}' needs another reference")
    check_plant(pb, plant_error)
    if config.weights is None:
        config = replace(config, weights=MpcWeights.for_vehicle(pb.vehicle))
    kinds = _kinds(pb)
    st = Mo.MpcStructure(pb.with_(targets=pb.targets), config.knots, config.step, kinds,
                         config.substeps, config.fine_knots)
    G = _global(config, pb, kinds)
    check_reference(reference, pb, kinds, G, st, control_box(config, pb))
    duration = config.duration if config.duration is not None else \
        max(reference.t_end + config.hold, config.period)
    n_steps = max(1, int(round(duration / config.period)))
    return _Episode(reference, pb, config, plant_error, noise, st, G, n_steps).run(progress)


class _Episode:
    def __init__(self, reference, pb, cfg, err, noise, st, G, n_steps) -> None:
        self.ref, self.pb, self.cfg, self.err, self.noise = reference, pb, cfg, err, noise
        self.st, self.n_steps = st, n_steps
        veh, act = pb.vehicle, pb.actuation
        self.veh, self.act = veh, act
        self.solver = RecedingHorizon(st, G, cfg.compile_c)
        self.estimator = DisturbanceEstimator(veh, act, cfg.period, cfg.estimator_gain,
                                              compile_c=cfg.compile_c)
        self.plant = make_plant(pb, err, cfg.n_sub, cfg.plant_dt, cfg.compile_c)
        self.rng = np.random.default_rng(noise.seed)
        self.rows = Mo.rows_function(st)
        self.ee_one = Mo.ee_function(veh)

    def _window(self, t: float) -> None:
        N, h = self.cfg.knots, self.cfg.knot_dt
        times = t + h * np.arange(N + 1)
        X, U, ee = self.ref.sample(times)
        RL, R = self.solver.RL, self.solver.R
        R[:, RL.slices["scale"]] = self.ref.scale(times)[:, None]
        w = self.cfg.weights
        R[:, RL.slices["ee_factor"]] = np.where(self.ref.moving(times), 1.0,
                                                w.ee_hold / max(w.ee, 1e-300))[:, None]
        R[:, RL.slices["x"]] = X
        R[:, RL.slices["u"]] = U
        R[:, RL.slices["ee"]] = ee

    def _measure(self, s: np.ndarray) -> np.ndarray:
        nq = self.veh.nq
        x = s[:self.veh.nx].copy()
        n = self.noise
        if n.on:
            x[0:3] += n.position * self.rng.standard_normal(3)
            x[3:7] = _perturbed_quaternion(x[3:7], n.attitude * self.rng.standard_normal(3))
            x[7:nq] += n.joints * self.rng.standard_normal(nq - 7)
            x[nq:] += n.velocity * self.rng.standard_normal(self.veh.nv)
        return x

    def _speeds(self, u: np.ndarray) -> np.ndarray:
        return self.plant.speeds(u[self.act.thrust])

    def run(self, progress=None) -> MpcResult:
        cfg, veh, act = self.cfg, self.veh, self.act
        N, n_sub = cfg.knots, cfg.n_sub
        x_start, u_start = self.ref.start()
        self.solver.initialise(np.tile(x_start, (N + 1, 1)), np.tile(u_start, (N, 1)))
        self.plant.reset(x_start[:veh.nq], x_start[veh.nq:], self._speeds(u_start))
        K = self.n_steps
        states = np.zeros((K * n_sub + 1, self.plant.s.size))
        states[0] = self.plant.s
        W_rec = np.zeros((K * n_sub, act.n_thrusters))
        tau_rec = np.zeros((K * n_sub, act.n_joints))
        rotors = self.plant.rotors
        u_rec = np.zeros((K, act.nu))
        d_rec = np.zeros((K, Mo.disturbance_size(veh)))
        solve_t, ok_rec, cost = np.zeros(K), np.zeros(K, bool), np.zeros(K)
        solve_c = np.zeros(K)
        snap_at = sorted({min(K - 1, int(round(f * K))) for f in SNAPSHOTS})
        snaps_ee, snaps_t = [], []
        ee_fn = Mo.ee_function(veh).map(N + 1)
        log: list[str] = []
        x_prev = u_prev = None
        bad, k_done = None, 0   # why the episode stopped early (qm_pin.infra.status: diverged)
        fraction = cfg.period / cfg.knot_dt
        for k in range(K):
            t = k * cfg.period
            x_meas = self._measure(self.plant.s)
            c0, t0 = time.thread_time(), time.perf_counter()
            if x_prev is not None:
                self.solver.set_disturbance(self.estimator.update(x_prev, u_prev, x_meas))
                self.solver.shift(fraction)
            self._window(t)
            info = self.solver.iterate(x_meas, cfg.iterations)
            u = np.clip(self.solver.U[0], self.solver.lb, self.solver.ub)
            solve_t[k] = time.perf_counter() - t0
            solve_c[k] = time.thread_time() - c0
            ok_rec[k], cost[k] = info.ok, self.solver.cost
            if not info.ok:
                log.append(f"t = {t:.3f} s: solver step failed ({info.message}); the previous "
                           f"plan's control applied")
            if k in snap_at:
                snaps_ee.append(np.array(ee_fn(self.solver.X[:, :veh.nq].T)).T)
                snaps_t.append(t)
            W = self._speeds(u)
            traj = self.plant.advance(W, u[act.torque])
            rows = slice(k * n_sub, (k + 1) * n_sub)
            states[k * n_sub + 1:(k + 1) * n_sub + 1] = traj
            W_applied = np.minimum(W, self.plant.W_max)
            if self.err.motor_lag is not None:
                W_rec[rows] = np.vstack([states[k * n_sub, rotors], traj[:-1, rotors]])
            else:
                W_rec[rows] = W_applied
            tau_rec[rows] = u[act.torque]
            u_rec[k], d_rec[k] = u, self.estimator.d
            x_prev, u_prev = x_meas, u
            k_done = k + 1
            s = self.plant.s
            if not np.all(np.isfinite(s)) or np.max(np.abs(s[:veh.nx])) > BLOWUP:
                bad = (f"the plant state left {BLOWUP:g} (m, m/s, rad/s) or is not finite at "
                       f"t = {t + cfg.period:.3f} s")
                break
            if k % 10 == 9:
                ee_now = np.array(self.ee_one(s[:veh.nq])).ravel()
                gap = float(np.linalg.norm(ee_now - self.ref.sample(
                    np.array([t + cfg.period]))[2][0]))
                if gap > LOST:
                    bad = (f"the end effector is {gap:.2f} m from its reference at "
                           f"t = {t + cfg.period:.3f} s")
                    break
            if progress is not None:
                progress((k + 1) / K)
        return self._result(states[:k_done * n_sub + 1], W_rec[:k_done * n_sub],
                            tau_rec[:k_done * n_sub], u_rec[:k_done], d_rec[:k_done],
                            solve_t[:k_done], solve_c[:k_done], ok_rec[:k_done], cost[:k_done],
                            snaps_t, snaps_ee, log, bad)

    def _result(self, states, W, tau, u, d, solve_t, solve_c, ok, cost, snaps_t, snaps_ee, log,
                bad) -> MpcResult:
        cfg, veh = self.cfg, self.veh
        nq, nx = veh.nq, veh.nx
        n = len(W)
        t = np.arange(n) * cfg.plant_dt
        q, v = states[:n, :nq], states[:n, nq:nx]
        Xr, _, ee_ref = self.ref.sample(t)
        ee_fn = Mo.ee_function(veh).map(n) if n else None
        ee = np.array(ee_fn(q.T)).T if n else np.zeros((0, 3))
        euler = np.radians(euler_zyx_deg(q)) if n else np.zeros((0, 3))
        euler_r = np.radians(euler_zyx_deg(Xr)) if n else np.zeros((0, 3))
        desired = np.column_stack([Xr[:, 0:3], euler_r[:, 2], Xr[:, 7:nq]]) if n else \
            np.zeros((0, 4 + veh.n_joints))
        t_c = np.arange(len(solve_t)) * cfg.period
        arrays = {
            "t": t, "q": q, "v": v, "rotor_speed": W, "joint_torque": tau,
            "desired": desired, "attitude_desired": euler_r[:, :2], "euler": euler,
            "ee_position": ee, "ee_desired": ee_ref,
            "saturated": (W >= self.plant.W_max - 1e-9) if n else np.zeros(0, bool),
            "t_control": t_c, "control": u, "disturbance": d, "solve_time_s": solve_t,
            "solve_cpu_s": solve_c,
            "solve_ok": ok, "mpc_cost": cost,
            "horizon_t": np.array(snaps_t), "horizon_ee": np.array(snaps_ee)
            if snaps_ee else np.zeros((0, cfg.knots + 1, 3)),
        }
        if veh.params is None:          # another vehicle: what the viewer needs to draw it
            layout = self.act.layout
            arrays.update(urdf_xml=np.array(veh.urdf_xml),
                          thruster_position_B=np.array([t.position_B for t in layout.thrusters]),
                          thruster_axis_B=np.array([t.axis_B for t in layout.thrusters]))
        summary = self._summary(arrays, bad, log)
        return MpcResult(arrays, summary, log)

    def _summary(self, a: dict, bad: str | None, log: list[str]) -> dict:
        """The figures of summary.json; ``status`` from the physics (:mod:`qm_pin.infra.status`:
        the end-effector error over the whole episode, the time at a rotor limit)."""
        cfg = self.cfg
        t = a["t"]
        err = np.linalg.norm(a["ee_position"] - a["ee_desired"], axis=1)
        channels = {}
        nq = self.veh.nq
        names = ("x", "y", "z", "psi") + joint_channels(self.veh)
        actual = np.column_stack([a["q"][:, 0:3], a["euler"][:, 2], a["q"][:, 7:nq]]) \
            if len(t) else np.zeros((0, len(names)))
        for j, name in enumerate(names):
            e = actual[:, j] - a["desired"][:, j]
            if name == "psi":
                e = (e + np.pi) % (2 * np.pi) - np.pi
            channels[name] = _stats(e)
        st = a["solve_time_s"]
        T = self.ref.t_end
        motion = t <= T + 1e-9 if T > 0 else np.ones(len(t), bool)
        hold = ~motion
        sim_time = float(len(t) * cfg.plant_dt)
        saturated = float(a["saturated"].any(axis=1).sum() * cfg.plant_dt) if len(t) else 0.0
        status, reason = run_status(bad, saturated, sim_time,
                                    float(err.max()) if err.size else None)
        out = {
            "status": status, "status_reason": reason, "reference": self.ref.kind,
            "ee_error_m": _stats(err[motion]),
            "ee_error_hold_m": _stats(err[hold]) if hold.any() else None,
            "reference_end_s": T, "tracking": channels,
            "solve_time_ms": {
                "mean": float(st.mean() * 1e3) if st.size else None,
                "p50": float(np.percentile(st, 50) * 1e3) if st.size else None,
                "p99": float(np.percentile(st, 99) * 1e3) if st.size else None,
                "max": float(st.max() * 1e3) if st.size else None,
                "deadline_misses": int(np.sum(st > cfg.period)),
                "control_steps": int(st.size),
                "iterations_per_step": cfg.iterations,
                "failed_steps": int(np.sum(~a["solve_ok"])),
                "cpu_mean": float(a["solve_cpu_s"].mean() * 1e3) if st.size else None,
                "cpu_p99": float(np.percentile(a["solve_cpu_s"], 99) * 1e3) if st.size
                else None,
            },
            "sim_time_s": sim_time,
            "final_disturbance": a["disturbance"][-1].tolist() if len(a["disturbance"])
            else None,
            "max_rotor_speed": float(a["rotor_speed"].max()) if len(t) else None,
            "saturated_time_s": saturated,
            "config": cfg.as_dict(), "plant_error": self.err.as_dict(),
            "noise": self.noise.as_dict(), "log": log[:50],
        }
        if isinstance(self.ref, TrajectoryReference) and len(t):
            rows = np.searchsorted(t, self.ref.t - 1e-9)
            okk = rows < len(t)
            ek = np.linalg.norm(a["ee_position"][rows[okk]] - self.ref.ee[okk], axis=1)
            out["ee_error_at_knots_m"] = _stats(ek)
        out["constraints"] = self._margins(a)
        return out

    def _margins(self, a: dict) -> dict:
        """Smallest margin of each path bound of the problem over the plant's motion."""
        kinds = self.st.kinds
        if not kinds or not len(a["t"]):
            return {}
        b = self.pb.bounds
        G = self.solver.G.copy()
        GL = self.solver.GL
        G[GL.slices["beta"]] = [math.cos(b.tilt_max) if k == "tilt_max" else getattr(b, k)
                                for k in kinds]
        X = np.hstack([a["q"], a["v"]])
        rows = np.array(self.rows.map(len(X))(X.T, G)).T
        out = {}
        for j, k in enumerate(kinds):
            m = float(rows[:, j].min())
            out[k] = {"min_margin": m, "violated": bool(m < 0),
                      "at_s": float(a["t"][int(np.argmin(rows[:, j]))])}
        return out


def joint_channels(vehicle) -> tuple[str, ...]:
    """Names of the joint channels of summary.json's "tracking": th1, th2, ... for the paper's
    vehicle, the URDF's joint names for another."""
    if vehicle.pin_model is None:
        return tuple(f"th{i + 1}" for i in range(vehicle.n_joints))
    return tuple(vehicle.pin_model.names[2:])


def _perturbed_quaternion(quat: np.ndarray, w_B: np.ndarray) -> np.ndarray:
    """quat * exp(w_B / 2) (x, y, z, w order, Pinocchio's): a rotation w_B (rad) in B."""
    th = float(np.linalg.norm(w_B))
    axis = w_B / th if th > 0 else np.zeros(3)
    b = np.r_[np.sin(th / 2) * axis, np.cos(th / 2)]
    (x1, y1, z1, w1), (x2, y2, z2, w2) = quat, b
    out = np.array([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                    w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                    w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                    w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])
    return out / np.linalg.norm(out)


def _stats(e: np.ndarray) -> dict:
    e = np.abs(np.asarray(e, dtype=float))
    if not e.size:
        return {"max": None, "rms": None, "final": None}
    return {"max": float(e.max()), "rms": float(np.sqrt(np.mean(e ** 2))),
            "final": float(e[-1])}
