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

Eye-in-hand only (the wrist camera; X = T_flange_cam, the board fixed on the bench). The
eye-to-hand set-up needs the board to ride on the flange; see docs/calibration.md for why that
is not built on the cell.

Frames as in :mod:`labarm.calibration.handeye` (OpenCV optical camera frame).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labarm import lie
from labarm.calibration.board import CharucoSpec, detect_board
from labarm.calibration.handeye import HandEyeOptions, HandEyeResult, HandEyeView, PoseDiversity, calibrate_hand_eye
from labarm.errors import InputError
from labarm.outcome import Outcome, Status

__all__ = [
    "CALIBRATION_BOARD",
    "MOUNT_FORMAT",
    "ViewRecord",
    "CellCalibration",
    "board_scenario",
    "view_poses",
    "calibrate_cell",
    "mount_document",
    "write_mount",
    "load_mount",
    "apply_mount",
]

# 9 × 6 squares of 35 mm (0.315 × 0.21 m): ~36 px squares for the wrist camera at 0.3 m
CALIBRATION_BOARD = CharucoSpec(9, 6, 0.035, 0.026, "DICT_5X5_100")
BOARD_OBJECT = "charuco_board"
MOUNT_FORMAT = "labarm-mount/1"


# -- the board in the scene -----------------------------------------------------------------
def board_scenario(scenario=None, board: CharucoSpec = CALIBRATION_BOARD, *, xy=(0.73, 0.0), yaw_rad: float = 0.0, clear_bench: bool = True,
                   thickness_m: float = 0.004, px_per_square: int = 120, name: str = BOARD_OBJECT):
    """``scenario`` (None = the default scene, a Scenario or a path) with ``board`` lying face up
    on the bench at world ``xy`` [m] (texture x toward world −y turned by ``yaw_rad``, texture top
    away from the robot), a fixed object named ``name``. ``clear_bench`` removes the other objects
    (a calibration set-up; the planner still avoids the bench, the pedestal and the obstacles)."""
    from labarm.scenario import Pose, Scenario, SceneObject, Texture, default_scenario, load_scenario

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


