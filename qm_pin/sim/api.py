"""Python API of the closed-loop simulation (what ``qm-pin simulate`` runs)::

    from qm_pin.sim import SimConfig, simulate, save_results
    result = simulate(SimConfig(controller="exact"))
    save_results(result, "out/")          # results.npz, summary.json, fig7.png/.svg, HTML

Scenario ``paper`` (Section IV): quintics 0 -> 1 (m, rad) for X, Y, Z, th1, th2 and
0 -> 0.1 rad for psi, all over ``duration`` seconds from ``t_start``; simulated for
``t_final`` seconds.  Plant: Pinocchio (pin.aba) of ``load_robot(plant_params)`` (default:
the controller's ``params``) with an optional end-effector payload, motor lag and
saturation, through the compiled CasADi twin (engine ``casadi``: one compiled loop for every
plant, the plant a runtime input; proven equal to the Pinocchio loop by the tests) or
directly (engine ``pinocchio``: plain Python loop, also the only one with the adaptive
integrator).  Many plants at once: :func:`qm_pin.sim.batch.simulate_batch`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..infra import checks as C
from ..infra.errors import InfeasibleReferenceError, QmPinError
from ..model.params import TABLE_II, TABLE_III, Gains, Params
from ..infra.report import progress_bar
from ..infra.status import check_can_hover, hover_speed, run_status
from .closed_loop import RECORD, LoopSpec
from .controller import MODELS, ControllerConfig, euler_from_R
from .engines import Rollout, balanced_chunk, run_casadi, run_pinocchio
from .layout import STATE
from .plant import PlantConfig, plant_inputs
from .reference import N_REF, RATE_JUMP_WINDOW, add_rate_jumps, ref_index, sample_reference
from .trajectory import Reference, paper_reference

SCENARIOS = ("paper",)
ENGINES = ("casadi", "pinocchio")
INTEGRATORS = ("rk4", "adaptive")
STARTS = ("reference", "rest")
#: Ceilings (docs/reliability.md, "Bad input"): longest simulated time and quintic, s;
MAX_TIME = 1e4
#: finest and coarsest RK4 step, s (the coarsest also bounds the control period);
MIN_DT, MAX_PERIOD = 1e-6, 0.05
#: plant steps per control sample (the compiled loop unrolls them: with a cold cache its
#: build took 1.6 s at 1, 21.5 s at 20 and 168 s at 100 on a loaded 2-core machine,
#: benchmarks/bench_input_ceilings.py: the build grows with it, so 10^6 hangs);
MAX_CONTROL_EVERY = 20
#: plant steps of one run (7000 for the paper's scenario).
MAX_PLANT_STEPS = 10_000_000
#: peak bytes per plant step (records, result arrays, reference samples), for the memory
#: ceiling of :func:`simulate`: 3222 B measured (peak RSS, 2001 vs 42001 steps,
#: benchmarks/bench_input_ceilings.py), with headroom.
BYTES_PER_STEP = 4096


@dataclass(frozen=True)
class SimConfig:
    """Simulation options (times in s).

    Attributes:
        scenario: reference scenario (``paper``).
        controller: controller model, ``paper`` or ``exact``.
        duration, t_start: duration and start time of every quintic.
        t_final: simulated time.
        dt: RK4 step.  control_every: plant steps per controller sample.
        integrator: ``rk4`` (fixed step) or ``adaptive`` (step doubling, Pinocchio engine).
        adaptive_tol: local error tolerance of the adaptive integrator.
        engine: ``casadi`` (compiled closed loop) or ``pinocchio`` (Python loop, pin.aba).
        start: ``reference`` (state of the reference at t = 0, including the attitude rate
            the quintics' initial jerk needs) or ``rest`` (all velocities zero).
        xy_feedback: (Kp, Kd) of an outer X/Y position loop, or None (paper: open loop).
        saturation, motor_lag, payload: plant options (:class:`PlantConfig`).
        params: the controller's nominal model (Table II by default).
        plant_params: the plant's parameters, unknown to the controller (None: ``params``).
        hold_lead: evaluate the controller half a period ahead (compensates the zero-order
            hold of the rotor speeds; see :func:`qm_pin.sim.controller.predict_half_period`).
        rate_jumps: realise the jumps of the attitude-rate reference (where the quintics'
            jerk jumps) as pulses of ``rate_jump_window`` s (see
            :func:`qm_pin.sim.reference.add_rate_jumps`); False: drop them.
        settle: tracking errors are measured for t >= settle.
        tilt_min: stop when |cos(phi) cos(theta)| < tilt_min.
        chunk: control steps per call of the compiled loop.
        gains: PID gains per channel (default Table III).
    """

    scenario: str = "paper"
    controller: str = "exact"
    duration: float = 5.0
    t_start: float = 0.0
    t_final: float = 7.0
    dt: float = 1e-3
    control_every: int = 1
    integrator: str = "rk4"
    adaptive_tol: float = 1e-10
    engine: str = "casadi"
    start: str = "reference"
    xy_feedback: tuple[float, float] | None = None
    saturation: bool = False
    motor_lag: float | None = None
    payload: float = 0.0
    rate_jumps: bool = True
    hold_lead: bool = True
    rate_jump_window: float = RATE_JUMP_WINDOW
    settle: float = 0.1
    tilt_min: float = 0.05
    chunk: int = 500
    gains: Gains = field(default_factory=lambda: TABLE_III)
    params: Params = field(default=TABLE_II, repr=False)
    plant_params: Params | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        """Types, ranges and conflicts, refused at construction (docs/reliability.md)."""
        for name, allowed in (("scenario", SCENARIOS), ("controller", MODELS),
                              ("engine", ENGINES), ("integrator", INTEGRATORS),
                              ("start", STARTS)):
            C.choice(name, getattr(self, name), allowed)
        C.number("duration", self.duration, 0.0, MAX_TIME, lo_open=True, unit="s")
        C.number("t_start", self.t_start, 0.0, MAX_TIME, unit="s")
        C.number("t_final", self.t_final, 0.0, MAX_TIME, lo_open=True, unit="s")
        C.number("dt", self.dt, MIN_DT, MAX_PERIOD, unit="s")
        C.integer("control_every", self.control_every, 1, MAX_CONTROL_EVERY)
        C.number("dt * control_every (the control period)", self.dt * self.control_every,
                 hi=MAX_PERIOD, unit="s")
        C.number("adaptive_tol", self.adaptive_tol, 0.0, 1e-2, lo_open=True)
        C.flag("rate_jumps", self.rate_jumps)
        C.number("rate_jump_window", self.rate_jump_window, 0.0, 1.0, lo_open=True, unit="s")
        C.number("settle", self.settle, 0.0, MAX_TIME, unit="s")
        C.number("tilt_min", self.tilt_min, 0.0, 1.0, lo_open=True, hi_open=True)
        C.integer("chunk", self.chunk, 1, 100_000)
        C.instance("gains", self.gains, Gains, "a qm_pin.model.params.Gains")
        C.instance("params", self.params, Params, "a qm_pin.model.params.Params")
        C.check_steps(f"t_final = {self.t_final:g} s at dt = {self.dt:g} s",
                      self.t_final / self.dt, MAX_PLANT_STEPS)
        self.controller_config()  # xy_feedback, hold_lead, gains: ControllerConfig's checks
        self.plant_config()  # saturation, motor_lag, payload: PlantConfig's checks
        if self.engine == "casadi" and self.integrator == "adaptive":
            raise QmPinError("the adaptive integrator needs engine 'pinocchio' (the compiled "
                             "'casadi' loop is fixed-step RK4)")
        if self.plant_params is not None:
            C.instance("plant_params", self.plant_params, Params, "a qm_pin.model.params.Params")

    def controller_config(self) -> ControllerConfig:
        return ControllerConfig(model=self.controller, gains=self.gains,
                                xy_feedback=self.xy_feedback,
                                period=self.dt * self.control_every, hold_lead=self.hold_lead)

    def plant_config(self) -> PlantConfig:
        return PlantConfig(saturation=self.saturation, motor_lag=self.motor_lag,
                           payload=self.payload)

    @property
    def plant(self) -> Params:
        """The plant's parameters (``plant_params``, else the controller's ``params``)."""
        return self.params if self.plant_params is None else self.plant_params

    def plant_inputs(self) -> np.ndarray:
        """The compiled loop's plant input vector (:data:`qm_pin.sim.layout.PLANT`)."""
        return plant_inputs(self.plant, self.plant_config())

    def loop_spec(self, n_ctrl: int) -> LoopSpec:
        """What the compiled loop depends on (not the plant) for ``n_ctrl`` control steps."""
        return LoopSpec(self.params, self.controller_config(), self.dt, self.control_every,
                        balanced_chunk(n_ctrl, self.chunk))

    def reference(self) -> Reference:
        return paper_reference(self.duration, self.t_start)

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("params")
        if self.plant_params is None:
            d.pop("plant_params")
        return d


