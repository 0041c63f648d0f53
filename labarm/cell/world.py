"""The world model of a cell: what the program believes about the lab, as data plus beliefs.

* :class:`ObjectSpec` — a known object: kind, geometry, how to see it (a perception spec;
  :class:`PlanarPerception` for a textured planar face today — fiducial, plate and cylinder
  kinds plug in here), how to grasp it (:class:`GraspSpec`) and how it rests on a surface.
* :class:`Station` — a named place on a surface (T_base_station: z out of the surface) with an
  optional footprint and the free space above it.
* named joint poses (``home`` and those of the scenario).
* beliefs (:class:`ObjectBelief`): where each object is believed to be, since when and from
  what (the scenario, a camera, a placement), or that the gripper holds it. The skills update
  them as they locate, pick and place: the program always knows where each thing is.

All poses in the robot base frame (SI units, ``T_a_b`` maps b-coordinates into a).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from labarm import lie
from labarm._validate import check_rigid
from labarm.collision import Box, CollisionChecker, Cylinder, HalfSpace, Scene, Sphere, scene_from_scenario
from labarm.errors import InputError
from labarm.robot import Capsule, RobotModel
from labarm.robots.grippers import GRIPPERS

__all__ = ["PlanarPerception", "CylinderPerception", "MicroplatePerception", "FiducialPerception", "MarkerDecl", "GraspSpec", "ObjectSpec", "Station",
           "Fixture", "ObjectBelief", "WorldModel", "world_from_scenario", "perception_for", "known", "PERCEPTION_BY_KIND"]


def known(what: str, name, names) -> InputError:
    """The InputError for an unknown ``name`` among ``names`` (listing the known ones)."""
    return InputError(f"{what}: unknown {name!r}; known: {sorted(names)}")


@dataclass(frozen=True, eq=False)
class PlanarPerception:
    """A textured planar face found by :mod:`labarm.vision` (SIFT + homography + depth):
    ``template`` (H, W, 3) uint8, ``face_size_m`` (width, height) of the printed area."""

    template: np.ndarray
    face_size_m: tuple[float, float]
    kind: str = "planar"


@dataclass(frozen=True, eq=False)
class MarkerDecl:
    """A declared fiducial: ``id``, ``size_m`` (the black square's side), ``T_obj_marker`` (4, 4)."""

    id: int
    size_m: float
    T_obj_marker: np.ndarray


@dataclass(frozen=True, eq=False)
class FiducialPerception:
    """Found by its ArUco/AprilTag ``markers`` (:class:`MarkerDecl`, object frame) of
    ``dictionary`` (:class:`labarm.vision.fiducials.FiducialDetector`: IPPE, depth disambiguation)."""

    markers: tuple[MarkerDecl, ...]
    dictionary: str = "DICT_APRILTAG_36h11"
    kind: str = "fiducial"


@dataclass(frozen=True, eq=False)
class CylinderPerception:
    """A label on a cylinder (bottle, vial; :class:`labarm.vision.cylinder.CylinderDetector`: axis
    and radius from depth, rotation by the unrolled label): ``label`` (H, W, 3) uint8,
    ``label_size_m`` (arc width, height), ``radius_m``."""

    label: np.ndarray
    label_size_m: tuple[float, float]
    radius_m: float
    kind: str = "cylinder"


@dataclass(frozen=True, eq=False)
class MicroplatePerception:
    """An SBS microplate on a surface (:class:`labarm.vision.microplate.MicroplateDetector`: the
    depth rectangle of ``size_m`` (long, short) ``height_m`` above the bench, the well grid of
    ``template`` for alignment and the 180° choice; ``markers`` tried first where declared)."""

    template: np.ndarray | None
    size_m: tuple[float, float]
    height_m: float
    markers: tuple[MarkerDecl, ...] = ()
    dictionary: str = "DICT_APRILTAG_36h11"
    kind: str = "microplate"


# objects stand this much bigger in the planner's collision scene [m]: with none, a path the model
# had as free brought a finger pad onto the 45 mm bottle and knocked it over (docs/labware.md)
OBJECT_PAD_M = 0.015

# the static scene (pedestal, bench, shelf, racks, nests; not the floor) stands this much bigger in
# the planner's collision scene [m]: the two capsules per finger leave the corners of the Hand-E's
# 20 × 8 mm pad up to 3.2 mm outside them, and with the scene as it is pads touched the bench top's
# front edge, rack walls and the pedestal's column on the way to a pre-grasp or viewing pose
# (docs/labware.md); the grasp's and the place's descents, which must go close, use it as it is
STATIC_PAD_M = 0.005
# obstacles never padded: the floor (a plane under everything)
UNPADDED = ("floor",)

# the wrist camera looks at a label on a cylinder from this far above its centre (deg)
CYLINDER_VIEW_ELEVATION_DEG = 20.0

# object kind → the detector family of labarm.vision (any other textured kind: planar)
PERCEPTION_BY_KIND = {"bottle": "cylinder", "vial": "cylinder", "microplate": "microplate", "plate": "microplate", "fiducial": "fiducial"}


@dataclass(frozen=True, eq=False)
class GraspSpec:
    """How the gripper takes an object.

    T_obj_tcp: (4, 4) TCP pose in the object frame when grasped.
    approach_axis: (3,) unit vector in the object frame the tool comes from (it descends
        along −axis onto the grasp pose); standoff_m: pre-grasp distance along it [m].
    width_open_m: opening before the grasp; width_closed_m: the measured opening expected
        when the object is between the fingers (its thickness), ± width_tol_m.
    name: which grasp of the kind ("top_edge", "neck_from_above", "long_sides_from_above").
    min_stroke_m: the gripper opening the grasp needs (the object's width + clearance): a
        gripper with a smaller stroke cannot make it (the grasp skill refuses, with the reason).
    """

    T_obj_tcp: np.ndarray
    approach_axis: np.ndarray
    standoff_m: float = 0.12
    width_open_m: float = 0.05
    width_closed_m: float = 0.03
    width_tol_m: float = 0.006
    name: str = "top_edge"
    min_stroke_m: float = 0.0

    def impossible(self, stroke_m: float, gripper: str = "the gripper") -> str:
        """Why ``gripper`` (``stroke_m`` full opening) cannot make this grasp, or ""."""
        if self.min_stroke_m > stroke_m + 1e-9:
            return (f"grasp impossible: {self.name} needs the fingers {self.min_stroke_m * 1e3:.1f} mm apart "
                    f"({self.width_closed_m * 1e3:.2f} mm between them + clearance); {gripper} opens {stroke_m * 1e3:.0f} mm")
        return ""

    def T_obj_pregrasp(self, extra_m: float = 0.0) -> np.ndarray:
        """The pre-grasp TCP pose (4, 4): the grasp pose moved ``standoff_m + extra_m`` along
        the approach axis (object frame)."""
        T = np.array(self.T_obj_tcp, float)
        T[:3, 3] += np.asarray(self.approach_axis, float) * (self.standoff_m + extra_m)
        return T


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """A known object. ``shape`` "box" (size w, h, t) or "cylinder" (radius, height);
    ``T_obj_center`` the geometric centre in the object frame; ``T_support_obj`` the object
    frame in the frame of the surface point it rests on (z up), i.e. how it stands when
    placed; ``T_obj_view`` the TCP pose from which the wrist camera watches it (the demo's
    15 cm face to face); ``T_fixture_obj`` how it stands in a rack slot or a nest: as placed,
    with the scenario pose's yaw (roll-pitch-yaw, R = Rz·Ry·Rx) taken out — its axes line up
    with the fixture's, whatever way it was turned on the bench; ``perception`` (by kind: :class:`PlanarPerception`,
    :class:`CylinderPerception`, :class:`MicroplatePerception`, :class:`FiducialPerception`) /
    ``grasp`` None when it cannot be seen / grasped."""

    name: str
    kind: str
    shape: str
    size: tuple[float, ...]
    T_obj_center: np.ndarray
    T_support_obj: np.ndarray
    T_obj_view: np.ndarray | None = None
    perception: PlanarPerception | CylinderPerception | MicroplatePerception | FiducialPerception | None = None
    grasp: GraspSpec | None = None
    movable: bool = True
    T_fixture_obj: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Station:
    """A named place: ``T_base_station`` (4, 4), origin on the surface, z out of it;
    ``size_m`` (x, y) footprint or None; ``clearance_m`` free height above it [m];
    ``tolerance_m`` / ``tolerance_rad``: how close a placed object must rest to its goal;
    ``kind`` "surface", "slot" (a rack's pocket; ``parent`` = the rack) or "nest"."""

    name: str
    T_base_station: np.ndarray
    size_m: tuple[float, float] | None = None
    clearance_m: float = 0.30
    tolerance_m: float = 0.005
    tolerance_rad: float = math.radians(3.0)
    kind: str = "surface"
    parent: str = ""


@dataclass(frozen=True, eq=False)
class Fixture:
    """A rack or a nest: ``T_base_fixture`` (4, 4) where it is believed to stand (origin at
    the centre of its underside, z up), ``source`` of that belief ("scenario" or a camera),
    its ``obstacles`` (names in the static scene) and ``stations`` (its slots, or the nest),
    and the fiducial ``markers`` (:class:`MarkerDecl`, fixture frame) of ``dictionary`` it
    carries; ``T_fixture_view``: the TCP pose from which the wrist camera sees them (None
    without markers)."""

    name: str
    kind: str
    T_base_fixture: np.ndarray
    obstacles: tuple[str, ...]
    stations: tuple[str, ...]
    markers: tuple[MarkerDecl, ...] = ()
    dictionary: str = "DICT_APRILTAG_36h11"
    T_fixture_view: np.ndarray | None = None
    source: str = "scenario"


@dataclass(frozen=True, eq=False)
class ObjectBelief:
    """Where an object is believed to be: ``T_base_obj`` (None while held), since robot time
    ``t_s``, from ``source`` ("scenario", a camera name, "placed"), with ``confidence``;
    ``held`` by the gripper at ``T_tcp_obj``."""

    T_base_obj: np.ndarray | None
    t_s: float
    source: str
    confidence: float = 1.0
    held: bool = False
    T_tcp_obj: np.ndarray | None = None


class WorldModel:
    """Known objects, stations, named poses, the static collision scene, and beliefs.

    Args:
        robot: the arm model (its capsules; a held object is added to them for planning).
        static_scene: obstacles that never move (base frame), e.g. bench, pedestal, shelf.
        objects, stations: the known ones, by name; poses: named joint configurations (n,).
        beliefs: initial belief per object (default: none — unknown until located).
        object_pad_m: how much bigger than they are the objects stand in the collision scene
            of :meth:`scene` / :meth:`checker` [m] (default :data:`OBJECT_PAD_M`): the arm
            lags its planned path while it moves; a grasp's or a place's descent, where the
            fingers must pass close to the object, asks for 0.
        static_pad_m: the same for the static scene (default :data:`STATIC_PAD_M`; every
            obstacle but those named in :data:`UNPADDED`).
    """

    def __init__(self, robot: RobotModel, static_scene: Scene, objects: Mapping[str, ObjectSpec], stations: Mapping[str, Station] = {}, poses: Mapping[str, np.ndarray] = {},
                 beliefs: Mapping[str, ObjectBelief] | None = None, object_pad_m: float = OBJECT_PAD_M, static_pad_m: float = STATIC_PAD_M,
                 fixtures: Mapping[str, Fixture] = {}) -> None:
        self.robot = robot
        self.object_pad_m = float(object_pad_m)
        self.static_pad_m = float(static_pad_m)
        self.static_scene = static_scene
        self.objects = dict(objects)
        self.stations = dict(stations)
        self.poses = {k: np.array(v, float) for k, v in poses.items()}
        self.fixtures = dict(fixtures)
        self._beliefs: dict[str, ObjectBelief] = dict(beliefs or {})

    # -- lookups (unknown names list the known ones) ------------------------------------------
    def object(self, name: str) -> ObjectSpec:
        if name not in self.objects:
            raise known("obj", name, self.objects)
        return self.objects[name]

    def station(self, name: str) -> Station:
        if name not in self.stations:
            raise known("station", name, self.stations)
        return self.stations[name]

    def pose(self, name: str) -> np.ndarray:
        if name not in self.poses:
            raise known("pose", name, self.poses)
        return self.poses[name].copy()

    def fixture(self, name: str) -> Fixture:
        if name not in self.fixtures:
            raise known("fixture", name, self.fixtures)
        return self.fixtures[name]

    def move_fixture(self, name: str, T_base_fixture, source: str) -> np.ndarray:
        """The fixture stands at ``T_base_fixture`` (seen by ``source``): its obstacles in the
        static scene and its stations move with it (rigidly). Returns the motion applied
        (T_new_old, base frame)."""
        f = self.fixture(name)
        T_new = check_rigid("T_base_fixture", T_base_fixture, atol=1e-5).copy()
        D = T_new @ lie.inverse(f.T_base_fixture)
        own = set(f.obstacles)
        self.static_scene = Scene(tuple(o.transformed(D) if o.name in own else o for o in self.static_scene.obstacles), self.static_scene.name)
        for st in f.stations:
            self.stations[st] = dataclasses.replace(self.stations[st], T_base_station=D @ self.stations[st].T_base_station)
        self.fixtures[name] = dataclasses.replace(f, T_base_fixture=T_new, source=source)
        return D

    def station_goal(self, station: str, obj: str) -> np.ndarray:
        """T_base_obj (4, 4) of ``obj`` resting at ``station``: on a surface as it rested at its
        scenario pose turned by the station's yaw; in a rack slot or a nest aligned with the
        fixture (``ObjectSpec.T_fixture_obj``)."""
        st, o = self.station(station), self.object(obj)
        T = o.T_fixture_obj if st.kind in ("slot", "nest") and o.T_fixture_obj is not None else o.T_support_obj
        return st.T_base_station @ T

    # -- beliefs -------------------------------------------------------------------------------
    def belief(self, name: str) -> ObjectBelief | None:
        self.object(name)
        return self._beliefs.get(name)

    @property
    def held(self) -> str | None:
        """The object the gripper holds, or None."""
        return next((k for k, b in self._beliefs.items() if b.held), None)

    def believe(self, name: str, T_base_obj, t_s: float, source: str, confidence: float = 1.0) -> ObjectBelief:
        """The object is at ``T_base_obj`` (seen by ``source`` at ``t_s``, or placed there)."""
        self.object(name)
        b = ObjectBelief(check_rigid("T_base_obj", T_base_obj, atol=1e-5).copy(), float(t_s), source, float(confidence))
        self._beliefs[name] = b
        return b

    def attach(self, name: str, T_tcp_obj, t_s: float) -> ObjectBelief:
        """The gripper holds ``name`` at ``T_tcp_obj`` (4, 4)."""
        self.object(name)
        if self.held not in (None, name):
            raise InputError(f"obj: the gripper already holds {self.held!r}; cannot attach {name!r}")
        b = ObjectBelief(None, float(t_s), "gripper", 1.0, True, check_rigid("T_tcp_obj", T_tcp_obj, atol=1e-5).copy())
        self._beliefs[name] = b
        return b

    # -- collision models ----------------------------------------------------------------------
    def scene(self, exclude=(), object_pad_m: float | None = None, static_pad_m: float | None = None) -> Scene:
        """Static scene grown by ``static_pad_m`` (default: the model's ``static_pad_m``; the
        obstacles of :data:`UNPADDED` as they are) + every believed, not held object (except
        ``exclude``) at its pose, grown by ``object_pad_m`` (default: the model's
        ``object_pad_m``) on every side."""
        pad = self.object_pad_m if object_pad_m is None else float(object_pad_m)
        spad = self.static_pad_m if static_pad_m is None else float(static_pad_m)
        ex = {exclude} if isinstance(exclude, str) else set(exclude)
        obs = [o if o.name in UNPADDED else _grown(o, spad) for o in self.static_scene.obstacles]
        for name, b in self._beliefs.items():
            if name in ex or b.held or b.T_base_obj is None:
                continue
            o = self.objects[name]
            T = b.T_base_obj @ o.T_obj_center
            if o.shape == "box":
                obs.append(Box(T, 0.5 * np.array(o.size) + pad, name))
            else:
                obs.append(Cylinder(T, o.size[0] + pad, 0.5 * o.size[1] + pad, name))  # T_obj_center: cylinder z = its axis
        return Scene(tuple(obs), self.static_scene.name)

    def planning_robot(self) -> RobotModel:
        """The arm with the held object as capsules on the flange (for planning a transfer)."""
        name = self.held
        if name is None:
            return self.robot
        b = self._beliefs[name]
        T_flange_obj = (self.robot.T_flange_tool if self.robot.T_flange_tool is not None else np.eye(4)) @ b.T_tcp_obj
        caps = _object_capsules(self.objects[name], T_flange_obj, self.robot.dof + 1)
        return dataclasses.replace(self.robot, capsules=tuple(self.robot.capsules) + caps)

    def checker(self, exclude=(), margin_m: float = 0.0, with_held: bool = True, object_pad_m: float | None = None, static_pad_m: float | None = None) -> CollisionChecker:
        """A collision checker of the current beliefs (held object attached when ``with_held``;
        objects grown by ``object_pad_m``, the static scene by ``static_pad_m``, defaults the
        model's)."""
        robot = self.planning_robot() if with_held else self.robot
        return CollisionChecker(robot, self.scene(exclude, object_pad_m, static_pad_m), margin_m=margin_m)


def _grown(o, pad_m: float):
    """Obstacle ``o`` grown by ``pad_m`` on every side (a box stays a box: its corners grow
    by up to √3·pad, the conservative side)."""
    if pad_m <= 0:
        return o
    if isinstance(o, Box):
        return Box(o.T_base_box, o.half_extents + pad_m, o.name)
    if isinstance(o, Cylinder):
        return Cylinder(o.T_base_cyl, o.radius + pad_m, o.half_length + pad_m, o.name)
    if isinstance(o, Sphere):
        return Sphere(o.center, o.radius + pad_m, o.name)
    if isinstance(o, HalfSpace):
        return HalfSpace(o.normal, o.offset + pad_m, o.name)
    raise InputError(f"static scene: cannot pad a {type(o).__name__}")


def _object_capsules(o: ObjectSpec, T_flange_obj: np.ndarray, frame: int, pad_m: float = 0.005) -> tuple[Capsule, ...]:
    """Capsules covering the object's box (along its longest side, spread over the second)
    or cylinder (its axis), expressed in the flange frame."""
    T = T_flange_obj @ o.T_obj_center
    if o.shape == "box":
        half = 0.5 * np.array(o.size, float)
        order = np.argsort(half)[::-1]  # longest, middle, shortest
        r = half[order[2]] + pad_m
        k = max(1, int(math.ceil(half[order[1]] / r)))
        offs = np.linspace(-half[order[1]] + r, half[order[1]] - r, k) if k > 1 else np.zeros(1)
        caps = []
        L = max(half[order[0]] - r, 0.0)
        for i, s in enumerate(offs):
            a = np.zeros(3)
            b = np.zeros(3)
            a[order[0]], b[order[0]] = -L, L
            a[order[1]] = b[order[1]] = s
            pa, pb = T[:3, :3] @ a + T[:3, 3], T[:3, :3] @ b + T[:3, 3]
            caps.append(Capsule(frame, tuple(pa), tuple(pb), float(r), f"held_{o.name}_{i}"))
        return tuple(caps)
    r, h = o.size
    pa, pb = T[:3, :3] @ np.array([0, 0, -h / 2]) + T[:3, 3], T[:3, :3] @ np.array([0, 0, h / 2]) + T[:3, 3]
    return (Capsule(frame, tuple(pa), tuple(pb), float(r + pad_m), f"held_{o.name}"),)


def _support_z(o, T_world_obj: np.ndarray) -> float:
    """Lowest world z of the object's geometry at T_world_obj."""
    T = T_world_obj @ o.T_obj_center
    if o.shape == "box":
        h = 0.5 * np.array(o.size)
        corners = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return float(np.min(corners @ T[:3, :3].T[:, 2] + T[2, 3]))
    r, hh = o.size[0], 0.5 * o.size[1]
    a = T[:3, 2]
    ends = [T[2, 3] + s * hh * a[2] for s in (-1, 1)]
    return float(min(ends) - r * math.sqrt(max(0.0, 1.0 - a[2] ** 2)))


def _grasp_from_above(o, T_world_obj: np.ndarray, stroke_m: float, depth_m: float) -> GraspSpec | None:
    """A top grasp of an object standing with y_obj up (the demo's top edge of the book, the
    neck of a bottle or vial): tool z down along −y_obj, fingers across the thickness (z_obj),
    the TCP ``depth_m`` below the top (at most a third of the height); None when it does not
    stand so."""
    if float(T_world_obj[2, 1]) < math.cos(math.radians(30.0)):
        return None
    h = o.size[1]
    thick = o.size[2] if o.shape == "box" else 2.0 * o.size[0]
    depth = min(depth_m, h / 3.0)
    T = lie.make_transform(lie.rot_x(math.pi / 2), np.array([0.0, h / 2 - depth, -thick / 2]))
    name = "neck_from_above" if o.shape == "cylinder" else "top_edge"
    return GraspSpec(T, np.array([0.0, 1.0, 0.0]), standoff_m=0.08 + depth, width_open_m=min(stroke_m, thick + 0.03) if stroke_m else 0.0,
                     width_closed_m=thick, name=name, min_stroke_m=thick + 0.004)


def _grasp_plate(o, T_world_obj: np.ndarray, stroke_m: float, pad_below_m: float) -> GraspSpec | None:
    """A plate lying flat (z_obj up, its frame on the top face): from above on its long sides —
    tool z down (−z_obj), fingers closing across the short side (y_obj), the pads' ends 3 mm
    above the surface it rests on."""
    if float(T_world_obj[2, 2]) < math.cos(math.radians(20.0)):
        return None
    w, t = o.size[1], o.size[2]
    R = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    depth = max(0.002, t - 0.003 - pad_below_m)  # TCP below the top face
    T = lie.make_transform(R, np.array([0.0, 0.0, -depth]))
    return GraspSpec(T, np.array([0.0, 0.0, 1.0]), standoff_m=0.10, width_open_m=min(stroke_m, w + 0.03) if stroke_m else 0.0, width_closed_m=w,
                     name="long_sides_from_above", min_stroke_m=w + 0.004)


def perception_for(o, T_world_obj=None):
    """The perception spec of a :class:`labarm.scenario.SceneObject` by its declared kind:
    declared markers → fiducial (a microplate keeps its geometry detector and tries the markers
    first); kind "bottle"/"vial" with a label → cylinder; "microplate" → microplate; any other
    texture → planar; None when it cannot be seen."""
    markers = tuple(MarkerDecl(m.id, m.size_m, m.pose.matrix) for m in getattr(o, "markers", ()))
    family = PERCEPTION_BY_KIND.get(o.kind, "planar")
    if family == "microplate" and o.shape == "box":
        return MicroplatePerception(o.texture.image() if o.texture is not None else None, (o.size[0], o.size[1]), o.size[2], markers, o.marker_dictionary)
    if markers:
        return FiducialPerception(markers, o.marker_dictionary)
    if family == "cylinder" and o.shape == "cylinder" and o.texture is not None:
        return CylinderPerception(o.texture.image(), tuple(o.face_size), float(o.size[0]))
    if o.texture is not None:
        return PlanarPerception(o.texture.image(), tuple(o.face_size))
    return None


def world_from_scenario(scenario, robot: RobotModel, view_standoff_m: float = 0.15, grasp_depth_m: float = 0.02) -> WorldModel:
    """The world model of a :class:`labarm.scenario.Scenario`: the static scene (pedestal,
    bench, obstacles, racks, nests, floor), every object with its perception spec by kind
    (:func:`perception_for`), grasp spec by kind (standing objects: from above onto the top
    edge / around the neck; plates: from above on the long sides; each with the opening it
    needs, whatever this gripper's stroke — the grasp skill refuses what it cannot make) and
    resting pose, the stations (the scenario's, every rack slot, every nest) and named poses
    (``home`` = the robot's home posture), and
    beliefs at the scenario's poses (source "scenario", confidence 0: a layout, not a sighting).

    ``grasp_depth_m``: TCP below the top edge. The Hand-E's body (its collision capsule ends
    25 mm above the TCP) must stay clear of the edge; 20 mm leaves 30 mm of finger pad on the
    object (the pads reach 10 mm below the TCP)."""
    T_base_world = lie.inverse(np.asarray(scenario.T_world_base, float))
    static = scene_from_scenario(scenario, include_objects=False)
    stroke = float(robot.tool_stroke_m or 0.0)

    g = next((x for x in GRIPPERS.values() if x.name == robot.tool_name), None)
    pad_below = g.pad_below_tcp_m if g is not None else 0.010
    objects, beliefs = {}, {}
    for o in scenario.objects:
        T_wo = o.pose.matrix
        c = T_wo @ o.T_obj_center
        S0 = lie.make_transform(None, np.array([c[0, 3], c[1, 3], _support_z(o, T_wo)]))
        perception = perception_for(o)
        view = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, view_standoff_m])) if perception is not None else None
        if isinstance(perception, CylinderPerception):  # from 30° above the label: the support plane and the axis in view, over rack walls
            view = lie.make_transform(lie.rot_x(-math.radians(CYLINDER_VIEW_ELEVATION_DEG)), np.zeros(3)) @ view
        grasp = None
        if o.dynamic:
            grasp = _grasp_plate(o, T_wo, stroke, pad_below) if PERCEPTION_BY_KIND.get(o.kind) == "microplate" else _grasp_from_above(o, T_wo, stroke, grasp_depth_m)
        T_support_obj = lie.inverse(S0) @ T_wo
        yaw = float(lie.rpy_from_matrix(T_wo[:3, :3])[2])
        T_fixture_obj = lie.make_transform(lie.rot_z(-yaw), np.zeros(3)) @ T_support_obj
        objects[o.name] = ObjectSpec(o.name, o.kind or o.shape, o.shape, tuple(o.size), o.T_obj_center, T_support_obj, view, perception, grasp, o.dynamic, T_fixture_obj)
        beliefs[o.name] = ObjectBelief(T_base_world @ T_wo, 0.0, "scenario", 0.0)
    stations = {s.name: Station(s.name, T_base_world @ s.pose.matrix, s.size, s.clearance_m, s.tolerance_m, math.radians(s.tolerance_deg), s.kind, s.parent)
                for s in getattr(scenario, "stations", ())}  # the loader's: [[stations]], every rack slot, every nest
    home = np.array(scenario.robot.home_q, float) if len(scenario.robot.home_q) else robot.q_mid.copy()
    poses = {"home": home}
    poses.update({p.name: np.array(p.q, float) for p in getattr(scenario, "poses", ())})
    fixtures = {}
    for f in tuple(getattr(scenario, "racks", ())) + tuple(getattr(scenario, "nests", ())):
        is_rack = hasattr(f, "slots")
        markers = tuple(MarkerDecl(m.id, m.size_m, m.pose.matrix) for m in f.markers)
        fixtures[f.name] = Fixture(f.name, "rack" if is_rack else "nest", T_base_world @ f.pose.matrix, tuple(b[0] for b in f.boxes()),
                                   tuple(n for n, _ in f.slots()) if is_rack else (f.name,), markers, f.marker_dictionary, fixture_view(markers))
    world = WorldModel(robot, static, objects, stations, poses, beliefs, fixtures=fixtures)
    for f in tuple(getattr(scenario, "racks", ())) + tuple(getattr(scenario, "nests", ())):
        if getattr(f, "layout_pose", None) is not None:  # moved from the layout: the program believes the layout
            world.move_fixture(f.name, T_base_world @ f.layout_pose.matrix, "scenario")
    return world


