"""The hand-eye calibration routine on a Cell: a ChArUco board in the scene, automatic views,
capture, detection, :func:`labarm.calibration.handeye.calibrate_hand_eye`, a mount file.

* :func:`board_scenario` — the scenario with a ChArUco board as a fixed, textured box lying on
  the bench (``Texture`` = :meth:`CharucoSpec.image`), in reach and in view of the wrist camera;
* :func:`view_poses` — candidate camera poses around the board (distance, tilt about varied
  axes, roll about the optical axis, aim jitter), as T_base_cam;
* :func:`calibrate_cell` — visit them with :func:`labarm.skills.move_to` (the unreachable ones are
  skipped with the reason), capture, detect, calibrate; a :class:`CellCalibration`;
* :func:`mount_document` / :func:`write_mount` / :func:`load_mount` — the mount file (JSON, one
  format, also written by ``labarm calibrate hand-eye``) and its :class:`~labarm.control.CameraMount`;
  :func:`apply_mount` puts a mount on a cell's camera (what the controller then uses).

Both set-ups: eye-in-hand (a wrist camera; X = T_flange_cam, the board fixed on the bench,
:func:`board_scenario`) and eye-to-hand (a fixed camera; X = T_base_cam, the board welded to the
flange beside the gripper, :func:`flange_board_cell`, views from :func:`board_view_poses`).

Frames as in :mod:`labarm.calibration.handeye` (OpenCV optical camera frame).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labarm import kinematics, lie, skills
from labarm._validate import check_rigid
from labarm.calibration.board import CharucoSpec, detect_board
from labarm.calibration.handeye import HandEyeOptions, HandEyeResult, HandEyeView, PoseDiversity, calibrate_hand_eye
from labarm.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from labarm.cell import SimCell
from labarm.cell.world import ObjectSpec
from labarm.control import CameraMount
from labarm.errors import InputError, OutputError
from labarm.outcome import Outcome, Status
from labarm.scenario import Pose, Scenario, SceneObject, Texture, default_scenario, load_scenario
from labarm.vision import Intrinsics, project

__all__ = [
    "CALIBRATION_BOARD",
    "MOUNT_FORMAT",
    "ViewRecord",
    "CellCalibration",
    "FLANGE_BOARD",
    "board_scenario",
    "view_poses",
    "flange_board",
    "flange_board_cell",
    "board_view_poses",
    "calibrate_cell",
    "calibrate_cell_intrinsics",
    "mount_document",
    "write_mount",
    "load_mount",
    "apply_mount",
    "CALIBRATION_FORMAT",
    "CellCalibrationFile",
    "write_calibration",
    "existing_calibration",
    "load_calibration",
]

# 9 × 6 squares of 35 mm (0.315 × 0.21 m): ~36 px squares for the wrist camera at 0.3 m
CALIBRATION_BOARD = CharucoSpec(9, 6, 0.035, 0.026, "DICT_5X5_100")
BOARD_OBJECT = "charuco_board"
MOUNT_FORMAT = "labarm-mount/1"
CALIBRATION_FORMAT = "labarm-calibration/1"
# eye-to-hand: 7 × 5 squares of 35 mm (0.245 × 0.175 m) on the flange, ~22-40 px squares for the
# scene camera (fx 615) at 0.55-0.95 m; 4 × 4 markers (larger cells at a distance), and another
# dictionary than the bench board's, so the two boards never mix
FLANGE_BOARD = CharucoSpec(7, 5, 0.035, 0.026, "DICT_4X4_50")
FLANGE_BOARD_OBJECT = "flange_board"


# -- the board in the scene -----------------------------------------------------------------
def board_scenario(scenario=None, board: CharucoSpec = CALIBRATION_BOARD, *, xy=(0.73, 0.0), yaw_rad: float = 0.0, clear_bench: bool = True,
                   thickness_m: float = 0.004, px_per_square: int = 120, name: str = BOARD_OBJECT):
    """``scenario`` (None = the default scene, a Scenario or a path) with ``board`` lying face up
    on the bench at world ``xy`` [m] (texture x toward world −y turned by ``yaw_rad``, texture top
    away from the robot), a fixed object named ``name``. ``clear_bench`` removes the other objects
    (a calibration set-up; the planner still avoids the bench, the pedestal and the obstacles)."""

    scn = default_scenario() if scenario is None else scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if scn.bench is None:
        raise InputError("scenario: the board lies on the bench, and this scenario has none")
    if not isinstance(board, CharucoSpec):
        raise InputError(f"board: expected a CharucoSpec, got {type(board).__name__}")
    w, h = board.size_m
    R = lie.matrix_from_rpy(np.array([0.0, 0.0, -math.pi / 2 + float(yaw_rad)]))
    T = lie.make_transform(R, np.array([float(xy[0]), float(xy[1]), scn.bench.height + thickness_m]))
    obj = SceneObject(name, "box", (w, h, thickness_m), Pose.from_matrix(T), texture=Texture(board.image(px_per_square)), kind="charuco",
                      rgba=(0.95, 0.95, 0.95, 1.0), dynamic=False)
    others = () if clear_bench else tuple(o for o in scn.objects if o.name != name)
    return scn.replace(objects=others + (obj,))


def view_poses(T_base_board_centre, n: int, rng: np.random.Generator, *, distance_m=(0.3, 0.6), tilt_deg=(15.0, 40.0), roll_deg=(-60.0, 60.0),
               aim_jitter_m: float = 0.03, azimuth_deg=(-110.0, 110.0)) -> np.ndarray:
    """(n, 4, 4) camera poses T_base_cam looking at the board: at a distance in ``distance_m``
    from the aim point (the centre jittered by up to ``aim_jitter_m`` in the board plane), the
    optical axis tilted from the board normal by ``tilt_deg`` toward an azimuth in ``azimuth_deg``
    (about the board normal, 0° = the board's −y, i.e. toward the robot for the bench board),
    turned about the optical axis by ``roll_deg``. Board-frame z is the face normal (out)."""
    T_bc = np.asarray(T_base_board_centre, float)
    out = np.empty((int(n), 4, 4))
    for k in range(int(n)):
        d = rng.uniform(*distance_m)
        tilt = math.radians(rng.uniform(*tilt_deg))
        az = math.radians(rng.uniform(*azimuth_deg)) - math.pi / 2
        aim = np.array([*rng.uniform(-aim_jitter_m, aim_jitter_m, 2), 0.0])
        direction = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])  # board frame, from aim to camera
        eye = aim + d * direction
        z = -direction
        x0 = np.cross(np.array([0.0, 1.0, 0.0]), z)  # image right ≈ board x when looking straight down (roll 0)
        x0 /= np.linalg.norm(x0)
        y0 = np.cross(z, x0)
        roll = math.radians(rng.uniform(*roll_deg))
        x = math.cos(roll) * x0 + math.sin(roll) * y0
        y = np.cross(z, x)
        out[k] = T_bc @ lie.make_transform(np.column_stack([x, y, z]), eye)
    return out


# -- eye-to-hand: the board on the flange ---------------------------------------------------------
def flange_board(board: CharucoSpec = FLANGE_BOARD, *, gap_m: float = 0.052, z0_m: float = 0.03, thickness_m: float = 0.004, px_per_square: int = 120,
                 name: str = FLANGE_BOARD_OBJECT):
    """(SceneObject, T_flange_obj): ``board`` as a textured plate beside the gripper, its face
    ``gap_m`` from the flange axis on the flange's −x side (the wrist camera is on +x) facing
    away from it, the long side along the flange y (the fingers' axis), the short side along the
    flange z from ``z0_m`` (clear of the wrist) toward the tool; texture "up" = the tool's
    direction (flange +z). T_flange_obj is the nominal (CAD) pose of the object frame."""

    if not isinstance(board, CharucoSpec):
        raise InputError(f"board: expected a CharucoSpec, got {type(board).__name__}")
    w, h = board.size_m
    R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # x_obj = −y_f, y_obj = z_f, z_obj (out of the face) = −x_f
    T = lie.make_transform(R, np.array([-float(gap_m), 0.0, float(z0_m) + h / 2]))
    obj = SceneObject(name, "box", (w, h, float(thickness_m)), Pose.from_matrix(np.eye(4)), texture=Texture(board.image(px_per_square)), kind="charuco",
                      rgba=(0.95, 0.95, 0.95, 1.0), mass_kg=0.1, dynamic=False)
    return obj, T


def flange_board_cell(scenario=None, board: CharucoSpec = FLANGE_BOARD, *, clear_bench: bool = True, T_flange_obj=None, **cell_kwargs):
    """A :class:`labarm.cell.SimCell` of ``scenario`` (None = the default scene) with ``board``
    welded to the flange (:func:`flange_board`; ``T_flange_obj`` overrides where), and its world
    model knowing it: an object held by the gripper, so the planner keeps it clear of the scene.
    ``clear_bench`` removes the scenario's objects (a calibration set-up). ``cell_kwargs`` go to
    ``SimCell.from_scenario`` (e.g. ``render_scale``)."""

    scn = default_scenario() if scenario is None else scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if clear_bench:
        scn = scn.replace(objects=())
    obj, T_fo = flange_board(board)
    if T_flange_obj is not None:

        T_fo = check_rigid("T_flange_obj", T_flange_obj)
    cell = SimCell.from_scenario(scn, flange_objects=[(obj, T_fo)], **cell_kwargs)
    m = cell.model
    T_flange_tcp = m.T_flange_tool if m.T_flange_tool is not None else np.eye(4)
    cell.world.objects[obj.name] = ObjectSpec(obj.name, "charuco", "box", tuple(obj.size), obj.T_obj_center, np.eye(4), movable=False)
    cell.world.attach(obj.name, lie.inverse(T_flange_tcp) @ T_fo, cell.time_s)
    return cell


def board_view_poses(T_base_cam, intrinsics, board: CharucoSpec, n: int, rng: np.random.Generator, *, distance_m=(0.4, 0.7), tilt_deg=(10.0, 40.0),
                     roll_deg: float = 30.0, image_fraction: float = 0.5, margin_px: float = 12.0, tool_axis_obj=(0.0, 1.0, 0.0),
                     down_base=(0.8, 0.0, -0.6), max_tries: int = 200) -> np.ndarray:
    """(n, 4, 4) board poses T_base_obj (object frame: face centre, z out of the face) in view of
    a fixed camera at ``T_base_cam``: the centre on the ray of a pixel in the middle
    ``image_fraction`` of the image at a distance in ``distance_m``, the face tilted from facing
    the camera by ``tilt_deg`` toward a random direction, turned about its normal so that
    ``tool_axis_obj`` (the tool's direction in the object frame) points as far along
    ``down_base`` as it can in the face's plane (default forward and down, 37° below the
    horizontal), then by ±``roll_deg``; the whole board inside the image by ``margin_px``.
    Measured on the default scene (scene camera, 0.4-0.7 m): 51 of 60 candidates have a
    collision-free IK solution (with ``down_base`` straight down, 45; at 0.55-0.95 m, 12: out
    of reach)."""

    T_bc = np.asarray(T_base_cam, float)
    K = intrinsics
    w, h = board.size_m
    corners = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]], float)
    a_obj = np.asarray(tool_axis_obj, float)
    down_cam = T_bc[:3, :3].T @ np.asarray(down_base, float)
    down_cam /= np.linalg.norm(down_cam)
    out = []
    for _ in range(int(n)):
        for _try in range(max_tries):
            f = float(image_fraction)
            u = K.cx + rng.uniform(-f / 2, f / 2) * K.width
            v = K.cy + rng.uniform(-f / 2, f / 2) * K.height
            ray = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
            ray /= np.linalg.norm(ray)
            p = rng.uniform(*distance_m) * ray
            n0 = -ray  # the face toward the camera
            e1 = np.cross(n0, [0.0, 1.0, 0.0] if abs(n0[1]) < 0.9 else [1.0, 0.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n0, e1)
            az = rng.uniform(0, 2 * math.pi)
            tilt = math.radians(rng.uniform(*tilt_deg))
            z = math.cos(tilt) * n0 + math.sin(tilt) * (math.cos(az) * e1 + math.sin(az) * e2)
            # the object-frame direction a_obj = (ax, ay, 0) in the face plane: point it down, then roll
            d = down_cam - (down_cam @ z) * z
            if np.linalg.norm(d) < 1e-6:
                d = np.cross(z, e1)
            d /= np.linalg.norm(d)
            roll = math.radians(rng.uniform(-roll_deg, roll_deg))
            d = math.cos(roll) * d + math.sin(roll) * np.cross(z, d)
            ang = math.atan2(a_obj[1], a_obj[0])  # the angle of a_obj from x_obj in the face plane
            x = math.cos(-ang) * d + math.sin(-ang) * np.cross(z, d)
            y = np.cross(z, x)
            T_cam_obj = lie.make_transform(np.column_stack([x, y, z]), p)
            uv = project(K, lie.transform_points(T_cam_obj, corners))
            if np.all(np.isfinite(uv)) and np.all(uv >= margin_px) and np.all(uv[:, 0] <= K.width - 1 - margin_px) and np.all(uv[:, 1] <= K.height - 1 - margin_px):
                out.append(T_bc @ T_cam_obj)
                break
        else:
            raise InputError(f"board_view_poses: cannot fit the {w:g}x{h:g} m board in the image at {distance_m} m; try other distances")
    return np.array(out).reshape(-1, 4, 4)


# -- results ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ViewRecord:
    """One candidate view: ``index``, ``status`` "used", "unreachable", "not_seen" or
    "skipped" (enough views already), ``reason``, the planned pose (4, 4) in
    ``T_base_cam_goal`` (eye-in-hand: the camera's T_base_cam; eye-to-hand: the board's
    T_base_obj), the encoders' T_base_flange at capture (or None) and the number of corners seen."""

    index: int
    status: str
    reason: str
    T_base_cam_goal: np.ndarray = field(repr=False)
    T_base_flange: np.ndarray | None = field(default=None, repr=False)
    n_corners: int = 0


@dataclass(frozen=True, eq=False)
class CellCalibration(Outcome):
    """The routine's result: ``mount`` (a :class:`~labarm.control.CameraMount`, or None),
    ``handeye`` (the :class:`HandEyeResult`: residuals, OpenCV's methods side by side, their
    spread, dropped views), ``diversity`` (the verdict), ``views`` (every candidate, with why it
    was or was not used), ``n_used``, ``camera``, ``mount_file`` (where it was written, or "")."""

    camera: str = ""
    mount: object | None = None
    handeye: HandEyeResult | None = None
    diversity: PoseDiversity = field(default_factory=PoseDiversity)
    views: tuple[ViewRecord, ...] = ()
    n_used: int = 0
    mount_file: str = ""

    @property
    def methods(self) -> dict:
        return {} if self.handeye is None else self.handeye.methods

    @property
    def rms_px(self) -> float:
        return math.nan if self.handeye is None else self.handeye.rms_px


# -- the routine --------------------------------------------------------------------------------
def _routine_setup(cell, camera: str, board, board_object, rng, n_views, min_n_views: int):
    """The checks and defaults both routines share: (the camera, "eye_in_hand" / "eye_to_hand"
    by its mount, the board, the board's object in the world model) — the bench board for a
    wrist camera, the flange board for a fixed one."""
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(n_views, int) or isinstance(n_views, bool) or not min_n_views <= n_views <= 200:
        raise InputError(f"n_views: expected a whole number in [{min_n_views}, 200], got {n_views!r}")
    cam = cell.camera(camera)
    mode = "eye_in_hand" if cam.mount.kind == "flange" else "eye_to_hand"
    board = board if board is not None else CALIBRATION_BOARD if mode == "eye_in_hand" else FLANGE_BOARD
    board_object = board_object or (BOARD_OBJECT if mode == "eye_in_hand" else FLANGE_BOARD_OBJECT)
    if board_object not in cell.world.objects:
        how = "a board on the bench: board_scenario()" if mode == "eye_in_hand" else "the board on the flange: flange_board_cell()"
        raise InputError(f"board_object: {board_object!r} is not in the world model ({camera!r} is mounted {cam.mount.kind!r}, so the routine needs "
                         f"{how}); objects: {sorted(cell.world.objects)}")
    return cam, mode, board, board_object


def calibrate_cell(cell, camera: str = "wrist", board: CharucoSpec | None = None, *, n_views: int = 15, rng: np.random.Generator,
                   board_object: str | None = None, nominal_mount=None, nominal_board=None, max_candidates: int | None = None,
                   options: HandEyeOptions | None = None, plan_budget_s: float = 1.0, settle_s: float = 0.3, out: str | Path | None = None,
                   view_kwargs: dict | None = None, intrinsics=None) -> CellCalibration:
    """Hand-eye calibration of ``camera`` on ``cell``: eye-in-hand for a wrist camera (mount
    "flange"; X = T_flange_cam, the board fixed in the cell), eye-to-hand for a fixed one
    (mount "fixed"; X = T_base_cam, the board riding on the flange: :func:`flange_board_cell`).

    ``board`` (default :data:`CALIBRATION_BOARD` / :data:`FLANGE_BOARD`) is the world model's
    ``board_object`` (default :data:`BOARD_OBJECT` / :data:`FLANGE_BOARD_OBJECT`): its rough pose
    (the scenario's place on the bench, or where the gripper holds it: ``nominal_board`` =
    T_flange_obj overrides) only plans the views; the fit estimates the exact one itself.
    Views are planned with ``nominal_mount`` (a CameraMount or its T (4, 4); default the cell's
    current mount — a CAD value on a real cell). Candidates (:func:`view_poses` around the bench
    board, :func:`board_view_poses` in front of the fixed camera) are visited with
    :func:`labarm.skills.move_to` until ``n_views`` saw the board (at most ``max_candidates``,
    default 3 × n_views); each skipped one keeps its reason. Then :func:`calibrate_hand_eye`
    with the camera's intrinsics (or ``intrinsics``: e.g. from :func:`calibrate_cell_intrinsics`); the mount is written to ``out`` (:func:`write_mount`) when
    given and the calibration succeeded.

    FAILED when fewer than ``options.min_views`` views saw the board (or the hand-eye fit
    failed), REFUSED when the views are degenerate; INTERRUPTED/ERROR from the robot."""

    cam, mode, board, board_object = _routine_setup(cell, camera, board, board_object, rng, n_views, 3)
    if nominal_mount is None:
        T_nom = cam.mount.T
    elif isinstance(nominal_mount, CameraMount):
        T_nom = nominal_mount.T
    else:
        T_nom = check_rigid("nominal_mount", nominal_mount)
    opts = options or HandEyeOptions()
    m = cell.model
    q0 = cell.robot.read().q
    T_flange_tcp = lie.inverse(kinematics.fk(m, q0, frame="flange")) @ kinematics.fk(m, q0)
    n_cand = max_candidates or 3 * n_views
    if mode == "eye_in_hand":
        T_tcp_cam = lie.inverse(T_flange_tcp) @ T_nom
        cands = view_poses(_belief_pose(cell, board_object, cell.world.object(board_object)), n_cand, rng, **(view_kwargs or {}))
        goals = cands @ lie.inverse(T_tcp_cam)[None]  # camera pose → TCP pose
    else:
        if nominal_board is not None:
            T_flange_obj = check_rigid("nominal_board", nominal_board)
        else:
            b = cell.world.belief(board_object)
            if b is None or not b.held:
                raise InputError(f"board_object: the world model does not hold {board_object!r} on the flange; build the cell with flange_board_cell() "
                                 "or pass nominal_board (T_flange_obj)")
            T_flange_obj = T_flange_tcp @ b.T_tcp_obj
        cands = board_view_poses(T_nom, cam.intrinsics, board, n_cand, rng, **(view_kwargs or {}))
        goals = cands @ (lie.inverse(T_flange_obj) @ T_flange_tcp)[None]  # board pose → TCP pose
    records, views, stop = _visit(cell, cam, board, cands, goals, n_views, rng, plan_budget_s, settle_s, opts.min_corners)
    if stop is not None:
        return CellCalibration(stop.status, stop.reason, camera=camera, views=tuple(records))
    figures = dict(camera=camera, views=tuple(records), n_used=len(views))
    if len(views) < opts.min_views:
        why = "; ".join(f"{s}: {sum(v.status == s for v in records)}" for s in ("unreachable", "not_seen") if any(v.status == s for v in records))
        return CellCalibration(Status.FAILED, f"only {len(views)} views saw the board, need {opts.min_views} ({why})", **figures)
    he = calibrate_hand_eye(views, intrinsics if intrinsics is not None else cam.intrinsics, mode, opts)
    if not he.ok:
        return CellCalibration(he.status, he.reason, handeye=he, diversity=he.diversity, **figures)
    mount = CameraMount(he.mount_kind, he.T)
    path = ""
    if out is not None:
        path = str(write_mount(out, he, camera=camera))
    reason = f"{mode}: {len(views)} views ({sum(v.status == 'unreachable' for v in records)} unreachable skipped), RMS {he.rms_px:.3f} px, {he.diversity.verdict} diversity"
    return CellCalibration(Status.SUCCEEDED, reason, mount=mount, handeye=he, diversity=he.diversity, mount_file=path, **figures)


def _visit(cell, cam, board, cands, goals, n_views, rng, plan_budget_s, settle_s, min_corners):
    """Visit the candidate TCP ``goals`` until ``n_views`` saw the board: (records, views, the
    move's result when the robot stopped (INTERRUPTED/ERROR), else None)."""

    m = cell.model
    records: list[ViewRecord] = []
    views: list[HandEyeView] = []
    for k, (T_cand, T_goal) in enumerate(zip(cands, goals)):
        if len(views) >= n_views:
            records.append(ViewRecord(k, "skipped", f"{n_views} views already", T_cand))
            continue
        cell.say(f"view {k + 1}: {len(views)}/{n_views} captured")
        r = skills.move_to(cell, T_goal, plan_budget_s=plan_budget_s, rng=rng, settle_s=settle_s)
        if r.status in (Status.INTERRUPTED, Status.ERROR):
            return records, views, r
        if not r.ok:
            records.append(ViewRecord(k, "unreachable", r.reason, T_cand))
            continue
        q = cell.robot.read().q
        frame = cam.camera.capture()
        F = kinematics.fk(m, q, frame="flange")
        if frame is None:
            records.append(ViewRecord(k, "not_seen", "no frame from the camera", T_cand, F))
            continue
        det = detect_board(frame.rgb, board, name=f"view_{k:02d}", min_corners=min_corners)
        if not det.ok:
            records.append(ViewRecord(k, "not_seen", det.reason, T_cand, F, det.n))
            continue
        views.append(HandEyeView(F, det, det.name))
        records.append(ViewRecord(k, "used", det.reason, T_cand, F, det.n))
    return records, views, None


def calibrate_cell_intrinsics(cell, camera: str, board: CharucoSpec | None = None, *, n_views: int = 20, rng: np.random.Generator,
                              board_object: str | None = None, max_candidates: int | None = None, options=None, plan_budget_s: float = 1.0,
                              settle_s: float = 0.3, view_kwargs: dict | None = None):
    """The intrinsics of ``camera`` from ChArUco views the arm makes on ``cell`` (the set-up of
    :func:`calibrate_cell`: the bench board for a wrist camera, the flange board for a fixed one),
    spread over the whole image: a wrist camera aims up to 15 cm off the board (the board lands
    near the image's edges and corners, partly outside: ChArUco corners are interpolated from
    the markers seen), a fixed camera sees the board's centre anywhere in 90 % of the image.
    Returns (:class:`~labarm.calibration.intrinsics.IntrinsicsResult`, the :class:`ViewRecord`
    of every candidate); the result is REFUSED by the coverage check when the views do not
    cover the image or the tilts (see :func:`~labarm.calibration.intrinsics.calibrate_intrinsics`)."""

    cam, mode, board, board_object = _routine_setup(cell, camera, board, board_object, rng, n_views, 6)
    m = cell.model
    q0 = cell.robot.read().q
    T_flange_tcp = lie.inverse(kinematics.fk(m, q0, frame="flange")) @ kinematics.fk(m, q0)
    n_cand = max_candidates or 3 * n_views
    if mode == "eye_in_hand":
        kw = dict(distance_m=(0.3, 0.5), tilt_deg=(5.0, 40.0), roll_deg=(-90.0, 90.0), aim_jitter_m=0.15)
        kw.update(view_kwargs or {})
        cands = view_poses(_belief_pose(cell, board_object, cell.world.object(board_object)), n_cand, rng, **kw)
        goals = cands @ (lie.inverse(lie.inverse(T_flange_tcp) @ cam.mount.T))[None]
    else:
        b = cell.world.belief(board_object)
        if b is None or not b.held:
            raise InputError(f"board_object: the world model does not hold {board_object!r} on the flange; build the cell with flange_board_cell()")
        T_flange_obj = T_flange_tcp @ b.T_tcp_obj
        kw = dict(image_fraction=0.9, margin_px=4.0, tilt_deg=(5.0, 40.0))
        kw.update(view_kwargs or {})
        cands = board_view_poses(cam.mount.T, cam.intrinsics, board, n_cand, rng, **kw)
        goals = cands @ (lie.inverse(T_flange_obj) @ T_flange_tcp)[None]
    records, views, stop = _visit(cell, cam, board, cands, goals, n_views, rng, plan_budget_s, settle_s, 6)
    if stop is not None:
        return IntrinsicsResult(stop.status, stop.reason), tuple(records)
    K = cam.intrinsics
    return calibrate_intrinsics([v.detection for v in views], (K.width, K.height), options), tuple(records)


def _belief_pose(cell, name: str, spec) -> np.ndarray:
    """T_base_obj of the board from the world model (belief, else its scenario pose)."""
    b = cell.world.belief(name)
    if b is not None and getattr(b, "T_base_obj", None) is not None:
        return np.asarray(b.T_base_obj, float)
    for attr in ("T_base_obj", "T_base_nominal"):
        T = getattr(spec, attr, None)
        if T is not None:
            return np.asarray(T, float)
    raise InputError(f"board_object: no pose known for {name!r} in the world model")


# -- the mount file ---------------------------------------------------------------------------
def mount_document(r: HandEyeResult, camera: str = "") -> dict:
    """The JSON document of a hand-eye result: ``format`` (:data:`MOUNT_FORMAT`), ``camera``,
    ``mode``, ``mount`` (a CameraMount kind), ``T`` (4 × 4: T_flange_cam or T_base_cam, metres),
    ``xyz``, ``rpy_deg`` (R = Rz·Ry·Rx), ``quat_wxyz``, and the figures (``T_target``, ``rms_px``,
    ``std_mm``, ``std_deg``, ``views``, ``dropped``, ``diversity``, ``methods``)."""
    T = np.asarray(r.T, float)
    return {
        "format": MOUNT_FORMAT, "camera": camera,
        "mode": r.mode, "mount": r.mount_kind, "T": T.tolist(), "xyz": T[:3, 3].tolist(),
        "rpy_deg": np.degrees(lie.rpy_from_matrix(T[:3, :3])).tolist(), "quat_wxyz": lie.quat_from_matrix(T[:3, :3]).tolist(),
        "T_target": np.asarray(r.T_target).tolist(), "rms_px": r.rms_px, "std_mm": r.std_mm, "std_deg": r.std_deg,
        "views": list(r.views), "dropped": [list(x) for x in r.dropped], "diversity": r.diversity.verdict,
        "methods": {k: np.asarray(v).tolist() for k, v in r.methods.items()},
    }


def write_mount(path: str | Path, r: HandEyeResult, camera: str = "") -> Path:
    """Write :func:`mount_document` of ``r`` as JSON to ``path``; returns the path."""

    p = Path(path)
    try:
        p.write_text(json.dumps(mount_document(r, camera), indent=2))
    except OSError as exc:
        raise OutputError(f"mount file: cannot write {str(p)!r} ({exc.strerror or exc})") from None
    return p


def load_mount(path: str | Path):
    """The :class:`~labarm.control.CameraMount` of a mount file (:func:`mount_document`).
    A missing or malformed file raises :class:`labarm.errors.InputError` saying what is wrong."""

    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"mount file: {str(p)!r} does not exist") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"mount file: cannot read {str(p)!r} as JSON ({exc})") from None
    if not isinstance(doc, dict) or "T" not in doc or doc.get("mount") not in ("flange", "fixed"):
        raise InputError(f"mount file {str(p)!r}: expected a JSON object with 'mount' ('flange' or 'fixed') and 'T' (4 × 4), as written by labarm calibrate")
    T = np.asarray(doc["T"], float) if _is_matrix(doc["T"]) else None
    if T is None:
        raise InputError(f"mount file {str(p)!r}: 'T' must be a 4 × 4 list of numbers")
    return CameraMount(doc["mount"], T)  # CameraMount checks that T is rigid


