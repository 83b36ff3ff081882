"""Results files for the viewer: load, validate and subsample a motion.

Contract of a results file (NumPy ``.npz``), all in SI units, positions in the inertial
frame I (Z up):

* ``t`` (K,) time, s, strictly increasing -- required;
* ``q`` (K, 9) Pinocchio configurations ``[x y z qx qy qz qw th1 th2]`` -- required;
* ``ee_position`` (K, 3) actual end-effector path in I, m (computed from ``q`` with the
  Pinocchio frame ``ee`` when absent);
* ``ee_desired`` (K, 3) desired end-effector path in I, m;
* ``targets`` (M, 3) and ``via_points`` (M, 3) markers in I, m;
* ``thrust`` (K or K-1, 4) rotor thrusts, N (an optimiser has one fewer control row than
  time rows: the last row is held), or ``rotor_speed`` (K, 4) rad/s with thrust
  ``Params.b * W**2``.  ``thrust`` wins when both are present.

Another vehicle (any URDF with thrusters: what ``qm-pin optimize --urdf/--vehicle`` writes)
adds ``urdf_xml`` (the URDF text, drawn with its own meshes), ``thruster_position_B`` and
``thruster_axis_B`` (n, 3) (rotor centres and thrust axes in the base frame B, m); then ``q``
is (K, nq) of that URDF on a free-flyer root, ``thrust`` (K or K-1, n) and ``ee_position``
is required.

Other arrays (``v``, ``joint_torque``, ``desired``, ...) are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from ..infra import checks as C
from ..infra.errors import InputError, QmPinError
from ..model.params import TABLE_II, Params
from ..model.robot import NQ, load_robot


class ResultsError(QmPinError):
    """A results file cannot be shown: the message names the file, the array and the fix."""


@dataclass(frozen=True)
class Motion:
    """A validated motion, ready to draw (frames and units as in the module docstring)."""

    t: np.ndarray  #: (K,) time, s
    q: np.ndarray  #: (K, 9) configurations, unit quaternions
    ee_position: np.ndarray  #: (K, 3) end-effector path in I, m
    ee_desired: np.ndarray | None = None  #: (K, 3) desired end-effector path in I, m
    targets: np.ndarray | None = None  #: (M, 3) target markers in I, m
    via_points: np.ndarray | None = None  #: (M, 3) via-point markers in I, m
    thrust: np.ndarray | None = None  #: (K, n) rotor thrusts, N
    urdf_xml: str | None = None  #: another vehicle's URDF (None: the paper's, from Params)
    rotor_positions: np.ndarray | None = None  #: (n, 3) rotor centres in B, m (other vehicle)
    rotor_axes: np.ndarray | None = None  #: (n, 3) thrust axes in B (other vehicle)

    @property
    def duration(self) -> float:
        """t[-1] - t[0], s."""
        return float(self.t[-1] - self.t[0])


ResultsSource = str | Path | Mapping[str, Any]


def load_motion(source: ResultsSource, params: Params = TABLE_II) -> Motion:
    """Validated :class:`Motion` from a results file path or a mapping of arrays."""
    if not isinstance(source, (str, Path, Mapping)) or isinstance(source, bool):
        raise ResultsError(f"results must be a path of an .npz file or a mapping of arrays, "
                           f"got {type(source).__name__}")
    C.instance("params", params, Params, "a qm_pin.model.params.Params")
    name = "results" if isinstance(source, Mapping) else str(source)
    arrays = dict(source) if isinstance(source, Mapping) else _read_npz(Path(source))
    t = _time(arrays, name)
    k = len(t)
    if "urdf_xml" in arrays:
        return _other_vehicle(arrays, name, t)
    q = _configurations(arrays, name, k)
    ee = _optional(arrays, "ee_position", name, (k, 3), "m, end-effector path in I")
    if ee is None:
        ee = ee_path(q, params)
    return Motion(
        t=t, q=q, ee_position=ee,
        ee_desired=_optional(arrays, "ee_desired", name, (k, 3), "m, desired path in I"),
        targets=_markers(arrays, "targets", name),
        via_points=_markers(arrays, "via_points", name),
        thrust=_thrust(arrays, name, k, params),
    )


def _other_vehicle(arrays: Mapping[str, Any], name: str, t: np.ndarray) -> Motion:
    """A motion of a URDF vehicle with its own thrusters (see the module docstring)."""
    from ..model.robot import build_model_from_xml

    k = len(t)
    xml = str(np.asarray(arrays["urdf_xml"]))
    nq = build_model_from_xml(xml, f"{name}: 'urdf_xml'").nq
    positions = _markers(arrays, "thruster_position_B", name)
    axes = _markers(arrays, "thruster_axis_B", name)
    if positions is None or axes is None or positions.shape != axes.shape:
        raise ResultsError(f"{name}: a URDF vehicle needs 'thruster_position_B' and "
                           "'thruster_axis_B' of the same shape (n, 3)")
    q = _configurations(arrays, name, k, nq)
    ee = _optional(arrays, "ee_position", name, (k, 3), "m, end-effector path in I")
    if ee is None:
        raise ResultsError(f"{name}: a URDF vehicle needs 'ee_position' (K, 3), m in I")
    return Motion(t=t, q=q, ee_position=ee,
                  ee_desired=_optional(arrays, "ee_desired", name, (k, 3), "m, desired path"),
                  targets=_markers(arrays, "targets", name),
                  via_points=_markers(arrays, "via_points", name),
                  thrust=_thrust(arrays, name, k, None, len(positions)),
                  urdf_xml=xml, rotor_positions=positions, rotor_axes=axes)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file (one-line errors for missing or foreign files)."""
    from ..infra.checks import read_npz

    if not path.exists():
        raise ResultsError(f"results file {path} not found (run qm-pin simulate or "
                           "qm-pin optimize first, or give the right path)")
    return read_npz(path, "results file", ResultsError)


