"""The Meshcat scene of the system: robot, inertial frame, ground grid, paths, markers, thrusts.

Everything is drawn in the inertial frame I (Z up, metres).  Scene paths, under the
visualizer's root ``/meshcat``:

* ``pinocchio/visuals/<geometry>`` the URDF's visuals (hector mesh ``base_0``, rods
  ``link0_0``, ``link1_0``, ``link2_0``), placed by Pinocchio's ``MeshcatVisualizer``;
* ``pinocchio/frames/<frame>`` triads of the body, joint and end-effector frames (option);
* ``qm_pin/inertial_frame`` triad of I; ``qm_pin/ground`` grid on Z = 0;
* ``qm_pin/ee_path`` actual end-effector path (orange line); ``qm_pin/ee_desired``
  desired path (cyan line); ``qm_pin/targets/<i>`` (red) and ``qm_pin/via_points/<i>``
  (yellow) spheres;
* ``qm_pin/rotors`` follows B; ``qm_pin/rotors/rotor<j>`` sits at rotor j (geometry.md:
  1 (+d,0,0), 2 (0,-d,0), 3 (-d,0,0), 4 (0,+d,0) in B); its ``shaft`` is scaled along +z_B
  to the arrow length ``THRUST_SCALE * F_j`` and its ``head`` rides on the tip.

Meshcat 0.3.2 aims its orbit camera at the world origin whatever the transform of
``/Cameras/default``, so :func:`frame_camera` moves the scene root ``/meshcat`` by minus the
point of interest and sets the camera position through ``/Cameras/default/rotated/<object>``.
"""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from ..params import TABLE_II, Params
from ..robot import Robot, load_robot

#: Arrow length per newton of thrust, m/N (hover, ~1.5 N per rotor, gives ~0.15 m).
THRUST_SCALE = 0.1
SHAFT_RADIUS = 0.006  # m
HEAD_LENGTH, HEAD_RADIUS = 0.03, 0.015  # m
MARKER_RADIUS = 0.02  # m
GRID_HALF, GRID_STEP = 2.0, 0.25  # m
FRAME_AXIS = 0.1  # m, triads of the model frames
COLORS = {"ee_path": 0xff7f0e, "ee_desired": 0x17becf, "targets": 0xd62728,
          "via_points": 0xffd700, "thrust": 0x2ca02c, "ground": 0x888888}
#: Frames drawn as triads with ``frames=True``.
TRIAD_FRAMES = ("base", "joint1", "joint2", "ee")
ROOT = "qm_pin"


def rotor_positions(params: Params = TABLE_II) -> np.ndarray:
    """(n, 3) rotor centres in B, m: the paper's layout (:func:`qm_pin.thrusters.paper_layout`)."""
    from ..thrusters import paper_layout

    return np.array([t.position_B for t in paper_layout(params).thrusters], dtype=float)


class _Placed(mg.Geometry):
    """A meshcat geometry with a fixed placement ``matrix`` (4x4, three.js Y-up local)."""

    def __init__(self, inner: mg.Geometry, matrix: np.ndarray) -> None:
        super().__init__()
        self.inner, self.matrix = inner, matrix
        self.uuid = inner.uuid

    def lower(self, object_data):
        return self.inner.lower(object_data)

    def intrinsic_transform(self) -> np.ndarray:
        # meshcat flattens row-major; three.js reads column-major: hand it the transpose.
        return self.matrix.T


def _along_z(inner: mg.Geometry, length: float) -> _Placed:
    """A Y-axis three.js solid of height ``length`` turned onto +Z, from z = 0 to ``length``."""
    return _Placed(inner, tf.translation_matrix([0, 0, length / 2]) @ tf.rotation_matrix(
        np.pi / 2, [1, 0, 0]))


@dataclass(frozen=True)
class Rotors:
    """Where the thrust arrows sit: rotor centres (n, 3, m) and unit thrust axes in B."""

    positions_B: np.ndarray
    axes_B: np.ndarray

    @property
    def n(self) -> int:
        return len(self.positions_B)


def paper_rotors(params: Params = TABLE_II) -> Rotors:
    """The paper's four rotors (:func:`qm_pin.thrusters.paper_layout`), thrust along +z_B."""
    from ..thrusters import paper_layout

    axes = np.array([t.axis_B for t in paper_layout(params).thrusters], dtype=float)
    return Rotors(rotor_positions(params), axes)