def _is_matrix(v) -> bool:
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        return False
    return a.shape == (4, 4) and bool(np.all(np.isfinite(a)))


def apply_mount(cell, camera: str, mount) -> None:
    """Use ``mount`` (a CameraMount or a mount file path) for ``camera`` of ``cell`` from now on:
    the cell's CellCamera is replaced by one with that mount (the camera and intrinsics kept)."""

    m = load_mount(mount) if isinstance(mount, (str, Path)) else mount
    if not isinstance(m, CameraMount):
        raise InputError(f"mount: expected a CameraMount or a mount file path, got {type(mount).__name__}")
    cc = cell.camera(camera)
    if cc.mount.kind != m.kind:
        raise InputError(f"mount: {camera!r} is mounted {cc.mount.kind!r}, the mount is {m.kind!r}")
    cell.cameras[camera] = dataclasses.replace(cc, mount=m)


# -- the calibration file of a cell (several cameras) -------------------------------------------
@dataclass(frozen=True)
class CellCalibrationFile:
    """A cell's calibration file read back: camera name → :class:`~labarm.control.CameraMount`
    (``mounts``) and → :class:`labarm.vision.Intrinsics` (``intrinsics``, the cameras that have
    them); pass both to ``SimCell.from_scenario(scenario, mounts=..., intrinsics=...)``."""

    mounts: dict
    intrinsics: dict
    path: str = ""