def _array(arrays: Mapping[str, Any], key: str, name: str) -> np.ndarray:
    try:
        return np.asarray(arrays[key], dtype=float)
    except (TypeError, ValueError):
        raise ResultsError(f"{name}: array '{key}' is not numeric") from None


def _check_finite(a: np.ndarray, key: str, name: str) -> None:
    bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise ResultsError(f"{name}: '{key}' has NaN or infinite values from row {row} "
                           f"({int(bad.sum())} bad row(s)); cut the motion before that row")


def _time(arrays: Mapping[str, Any], name: str) -> np.ndarray:
    for key in ("t", "q"):
        if key not in arrays:
            raise ResultsError(f"{name}: no array '{key}' (a results file needs t (K,) in s "
                               f"and q (K,9) configurations); found: "
                               f"{', '.join(sorted(arrays)) or 'nothing'}")
    t = _array(arrays, "t", name)
    if t.ndim != 1 or len(t) < 1:
        raise ResultsError(f"{name}: 't' must have shape (K,) with K >= 1, got {t.shape}")
    _check_finite(t, "t", name)
    steps = np.diff(t)
    if (steps <= 0).any():
        row = int(np.argmax(steps <= 0)) + 1
        raise ResultsError(f"{name}: 't' must be strictly increasing (row {row}: "
                           f"{t[row]} after {t[row - 1]})")
    return t


def _configurations(arrays: Mapping[str, Any], name: str, k: int, nq: int = NQ) -> np.ndarray:
    q = _array(arrays, "q", name)
    if q.shape != (k, nq):
        layout = "[x y z qx qy qz qw th1 th2]" if nq == NQ else "[x y z qx qy qz qw joints]"
        raise ResultsError(f"{name}: 'q' must have shape ({k}, {nq}) "
                           f"{layout} to match t, got {q.shape}")
    _check_finite(q, "q", name)
    norms = np.linalg.norm(q[:, 3:7], axis=1)
    if (norms < 1e-6).any():
        row = int(np.argmax(norms < 1e-6))
        raise ResultsError(f"{name}: 'q' row {row} has a zero quaternion (qx qy qz qw = "
                           "columns 3..6); write unit quaternions")
    q = q.copy()
    q[:, 3:7] /= norms[:, None]
    return q


