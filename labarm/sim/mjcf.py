"""MJCF scene generated from a :class:`~labarm.robot.RobotModel` and a :class:`~labarm.scenario.Scenario`.

One source of truth for the arm: each joint frame of the model becomes a MuJoCo body whose
home pose relative to its parent is M_{i−1}⁻¹ M_i, with a hinge (slide) joint on the body
screw axis B_i = Ad(M_i⁻¹) S_i — the product of exponentials (paper eq. 3–4) rewritten as a
kinematic tree, so MuJoCo's forward kinematics and :func:`labarm.kinematics.fk` agree to
machine precision. Visual and collision geometry are the model's capsules.

Everything else (Hand-E fingers, pedestal, bench, textured objects, obstacles, cameras,
lights) comes from the scenario. Textures are passed to MuJoCo as in-memory PNG assets.
This module builds text only; :mod:`labarm.sim.world` compiles it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

import numpy as np

from labarm import lie
from labarm.errors import InputError
from labarm.robot import RobotModel
from labarm.robots.grippers import GRIPPERS
from labarm.robots.hand_e import HAND_E_BODY_Z_M
from labarm.scenario import DEPTH_FARTHEST_M, CameraSpec, Scenario, SceneObject
from labarm.vision.fiducials import marker_image

__all__ = ["SceneXML", "build_scene_xml", "IIWA14_INERTIALS", "IIWA14_TORQUE_LIMITS_NM", "ServoGains", "IIWA14_GAINS"]

# Link inertials of the iiwa 14 in labarm's joint frames (which are the frames of the widely
# used iiwa description, IFL-CAMP iiwa_stack ``iiwa14.xacro``, also shipped by pybullet as
# ``kuka_iiwa/model.urdf``): (mass kg, COM xyz m, principal inertia diag kg·m²).
IIWA14_INERTIALS = (
    (4.0, (0.0, -0.03, 0.12), (0.1, 0.09, 0.02)),
    (4.0, (0.0003, 0.059, 0.042), (0.05, 0.018, 0.044)),
    (3.0, (0.0, 0.03, 0.13), (0.08, 0.075, 0.01)),
    (2.7, (0.0, 0.067, 0.034), (0.03, 0.01, 0.029)),
    (1.7, (0.0001, 0.021, 0.076), (0.02, 0.018, 0.005)),
    (1.8, (0.0, 0.0006, 0.0004), (0.005, 0.0036, 0.0047)),
    (0.3, (0.0, 0.0, 0.02), (0.001, 0.001, 0.001)),
)
# KUKA LBR iiwa 14 R820 datasheet: maximum torques A1..A7 (N·m).
IIWA14_TORQUE_LIMITS_NM = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)


@dataclass(frozen=True)
class ServoGains:
    """Joint servo: τ = clip(kp (q_ref − q) + kv (q̇_ref − q̇), ±tau_max) + gravity compensation.

    kp [N·m/rad], kv [N·m·s/rad], tau_max [N·m], armature [kg·m²] (reflected rotor inertia)."""

    kp: tuple[float, ...]
    kv: tuple[float, ...]
    tau_max: tuple[float, ...]
    armature: tuple[float, ...]
    damping: tuple[float, ...]


# iiwa-like stiff position control (KUKA's joint impedance mode allows up to 5000 N·m/rad).
IIWA14_GAINS = ServoGains(
    kp=(3000.0, 3000.0, 2000.0, 2000.0, 1000.0, 500.0, 300.0),
    kv=(150.0, 150.0, 90.0, 90.0, 40.0, 18.0, 10.0),
    tau_max=IIWA14_TORQUE_LIMITS_NM,
    armature=(0.6, 0.6, 0.3, 0.3, 0.15, 0.08, 0.08),
    damping=(0.5, 0.5, 0.4, 0.4, 0.2, 0.1, 0.1),
)

# Hand-E finger servo (per finger): Robotiq quotes 20–185 N grip force, 150 mm/s max speed.
FINGER_KP_N_M = 1500.0
FINGER_KV_N_S_M = 40.0
FINGER_FORCE_MAX_N = 90.0
FINGER_SPEED_MAX_M_S = 0.075  # per finger (150 mm/s closing speed of the pair)
FINGER_PAD = (0.020, 0.008, 0.045)  # x (width), y (thickness), z (length) of a fingertip pad
FINGER_PAD_Z_M = HAND_E_BODY_Z_M + FINGER_PAD[2] / 2  # pad centre along the flange z

# Contact groups: robot (2) collides with environment (1); robot–robot contacts are off.
_ENV = 'contype="1" conaffinity="3"'
_ROBOT = 'contype="2" conaffinity="1"'
_VIS = 'contype="0" conaffinity="0"'
FACE_SKIN_M = 0.0008  # thickness of the textured skin on an object's face
# a label on a cylinder stands this far proud of the body (a paper label's thickness): the
# object frame is on the body's radius, and with 0.8 mm a detector that unrolls the label on
# the fitted body saw it shifted by the parallax — the 25 mm vial's label turned 2–3° (docs/labware.md)
LABEL_SKIN_M = 0.0002
OVERVIEW_MAX = (1280, 960)  # largest free-camera picture (offscreen buffer size)


def _f(x) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(x))  # round-trip exact: FK agrees to 1e-15


def _quat(R) -> str:
    q = lie.quat_from_matrix(np.asarray(R, float))
    return _f(q if q[0] >= 0 else -q)


def _pose_attr(T) -> str:
    T = np.asarray(T, float)
    return f'pos="{_f(T[:3, 3])}" quat="{_quat(T[:3, :3])}"'


def _mj_cam_R(R_opt: np.ndarray) -> np.ndarray:
    """MuJoCo cameras look along −z with y up: R_mj = R_optical · diag(1, −1, −1)."""
    return R_opt @ np.diag([1.0, -1.0, -1.0])


@dataclass
class SceneXML:
    """The generated MJCF text, its in-memory assets, and name maps for the simulator."""

    xml: str
    assets: dict[str, bytes]
    joint_names: tuple[str, ...]
    finger_joints: tuple[str, str]
    object_bodies: dict[str, str] = field(default_factory=dict)
    mocap_bodies: dict[str, str] = field(default_factory=dict)
    weld_names: dict[str, str] = field(default_factory=dict)
    camera_names: dict[str, str] = field(default_factory=dict)
    textures: dict[str, np.ndarray] = field(default_factory=dict)
    gains: ServoGains | None = None


def _slab_mesh(name: str, points: np.ndarray, normals: np.ndarray, uv: np.ndarray, thickness: float) -> str:
    """A closed slab mesh over a (nu, nv) grid of surface points: the outer skin carries the
    texture coordinates ``uv`` (nu, nv, 2); the inner skin is offset by −thickness·normal."""
    nu, nv = points.shape[:2]
    outer = points.reshape(-1, 3)
    inner = (points - thickness * normals).reshape(-1, 3)
    verts = np.vstack([outer, inner])
    tex = np.vstack([uv.reshape(-1, 2), uv.reshape(-1, 2)])
    N = nu * nv

    def idx(i, j, layer=0):
        return layer * N + i * nv + j

    faces = []
    for i in range(nu - 1):
        for j in range(nv - 1):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            faces += [(a, b, c), (a, c, d)]  # outer, CCW seen from outside (u × v = normal)
            a, b, c, d = idx(i, j, 1), idx(i + 1, j, 1), idx(i + 1, j + 1, 1), idx(i, j + 1, 1)
            faces += [(a, c, b), (a, d, c)]
    # rim
    rim = [(i, 0) for i in range(nu - 1)] + [(nu - 1, j) for j in range(nv - 1)] + [(i, nv - 1) for i in range(nu - 1, 0, -1)] + [(0, j) for j in range(nv - 1, 0, -1)]
    for k in range(len(rim)):
        i0, j0 = rim[k]
        i1, j1 = rim[(k + 1) % len(rim)]
        a, b = idx(i0, j0), idx(i1, j1)
        c, d = idx(i1, j1, 1), idx(i0, j0, 1)
        faces += [(a, d, c), (a, c, b)]
    return f'<mesh name="{name}" vertex="{_f(verts)}" face="{" ".join(str(v) for t in faces for v in t)}" texcoord="{_f(tex)}"/>'


def _face_mesh(o: SceneObject, name: str) -> str:
    """Textured skin of an object's face in the object frame (z = 0 is the face)."""
    if o.shape == "box":
        w, h = o.size[0], o.size[1]
        xs, ys = np.array([-w / 2, w / 2]), np.array([-h / 2, h / 2])
        P = np.zeros((2, 2, 3))
        P[:, :, 0] = xs[:, None]
        P[:, :, 1] = ys[None, :]
        Nrm = np.zeros_like(P)
        Nrm[:, :, 2] = 1.0
        uv = np.stack(np.meshgrid([0.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1)
        return _slab_mesh(name, P, Nrm, uv, FACE_SKIN_M)
    r, _ = o.size
    aw, ah = o.face_size
    rr = r + LABEL_SKIN_M
    n_seg = max(4, int(math.ceil(aw / rr / (math.pi / 24))))
    phis = np.linspace(-aw / rr / 2, aw / rr / 2, n_seg + 1)
    ys = np.array([-ah / 2, ah / 2])
    # cylinder axis along obj y at z = −r; the surface point at angle φ: x = rr sin φ, z = rr cos φ − r
    P = np.zeros((len(phis), 2, 3))
    P[:, :, 0] = (rr * np.sin(phis))[:, None]
    P[:, :, 1] = ys[None, :]
    P[:, :, 2] = (rr * np.cos(phis) - r)[:, None]
    Nrm = np.zeros_like(P)
    Nrm[:, :, 0] = np.sin(phis)[:, None]
    Nrm[:, :, 2] = np.cos(phis)[:, None]
    uv = np.stack(np.meshgrid(np.linspace(0.0, 1.0, len(phis)), [0.0, 1.0], indexing="ij"), axis=-1)
    return _slab_mesh(name, P, Nrm, uv, LABEL_SKIN_M * 0.9)


def _square_texels(img: np.ndarray, width_m: float, height_m: float) -> np.ndarray:
    """The texture resampled so that its texels are square on the face it is printed on
    (``width_m`` × ``height_m``), the sparser axis upsampled to the denser one's density; as
    it is when the texels are square within 5 %. The renderer picks a texture's mipmap level
    from the denser axis, so a label stretched 2.2 : 1 (the built-in reagent label, 720 × 300
    px on 75 × 70 mm) was printed 2.2 times blurrier along its height than across, and the
    more so the farther the camera: a blur no camera has (docs/labware.md)."""
    import cv2

    h, w = img.shape[:2]
    du, dv = w / width_m, h / height_m  # texels per metre across and along the height
    if abs(du / dv - 1.0) <= 0.05:
        return img
    if du > dv:
        size = (w, int(round(height_m * du)))
    else:
        size = (int(round(width_m * dv)), h)
    return cv2.resize(img, size, interpolation=cv2.INTER_CUBIC)


def _png(img: np.ndarray) -> bytes:
    import cv2

    # MuJoCo maps texture row 0 to v = 1 for 2D textures on meshes (OpenGL convention), so the
    # PNG is written upside down: the image's top row ends up at the face's top edge (obj +y).
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[::-1, :, ::-1]))
    if not ok:  # pragma: no cover - cv2 failure
        raise RuntimeError("could not encode texture as PNG")
    return buf.tobytes()