@dataclass
class SimResult:
    """Arrays of the run (results.npz keys), the summary, and the configuration."""

    arrays: dict[str, np.ndarray]
    summary: dict
    config: SimConfig


# ----------------------------------------------------------------------------- set-up
def initial_state(cfg: SimConfig, r0: np.ndarray) -> np.ndarray:
    """x0 (:data:`qm_pin.sim.layout.STATE`) = [q, v, xi = 0, W_m = hover speed of the
    nominal model, v_prev = v]: on the reference at t = 0, or at rest there."""
    from ..model.kinematics import R_IB_from_euler, euler_rate_jacobian
    import pinocchio as pin

    p = cfg.params
    eta = [r0[ref_index(c)] for c in ("phi", "theta", "psi")]
    R_IB = R_IB_from_euler(*eta)
    q = np.concatenate([[r0[ref_index(c)] for c in "xyz"], pin.Quaternion(R_IB).coeffs(),
                        [r0[ref_index("th1")], r0[ref_index("th2")]]])
    v = np.zeros(8)
    if cfg.start == "reference":
        pd_I = np.array([r0[ref_index(c, 1)] for c in "xyz"])
        eta_d = np.array([r0[ref_index(c, 1)] for c in ("phi", "theta", "psi")])
        v[:3] = R_IB.T @ pd_I
        v[3:6] = euler_rate_jacobian(eta[0], eta[1]) @ eta_d
        v[6:8] = [r0[ref_index("th1", 1)], r0[ref_index("th2", 1)]]
    return STATE.pack(q=q, v=v, xi=np.zeros(6), W_m=np.full(4, hover_speed(p)), v_prev=v)


