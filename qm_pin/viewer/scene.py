"""The Meshcat scene of the system: robot, inertial frame, ground grid, paths, markers, thrusts.

Everything is drawn in the inertial frame I (Z up, metres).  Scene paths, under the
visualizer's root ``/meshcat``:

* ``pinocchio/visuals/<geometry>`` the URDF's visuals (hector mesh ``base_0``, rods
  ``link0_0``, ``link1_0``, ``link2_0``), placed by Pinocchio's ``MeshcatVisualizer``;
* ``pinocchio/frames/<frame>`` triads of the body, joint and end-effector frames (option);
* ``qm_pin/inertial_frame`` triad of I; ``qm_pin/ground`` grid on Z = 0;
* ``qm_pin/ee_path`` actual end-effector path (orange tube, :data:`PATH_RADIUS`);
  ``qm_pin/ee_desired`` desired path (cyan tube); ``qm_pin/targets/<i>`` (red) and
  ``qm_pin/via_points/<i>`` (yellow) spheres;
* ``qm_pin/rotors`` follows B; ``qm_pin/rotors/rotor<j>`` sits at rotor j (docs/conventions.md:
  1 (+d,0,0), 2 (0,-d,0), 3 (-d,0,0), 4 (0,+d,0) in B); its ``shaft`` is scaled along +z_B
  to the arrow length ``THRUST_SCALE * F_j`` and its ``head`` rides on the tip.

The URDF's visuals keep their geometry; the viewer paints the arm's rods in
:data:`LINK_COLORS` (the URDF's orange arm would vanish against the orange path).

Camera.  Meshcat 0.3.2 aims its orbit camera at the world origin whatever the transform of
``/Cameras/default`` (its viewer has no ``set_cam_target``), so :func:`frame_camera` moves
the scene root ``/meshcat`` by minus the point of interest (the centre of the bounding box
of what is framed), which makes that point the orbit centre, and places the camera on
``/Cameras/default/rotated/<object>`` at the distance where the whole box fits the view
(:func:`fit_distance`, the three.js camera Meshcat creates: 75 deg vertical field of view).
"Follow the vehicle" keyframes that root shift on the body's position in the animation, so
the orbit centre rides with the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from ..model.params import TABLE_II, Params
from ..model.robot import Robot, load_robot

#: Arrow length per newton of thrust, m/N (hover, ~1.5 N per rotor, gives ~0.15 m).
THRUST_SCALE = 0.1
SHAFT_RADIUS = 0.006  # m
HEAD_LENGTH, HEAD_RADIUS = 0.03, 0.015  # m
MARKER_RADIUS = 0.02  # m
GRID_HALF, GRID_STEP = 2.0, 0.25  # m
FRAME_AXIS = 0.1  # m, triads of the model frames
COLORS = {"ee_path": 0xff7f0e, "ee_desired": 0x17becf, "targets": 0xd62728,
          "via_points": 0xffd700, "thrust": 0x2ca02c, "ground": 0x888888}
#: Colours (RGBA, 0..1) of the arm's visuals: rod 0 (fixed under B), link 1, link 2.
LINK_COLORS = {"link0_0": (0.15, 0.15, 0.15, 1.0), "link1_0": (0.90, 0.10, 0.45, 1.0),
               "link2_0": (0.98, 0.98, 0.98, 1.0)}
#: Radius of the path tubes, m, and the sides of their cross-section.  The desired path is
#: a wider translucent sleeve around the actual one (they coincide to 1e-4 m when tracking).
PATH_RADIUS, PATH_SIDES = 0.003, 8
DESIRED_RADIUS, DESIRED_OPACITY = 0.007, 0.35
#: Meshcat 0.3.2's default camera: three.js PerspectiveCamera(75 deg vertical fov, ...).
CAMERA_FOV_DEG = 75.0
#: Narrowest width/height the framing plans for (the README picture is 1024 x 768).
CAMERA_MIN_ASPECT = 4.0 / 3.0
#: Default viewing direction (from the framed centre towards the camera), in I.
CAMERA_DIRECTION = (0.6, -1.0, 0.15)
#: Frames drawn as triads with ``frames=True``.
TRIAD_FRAMES = ("base", "joint1", "joint2", "ee")
ROOT = "qm_pin"


def rotor_positions(params: Params = TABLE_II) -> np.ndarray:
    """(n, 3) rotor centres in B, m: the paper's layout
    (:func:`qm_pin.model.thrusters.paper_layout`)."""
    from ..model.thrusters import paper_layout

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
    """The paper's four rotors (:func:`qm_pin.model.thrusters.paper_layout`), thrust along +z_B."""
    from ..model.thrusters import paper_layout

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
    from ..model.robot import build_model_from_xml, build_visual_model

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
    for geom in robot.visual_model.geometryObjects:
        if geom.name in LINK_COLORS:
            geom.meshColor = np.array(LINK_COLORS[geom.name])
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
              max_points: int = 1000, radius: float = PATH_RADIUS,
              opacity: float = 1.0) -> None:
    """A tube of ``radius`` (m) along the polyline ``points`` (N, 3) in I, m.

    WebGL ignores line widths (three.js lines are 1 px whatever ``linewidth``), so paths are
    meshes: :func:`tube_mesh` over the points thinned to ``max_points``.
    """
    step = max(1, int(np.ceil(len(points) / max_points)))
    pts = np.vstack([points[::step], points[-1:]])
    vertices, faces = tube_mesh(pts, radius)
    node = vis[f"{ROOT}/{name}"]
    material = mg.MeshLambertMaterial(color=color, opacity=opacity,
                                      transparent=opacity < 1.0)
    if len(faces) == 0:  # a motion that never moves the point: a dot
        node.set_object(mg.Sphere(radius), material)
        node.set_transform(tf.translation_matrix(np.asarray(points, dtype=float)[0]))
        return
    node.set_object(mg.TriangularMeshGeometry(vertices.astype(np.float32), faces), material)


