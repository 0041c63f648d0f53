"""``locate``: a confirmed pose of a known object from one camera, the arm held still."""

from __future__ import annotations

import numpy as np

from labarm import events as ev
from labarm import lie
from labarm.errors import InputError
from labarm.outcome import Status
from labarm.skills._common import positive, run_skill
from labarm.skills.results import LocateResult

__all__ = ["locate"]


def locate(cell, obj: str, camera: str | None = None, *, max_age_s: float = 0.5, min_confidence: float = 0.5, confirm_frames: int = 3,
           consistency_m: float = 0.005, consistency_rad: float = 0.03, timeout_s: float = 3.0) -> LocateResult:
    """Find ``obj`` with ``camera`` (default: the cell's fixed camera) and confirm it.

    The arm is brought to rest and held; frames are taken at the cell's camera rate. The pose
    is confirmed by ``confirm_frames`` consecutive detections with confidence ≥
    ``min_confidence`` that agree with the newest within ``consistency_m`` / ``consistency_rad``;
    the newest must be at most ``max_age_s`` old (capture → return, the vision latency
    included). Updates the world model's belief and emits :class:`labarm.events.Located`.

    Returns SUCCEEDED with the pose, or FAILED (not found / not confirmed within ``timeout_s``
    of robot time, with the last detector's reason)."""
    spec = cell.world.object(obj)
    cam_name = camera if camera is not None else cell.camera_with_mount("fixed")
    cam = cell.camera(cam_name)
    est = cell.estimator(spec.name, cam_name)
    positive("max_age_s", max_age_s)
    positive("min_confidence", min_confidence, allow_zero=True, hi=1.0)
    positive("timeout_s", timeout_s)
    if isinstance(confirm_frames, bool) or not isinstance(confirm_frames, int) or confirm_frames < 1:
        raise InputError(f"confirm_frames: expected an int >= 1, got {confirm_frames!r}")
    args = dict(obj=obj, camera=cam_name, max_age_s=max_age_s, min_confidence=min_confidence, confirm_frames=confirm_frames, timeout_s=timeout_s)
    return run_skill(cell, "locate", args, LocateResult, lambda: _locate(cell, obj, cam_name, cam, est, max_age_s, min_confidence, confirm_frames, consistency_m, consistency_rad, timeout_s))


def _agree(a: np.ndarray, b: np.ndarray, tol_m: float, tol_rad: float) -> bool:
    e = lie.pose_error(a, b)
    return bool(np.linalg.norm(e[:3]) <= tol_m and np.linalg.norm(e[3:]) <= tol_rad)


def _locate(cell, obj, cam_name, cam, est, max_age_s, min_conf, n_conf, tol_m, tol_rad, timeout_s) -> LocateResult:
    hit, frames, found, why = confirm_pose(cell, cam, est, max_age_s, min_conf, n_conf, tol_m, tol_rad, timeout_s)
    if hit is None:
        return LocateResult(Status.FAILED, f"{obj!r} not confirmed by camera {cam_name!r} within {timeout_s:.1f} s ({found} of {frames} frames found; last: {why})", obj, cam_name, frames=frames, detections=found)
    T, r, t_c, age, conf = hit
    cell.world.believe(obj, T, t_c, cam_name, conf)
    cell.emit(ev.Located(cell.time_s, obj, cam_name, T, conf, age))
    return LocateResult(Status.SUCCEEDED, f"{n_conf} consistent detections", obj, cam_name, T, np.asarray(r.T_cam_obj, float), t_c, age, conf, int(getattr(r, "inliers", 0)), frames, found)


def confirm_pose(cell, cam, est, max_age_s, min_conf, n_conf, tol_m, tol_rad, timeout_s):
    """The confirmation loop of :func:`locate` (the arm held still): ``((T_base_obj, newest
    estimate, t_capture, age, lowest confidence) or None, frames, detections, last reason)``."""
    cell.brake_to_rest()
    t0 = cell.time_s
    period = 1.0 / cell.camera_fps
    hits: list[tuple[float, np.ndarray, object]] = []  # consecutive good detections (t_capture, T_base_obj, estimate)
    frames = found = 0
    why = "no frame"
    while cell.time_s - t0 < timeout_s:
        q_capture = cell.robot.read().q
        frame = cam.camera.capture()
        cell.hold(cell.vision_latency_s)  # the estimate takes this long (robot time)
        if frame is None:
            hits, why = [], "frame dropped"
        else:
            frames += 1
            if getattr(est, "accepts_up", False):  # gravity in the camera frame: the robot base stands upright
                R_base_cam = cam.mount.T_base_cam(cell.model, q_capture)[:3, :3]
                r = est.estimate(frame.rgb, frame.depth_m, up_cam=R_base_cam.T @ np.array([0.0, 0.0, 1.0]))
            else:
                r = est.estimate(frame.rgb, frame.depth_m)
            found += int(bool(r.found))
            if r.found and r.confidence >= min_conf:
                T = cam.mount.T_base_cam(cell.model, q_capture) @ np.asarray(r.T_cam_obj, float)
                hits = [h for h in hits if _agree(h[1], T, tol_m, tol_rad)] + [(frame.t_s, T, r)]
            else:
                hits, why = [], (r.reason if not r.found else f"confidence {r.confidence:.2f} < {min_conf:.2f}")
        if len(hits) >= n_conf:
            t_c, T, r = hits[-1]
            age = cell.time_s - t_c
            if age <= max_age_s:
                conf = min(float(h[2].confidence) for h in hits[-n_conf:])
                return (T, r, t_c, age, conf), frames, found, why
            why = f"the newest pose is {age:.2f} s old (limit {max_age_s:.2f} s)"
        cell.hold(max(period - cell.vision_latency_s, cell.control_dt_s))
    return None, frames, found, why
