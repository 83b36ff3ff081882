"""Files of an MPC episode: results.npz, summary.json, mpc.png/svg and the viewer page.

``results.npz`` has the keys of ``qm-pin simulate``'s (:mod:`qm_pin.sim.outputs`: t, q, v,
rotor_speed, joint_torque, desired, attitude_desired, euler, ee_position, ee_desired,
saturated; at every plant step) plus, per control step, ``t_control``, ``control`` (thrusts
and joint torques applied), ``disturbance`` (the estimate d), ``solve_time_s``,
``solve_ok``, ``mpc_cost``, and the predicted end-effector paths of the plan at a few
instants, ``horizon_t`` (S,) and ``horizon_ee`` (S, N+1, 3) (also drawn on the viewer
page).  Written as one set
(:class:`qm_pin.infra.atomic.OutputSet`); an episode whose status is not ``ok`` (diverged,
saturated, did not track: :mod:`qm_pin.infra.status`) writes ``*.partial.*`` names instead
(summary status ``failed``, ``failure`` ``"<status>: <reason>"``), never over an earlier good
result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qm_pin.infra.atomic import OutputSet, save_json, save_npz, savefig
from qm_pin.infra.checks import output_dir
from qm_pin.infra.status import OK, failure_text

NAMES = {"results": "results.npz", "summary": "summary.json", "png": "mpc.png",
         "svg": "mpc.svg", "html": "results.html"}
PARTIAL_NAMES = {k: v.replace(".", ".partial.", 1) for k, v in NAMES.items()}


def figure(arrays: dict, summary: dict, paths: list[Path], fl: dict | None = None) -> None:
    """End-effector error, path (x-z), solve time per step and thrusts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = arrays["t"]
    err = np.linalg.norm(arrays["ee_position"] - arrays["ee_desired"], axis=1)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    ax[0, 0].plot(t, err * 1e3, label="MPC")
    if fl is not None:
        ax[0, 0].plot(fl["t"], fl["err"] * 1e3, label="FL (paper's controller)", alpha=0.8)
        ax[0, 0].set_yscale("log")
    ax[0, 0].set_ylabel("|p_ee - p_ee_ref| (mm)")
    ax[0, 0].set_xlabel("t (s)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].grid(alpha=0.3)
    ee, ref = arrays["ee_position"], arrays["ee_desired"]
    ax[0, 1].plot(ref[:, 0], ref[:, 2], "k--", lw=1.2, label="reference")
    ax[0, 1].plot(ee[:, 0], ee[:, 2], lw=1.0, label="actual")
    for k, h in enumerate(arrays["horizon_ee"]):
        ax[0, 1].plot(h[:, 0], h[:, 2], ":", lw=1.0,
                      label="predicted horizons" if k == 0 else None, color="tab:red")
    ax[0, 1].set_xlabel("x_ee (m)")
    ax[0, 1].set_ylabel("z_ee (m)")
    ax[0, 1].legend(fontsize=8)
    ax[0, 1].grid(alpha=0.3)
    tc = arrays["t_control"]
    ax[1, 0].plot(tc, arrays["solve_time_s"] * 1e3, ".", ms=2)
    period = summary["config"]["period"]
    ax[1, 0].axhline(period * 1e3, color="r", lw=0.8, label="period")
    ax[1, 0].set_ylabel("controller step (ms)")
    ax[1, 0].set_xlabel("t (s)")
    ax[1, 0].set_yscale("log")
    ax[1, 0].legend(fontsize=8)
    ax[1, 0].grid(alpha=0.3)
    ax[1, 1].plot(tc, arrays["control"][:, :arrays["rotor_speed"].shape[1]])
    ax[1, 1].set_ylabel("thrusts (N)")
    ax[1, 1].set_xlabel("t (s)")
    ax[1, 1].grid(alpha=0.3)
    s = summary["ee_error_m"]
    fig.suptitle(f"MPC ({summary['status']}): end-effector error max {s['max'] * 1e3:.2f} mm, "
                 f"rms {s['rms'] * 1e3:.2f} mm; controller step mean "
                 f"{summary['solve_time_ms']['mean']:.2f} ms")
    fig.tight_layout()
    try:
        for p in paths:
            savefig(fig, p, dpi=110)
    finally:
        plt.close(fig)


#: Colour and radius (m) of the predicted end-effector horizons on the viewer page.
HORIZON_COLOR, HORIZON_RADIUS = 0xd62728, 0.002


def write_page(arrays: dict, path: Path, params=None) -> Path:
    """The viewer's standalone page (qm_pin.viewer: robot, actual end-effector path, the
    reference path) plus the plan's predicted end-effector paths at the saved instants
    (``qm_pin/mpc_horizons/<i>``, thin red tubes)."""
    from qm_pin.infra.atomic import write_text
    from qm_pin.viewer import recording_visualizer, show_motion
    from qm_pin.viewer.scene import draw_line

    vis = recording_visualizer()
    show_motion(vis, arrays, **({} if params is None else {"params": params}))
    for i, h in enumerate(arrays["horizon_ee"]):
        draw_line(vis, f"mpc_horizons/{i}", np.asarray(h), HORIZON_COLOR,
                  radius=HORIZON_RADIUS)
    return write_text(path, vis.static_html())


def save_results(result, out_dir: str | Path, html: bool = True, params=None,
                 fl: dict | None = None, extra: dict | None = None) -> dict[str, Path]:
    """Write the files of ``result`` (an :class:`ocp.mpc.run.MpcResult`) to ``out_dir``."""
    output_dir("out_dir", out_dir)
    ok = result.summary["status"] == OK
    names = NAMES if ok else PARTIAL_NAMES
    summary = dict(result.summary) if ok else {
        **result.summary, "status": "failed",
        "failure": failure_text(result.summary["status"], result.summary["status_reason"])}
    if extra:
        summary.update(extra)
    stale = tuple(NAMES.values()) + tuple(PARTIAL_NAMES.values()) if ok else \
        tuple(PARTIAL_NAMES.values())
    with OutputSet(out_dir, stale=stale) as outs:
        save_npz(outs.stage(names["results"]), result.arrays, compressed=True)
        save_json(outs.stage(names["summary"]), summary)
        paths = {k: outs.final(names[k]) for k in ("results", "summary")}
        if len(result.arrays["t"]) >= 2:
            figure(result.arrays, result.summary, [outs.stage(names["png"]),
                                                   outs.stage(names["svg"])], fl)
            paths.update(png=outs.final(names["png"]), svg=outs.final(names["svg"]))
            if ok and html:
                write_page(result.arrays, outs.stage(names["html"]), params)
                paths["html"] = outs.final(names["html"])
    return paths
