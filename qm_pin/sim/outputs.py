"""Outputs of a simulation: results.npz, summary.json, the Fig. 7-style figure, the HTML.

``results.npz`` (SI units, inertial frame I, K rows at the times ``t``):

* ``t`` (K,) s; ``q`` (K, 9) and ``v`` (K, 8) Pinocchio state at each step's start;
* ``rotor_speed`` (K, 4) rad/s applied over each step; ``joint_torque`` (K, 2) N m;
* ``desired`` (K, 6) X, Y, Z (m), psi, th1, th2 (rad); ``attitude_desired`` (K, 2)
  phi_d, theta_d (rad); ``euler`` (K, 3) actual phi, theta, psi (rad);
* ``ee_position``, ``ee_desired`` (K, 3) m (Pinocchio frame ``ee``); ``saturated`` (K,).

The files of a run are committed together (:class:`qm_pin.infra.atomic.OutputSet`): an
interrupted run writes nothing, and a run that did not end ``ok`` (diverged, saturated, did
not track: :mod:`qm_pin.infra.status`) writes its results under their own names
(``results.partial.npz``, ``summary.partial.json`` with ``"status": "failed"`` and
``"failure": "<status>: <reason>"``, ``fig7.partial.png/svg``), never over a previous good
result.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..infra.atomic import OutputSet, save_json, save_npz, savefig
from ..infra.checks import output_dir
from ..model.robot import Robot
from ..infra.status import OK, failure_text

#: File names of a complete run and of a failed run's partial results (same keys).
NAMES = {"results": "results.npz", "summary": "summary.json", "png": "fig7.png",
         "svg": "fig7.svg", "html": "results.html"}
PARTIAL_NAMES = {k: v.replace(".", ".partial.", 1) for k, v in NAMES.items()}

PANELS = (("x", "X (m)"), ("y", "Y (m)"), ("z", "Z (m)"), ("psi", "psi (rad)"),
          ("th1", "th1 (rad)"), ("th2", "th2 (rad)"))


def ee_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(K, 3) end-effector positions in I of configurations q (K, 9), m."""
    model, data = robot.model, robot.data()
    fid = robot.frame_id("ee")
    out = np.full((len(q), 3), np.nan)
    for k, qk in enumerate(q):
        if np.all(np.isfinite(qk)):
            pin.framesForwardKinematics(model, data, qk)
            out[k] = data.oMf[fid].translation
    return out


def actual_channels(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """(K, 6) actual X, Y, Z, psi, th1, th2."""
    q = arrays["q"]
    return np.column_stack([q[:, 0], q[:, 1], q[:, 2], arrays["euler"][:, 2], q[:, 7], q[:, 8]])


def figure(arrays: dict[str, np.ndarray], title: str, paths: list[Path]) -> None:
    """Six panels (a)-(f), desired (dashed) vs actual, like the paper's Fig. 7."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, des = arrays["t"], arrays["desired"]
    act = actual_channels(arrays)
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    for j, (ax, (_, label)) in enumerate(zip(axes.ravel(), PANELS)):
        ax.plot(t, des[:, j], "k--", lw=1.2, label="desired")
        ax.plot(t, act[:, j], "tab:blue", lw=1.0, label="actual")
        ax.set_ylabel(label)
        ax.set_title(f"({'abcdef'[j]})", loc="left", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    try:
        for path in paths:
            savefig(fig, path, dpi=120)
    finally:
        plt.close(fig)


def _write_html(arrays: dict, html: Path, params) -> bool:
    try:
        from ..viewer import export_html
    except ImportError:
        print("qm-pin: note: viewer not available, no HTML written", file=sys.stderr)
        return False
    export_html(arrays, html, params=params)
    return True


def save_results(result, out_dir: str | Path, html: bool = True) -> dict[str, Path]:
    """Write results.npz, summary.json, fig7.png, fig7.svg (and results.html) to out_dir.

    All files are written first under temporary names and renamed together at the end, so
    an exception or a signal on the way leaves ``out_dir`` as it was.  A run whose status is
    not ``ok`` writes the ``PARTIAL_NAMES`` instead (summary status ``"failed"``, the
    reason in ``"failure"``), leaving a previous good result in place.  A complete run
    removes the files of earlier runs that it does not write itself (the partial files of
    a failed run, results.html after ``html=False``), so the folder holds one run's set.
    """
    output_dir("out_dir", out_dir)
    ok = result.summary["status"] == OK
    names = NAMES if ok else PARTIAL_NAMES
    summary = result.summary if ok else {
        **result.summary, "status": "failed",
        "failure": failure_text(result.summary["status"], result.summary["status_reason"])}
    paths = {}
    # files of an earlier run that this one does not write (e.g. --no-html) go at the commit
    stale = tuple(NAMES.values()) + tuple(PARTIAL_NAMES.values()) if ok else \
        tuple(PARTIAL_NAMES.values())
    with OutputSet(out_dir, stale=stale) as outs:
        save_npz(outs.stage(names["results"]), result.arrays, compressed=True)
        save_json(outs.stage(names["summary"]), summary)
        paths = {k: outs.final(names[k]) for k in ("results", "summary")}
        cfg = result.config
        title = (f"{cfg.scenario} scenario, {cfg.controller} controller "
                 f"({result.summary['status']})")
        if len(result.arrays["t"]):
            figure(result.arrays, title, [outs.stage(names["png"]), outs.stage(names["svg"])])
            paths.update(png=outs.final(names["png"]), svg=outs.final(names["svg"]))
            if ok and html and len(result.arrays["t"]) >= 2:
                if _write_html(result.arrays, outs.stage(names["html"]), cfg.params):
                    paths["html"] = outs.final(names["html"])
    return paths