def _optional(arrays: Mapping[str, Any], key: str, name: str, shape: tuple[int, ...],
              what: str) -> np.ndarray | None:
    if key not in arrays:
        return None
    a = _array(arrays, key, name)
    if a.shape != shape:
        raise ResultsError(f"{name}: '{key}' ({what}) must have shape {shape}, got {a.shape}")
    _check_finite(a, key, name)
    return a


def _markers(arrays: Mapping[str, Any], key: str, name: str) -> np.ndarray | None:
    if key not in arrays:
        return None
    a = _array(arrays, key, name)
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ResultsError(f"{name}: '{key}' must have shape (M, 3) (points in I, m), "
                           f"got {a.shape}")
    if len(a):
        _check_finite(a, key, name)
    return a


def _thrust(arrays: Mapping[str, Any], name: str, k: int, params: Params | None,
            n: int = 4) -> np.ndarray | None:
    """(K, n) thrusts in N from 'thrust' (K or K-1 rows) or 'rotor_speed' (K rows, rad/s)."""
    if "thrust" in arrays:
        f = _array(arrays, "thrust", name)
        if f.ndim != 2 or f.shape[1] != n or len(f) not in (k, k - 1) or len(f) == 0:
            raise ResultsError(f"{name}: 'thrust' (N) must have shape ({k}, {n}) or "
                               f"({k - 1}, {n}), got {f.shape}")
        _check_finite(f, "thrust", name)
        return np.vstack([f, f[-1:]]) if len(f) == k - 1 else f
    if params is None:
        return None
    w = _optional(arrays, "rotor_speed", name, (k, 4), "rad/s")
    return None if w is None else params.b * w ** 2


def ee_path(q: np.ndarray, params: Params = TABLE_II) -> np.ndarray:
    """(K, 3) position in I of the Pinocchio frame 'ee' for each configuration, m."""
    robot = load_robot(params)
    data = robot.data()
    fid = robot.frame_id("ee")
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(robot.model, data, qi)
        out[i] = data.oMf[fid].translation
    return out


#: Playback ranges and ceiling (docs/reliability.md): speed factor, keyframes per second of
#: playback, keyframes of one animation.
MIN_SPEED, MAX_SPEED = 1e-3, 1e3
MAX_FPS = 240.0
MAX_FRAMES = 100_000


def check_playback(speed: Any, fps: Any) -> tuple[float, float]:
    """(speed, fps) within their ranges, else ResultsError naming the field."""
    try:
        return (C.number("speed", speed, MIN_SPEED, MAX_SPEED),
                C.number("fps", fps, 0.0, MAX_FPS, lo_open=True, unit="frames/s"))
    except InputError as exc:
        raise ResultsError(str(exc)) from None


def select_frames(t: np.ndarray, fps: float, speed: float = 1.0) -> np.ndarray:
    """Indices of the rows of ``t`` to use as animation keyframes.

    Playback time is ``(t - t[0]) / speed`` (s).  Rows are kept at most ``fps`` per second of
    playback (the nearest row at or after each frame instant), the first and last rows
    always; a motion sampled more coarsely keeps every row (Meshcat interpolates).
    """
    check_playback(speed, fps)
    playback = (t - t[0]) / speed
    n = playback[-1] * fps
    if n > MAX_FRAMES:
        raise ResultsError(f"{playback[-1]:.3g} s of playback at {fps:g} frames/s would need "
                           f"{n:.3g} keyframes; the ceiling is {MAX_FRAMES}: raise --speed or "
                           "lower --fps")
    grid = np.arange(0.0, playback[-1], 1.0 / fps)
    idx = np.searchsorted(playback, grid - 1e-12)
    idx = np.unique(np.concatenate([idx[idx < len(t)], [0, len(t) - 1]]))
    return idx.astype(int)