# -- results ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ViewRecord:
    """One candidate view: ``index``, ``status`` "used", "unreachable", "not_seen" or
    "skipped" (enough views already), ``reason``, the planned T_base_cam (4, 4), the encoders'
    T_base_flange at capture (or None) and the number of corners seen."""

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
def calibrate_cell(cell, camera: str = "wrist", board: CharucoSpec = CALIBRATION_BOARD, *, n_views: int = 15, rng: np.random.Generator,
                   board_object: str = BOARD_OBJECT, nominal_mount=None, max_candidates: int | None = None, options: HandEyeOptions | None = None,
                   plan_budget_s: float = 1.0, settle_s: float = 0.3, out: str | Path | None = None, view_kwargs: dict | None = None) -> CellCalibration:
    """Eye-in-hand calibration of ``camera`` (mount "flange") on ``cell``.

    The board's rough place comes from the world model's ``board_object`` (the scenario pose:
    the routine plans views around it and estimates the exact board pose itself); views are
    planned with ``nominal_mount`` (a CameraMount or T_flange_cam (4, 4); default the cell's
    current mount — a CAD value on a real cell). Candidates from :func:`view_poses` are visited
    with :func:`labarm.skills.move_to` until ``n_views`` saw the board (at most
    ``max_candidates``, default 3 × n_views); each skipped one keeps its reason.
    Then :func:`calibrate_hand_eye` with the camera's intrinsics; the mount is written to ``out``
    (:func:`write_mount`) when given and the calibration succeeded.

    FAILED when fewer than ``options.min_views`` views saw the board (or the hand-eye fit
    failed), REFUSED when the views are degenerate; INTERRUPTED/ERROR from the robot."""
    from labarm import skills
    from labarm.control import CameraMount

    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(n_views, int) or isinstance(n_views, bool) or not 3 <= n_views <= 200:
        raise InputError(f"n_views: expected a whole number in [3, 200], got {n_views!r}")
    cam = cell.camera(camera)
    if cam.mount.kind != "flange":
        raise InputError(f"camera: {camera!r} is mounted {cam.mount.kind!r}; the routine calibrates a wrist (flange) camera; flange cameras: "
                         f"{[n for n, c in cell.cameras.items() if c.mount.kind == 'flange']}")
    spec = cell.world.object(board_object)
    opts = options or HandEyeOptions()
    if nominal_mount is None:
        T_flange_cam = cam.mount.T
    elif isinstance(nominal_mount, CameraMount):
        T_flange_cam = nominal_mount.T
    else:
        from labarm._validate import check_rigid

        T_flange_cam = check_rigid("nominal_mount", nominal_mount)
    m = cell.model
    q0 = cell.robot.read().q
    T_tcp_cam = lie.inverse(m.fk(q0)) @ m.fk(q0, frame="flange") @ T_flange_cam
    T_base_board = _belief_pose(cell, board_object, spec)
    cands = view_poses(T_base_board, max_candidates or 3 * n_views, rng, **(view_kwargs or {}))
    records: list[ViewRecord] = []
    views: list[HandEyeView] = []
    for k, T_cam in enumerate(cands):
        if len(views) >= n_views:
            records.append(ViewRecord(k, "skipped", f"{n_views} views already", T_cam))
            continue
        cell.say(f"view {k + 1}: {len(views)}/{n_views} captured")
        r = skills.move_to(cell, T_cam @ lie.inverse(T_tcp_cam), plan_budget_s=plan_budget_s, rng=rng, settle_s=settle_s)
        if r.status in (Status.INTERRUPTED, Status.ERROR):
            return CellCalibration(r.status, f"view {k}: {r.reason}", camera=camera, views=tuple(records))
        if not r.ok:
            records.append(ViewRecord(k, "unreachable", r.reason, T_cam))
            continue
        q = cell.robot.read().q
        frame = cam.camera.capture()
        F = m.fk(q, frame="flange")
        if frame is None:
            records.append(ViewRecord(k, "not_seen", "no frame from the camera", T_cam, F))
            continue
        det = detect_board(frame.rgb, board, name=f"view_{k:02d}", min_corners=opts.min_corners)
        if not det.ok:
            records.append(ViewRecord(k, "not_seen", det.reason, T_cam, F, det.n))
            continue
        views.append(HandEyeView(F, det, det.name))
        records.append(ViewRecord(k, "used", det.reason, T_cam, F, det.n))
    figures = dict(camera=camera, views=tuple(records), n_used=len(views))
    if len(views) < opts.min_views:
        why = "; ".join(f"{s}: {sum(v.status == s for v in records)}" for s in ("unreachable", "not_seen") if any(v.status == s for v in records))
        return CellCalibration(Status.FAILED, f"only {len(views)} views saw the board, need {opts.min_views} ({why})", **figures)
    he = calibrate_hand_eye(views, cam.intrinsics, "eye_in_hand", opts)
    if not he.ok:
        return CellCalibration(he.status, he.reason, handeye=he, diversity=he.diversity, **figures)
    mount = CameraMount("flange", he.T)
    path = ""
    if out is not None:
        path = str(write_mount(out, he, camera=camera))
    reason = f"{len(views)} views ({sum(v.status == 'unreachable' for v in records)} unreachable skipped), RMS {he.rms_px:.3f} px, {he.diversity.verdict} diversity"
    return CellCalibration(Status.SUCCEEDED, reason, mount=mount, handeye=he, diversity=he.diversity, mount_file=path, **figures)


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
    from labarm.errors import OutputError

    p = Path(path)
    try:
        p.write_text(json.dumps(mount_document(r, camera), indent=2))
    except OSError as exc:
        raise OutputError(f"mount file: cannot write {str(p)!r} ({exc.strerror or exc})") from None
    return p


def load_mount(path: str | Path):
    """The :class:`~labarm.control.CameraMount` of a mount file (:func:`mount_document`).
    A missing or malformed file raises :class:`labarm.errors.InputError` saying what is wrong."""
    from labarm.control import CameraMount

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
    from labarm.control import CameraMount

    m = load_mount(mount) if isinstance(mount, (str, Path)) else mount
    if not isinstance(m, CameraMount):
        raise InputError(f"mount: expected a CameraMount or a mount file path, got {type(mount).__name__}")
    cc = cell.camera(camera)
    if cc.mount.kind != m.kind:
        raise InputError(f"mount: {camera!r} is mounted {cc.mount.kind!r}, the mount is {m.kind!r}")
    cell.cameras[camera] = dataclasses.replace(cc, mount=m)