def control_reference(cfg: SimConfig, t_ctrl: np.ndarray) -> np.ndarray:
    """The controller's reference samples (N, N_REF) for control instants ``t_ctrl``: taken
    at ``t + lead`` (the hold prediction), with the attitude-rate jumps as pulses."""
    t_ref = np.asarray(t_ctrl) + cfg.controller_config().lead
    R = sample_reference(cfg.params, cfg.reference(), t_ref, cfg.controller)
    if cfg.rate_jumps:
        R = add_rate_jumps(cfg.params, cfg.reference(), t_ref, R, cfg.controller,
                           window=cfg.rate_jump_window, skip_first=cfg.start == "reference",
                           gains=cfg.gains)
    return R


def time_grid(cfg: SimConfig) -> np.ndarray:
    """Control instants, s (the last at or just before t_final)."""
    t_ctrl = cfg.dt * cfg.control_every
    n = int(math.floor(cfg.t_final / t_ctrl + 1e-9)) + 1
    return np.arange(n) * t_ctrl


# ----------------------------------------------------------------------------- run
def check_memory(cfg: SimConfig) -> None:
    """Refuse a run whose records and result arrays exceed the memory ceiling
    (:data:`qm_pin.infra.checks.MEMORY_FRACTION` of the memory available now)."""
    steps = cfg.t_final / cfg.dt + 1
    C.check_memory(f"simulating {cfg.t_final:g} s at dt = {cfg.dt:g} s",
                   steps * BYTES_PER_STEP)