@dataclass
class Scene:
    """A drawn system on one meshcat ``Visualizer`` (live server or recording window)."""

    vis: meshcat.Visualizer
    robot: Robot
    viz: MeshcatVisualizer
    frames: bool = False
    rotors: Rotors | None = None

    def display(self, q: np.ndarray, thrust: np.ndarray | None = None, target=None) -> None:
        """Place the robot at ``q`` and the thrust arrows (N, n values or None: hidden)."""
        target = self.vis if target is None else target
        saved, self.viz.viewer = self.viz.viewer, target
        try:
            self.viz.display(q)
        finally:
            self.viz.viewer = saved
        _place_rotors(target, q, thrust, 4 if self.rotors is None else self.rotors.n)


def urdf_robot(xml: str) -> Robot:
    """A Robot (model and visual meshes, package:// paths through package_dirs) of a URDF text
    on a free-flyer root, for drawing another vehicle (``params`` None)."""
    from ..robot import build_model_from_xml, build_visual_model

    model = build_model_from_xml(xml, "the vehicle's URDF")
    return Robot(model=model, params=None, urdf_xml=xml,
                 visual_model=build_visual_model(model, xml))


def build_scene(vis: meshcat.Visualizer, params: Params = TABLE_II,
                frames: bool = False, robot: Robot | None = None,
                rotors: Rotors | None = None) -> Scene:
    """Robot, inertial frame, ground grid and rotor arrows on ``vis``.

    Default: the paper's vehicle of ``params``; another vehicle gives its ``robot``
    (:func:`urdf_robot`) and ``rotors``.
    """
    robot = load_robot(params, with_visuals=True) if robot is None else robot
    viz = MeshcatVisualizer(robot.model, visual_model=robot.visual_model)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName="pinocchio")
    if frames:
        names = [n for n in TRIAD_FRAMES if robot.model.existFrame(n)]
        ids = [robot.frame_id(name) for name in names]
        viz.displayFrames(True, frame_ids=ids, axis_length=FRAME_AXIS, axis_width=3)
    vis["/Grid"].set_property("visible", False)  # meshcat's grid: ours is under /meshcat
    vis["/Axes"].set_property("visible", False)
    vis[f"{ROOT}/inertial_frame"].set_object(mg.triad(0.3))
    _draw_ground(vis)
    if rotors is None:
        _draw_rotors(vis, params)
    else:
        _draw_rotors(vis, params, rotors)
    return Scene(vis=vis, robot=robot, viz=viz, frames=frames, rotors=rotors)


def _draw_ground(vis: meshcat.Visualizer) -> None:
    ticks = np.arange(-GRID_HALF, GRID_HALF + 1e-9, GRID_STEP)
    seg = []
    for c in ticks:
        seg += [[c, -GRID_HALF, 0], [c, GRID_HALF, 0], [-GRID_HALF, c, 0], [GRID_HALF, c, 0]]
    pts = np.asarray(seg, dtype=np.float32).T
    vis[f"{ROOT}/ground"].set_object(mg.LineSegments(
        mg.PointsGeometry(pts), mg.LineBasicMaterial(color=COLORS["ground"])))


