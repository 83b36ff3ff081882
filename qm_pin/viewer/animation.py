"""A motion as a Meshcat animation (meshcat.animation.Animation), played by Meshcat's controls.

Keyframes are the rows kept by :func:`qm_pin.viewer.results.select_frames` (at most ``fps``
per second of playback).  A row at time ``t`` (s) is keyed at playback time
``(t - t[0]) / speed``: ``speed = 1`` is real time, 2 twice as fast.  Meshcat interpolates
between keyframes and shows play / pause / reset, a time scrubber and a time scale under
"Animations" in its control panel.

With ``follow=True`` the camera follows the vehicle: the scene root ``/meshcat`` is keyed at
minus (the body's position + a fixed offset to the centre of the robot at t = 0); the root
shift makes that point the orbit centre (scene.py), so the robot stays framed at the centre
of the picture while the world moves past it.
"""

from __future__ import annotations

import meshcat.transformations as tf
import numpy as np
from meshcat.animation import Animation

from .results import Motion, select_frames
from .scene import (COLORS, DESIRED_OPACITY, DESIRED_RADIUS, HEAD_LENGTH, Scene, arrow_lengths,
                    draw_line, draw_markers, frame_camera, robot_points)

#: Default keyframe rate of the animation, frames per second of playback.
DEFAULT_FPS = 30


def draw_motion(scene: Scene, motion: Motion, follow: bool = False) -> np.ndarray | None:
    """Static overlays of a motion: both end-effector paths, targets, via-points, camera.

    The camera frames both paths, the body's path, the markers and the robot at 12 instants
    (the first and the last included).  With ``follow`` it frames the robot at t = 0 and
    returns the offset (I, m) from the body's position to the orbit centre, which the
    animation keeps.
    """
    vis = scene.vis
    draw_line(vis, "ee_path", motion.ee_position, COLORS["ee_path"])
    pts = [motion.ee_position, motion.q[:, :3]]
    if motion.ee_desired is not None:
        draw_line(vis, "ee_desired", motion.ee_desired, COLORS["ee_desired"],
                  radius=DESIRED_RADIUS, opacity=DESIRED_OPACITY)
        pts.append(motion.ee_desired)
    for name in ("targets", "via_points"):
        markers = getattr(motion, name)
        if markers is not None and len(markers):
            draw_markers(vis, name, markers, COLORS[name])
            pts.append(markers)
    rotors = scene.rotors
    if follow:  # the robot and its thrust arrows at t = 0
        arrow = 0.0 if motion.thrust is None else float(arrow_lengths(motion.thrust[0]).max())
        centre = frame_camera(vis, robot_points(scene.robot, motion.q[0], scene.robot.params,
                                                rotors=rotors, arrow=arrow + HEAD_LENGTH),
                              min_distance=0.0)
        return centre - motion.q[0, :3]
    rows = np.unique(np.linspace(0, len(motion.q) - 1, 12).astype(int))
    robots = [robot_points(scene.robot, motion.q[i], scene.robot.params, rotors=rotors)
              for i in rows]
    frame_camera(vis, np.vstack(pts + robots))
    return None


def build_animation(scene: Scene, motion: Motion, fps: float = DEFAULT_FPS,
                    speed: float = 1.0, follow: np.ndarray | None = None
                    ) -> tuple[Animation, np.ndarray]:
    """The animation of ``motion`` on ``scene`` and the row indices used as keyframes.

    ``follow``: an offset (3,) in I, m; the orbit centre is then keyed at the body's position
    plus that offset.
    """
    idx = select_frames(motion.t, fps, speed)
    anim = Animation(default_framerate=fps)
    for i in idx:
        key = float((motion.t[i] - motion.t[0]) / speed * fps)  # in frames of 1/fps s
        thrust = None if motion.thrust is None else motion.thrust[i]
        with anim.at_frame(scene.vis, key) as frame:
            scene.display(motion.q[i], thrust, target=frame)
            if follow is not None:  # the orbit centre p_B + offset (I, m) at the origin
                frame.set_transform(tf.translation_matrix(-(motion.q[i, :3] + follow)))
    return anim, idx


def play_motion(scene: Scene, motion: Motion, fps: float = DEFAULT_FPS, speed: float = 1.0,
                play: bool = True, repetitions: int = 1, follow: bool = False) -> np.ndarray:
    """Draw ``motion`` on ``scene`` and load it as Meshcat's animation; returns the rows used."""
    offset = draw_motion(scene, motion, follow)
    thrust0 = None if motion.thrust is None else motion.thrust[0]
    scene.display(motion.q[0], thrust0)
    anim, idx = build_animation(scene, motion, fps, speed, offset)
    scene.vis.set_animation(anim, play=play, repetitions=repetitions)
    return idx