def simulate(cfg: SimConfig = SimConfig(), progress: bool = False) -> SimResult:
    """Run the closed loop.  The summary's ``status`` says how it went, from the physics
    (:mod:`qm_pin.infra.status`: ``ok``, ``saturated``, ``diverged``, ``did not track``), and
    ``status_reason`` why (empty for ``ok``).  With saturation, a plant whose W_max is below
    its hover speed is refused first (:class:`qm_pin.infra.errors.InputError`)."""
    C.instance("cfg", cfg, SimConfig, "a qm_pin.sim.SimConfig")
    check_memory(cfg)
    if cfg.saturation:  # rotors that cannot carry the vehicle cannot fly any reference
        check_can_hover(cfg.plant, cfg.payload)  # (a study's sample: a row, not a refusal)
    t_ctrl = time_grid(cfg)
    R = control_reference(cfg, t_ctrl)
    R0 = sample_reference(cfg.params, cfg.reference(), t_ctrl[:1], cfg.controller)
    _check_reference(cfg, np.concatenate([t_ctrl[:1], t_ctrl]), np.vstack([R0, R]))
    x0 = initial_state(cfg, R0[0])
    bar = progress_bar(t_ctrl[-1] + cfg.dt * cfg.control_every) if progress else None
    try:
        rollout = _run_engine(cfg, x0, R, bar)
    finally:
        if bar is not None:
            bar.close()
    arrays = _arrays(cfg, rollout, R)
    summary = _summary(cfg, rollout, arrays)
    return SimResult(arrays, summary, cfg)


def _check_reference(cfg: SimConfig, t_ctrl: np.ndarray, R: np.ndarray) -> None:
    """Refuse, before the run, a reference whose attitude (eqs. 56-57) is undefined.

    phi_d, theta_d point the thrust along the specific force u = a_I - F_mq/m + g e_z; where
    u vanishes (at rest in free space, g = 0; in free fall) the attitude, and so the whole
    feedback linearization, is undefined and the samples are not finite.
    """
    F_over_m = R[:, N_REF - 3:]
    u_I = np.column_stack([R[:, ref_index(c, 2)] for c in "xyz"]) - F_over_m
    u_I[:, 2] += cfg.params.g
    specific_force = np.linalg.norm(u_I, axis=1)
    bad = ~np.all(np.isfinite(R), axis=1) | ~(specific_force > 1e-9 * max(1.0, cfg.params.g))
    if bad.any():
        t_bad = float(t_ctrl[int(np.argmax(bad))])
        where = " (g = 0: free space, the thrust needed at rest is zero)" if cfg.params.g == 0 \
            else ""
        raise InfeasibleReferenceError(
            f"the attitude reference of eqs. 56-57 is undefined at t = {t_bad:.4f} s: the "
            f"specific force that the thrust must produce vanishes there{where}; the paper's "
            "controller cannot fly this reference")


def _run_engine(cfg: SimConfig, x0: np.ndarray, R: np.ndarray, bar) -> Rollout:
    ctrl, plant = cfg.controller_config(), cfg.plant_config()
    if cfg.engine == "casadi":
        return run_casadi(cfg.loop_spec(len(R)), cfg.plant_inputs(), x0, R, cfg.tilt_min, bar)
    tol = cfg.adaptive_tol if cfg.integrator == "adaptive" else None
    return run_pinocchio(cfg.params, ctrl, plant, cfg.dt, cfg.control_every, x0, R,
                         cfg.tilt_min, bar, tol, plant_params=cfg.plant)


def _split(records: np.ndarray) -> dict[str, np.ndarray]:
    out, i = {}, 0
    for name, n in RECORD:
        out[name] = records[:, i:i + n]
        i += n
    return out


def _arrays(cfg: SimConfig, rollout: Rollout, R: np.ndarray) -> dict[str, np.ndarray]:
    """results.npz arrays (see :func:`qm_pin.sim.outputs.save_results`)."""
    from ..model.robot import load_robot
    from .outputs import ee_positions

    t = rollout.t
    rec = _split(rollout.records) if len(t) else {n: np.zeros((0, k)) for n, k in RECORD}
    ref = cfg.reference()
    desired = ref.values(t) if len(t) else np.zeros((0, 6))
    rows = np.minimum((t / (cfg.dt * cfg.control_every) + 1e-9).astype(int), len(R) - 1)
    Rk = R[rows] if len(t) else np.zeros((0, R.shape[1]))
    att_d = Rk[:, [ref_index("phi"), ref_index("theta")]]
    q_des = reference_configurations(desired, att_d)
    return {
        "t": t, "q": rec["q"], "v": rec["v"], "rotor_speed": rec["rotor_speed"],
        "joint_torque": rec["joint_torque"], "desired": desired,
        "attitude_desired": att_d, "ee_position": ee_positions(load_robot(cfg.plant), rec["q"]),
        "ee_desired": ee_positions(load_robot(cfg.params), q_des), "euler": _euler(rec["q"]),
        "saturated": _saturated(cfg, rec),
    }


