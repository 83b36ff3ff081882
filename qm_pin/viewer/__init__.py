"""3-D browser viewer of the system on Meshcat (Pinocchio's ``MeshcatVisualizer``).

Two outputs, the same scene (see :mod:`qm_pin.viewer.scene` for what is drawn, in the
inertial frame I, metres):

* a standalone HTML file that plays offline from ``file://`` (no server, no network)::

      from qm_pin.viewer import export_html
      export_html("results.npz", "results.html", speed=1.0)   # or a dict of arrays

* a live Meshcat server bound to 127.0.0.1 (:func:`start_live`), as ``qm-pin view`` runs.

Results files follow the contract of :mod:`qm_pin.viewer.results`.  Angles given to
:func:`configuration` are in radians (the command line takes degrees).
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin

from ..infra import checks as C
from ..infra.atomic import OutputError, write_text
from ..model.kinematics import R_IB_from_euler
from ..model.params import TABLE_II, Params
from .animation import DEFAULT_FPS, play_motion
from .recording import RecordingWindow
from .results import (Motion, ResultsError, ResultsSource, check_playback, load_motion,
                      select_frames)
from .scene import Scene, build_scene, frame_camera, robot_points
from .server import LOOPBACK, MeshcatServer, start_server

__all__ = ["DEFAULT_FPS", "Motion", "ResultsError", "configuration", "export_html",
           "configuration_html", "load_motion", "select_frames", "show_configuration",
           "show_motion", "start_live", "recording_visualizer", "HOVER_POSITION"]

#: Where :func:`configuration` puts the body by default (I, m): clear of the ground grid.
HOVER_POSITION = (0.0, 0.0, 0.5)
#: Largest joint or attitude angle :func:`configuration` accepts, rad (two turns).
MAX_ANGLE = 4 * math.pi


def configuration(th1: float = 0.0, th2: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
                  yaw: float = 0.0, position=HOVER_POSITION) -> np.ndarray:
    """Pinocchio q (9,) from joint angles and ZYX attitude, all in rad; position in I, m."""
    th1, th2, roll, pitch, yaw = (
        C.number(name, value, -MAX_ANGLE, MAX_ANGLE, unit="rad")
        for name, value in zip(("th1", "th2", "roll", "pitch", "yaw"),
                               (th1, th2, roll, pitch, yaw)))
    position = C.vector("position", position, 3)
    R = np.asarray(R_IB_from_euler(roll, pitch, yaw), dtype=float)
    quat = pin.Quaternion(R).coeffs()  # x, y, z, w
    return np.concatenate([np.asarray(position, dtype=float), quat, [th1, th2]])


def recording_visualizer() -> meshcat.Visualizer:
    """A meshcat Visualizer with no server; ``static_html()`` gives the standalone page."""
    return meshcat.Visualizer(window=RecordingWindow())


def show_configuration(vis: meshcat.Visualizer, q: np.ndarray, params: Params = TABLE_II,
                       frames: bool = False, thrust: np.ndarray | None = None) -> Scene:
    """Draw the system at configuration ``q`` (optional thrusts, N) and frame the camera."""
    q = C.vector("q", q, 9)
    scene = build_scene(vis, params, frames=frames)
    scene.display(q, thrust)
    frame_camera(vis, robot_points(scene.robot, q, params))
    return scene


def show_motion(vis: meshcat.Visualizer, results: ResultsSource, speed: float = 1.0,
                fps: float = DEFAULT_FPS, params: Params = TABLE_II, frames: bool = False,
                play: bool = True, follow: bool = False) -> Motion:
    """Draw a results file (path or arrays) on ``vis`` and load it as an animation.

    ``follow``: the camera follows the vehicle (orbit centre on the body, robot framed).
    """
    motion = results if isinstance(results, Motion) else load_motion(results, params)
    if motion.urdf_xml is None:
        scene = build_scene(vis, params, frames=frames)
    else:                           # another vehicle: its own URDF meshes and thrusters
        from .scene import Rotors, urdf_robot

        scene = build_scene(vis, params, frames=frames, robot=urdf_robot(motion.urdf_xml),
                            rotors=Rotors(motion.rotor_positions, motion.rotor_axes))
    play_motion(scene, motion, fps=fps, speed=speed, play=play, follow=follow)
    return motion


def _write(vis: meshcat.Visualizer, html_path: str | Path) -> Path:
    """The standalone page, written atomically (:mod:`qm_pin.infra.atomic`)."""
    path = Path(html_path)
    try:
        return write_text(path, vis.static_html())
    except OutputError as exc:
        raise ResultsError(str(exc)) from None


def export_html(results: ResultsSource | Motion, html_path: str | Path, speed: float = 1.0,
                fps: float = DEFAULT_FPS, params: Params = TABLE_II,
                frames: bool = False, follow: bool = False) -> Path:
    """Write one standalone HTML file that plays ``results`` offline; returns its path.

    ``results`` is a results-file path, a mapping of arrays with the same keys, or a
    :class:`Motion`.  The page needs no server and no network (open it with any browser).
    ``follow``: the camera follows the vehicle.
    """
    check_playback(speed, fps)
    C.output_file("html_path", html_path)
    vis = recording_visualizer()
    show_motion(vis, results, speed=speed, fps=fps, params=params, frames=frames,
                follow=follow)
    return _write(vis, html_path)


def configuration_html(q: np.ndarray, html_path: str | Path, params: Params = TABLE_II,
                       frames: bool = False) -> Path:
    """Write a standalone HTML page of the system at configuration ``q``."""
    C.output_file("html_path", html_path)
    vis = recording_visualizer()
    show_configuration(vis, q, params, frames=frames)
    return _write(vis, html_path)


def start_live(host: str = LOOPBACK, port: int | None = None
               ) -> tuple[MeshcatServer, meshcat.Visualizer]:
    """Start a Meshcat server on ``host``:``port`` and connect a Visualizer to it."""
    server = start_server(host, port)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own URL banner
            vis = meshcat.Visualizer(zmq_url=server.zmq_url)
    except BaseException:
        server.stop()
        raise
    return server, vis
