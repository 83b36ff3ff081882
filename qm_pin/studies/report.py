"""Totals and figures of a study's table.

* robustness, gains: status counts, failure rate (status != ok) with its 95 % Wilson score
  interval (:func:`wilson_interval`), histograms of the end-effector error, the tracking
  maxima and the largest rotor speed (``histograms.png``); gains: the stability region
  (``stability.png``: ok / not ok over the first two varied gains).
* reach-map: feasibility and cost slices over x, y at each target height z
  (``reach_slices.png``) and a Meshcat page with the targets as a 3-D point cloud coloured
  by cost, infeasible targets red (``reach_map.html``, standalone, no server).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..infra.atomic import savefig, write_bytes
from .definition import StudyDefinition

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(failures: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion failures/n (Wilson 1927)."""
    if n == 0:
        return (0.0, 1.0)
    p = failures / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if failures == 0 else max(0.0, centre - half)  # exact ends (no round-off)
    hi = 1.0 if failures == n else min(1.0, centre + half)
    return (lo, hi)


def summarise(defn: StudyDefinition, df) -> dict:
    """Totals for study.json: counts per status, failure rate and its 95 % CI, run times."""
    n = int(len(df))
    if n == 0:
        return {"rows": 0}
    counts = {str(k): int(v) for k, v in df["status"].value_counts().items()}
    fails = n - counts.get("ok", 0)
    lo, hi = wilson_interval(fails, n)
    out = {"rows": n, "status_counts": counts, "failure_rate": fails / n,
           "failure_rate_ci95_wilson": [lo, hi],
           "run_wall_time_s": {"sum": float(df["wall_time_s"].sum()),
                               "mean": float(df["wall_time_s"].mean()),
                               "max": float(df["wall_time_s"].max())},
           "workers_used": sorted(map(str, df["worker"].unique()))}
    if defn.kind == "reach-map":
        ok = df[df["success"]]
        out["feasible"] = int(len(ok))
        out["cost_min"] = float(ok["cost"].min()) if len(ok) else None
        out["cost_median"] = float(ok["cost"].median()) if len(ok) else None
    else:
        for col in ("ee_error_max", "max_rotor_speed"):
            v = df[col].dropna()
            out[col] = {"median": float(v.median()), "p95": float(v.quantile(0.95)),
                        "max": float(v.max())} if len(v) else None
    return out


#: Every figure a study may write (a new report drops those it does not write again).
FIGURE_NAMES = ("histograms.png", "stability.png", "reach_slices.png", "reach_map.html")


def write_figures(defn: StudyDefinition, df, out_dir: Path) -> list[Path]:
    if len(df) == 0:
        return []
    import matplotlib

    matplotlib.use("Agg")
    if defn.kind == "reach-map":
        return [_reach_slices(df, out_dir / "reach_slices.png"),
                *_reach_viewer(df, out_dir / "reach_map.html")]
    paths = [_histograms(defn, df, out_dir / "histograms.png")]
    if defn.kind == "gains":
        paths.append(_stability(defn, df, out_dir / "stability.png"))
    return paths


