"""A motion as a Meshcat animation (meshcat.animation.Animation), played by Meshcat's controls.

Keyframes are the rows kept by :func:`qm_pin.viewer.results.select_frames` (at most ``fps``
per second of playback).  A row at time ``t`` (s) is keyed at playback time
``(t - t[0]) / speed``: ``speed = 1`` is real time, 2 twice as fast.  Meshcat interpolates
between keyframes and shows play / pause / reset, a time scrubber and a time scale under
"Animations" in its control panel.
"""

from __future__ import annotations

import numpy as np
from meshcat.animation import Animation

from .results import Motion, select_frames
from .scene import COLORS, Scene, draw_line, draw_markers, frame_camera, robot_points

#: Default keyframe rate of the animation, frames per second of playback.
DEFAULT_FPS = 30


def draw_motion(scene: Scene, motion: Motion) -> None:
    """Static overlays of a motion: both end-effector paths, targets, via-points, camera."""
    vis = scene.vis
    draw_line(vis, "ee_path", motion.ee_position, COLORS["ee_path"])
    pts = [motion.ee_position, motion.q[:, :3]]
    if motion.ee_desired is not None:
        draw_line(vis, "ee_desired", motion.ee_desired, COLORS["ee_desired"])
        pts.append(motion.ee_desired)
    for name in ("targets", "via_points"):
        markers = getattr(motion, name)
        if markers is not None and len(markers):
            draw_markers(vis, name, markers, COLORS[name])
            pts.append(markers)
    if scene.rotors is None:
        pts.append(robot_points(scene.robot, motion.q[0], scene.robot.params))
    else:
        pts.append(robot_points(scene.robot, motion.q[0], rotors=scene.rotors))
    frame_camera(vis, np.vstack(pts))


def build_animation(scene: Scene, motion: Motion, fps: float = DEFAULT_FPS,
                    speed: float = 1.0) -> tuple[Animation, np.ndarray]:
    """The animation of ``motion`` on ``scene`` and the row indices used as keyframes."""
    idx = select_frames(motion.t, fps, speed)
    anim = Animation(default_framerate=fps)
    for i in idx:
        key = float((motion.t[i] - motion.t[0]) / speed * fps)  # in frames of 1/fps s
        thrust = None if motion.thrust is None else motion.thrust[i]
        with anim.at_frame(scene.vis, key) as frame:
            scene.display(motion.q[i], thrust, target=frame)
    return anim, idx


def play_motion(scene: Scene, motion: Motion, fps: float = DEFAULT_FPS, speed: float = 1.0,
                play: bool = True, repetitions: int = 1) -> np.ndarray:
    """Draw ``motion`` on ``scene`` and load it as Meshcat's animation; returns the rows used."""
    draw_motion(scene, motion)
    thrust0 = None if motion.thrust is None else motion.thrust[0]
    scene.display(motion.q[0], thrust0)
    anim, idx = build_animation(scene, motion, fps, speed)
    scene.vis.set_animation(anim, play=play, repetitions=repetitions)
    return idx
