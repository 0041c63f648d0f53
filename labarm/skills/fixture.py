"""``locate_fixture``: where a rack or a nest stands, found by the fiducial markers it carries
(declared in the scenario), and the world model's fixture, its slots and its collision
geometry moved there."""

from __future__ import annotations

import math

import numpy as np

from labarm import lie
from labarm.cell.cell import make_estimator
from labarm.cell.world import FiducialPerception
from labarm.errors import InputError
from labarm.outcome import Status
from labarm.skills._common import positive, run_skill
from labarm.skills.locate import confirm_pose
from labarm.skills.motion import PLAN_GUARD_S, move_to
from labarm.skills.results import FixtureResult

__all__ = ["locate_fixture"]


def locate_fixture(cell, fixture: str, camera: str | None = None, *, view: bool = True, max_age_s: float = 0.5, min_confidence: float = 0.15, confirm_frames: int = 3,
                   consistency_m: float = 0.002, consistency_rad: float = 0.02, timeout_s: float = 3.0, max_tilt_deg: float = 5.0, max_height_mm: float = 10.0,
                   plan_budget_s: float = PLAN_GUARD_S, rng: np.random.Generator | None = None) -> FixtureResult:
    """Find the rack or nest ``fixture`` by its declared markers with ``camera`` (default the
    wrist camera) and move it in the world model: its slots (or the nest station) and its
    collision geometry follow, so a later ``place`` goes where it now stands.

    With a camera on the arm and ``view``, the arm first moves (RRT*) to the fixture's viewing
    pose (``Fixture.T_fixture_view`` at where it is believed to stand); when the first sighting
    puts it more than :data:`RECENTER_M` / :data:`RECENTER_DEG` away, it views it again from
    where it was seen (its markers centred, both in the frame). The pose is confirmed
    as :func:`labarm.skills.locate` confirms an object's (``confirm_frames`` consecutive
    detections of confidence ≥ ``min_confidence`` agreeing within ``consistency_m`` /
    ``consistency_rad``, the newest at most ``max_age_s`` old). A fixture stands on its
    surface: the estimate gives its position and its yaw, the surface (the belief) its height
    and level — an estimate tilted more than ``max_tilt_deg`` or off the surface by more than
    ``max_height_mm`` is FAILED with the figures (a wrong marker pose, or the fixture not
    standing where a fixture stands). FAILED when the markers are not confirmed within
    ``timeout_s`` or the viewing pose cannot be reached."""
    f = cell.world.fixture(fixture)
    if not f.markers:
        raise InputError(f"fixture: {fixture!r} carries no markers; fixtures with markers: {sorted(k for k, x in cell.world.fixtures.items() if x.markers)}")
    cam_name = camera if camera is not None else cell.camera_with_mount("flange")
    cam = cell.camera(cam_name)
    for name, v in (("max_age_s", max_age_s), ("timeout_s", timeout_s), ("max_tilt_deg", max_tilt_deg), ("max_height_mm", max_height_mm), ("consistency_m", consistency_m), ("consistency_rad", consistency_rad)):
        positive(name, v)
    positive("min_confidence", min_confidence, allow_zero=True, hi=1.0)
    if isinstance(confirm_frames, bool) or not isinstance(confirm_frames, int) or confirm_frames < 1:
        raise InputError(f"confirm_frames: expected an int >= 1, got {confirm_frames!r}")
    if not isinstance(view, bool):
        raise InputError(f"view: expected True or False, got {view!r}")
    args = dict(fixture=fixture, camera=cam_name, view=view, min_confidence=min_confidence, confirm_frames=confirm_frames, timeout_s=timeout_s)
    return run_skill(cell, "locate_fixture", args, FixtureResult,
                     lambda: _locate_fixture(cell, f, cam_name, cam, view, max_age_s, min_confidence, confirm_frames, consistency_m, consistency_rad, timeout_s, max_tilt_deg, max_height_mm,
                                             plan_budget_s, rng))