def write_calibration(path: str | Path, camera: str, result: HandEyeResult, intrinsics=None) -> Path:
    """Put ``camera``'s hand-eye ``result`` (its :func:`mount_document`) and, when given, its
    calibrated ``intrinsics`` into the cell calibration file ``path`` (JSON, ``format``
    :data:`CALIBRATION_FORMAT`, ``cameras``: name → document), keeping the other cameras'
    entries of an existing file; returns the path."""

    if not isinstance(camera, str) or not camera:
        raise InputError(f"camera: expected a camera name, got {camera!r}")
    if not isinstance(result, HandEyeResult) or not result.ok:
        raise InputError("result: expected a successful HandEyeResult (a failed calibration has no mount to write)")
    p = Path(path)
    doc = existing_calibration(p) or {"format": CALIBRATION_FORMAT, "cameras": {}}
    entry = mount_document(result, camera)
    if intrinsics is not None:
        entry["intrinsics"] = intrinsics.to_dict()
    doc["cameras"][camera] = entry
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(doc, indent=2))
    except OSError as exc:
        raise OutputError(f"calibration file: cannot write {str(p)!r} ({exc.strerror or exc})") from None
    return p


def existing_calibration(path: str | Path) -> dict | None:
    """The document of the calibration file at ``path`` that :func:`write_calibration` would
    update, None when there is none; a file there that is not one raises
    :class:`labarm.errors.InputError` (check it before a long calibration)."""
    p = Path(path)
    if not p.exists():
        return None
    if p.is_dir():
        raise InputError(f"calibration file: {str(p)!r} is a folder")
    old = _read_json(p, "calibration file")
    if not isinstance(old, dict) or old.get("format") != CALIBRATION_FORMAT or not isinstance(old.get("cameras"), dict):
        raise InputError(f"calibration file {str(p)!r} exists and is not a labarm calibration file (format {CALIBRATION_FORMAT!r}); "
                         "choose another path or remove it")
    return old