def _histograms(defn, df, path: Path) -> Path:
    import matplotlib.pyplot as plt

    cols = [("ee_error_max", "end-effector error, max (m)"),
            ("track_x_max", "X tracking, max |e| (m)"), ("track_y_max", "Y, max |e| (m)"),
            ("track_z_max", "Z, max |e| (m)"), ("track_psi_max", "psi, max |e| (rad)"),
            ("track_th1_max", "th1, max |e| (rad)"), ("track_th2_max", "th2, max |e| (rad)"),
            ("max_rotor_speed", "max rotor speed (rad/s)")]
    fig, axes = plt.subplots(3, 3, figsize=(12, 9))
    for ax, (col, label) in zip(axes.ravel(), cols):
        v = df.loc[df["status"] != "diverged", col].dropna().to_numpy()
        if v.size:
            ax.hist(v, bins=min(50, max(5, int(np.sqrt(v.size)))), color="tab:blue")
        ax.set_xlabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
    n = len(df)
    fails = int((df["status"] != "ok").sum())
    lo, hi = wilson_interval(fails, n)
    ax = axes.ravel()[-1]
    counts = df["status"].value_counts()
    ax.bar(counts.index.astype(str), counts.to_numpy(), color="tab:gray")
    ax.set_title(f"failure rate {fails / n:.3g} (95 % Wilson CI {lo:.3g}-{hi:.3g}), n={n}",
                 fontsize=8)
    fig.suptitle(f"{defn.kind} study {defn.study_id}: "
                 + ", ".join(f.text() for f in defn.factors), fontsize=9)
    fig.tight_layout()
    savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def _stability(defn, df, path: Path) -> Path:
    import matplotlib.pyplot as plt

    names = [f.name for f in defn.factors][:2]
    fig, ax = plt.subplots(figsize=(6, 5))
    ok = (df["status"] == "ok").to_numpy()
    xs = df[names[0]].to_numpy()
    ys = df[names[1]].to_numpy() if len(names) > 1 else np.zeros(len(df))
    ax.scatter(xs[ok], ys[ok], c="tab:green", marker="o", s=25, label="ok")
    ax.scatter(xs[~ok], ys[~ok], c="tab:red", marker="x", s=25, label="diverged/saturated")
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1] if len(names) > 1 else "")
    ax.legend(fontsize=8)
    ax.set_title("stability region (paper scenario)", fontsize=9)
    fig.tight_layout()
    savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def _reach_slices(df, path: Path) -> Path:
    import matplotlib.pyplot as plt

    levels = np.unique(df["z"].to_numpy())
    if len(levels) > 6:
        levels = levels[np.linspace(0, len(levels) - 1, 6).round().astype(int)]
    ok = df["success"].to_numpy(bool)
    cost = df["cost"].to_numpy(float)
    vmin, vmax = (np.nanmin(cost[ok]), np.nanmax(cost[ok])) if ok.any() else (0.0, 1.0)
    cols = min(3, len(levels))
    rows = -(-len(levels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    sc = None
    for ax, z in zip(axes.ravel(), levels):
        sel = np.isclose(df["z"].to_numpy(), z)
        good, bad = sel & ok, sel & ~ok
        sc = ax.scatter(df["x"][good], df["y"][good], c=cost[good], cmap="viridis",
                        vmin=vmin, vmax=vmax, marker="s", s=40)
        ax.scatter(df["x"][bad], df["y"][bad], c="tab:red", marker="x", s=20)
        ax.set_title(f"z = {z:.3g} m: {int(good.sum())}/{int(sel.sum())} feasible", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    for ax in axes.ravel()[len(levels):]:
        ax.axis("off")
    if sc is not None:
        fig.colorbar(sc, ax=axes.ravel().tolist(), label="cost J (red x: not reached)")
    savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def _reach_viewer(df, path: Path) -> list[Path]:
    """Meshcat standalone page: the vehicle at the start, targets coloured by cost."""
    try:
        import meshcat.geometry as mg
        from matplotlib import colormaps

        from ..viewer import configuration, recording_visualizer, show_configuration
        from ..viewer.scene import frame_camera
    except ImportError:
        return []
    vis = recording_visualizer()
    show_configuration(vis, configuration(position=(0.0, 0.0, 0.0)))
    ok = df["success"].to_numpy(bool)
    pts = df[["x", "y", "z"]].to_numpy(float)
    cost = df["cost"].to_numpy(float)
    colors = np.tile([1.0, 0.0, 0.0], (len(df), 1))
    if ok.any():
        c = cost[ok]
        span = max(np.ptp(np.log10(c)), 1e-12) if np.all(c > 0) else max(np.ptp(c), 1e-12)
        s = (np.log10(c) - np.log10(c).min()) / span if np.all(c > 0) else (c - c.min()) / span
        colors[ok] = colormaps["viridis"](s)[:, :3]
    vis["/meshcat/study/targets"].set_object(
        mg.PointCloud(pts.T.astype(np.float32), colors.T.astype(np.float32), size=0.03))
    frame_camera(vis, np.vstack([pts, np.zeros((1, 3))]))  # the targets and the vehicle
    write_bytes(path, vis.static_html().encode("utf-8"))
    return [path]