# the wrist camera looks at a fixture's markers with the TCP this far from them and this far above
# them (deg): a 20 mm marker on a rack's front face is then ~27 px in a half-resolution wrist frame
# (15 cm from the camera), found within 0.8 mm / 0.1° (measured; docs/labware.md)
FIXTURE_VIEW_STANDOFF_M = 0.10
FIXTURE_VIEW_ELEVATION_DEG = 30.0


def fixture_view(markers) -> np.ndarray | None:
    """The TCP pose (fixture frame) from which the wrist camera sees the fixture's markers:
    ``FIXTURE_VIEW_STANDOFF_M`` from their centroid along their mean face normal, raised
    ``FIXTURE_VIEW_ELEVATION_DEG`` above it (markers on a rack's front face are looked at from
    in front and above), tool z toward the centroid, tool x up (the wrist camera, on the
    flange's +x side, above the fingers, which stay level and clear of the bench); markers
    facing up are looked at from straight above. None without markers."""
    if not markers:
        return None
    up = np.array([0.0, 0.0, 1.0])
    c = np.mean([m.T_obj_marker[:3, 3] for m in markers], axis=0)
    n = np.mean([m.T_obj_marker[:3, 2] for m in markers], axis=0)
    n_h = np.array([n[0], n[1], 0.0])
    if np.linalg.norm(n_h) < 1e-6:
        d, x = up, np.array([1.0, 0.0, 0.0])
    else:
        n_h /= np.linalg.norm(n_h)
        e = math.radians(FIXTURE_VIEW_ELEVATION_DEG)
        d = math.cos(e) * n_h + math.sin(e) * up
        x = up - (up @ -d) * -d
        x /= np.linalg.norm(x)
    z = -d  # the tool looks back at the centroid
    return lie.make_transform(np.column_stack([x, np.cross(z, x), z]), c + FIXTURE_VIEW_STANDOFF_M * d)