def _z_onto(axis: np.ndarray) -> np.ndarray:
    """4x4 rotation taking +z onto the unit vector ``axis`` (identity for +z)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    c = float(a[2])
    k = np.cross([0.0, 0.0, 1.0], a)
    s_ = float(np.linalg.norm(k))
    if s_ < 1e-12:
        return np.eye(4) if c > 0 else tf.rotation_matrix(np.pi, [1, 0, 0])
    return tf.rotation_matrix(float(np.arctan2(s_, c)), k / s_)


def _draw_rotors(vis: meshcat.Visualizer, params: Params, rotors: Rotors | None = None) -> None:
    material = mg.MeshLambertMaterial(color=COLORS["thrust"])
    if rotors is None:
        placements = [tf.translation_matrix(p) for p in rotor_positions(params)]
    else:
        placements = [tf.translation_matrix(p) @ _z_onto(a)
                      for p, a in zip(rotors.positions_B, rotors.axes_B, strict=True)]
    for j, M in enumerate(placements, start=1):
        node = vis[f"{ROOT}/rotors/rotor{j}"]
        node.set_transform(M)
        node["shaft"].set_object(_along_z(mg.Cylinder(1.0, SHAFT_RADIUS), 1.0), material)
        node["head"].set_object(
            _along_z(mg.Cylinder(HEAD_LENGTH, radiusTop=0.0, radiusBottom=HEAD_RADIUS),
                     HEAD_LENGTH), material)


def arrow_lengths(thrust: np.ndarray | None, n: int = 4) -> np.ndarray:
    """Arrow lengths, m, for n thrusts in N (negative thrusts drawn as a stub)."""
    if thrust is None:
        return np.full(n, 1e-4)
    return np.maximum(THRUST_SCALE * np.asarray(thrust, dtype=float), 1e-4)


def _place_rotors(target, q: np.ndarray, thrust: np.ndarray | None, n: int = 4) -> None:
    """Rotor group on B's pose; shafts scaled and heads moved to the thrust lengths."""
    target[f"{ROOT}/rotors"].set_transform(pin.XYZQUATToSE3(q[:7]).homogeneous)
    for j, length in enumerate(arrow_lengths(thrust, n), start=1):
        node = target[f"{ROOT}/rotors/rotor{j}"]
        if isinstance(target, meshcat.Visualizer):
            node["shaft"].set_transform(np.diag([1.0, 1.0, length, 1.0]))
            node["head"].set_transform(tf.translation_matrix([0, 0, length]))
        else:  # an animation frame: keyframe the scale (vector3) and the tip position
            node["shaft"].set_property("scale", "vector3", [1.0, 1.0, float(length)])
            node["head"].set_property("position", "vector3", [0.0, 0.0, float(length)])


def draw_line(vis: meshcat.Visualizer, name: str, points: np.ndarray, color: int,
              max_points: int = 2000) -> None:
    """A polyline through ``points`` (N, 3) in I, m (thinned to ``max_points``)."""
    step = max(1, int(np.ceil(len(points) / max_points)))
    pts = np.vstack([points[::step], points[-1:]]).astype(np.float32).T
    vis[f"{ROOT}/{name}"].set_object(mg.Line(mg.PointsGeometry(pts),
                                             mg.LineBasicMaterial(color=color, linewidth=3)))


def draw_markers(vis: meshcat.Visualizer, name: str, points: np.ndarray, color: int) -> None:
    """One sphere per point (M, 3) in I, m."""
    material = mg.MeshLambertMaterial(color=color)
    for i, p in enumerate(np.asarray(points, dtype=float)):
        node = vis[f"{ROOT}/{name}/{i}"]
        node.set_object(mg.Sphere(MARKER_RADIUS), material)
        node.set_transform(tf.translation_matrix(p))


def frame_camera(vis: meshcat.Visualizer, points: np.ndarray,
                 direction=(0.5, -1.4, 0.3), min_distance: float = 0.8) -> None:
    """Aim the camera at the centre of ``points`` (N, 3 in I, m) from ``direction``.

    The scene root is shifted so that the centre sits at the world origin, where meshcat
    0.3.2's orbit controls look; the camera distance grows with the extent of the points.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    extent = float(np.linalg.norm(hi - lo))
    dist = max(min_distance, 0.9 * extent)
    d = np.asarray(direction, dtype=float)
    X, Y, Z = dist * d / np.linalg.norm(d)
    vis.set_transform(tf.translation_matrix(-centre))
    # /Cameras/default/rotated is turned Y-up -> Z-up: world (X, Y, Z) is local (X, Z, -Y).
    vis["/Cameras/default"].set_transform(np.eye(4))
    vis["/Cameras/default/rotated/<object>"].set_property("position", [X, Z, -Y])


def robot_points(robot: Robot, q: np.ndarray, params: Params = TABLE_II,
                 rotors: Rotors | None = None) -> np.ndarray:
    """Points that bound the robot at ``q`` (rotor tips and frames), in I, m."""
    data = robot.data()
    pin.framesForwardKinematics(robot.model, data, q)
    if rotors is not None:           # another vehicle: its rotors and every frame
        base = data.oMi[1]
        tips = [base.act(p) for p in np.asarray(rotors.positions_B) * 1.3]
        return np.array(tips + [f.translation for f in data.oMf])
    base = data.oMf[robot.frame_id("base")]
    tips = [base.act(p) for p in rotor_positions(params) * 1.3]
    frames = [data.oMf[robot.frame_id(n)].translation for n in TRIAD_FRAMES]
    return np.array(tips + frames)


def new_scene_visualizer(window) -> meshcat.Visualizer:
    """A meshcat Visualizer on ``window`` (a RecordingWindow or a live ViewerWindow)."""
    return meshcat.Visualizer(window=window)