def _locate_fixture(cell, f, cam_name, cam, view, max_age_s, min_conf, n_conf, tol_m, tol_rad, timeout_s, max_tilt_deg, max_height_mm, budget_s, rng) -> FixtureResult:
    T_before = np.array(f.T_base_fixture, float)
    base = dict(fixture=f.name, camera=cam_name, T_base_fixture_before=T_before)
    est = make_estimator(FiducialPerception(f.markers, f.dictionary), cam.intrinsics, f.name)
    on_arm = view and cam.mount.kind == "flange" and f.T_fixture_view is not None
    mv = None
    if on_arm:
        mv = move_to(cell, T_before @ f.T_fixture_view, plan_budget_s=budget_s, rng=rng)
        if not mv.ok:
            return FixtureResult(mv.status, f"to the viewing pose of {f.name!r}: {mv.reason}", view=mv, **base)
        # a first sighting from where it was believed; when that is off (the rack moved: its
        # markers off-centre, one perhaps out of the frame), the view again from where it was seen
        hit, frames, found, why = confirm_pose(cell, cam, est, max_age_s, 0.0, 1, tol_m, tol_rad, timeout_s)
        if hit is None:
            return FixtureResult(Status.FAILED, f"not found: no marker of {f.name!r} seen by camera {cam_name!r} from its viewing pose within {timeout_s:.1f} s ({found} of {frames} frames found; last: {why})",
                                 frames=frames, detections=found, view=mv, **base)
        T_coarse = _on_surface(T_before, hit[0])
        if np.linalg.norm(T_coarse[:3, 3] - T_before[:3, 3]) > RECENTER_M or lie.rotation_distance(T_coarse[:3, :3], T_before[:3, :3]) > math.radians(RECENTER_DEG):
            cell.say(f"{f.name!r} seen {np.linalg.norm(T_coarse[:3, 3] - T_before[:3, 3]) * 1e3:.0f} mm from where it was believed: viewing it again from there")
            mv = move_to(cell, T_coarse @ f.T_fixture_view, plan_budget_s=budget_s, rng=rng)
            if not mv.ok:
                return FixtureResult(mv.status, f"to the viewing pose of {f.name!r} where it was first seen: {mv.reason}", view=mv, **base)
    hit, frames, found, why = confirm_pose(cell, cam, est, max_age_s, min_conf, n_conf, tol_m, tol_rad, timeout_s)
    if hit is None:
        return FixtureResult(Status.FAILED, f"not found: the markers of {f.name!r} not confirmed by camera {cam_name!r} within {timeout_s:.1f} s ({found} of {frames} frames found; last: {why})",
                             frames=frames, detections=found, view=mv, **base)
    T_seen, r, t_c, age, conf = hit
    up = T_before[:3, 2]
    tilt = math.degrees(math.acos(float(np.clip(T_seen[:3, 2] @ up, -1.0, 1.0))))
    dz = float((T_seen[:3, 3] - T_before[:3, 3]) @ up)
    figures = dict(tilt_deg=tilt, height_error_mm=dz * 1e3, markers=len(getattr(r, "marker_ids", ())), confidence=conf, frames=frames, detections=found, view=mv, **base)
    if tilt > max_tilt_deg or abs(dz) * 1e3 > max_height_mm:
        return FixtureResult(Status.FAILED, f"ambiguous: the markers put {f.name!r} {tilt:.1f}° off level and {dz * 1e3:+.1f} mm off its surface (limits {max_tilt_deg:g}° / {max_height_mm:g} mm): "
                             "not standing as a fixture stands; the world model keeps it where it was", **figures)
    T_new = _on_surface(T_before, T_seen)
    cell.world.move_fixture(f.name, T_new, cam_name)
    moved = float(np.linalg.norm(T_new[:3, 3] - T_before[:3, 3])) * 1e3
    turned = math.degrees(_yaw(T_before, T_new))
    return FixtureResult(Status.SUCCEEDED, f"{f.name!r} found by its markers ({n_conf} consistent detections): {moved:.1f} mm and {turned:+.2f}° from where it was believed", T_base_fixture=T_new,
                         moved_mm=moved, turned_deg=turned, **figures)


# a first sighting this far from the belief views the fixture again from where it was seen
RECENTER_M = 0.005
RECENTER_DEG = 1.0


def _yaw(T_before: np.ndarray, T_seen: np.ndarray) -> float:
    """The turn of ``T_seen``'s x about ``T_before``'s up (its z) [rad]."""
    up = T_before[:3, 2]
    x_seen = T_seen[:3, 0] - (T_seen[:3, 0] @ up) * up
    x_before = T_before[:3, 0]
    return math.atan2(float(np.cross(x_before, x_seen) @ up), float(x_before @ x_seen))


def _on_surface(T_before: np.ndarray, T_seen: np.ndarray) -> np.ndarray:
    """A fixture seen at ``T_seen`` standing on the surface of ``T_before``: the seen position
    in the surface's plane and the seen yaw about its up, the surface's height and level."""
    up = T_before[:3, 2]
    d = T_seen[:3, 3] - T_before[:3, 3]
    d -= (d @ up) * up
    return lie.make_transform(_rot(up, _yaw(T_before, T_seen)) @ T_before[:3, :3], T_before[:3, 3] + d)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