def tube_mesh(points: np.ndarray, radius: float, sides: int = PATH_SIDES
              ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (M, 3) and triangles (F, 3) of a tube of ``radius`` around a polyline.

    Repeated points are dropped; the cross-sections are carried along the curve by parallel
    transport (each ring's normal is the previous one with its tangential part removed), so
    the tube does not twist.  Fewer than two distinct points give no triangles.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    if len(pts) < 2:
        return pts, np.zeros((0, 3), dtype=np.uint32)
    seg = np.diff(pts, axis=0)
    seg /= np.linalg.norm(seg, axis=1)[:, None]
    tangents = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    norms = np.linalg.norm(tangents, axis=1)
    tangents[norms < 1e-12] = np.vstack([seg, seg[-1:]])[norms < 1e-12]  # a U-turn
    tangents /= np.linalg.norm(tangents, axis=1)[:, None]
    helper = np.eye(3)[int(np.argmin(np.abs(tangents[0])))]
    normal = np.cross(tangents[0], helper)
    normal /= np.linalg.norm(normal)
    angles = 2 * np.pi * np.arange(sides) / sides
    rings = np.empty((len(pts), sides, 3))
    for i, (p, t) in enumerate(zip(pts, tangents)):
        normal = normal - (normal @ t) * t
        n = np.linalg.norm(normal)
        if n < 1e-9:  # the tangent turned onto the normal: start a fresh one
            helper = np.eye(3)[int(np.argmin(np.abs(t)))]
            normal = np.cross(t, helper)
            n = np.linalg.norm(normal)
        normal = normal / n
        binormal = np.cross(t, normal)
        rings[i] = p + radius * (np.cos(angles)[:, None] * normal
                                 + np.sin(angles)[:, None] * binormal)
    k = np.arange(len(pts) - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a, b = k + j, k + (j + 1) % sides
    c, d = a + sides, b + sides
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                            np.stack([a, d, c], -1).reshape(-1, 3)]).astype(np.uint32)
    return rings.reshape(-1, 3), faces


def draw_markers(vis: meshcat.Visualizer, name: str, points: np.ndarray, color: int) -> None:
    """One sphere per point (M, 3) in I, m."""
    material = mg.MeshLambertMaterial(color=color)
    for i, p in enumerate(np.asarray(points, dtype=float)):
        node = vis[f"{ROOT}/{name}/{i}"]
        node.set_object(mg.Sphere(MARKER_RADIUS), material)
        node.set_transform(tf.translation_matrix(p))


def fit_distance(points: np.ndarray, centre: np.ndarray, direction, fov_deg: float =
                 CAMERA_FOV_DEG, aspect: float = CAMERA_MIN_ASPECT, margin: float = 0.9
                 ) -> float:
    """Distance from ``centre`` along ``direction`` at which every point is in the view.

    The camera looks from ``centre + dist * d`` at ``centre`` (d the unit direction), with
    Z of I up on the picture.  A point at r from the centre projects inside the view when
    its lateral offsets (x right, y up) satisfy |y| <= m tan(fov/2) (dist - r.d) and
    |x| <= m aspect tan(fov/2) (dist - r.d): the smallest such dist over the points, with
    ``margin`` m the share of the half-view they may fill.
    """
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    right = np.cross([0.0, 0.0, 1.0], d)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array(
        [1.0, 0.0, 0.0])
    up = np.cross(d, right)
    r = np.asarray(points, dtype=float).reshape(-1, 3) - centre
    tan_v = margin * np.tan(np.radians(fov_deg) / 2)
    tan_h = aspect * tan_v
    need = np.maximum(np.abs(r @ up) / tan_v, np.abs(r @ right) / tan_h) + r @ d
    return float(need.max())


def bounding_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (3,) of the axis-aligned box of ``points`` (N, 3), m."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return pts.min(axis=0), pts.max(axis=0)


def frame_camera(vis: meshcat.Visualizer, points: np.ndarray,
                 direction=CAMERA_DIRECTION, min_distance: float = 0.5) -> np.ndarray:
    """Aim the camera at the centre of the bounding box of ``points`` (N, 3 in I, m).

    The scene root is shifted so that the centre sits at the world origin, where meshcat
    0.3.2's orbit controls look (the orbit centre); the camera sits along ``direction`` at
    the distance where all the points are in the view (:func:`fit_distance`), no closer
    than ``min_distance``.  Returns the centre.
    """
    lo, hi = bounding_box(points)
    centre = (lo + hi) / 2
    dist = max(min_distance, fit_distance(points, centre, direction))
    d = np.asarray(direction, dtype=float)
    X, Y, Z = dist * d / np.linalg.norm(d)
    vis.set_transform(tf.translation_matrix(-centre))
    # /Cameras/default/rotated is turned Y-up -> Z-up: world (X, Y, Z) is local (X, Z, -Y).
    vis["/Cameras/default"].set_transform(np.eye(4))
    vis["/Cameras/default/rotated/<object>"].set_property("position", [X, Z, -Y])
    return centre


def robot_points(robot: Robot, q: np.ndarray, params: Params = TABLE_II,
                 rotors: Rotors | None = None, arrow: float = 0.0) -> np.ndarray:
    """Points that bound the robot at ``q`` (rotor tips and frames), in I, m.

    ``rotors``: another vehicle's rotors (default: the paper's of ``params``).
    ``arrow`` (m): also the tips of thrust arrows of that length along the rotor axes.
    """
    data = robot.data()
    pin.framesForwardKinematics(robot.model, data, q)
    if rotors is not None:           # another vehicle: its rotors and every frame
        base = data.oMi[1]
        tips = [base.act(p) for p in np.asarray(rotors.positions_B) * 1.3]
        arrows = ([base.act(p + arrow * np.asarray(a))
                   for p, a in zip(np.asarray(rotors.positions_B), np.asarray(rotors.axes_B))]
                  if arrow else [])
        return np.array(tips + [f.translation for f in data.oMf] + arrows)
    base = data.oMf[robot.frame_id("base")]
    tips = [base.act(p) for p in rotor_positions(params) * 1.3]
    frames = [data.oMf[robot.frame_id(n)].translation for n in TRIAD_FRAMES]
    arrows = [base.act(p + [0.0, 0.0, arrow]) for p in rotor_positions(params)] if arrow else []
    return np.array(tips + frames + arrows)


def new_scene_visualizer(window) -> meshcat.Visualizer:
    """A meshcat Visualizer on ``window`` (a RecordingWindow or a live ViewerWindow)."""
    return meshcat.Visualizer(window=window)