def reference_configurations(desired: np.ndarray, att_d: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    from ..model.kinematics import R_IB_from_euler

    q = np.zeros((len(desired), 9))
    for k, (d, a) in enumerate(zip(desired, att_d)):
        quat = pin.Quaternion(R_IB_from_euler(a[0], a[1], d[3])).coeffs()
        q[k] = np.concatenate([d[:3], quat, d[4:6]])
    return q


def _euler(q: np.ndarray) -> np.ndarray:
    """(K, 3) ZYX Euler angles (phi, theta, psi) of the configurations, rad."""
    from ..model._math import quat_to_R

    return np.array([euler_from_R(quat_to_R(*qq[3:7])) for qq in q]).reshape(len(q), 3)


def _saturated(cfg: SimConfig, rec: dict[str, np.ndarray]) -> np.ndarray:
    """Per step: a demanded W^2 < 0 (clipped to 0) or, with saturation, W_cmd > W_max."""
    low = rec["W2_min"][:, 0] < 0.0
    high = rec["W_cmd_max"][:, 0] > cfg.plant.W_max if cfg.saturation else False
    return low | high


def tracking_errors(arrays: dict[str, np.ndarray], settle: float) -> dict:
    """{"x"|...|"th2": {"rms", "max"}} of actual - desired for t >= settle (m, rad)."""
    t, q, des = arrays["t"], arrays["q"], arrays["desired"]
    keep = t >= settle
    actual = np.column_stack([q[:, 0], q[:, 1], q[:, 2], arrays["euler"][:, 2], q[:, 7],
                              q[:, 8]]) if len(t) else np.zeros((0, 6))
    err = (actual - des)[keep]
    out = {}
    for j, name in enumerate(("x", "y", "z", "psi", "th1", "th2")):
        e = err[:, j]
        out[name] = {"rms": float(np.sqrt(np.mean(e ** 2))) if e.size else None,
                     "max": float(np.max(np.abs(e))) if e.size else None}
    return out


def _largest(values) -> float | None:
    """Largest of the measured errors (None if none was measured; NaN counts as largest)."""
    values = [v for v in values if v is not None]
    return None if not values else float(np.max(values))


def _summary(cfg: SimConfig, rollout: Rollout, arrays: dict[str, np.ndarray]) -> dict:
    t = arrays["t"]
    step = cfg.dt if cfg.integrator == "rk4" else cfg.dt * cfg.control_every
    tracking = tracking_errors(arrays, cfg.settle)
    keep = t >= cfg.settle
    ee = np.linalg.norm(arrays["ee_position"][keep] - arrays["ee_desired"][keep], axis=1)
    sim_time = float(t[-1] + step) if len(t) else 0.0
    saturated = float(np.sum(arrays["saturated"]) * step)
    status, reason = run_status(
        rollout.bad, saturated, sim_time,
        _largest([tracking[c]["max"] for c in "xyz"] + ([ee.max()] if ee.size else [])),
        _largest([tracking[c]["max"] for c in ("psi", "th1", "th2")]))
    return {
        "status": status, "status_reason": reason,
        "tracking": tracking,
        "tracking_from_s": cfg.settle,
        "sim_time_s": sim_time,
        "wall_time_s": rollout.wall_time_s,
        "real_time_factor": (float(t[-1] + step) / rollout.wall_time_s
                             if len(t) and rollout.wall_time_s > 0 else None),
        "max_rotor_speed": float(np.max(arrays["rotor_speed"])) if len(t) else None,
        "max_joint_torque": float(np.max(np.abs(arrays["joint_torque"]))) if len(t) else None,
        "saturated_time_s": saturated,
        "config": cfg.as_dict(),
    }
