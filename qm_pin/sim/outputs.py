"""Outputs of a simulation: results.npz, summary.json, the Fig. 7-style figure, the HTML.

``results.npz`` (SI units, inertial frame I, K rows at the times ``t``):

* ``t`` (K,) s; ``q`` (K, 9) and ``v`` (K, 8) Pinocchio state at each step's start;
* ``rotor_speed`` (K, 4) rad/s applied over each step; ``joint_torque`` (K, 2) N m;
* ``desired`` (K, 6) X, Y, Z (m), psi, th1, th2 (rad); ``attitude_desired`` (K, 2)
  phi_d, theta_d (rad); ``euler`` (K, 3) actual phi, theta, psi (rad);
* ``ee_position``, ``ee_desired`` (K, 3) m (Pinocchio frame ``ee``); ``saturated`` (K,).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..checks import output_dir
from ..errors import QmPinError
from ..robot import Robot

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
    for path in paths:
        fig.savefig(path, dpi=120)
    plt.close(fig)


def _write_html(npz: Path, html: Path, params) -> Path | None:
    try:
        from ..viewer import export_html
    except ImportError:
        print("qm-pin: note: viewer not available, no HTML written", file=sys.stderr)
        return None
    return Path(export_html(npz, html, params=params))


def save_results(result, out_dir: str | Path, html: bool = True) -> dict[str, Path]:
    """Write results.npz, summary.json, fig7.png, fig7.svg (and results.html) to out_dir."""
    out = output_dir("out_dir", out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise QmPinError(f"cannot create output folder {out}: {exc.strerror}") from None
    paths = {"results": out / "results.npz", "summary": out / "summary.json",
             "png": out / "fig7.png", "svg": out / "fig7.svg"}
    np.savez_compressed(paths["results"], **result.arrays)
    paths["summary"].write_text(json.dumps(result.summary, indent=2) + "\n", encoding="utf-8")
    cfg = result.config
    title = (f"{cfg.scenario} scenario, {cfg.controller} controller "
             f"({result.summary['status']})")
    if len(result.arrays["t"]):
        figure(result.arrays, title, [paths["png"], paths["svg"]])
        if html and len(result.arrays["t"]) >= 2:
            written = _write_html(paths["results"], out / "results.html", cfg.params)
            if written:
                paths["html"] = written
    return paths