def _read_json(p: Path, what: str):
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"{what}: {str(p)!r} does not exist") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{what}: cannot read {str(p)!r} as JSON ({exc})") from None


def load_calibration(path: str | Path) -> CellCalibrationFile:
    """The mounts (and intrinsics) of a cell calibration file (:func:`write_calibration`) or of
    a single mount file (:func:`write_mount`, with its ``camera``). What is wrong with a file
    raises :class:`labarm.errors.InputError`, naming the camera and the key."""

    p = Path(path)
    doc = _read_json(p, "calibration file")
    if isinstance(doc, dict) and doc.get("format") == MOUNT_FORMAT:
        if not doc.get("camera"):
            raise InputError(f"calibration file {str(p)!r}: a mount file without a 'camera' name; write it with labarm calibrate run, or name the camera")
        entries = {doc["camera"]: doc}
    elif isinstance(doc, dict) and doc.get("format") == CALIBRATION_FORMAT and isinstance(doc.get("cameras"), dict):
        entries = doc["cameras"]
    else:
        raise InputError(f"calibration file {str(p)!r}: expected format {CALIBRATION_FORMAT!r} (cameras: name → mount) or {MOUNT_FORMAT!r}, as written by labarm calibrate")
    mounts, intr = {}, {}
    for name, e in entries.items():
        if not isinstance(e, dict) or e.get("mount") not in ("flange", "fixed") or not _is_matrix(e.get("T")):
            raise InputError(f"calibration file {str(p)!r}: camera {name!r}: expected 'mount' ('flange' or 'fixed') and 'T' (4 × 4 numbers)")
        mounts[name] = CameraMount(e["mount"], np.asarray(e["T"], float))
        if e.get("intrinsics") is not None:
            try:
                intr[name] = Intrinsics.from_dict(e["intrinsics"])
            except InputError as exc:
                raise InputError(f"calibration file {str(p)!r}: camera {name!r}: intrinsics: {exc}") from None
    return CellCalibrationFile(mounts, intr, str(p))