MARKER_QUIET_ZONE = 0.25  # white margin around a drawn marker, in units of its side (labarm.vision.fiducials.marker_image)


def _marker_geom(name: str, m, dictionary: str, T_parent: np.ndarray, asset_xml: list, assets: dict, proud_m: float = 0.0003 + FACE_SKIN_M * 0.5) -> str:
    """A declared fiducial drawn as a thin textured skin (visual only) at ``T_parent @ m.pose``:
    the black square ``m.size_m`` wide inside its white quiet zone, its printed face ``proud_m``
    in front of the declared pose — on an object 0.3 mm over the face's own textured skin
    (``FACE_SKIN_M``), on a rack's or nest's bare face 0.3 mm (a sticker: drawn 0.7 mm proud,
    the fixture's markers put it 0.7 mm off, measured)."""

    img = marker_image(m.id, 240, dictionary, MARKER_QUIET_ZONE)
    side = m.size_m * (1 + 2 * MARKER_QUIET_ZONE)
    assets[f"tex_{name}.png"] = _png(img)
    asset_xml.append(f'<texture name="tex_{name}" type="2d" file="tex_{name}.png"/>')
    asset_xml.append(f'<material name="mat_{name}" texture="tex_{name}" texrepeat="1 1" specular="0.05" shininess="0.1"/>')
    xs = np.array([-side / 2, side / 2])
    P = np.zeros((2, 2, 3))
    P[:, :, 0] = xs[:, None]
    P[:, :, 1] = xs[None, :]
    P[:, :, 2] = proud_m
    Nrm = np.zeros_like(P)
    Nrm[:, :, 2] = 1.0
    uv = np.stack(np.meshgrid([0.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1)
    asset_xml.append(_slab_mesh(f"mesh_{name}", P, Nrm, uv, 0.0003))
    return f'<geom name="{name}" type="mesh" mesh="mesh_{name}" material="mat_{name}" {_pose_attr(T_parent @ m.pose.matrix)} {_VIS} group="1"/>'


def _inertia_box(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    return (m * (sy * sy + sz * sz) / 12, m * (sx * sx + sz * sz) / 12, m * (sx * sx + sy * sy) / 12)


def _flange_object(o: SceneObject, T_flange_obj, asset_xml: list[str], assets: dict[str, bytes], textures: dict[str, np.ndarray]) -> str:
    """A textured box welded rigidly to the flange (a body without a joint): a calibration
    board on the tool. Its collision box is in the robot's contact group (it touches the
    scene, not the arm); its geom is named ``robot_attached_<name>``."""

    if o.shape != "box":
        raise InputError(f"flange object {o.name!r}: only a box can ride on the flange, got shape {o.shape!r}")
    T = np.asarray(T_flange_obj, float)
    if T.shape != (4, 4):
        raise InputError(f"flange object {o.name!r}: T_flange_obj must be (4, 4), got {T.shape}")
    w, h, t = o.size
    inner = lie.make_transform(None, np.array([0.0, 0.0, -(t + FACE_SKIN_M) / 2]))
    geoms = [f'<geom name="robot_attached_{o.name}" type="box" size="{_f([w / 2, h / 2, (t - FACE_SKIN_M) / 2])}" {_pose_attr(inner)} rgba="{_f(o.rgba)}" {_ROBOT}/>']
    if o.texture is not None:
        img = o.texture.image()
        textures[o.name] = img
        assets[f"tex_{o.name}.png"] = _png(img)
        asset_xml.append(f'<texture name="tex_{o.name}" type="2d" file="tex_{o.name}.png"/>')
        asset_xml.append(f'<material name="mat_{o.name}" texture="tex_{o.name}" texrepeat="1 1" specular="0.15" shininess="0.2"/>')
        asset_xml.append(_face_mesh(o, f"face_{o.name}"))
        geoms.append(f'<geom name="obj_{o.name}_face" type="mesh" mesh="face_{o.name}" material="mat_{o.name}" {_VIS} group="1"/>')
    inertial = f'<inertial pos="{_f(o.T_obj_center[:3, 3])}" mass="{o.mass_kg:.6g}" diaginertia="{_f(_inertia_box(o.mass_kg, w, h, t))}"/>'
    return f'<body name="obj_{o.name}" {_pose_attr(T)} gravcomp="1">{inertial}{"".join(geoms)}</body>'


def build_scene_xml(robot: RobotModel, scenario: Scenario, gains: ServoGains | None = None,
                    flange_objects: Sequence[tuple[SceneObject, np.ndarray]] = ()) -> SceneXML:
    """MJCF text + assets of the whole scene. The arm's joint i is named ``robot.joint_names[i]``.

    ``flange_objects``: (box SceneObject, T_flange_obj (4, 4)) pairs welded rigidly to the
    flange (e.g. a calibration board on the tool; its ``pose`` is ignored); their ground truth
    is read like any object's (``LabSim.T_world_obj``)."""
    n = robot.dof
    is_iiwa = robot.name.startswith("kuka_iiwa14") and n == 7
    if gains is None:
        if is_iiwa:
            gains = IIWA14_GAINS
        else:  # another arm: no published data here; moderate defaults, pass ServoGains to tune
            gains = ServoGains((1000.0,) * n, (60.0,) * n, (200.0,) * n, (0.2,) * n, (0.3,) * n)
    assets: dict[str, bytes] = {}
    textures: dict[str, np.ndarray] = {}
    asset_xml: list[str] = []
    world: list[str] = []
    sc = scenario

    # -- environment ----------------------------------------------------------------------
    asset_xml.append('<texture name="floor_tex" type="2d" builtin="checker" rgb1="0.46 0.47 0.50" rgb2="0.40 0.41 0.44" width="256" height="256"/>')
    asset_xml.append(f'<material name="floor_mat" texture="floor_tex" texrepeat="8 8" rgba="{_f(sc.floor_rgba)}"/>')
    world.append(f'<geom name="floor" type="plane" size="6 6 0.05" material="floor_mat" {_ENV}/>')
    for pname, psize, T in sc.robot.pedestal_boxes():
        world.append(f'<geom name="{pname}" type="box" size="{_f(np.array(psize) / 2)}" {_pose_attr(T)} rgba="{_f(sc.robot.pedestal_rgba)}" {_ENV}/>')
    if sc.bench is not None:
        b = sc.bench
        cx, cy = b.center_xy
        world.append(f'<geom name="bench" type="box" size="{_f([b.size[0] / 2, b.size[1] / 2, (b.height - b.top_thickness) / 2])}" pos="{_f([cx, cy, (b.height - b.top_thickness) / 2])}" rgba="{_f(b.body_rgba)}" {_ENV}/>')
        world.append(f'<geom name="bench_top" type="box" size="{_f(np.array(b.top_size) / 2)}" pos="{_f(b.T_world_top[:3, 3])}" rgba="{_f(b.rgba)}" {_ENV} friction="0.9 0.01 0.001"/>')
    for o in sc.obstacles:
        if o.shape == "box":
            size = np.array(o.size) / 2
        elif o.shape == "sphere":
            size = np.array(o.size[:1])
        else:
            size = np.array([o.size[0], o.size[1] / 2])
        world.append(f'<geom name="{o.name}" type="{o.shape}" size="{_f(size)}" {_pose_attr(o.pose.matrix)} rgba="{_f(o.rgba)}" {_ENV}/>')
    for fx in sc.racks + sc.nests:
        for bname, bsize, T in fx.boxes():
            world.append(f'<geom name="{bname}" type="box" size="{_f(np.array(bsize) / 2)}" {_pose_attr(T)} rgba="{_f(fx.rgba)}" {_ENV} friction="0.6 0.01 0.001"/>')
        top = fx.pose.matrix
        for m in fx.markers:
            world.append(_marker_geom(f"{fx.name}_m{m.id}", m, fx.marker_dictionary, top, asset_xml, assets, proud_m=0.0003))
    for lt in sc.lights:
        kind = 'directional="true"' if lt.directional else ""
        world.append(
            f'<light name="{lt.name}" pos="{_f(lt.pos)}" dir="{_f(lt.dir)}" diffuse="{_f(lt.diffuse)}" ambient="{_f(lt.ambient)}" specular="{_f(lt.specular)}" castshadow="{str(lt.castshadow).lower()}" {kind}/>'
        )

    # -- objects (free bodies with a mocap "hand" each) --------------------------------------
    object_bodies, mocap_bodies, weld_names = {}, {}, {}
    equality: list[str] = []
    for o in sc.objects:
        bname = f"obj_{o.name}"
        object_bodies[o.name] = bname
        geoms = []
        T_c = o.T_obj_center
        fr = f'friction="{o.friction:.6g} 0.02 0.001" condim="4"'
        if o.shape == "box":
            w, h, t = o.size
            inner = lie.make_transform(None, np.array([0.0, 0.0, -(t + FACE_SKIN_M) / 2]))
            geoms.append(f'<geom name="{bname}_body" type="box" size="{_f([w / 2, h / 2, (t - FACE_SKIN_M) / 2])}" {_pose_attr(inner)} rgba="{_f(o.rgba)}" {_ENV} {fr}/>')
            inertia = _inertia_box(o.mass_kg, w, h, t)
            com = T_c[:3, 3]
        else:
            r, h = o.size
            geoms.append(f'<geom name="{bname}_body" type="cylinder" size="{_f([r, h / 2])}" {_pose_attr(T_c)} rgba="{_f(o.rgba)}" {_ENV} {fr}/>')
            ixx = o.mass_kg * (3 * r * r + h * h) / 12
            inertia = (ixx, o.mass_kg * r * r / 2, ixx)  # cylinder axis = body y
            com = T_c[:3, 3]
        if o.texture is not None:
            img = o.texture.image()
            textures[o.name] = img
            assets[f"tex_{o.name}.png"] = _png(_square_texels(img, *(o.size[:2] if o.shape == "box" else o.face_size)))
            asset_xml.append(f'<texture name="tex_{o.name}" type="2d" file="tex_{o.name}.png"/>')
            asset_xml.append(f'<material name="mat_{o.name}" texture="tex_{o.name}" texrepeat="1 1" specular="0.15" shininess="0.2"/>')
            asset_xml.append(_face_mesh(o, f"face_{o.name}"))
            geoms.append(f'<geom name="{bname}_face" type="mesh" mesh="face_{o.name}" material="mat_{o.name}" {_VIS} group="1"/>')
        for m in o.markers:
            geoms.append(_marker_geom(f"{bname}_m{m.id}", m, o.marker_dictionary, np.eye(4), asset_xml, assets))
        inertial = f'<inertial pos="{_f(com)}" mass="{o.mass_kg:.6g}" diaginertia="{_f(inertia)}"/>'
        joint = f'<freejoint name="{bname}_free"/>' if o.dynamic else ""
        world.append(f'<body name="{bname}" {_pose_attr(o.pose.matrix)}>{joint}{inertial}{"".join(geoms)}</body>')
        if o.dynamic:
            mname = f"hand_{o.name}"
            mocap_bodies[o.name] = mname
            world.append(f'<body name="{mname}" mocap="true" {_pose_attr(o.pose.matrix)}/>')
            wname = f"weld_{o.name}"
            weld_names[o.name] = wname
            equality.append(f'<weld name="{wname}" body1="{mname}" body2="{bname}" relpose="0 0 0 1 0 0 0" active="false" solref="0.01 1" solimp="0.95 0.99 0.001"/>')

    # -- cameras ----------------------------------------------------------------------------
    cam_names: dict[str, str] = {}
    wrist_cams: list[CameraSpec] = []

    def cam_xml(c: CameraSpec, T: np.ndarray) -> str:
        mj = f"cam_{c.name}"
        cam_names[c.name] = mj
        R = _mj_cam_R(T[:3, :3])
        # pinhole intrinsics: MuJoCo 4 takes focal/principal in pixels with a sensor size; its
        # principal offset is measured opposite to OpenCV's (u right, v down) on both axes
        # (pinned by tests/sim/test_world.py::test_projection_matches_render with cx, cy off-centre)
        body = lie.make_transform(T[:3, :3], T[:3, :3] @ np.array([0.0, 0.0, -c.body_size[2] / 2 - 0.001]) + T[:3, 3])
        return (
            f'<camera name="{mj}" pos="{_f(T[:3, 3])}" quat="{_quat(R)}" resolution="{c.width} {c.height}" '
            f'focalpixel="{c.fx:.9g} {c.fy:.9g}" principalpixel="{-(c.cx - (c.width - 1) / 2):.9g} {-(c.cy - (c.height - 1) / 2):.9g}" sensorsize="{c.width * 1e-5:.9g} {c.height * 1e-5:.9g}"/>'
            f'<geom name="{mj}_housing" type="box" size="{_f(np.array(c.body_size) / 2)}" {_pose_attr(body)} rgba="0.15 0.15 0.17 1" {_VIS}/>'
        )

    for c in sc.cameras:
        if c.mount == "world":
            world.append(cam_xml(c, c.pose.matrix))
        else:
            wrist_cams.append(c)

    # -- the arm ------------------------------------------------------------------------------
    T_wb = sc.T_world_base
    caps_by_frame: dict[int, list] = {}
    for cap in robot.capsules:
        if cap.name.startswith("tool_finger"):
            continue  # fingers are modelled as moving bodies below
        caps_by_frame.setdefault(cap.frame, []).append(cap)

    def capsule_geoms(frame: int, rgba: str) -> str:
        out = []
        for k, cap in enumerate(caps_by_frame.get(frame, [])):
            nm = cap.name or f"f{frame}_{k}"
            a, b = np.array(cap.a), np.array(cap.b)
            if np.linalg.norm(b - a) < 1e-9:
                out.append(f'<geom name="robot_{nm}" type="sphere" size="{cap.radius:.6g}" pos="{_f(a)}" rgba="{rgba}" {_ROBOT} mass="0"/>')
            else:
                out.append(f'<geom name="robot_{nm}" type="capsule" fromto="{_f(np.concatenate([a, b]))}" size="{cap.radius:.6g}" rgba="{rgba}" {_ROBOT} mass="0"/>')
        return "".join(out)

    orange, grey = "1.0 0.42 0.05 1", "0.85 0.85 0.85 1"
    M = robot.M_joints
    tree_open: list[str] = [f'<body name="robot_base" {_pose_attr(T_wb)}>' + capsule_geoms(0, grey)]
    T_parent = np.eye(4)
    actuators, vel_actuators, joints = [], [], []  # ids: positions 0..n-1, velocities n..2n-1, fingers
    for i in range(n):
        T_rel = lie.inverse(T_parent) @ M[i]
        Rinv = M[i][:3, :3].T
        S = robot.screw_axes[i]
        jname = robot.joint_names[i]
        lo, hi = robot.q_lower[i], robot.q_upper[i]
        limited = np.isfinite(lo) and np.isfinite(hi)
        rng = f'limited="true" range="{lo:.17g} {hi:.17g}"' if limited else 'limited="false"'
        if robot.joint_types[i] == "revolute":
            w, v = S[3:], S[:3]
            p_axis = np.cross(w, v)  # point on the axis closest to the base origin
            p_loc = lie.inverse(M[i]) @ np.append(p_axis, 1.0)
            jx = f'<joint name="{jname}" type="hinge" axis="{_f(Rinv @ w)}" pos="{_f(p_loc[:3])}" {rng}'
        else:
            jx = f'<joint name="{jname}" type="slide" axis="{_f(Rinv @ S[:3])}" pos="0 0 0" {rng}'
        jx += f' armature="{gains.armature[i]:.6g}" damping="{gains.damping[i]:.6g}" actuatorfrclimited="true" actuatorfrcrange="{-gains.tau_max[i]:.6g} {gains.tau_max[i]:.6g}"/>'
        joints.append(jname)
        if is_iiwa:
            m, com, I = IIWA14_INERTIALS[i]
            inertial = f'<inertial pos="{_f(com)}" mass="{m}" diaginertia="{_f(I)}"/>'
        else:  # no published data: a capsule-shaped guess of 2 kg per link
            inertial = '<inertial pos="0 0 0.05" mass="2" diaginertia="0.02 0.02 0.005"/>'
        tree_open.append(f'<body name="robot_link{i + 1}" {_pose_attr(T_rel)} gravcomp="1">{jx}{inertial}{capsule_geoms(i + 1, orange if i % 2 else grey)}')
        actuators.append(f'<position name="act_pos_{i + 1}" joint="{jname}" kp="{gains.kp[i]:.6g}" kv="0"/>')
        vel_actuators.append(f'<velocity name="act_vel_{i + 1}" joint="{jname}" kv="{gains.kv[i]:.6g}"/>')
        T_parent = M[i]
    actuators += vel_actuators
    # flange + tool
    T_rel = lie.inverse(T_parent) @ robot.M_flange
    flange = [f'<body name="robot_flange" {_pose_attr(T_rel)} gravcomp="1">', '<site name="flange" pos="0 0 0" size="0.005" rgba="0 0 1 0"/>']
    finger_joints = ("", "")
    if robot.T_flange_tool is not None:
        flange.append(f'<site name="tcp" {_pose_attr(robot.T_flange_tool)} size="0.004" rgba="1 0 0 0"/>')
        flange.append(capsule_geoms(n + 1, "0.12 0.12 0.13 1"))
        g = next((x for x in GRIPPERS.values() if x.name == robot.tool_name), None)
        if g is not None:
            prefix = "hand_e" if g.name == "robotiq_hand_e" else g.name.removeprefix("robotiq_")
            m_body = g.mass_kg - 0.1
            flange.append(f'<inertial pos="0 0 {g.body_z_m / 2:.6g}" mass="{m_body}" diaginertia="0.003 0.003 0.0015"/>')
            half_y = 0.035 if g.stroke_m <= 0.05 else g.stroke_m / 2 + 0.01
            flange.append(f'<geom name="{prefix}_housing" type="box" size="0.045 {half_y:.6g} {g.body_z_m / 2 - 0.008:.6g}" pos="0 0 {g.body_z_m / 2 + 0.008:.6g}" rgba="0.12 0.12 0.13 1" {_VIS}/>')
            pad = g.pad_m
            pad_z = g.pad_center_z_m
            f_max = g.force_max_n / 2 if g.name != "robotiq_hand_e" else FINGER_FORCE_MAX_N
            for side, sgn in (("left", 1.0), ("right", -1.0)):
                jn = f"{prefix}_finger_{side}"
                flange.append(
                    f'<body name="robot_finger_{side}" pos="0 0 0" gravcomp="1">'
                    f'<joint name="{jn}" type="slide" axis="0 {sgn:.0f} 0" limited="true" range="0 {g.stroke_m / 2:.6g}" damping="2" armature="0.01"/>'
                    f'<inertial pos="0 {sgn * 0.01:.4g} {pad_z:.6g}" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>'
                    f'<geom name="robot_finger_{side}_pad" type="box" size="{_f(np.array(pad) / 2)}" pos="0 {sgn * pad[1] / 2:.6g} {pad_z:.6g}" rgba="0.25 0.25 0.27 1" {_ROBOT} friction="1.5 0.03 0.001" condim="4" solref="0.004 1" solimp="0.97 0.995 0.0005"/>'
                    f'<geom name="robot_finger_{side}_base" type="box" size="0.012 0.006 0.008" pos="0 {sgn * (pad[1] + 0.006):.6g} {g.body_z_m - 0.004:.6g}" rgba="0.3 0.3 0.32 1" {_VIS}/>'
                    "</body>"
                )
                actuators.append(f'<position name="act_{jn}" joint="{jn}" kp="{FINGER_KP_N_M}" kv="{FINGER_KV_N_S_M}" forcelimited="true" forcerange="{-f_max:.6g} {f_max:.6g}" ctrllimited="true" ctrlrange="0 {g.stroke_m / 2:.6g}"/>')
            finger_joints = (f"{prefix}_finger_left", f"{prefix}_finger_right")
    for c in wrist_cams:
        flange.append(cam_xml(c, c.pose.matrix))
    for o, T_fo in flange_objects:
        if o.name in object_bodies:

            raise InputError(f"flange object {o.name!r}: the scenario has an object of that name")
        object_bodies[o.name] = f"obj_{o.name}"
        flange.append(_flange_object(o, T_fo, asset_xml, assets, textures))
    tree = "".join(tree_open) + "".join(flange) + "</body>" + "</body>" * (n + 1)
    world.append(tree)

    max_w = max([c.width for c in sc.cameras] + [OVERVIEW_MAX[0]])
    max_h = max([c.height for c in sc.cameras] + [OVERVIEW_MAX[1]])
    znear_m = min([c.depth_min_m for c in sc.cameras] + [0.05]) * 0.5
    extent = 3.0
    xml = f"""<mujoco model={quoteattr('labarm_' + sc.name)}>
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
  <option timestep="{sc.physics.timestep_s:.9g}" gravity="{_f(sc.physics.gravity)}" integrator="{sc.physics.integrator}" cone="elliptic" impratio="10"/>
  <statistic extent="{extent}" center="0.5 0 0.8"/>
  <visual>
    <global offwidth="{max_w}" offheight="{max_h}"/>
    <map znear="{znear_m / extent:.6g}" zfar="{DEPTH_FARTHEST_M / extent:.6g}"/>
    <quality shadowsize="2048" offsamples="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
  </visual>
  <asset>
    {"".join(asset_xml)}
  </asset>
  <worldbody>
    {"".join(world)}
  </worldbody>
  <contact>
    <exclude body1="robot_base" body2="robot_link1"/>
  </contact>
  <equality>
    {"".join(equality)}
  </equality>
  <actuator>
    {"".join(actuators)}
  </actuator>
</mujoco>
"""
    return SceneXML(
        xml=xml,
        assets=assets,
        joint_names=tuple(joints),
        finger_joints=finger_joints,
        object_bodies=object_bodies,
        mocap_bodies=mocap_bodies,
        weld_names=weld_names,
        camera_names=cam_names,
        textures=textures,
        gains=gains,
    )
