"""The closed loop over the Protocols: camera → pose source → target filter → watchdog → PBVS → robot.

Two phases, as the paper's motion stack (§3.6 end, §4): a planned approach trajectory is
played (:func:`follow_trajectory`), then the loop servos on every new pose estimate without
re-planning (:func:`run_servo`). Poses arrive at camera rate; the DLS step runs every
control period on the target predicted by the constant-velocity filter for that instant
(a finer version of the paper's once-per-frame update: the command has no 15 Hz steps).
The hand-over is smooth by construction: the approach ends at rest, the servo starts from
the trajectory's final joint velocity and the watchdog ramps its weight in.

Nothing raised by the camera, the pose source, the servo or the recorder escapes
:func:`run_servo`: a failing frame counts as a lost pose (the watchdog decides), a failing
servo step brakes, a failing robot ends the run with status "robot_error". A
KeyboardInterrupt (Ctrl-C, or a signal handler raising one) ends the run at once with status
"interrupted" and the interrupt's name as reason (:func:`interrupt_reason`: the handler may
pass it, ``KeyboardInterrupt("SIGTERM")``; the last set-point stays
commanded; a real driver must brake on its own when commands stop); the recorder has
everything up to then.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from labarm._validate import check_q
from labarm.control.protocols import Camera, CameraFrame, CameraMount, PoseSource, Recorder, Robot
from labarm.control.servo import PBVSServo
from labarm.control.target import TargetFilter
from labarm.control.watchdog import TRACKING, Watchdog
from labarm.errors import InputError
from labarm.outcome import Outcome, Status

__all__ = ["LoopConfig", "LoopResult", "run_servo", "follow_trajectory", "TrajectoryResult", "interrupt_reason"]


def interrupt_reason(exc: BaseException) -> str:
    """What stopped a run, from its KeyboardInterrupt: the name a signal handler gave it
    (``raise KeyboardInterrupt("SIGTERM")``), else "KeyboardInterrupt" (Python's own Ctrl-C
    handler gives none; the loop cannot tell which signal it was)."""
    name = exc.args[0] if exc.args else None
    return str(name) if name else "KeyboardInterrupt"


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop (robot clock, seconds).

    control_dt_s: servo period; camera_period_s: time between frames (1/15 ≈ the paper's
    13 FPS); latency_s: delay between capture and the estimate being usable (vision
    processing); min_confidence: estimates below it are ignored; horizon_s: longest
    extrapolation of the target filter; progress_every_s: period of the progress callback.
    """

    control_dt_s: float = 0.01
    camera_period_s: float = 1.0 / 15.0
    latency_s: float = 0.0
    min_confidence: float = 0.0
    horizon_s: float = 0.5
    progress_every_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("control_dt_s", "camera_period_s", "progress_every_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"LoopConfig.{name}: expected a finite value > 0, got {v}")
        for name in ("latency_s", "min_confidence", "horizon_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"LoopConfig.{name}: expected a finite value >= 0, got {v}")


@dataclass(frozen=True, eq=False)
class LoopResult(Outcome):
    """What a servo run did (:class:`labarm.outcome.Outcome`): ``status`` SUCCEEDED (duration or
    stop condition reached), ERROR (the robot failed), INTERRUPTED (KeyboardInterrupt);
    ``reason`` in words; ``ok``. The figures: end time, the command stream's last state (hand it
    to the next phase), frame counts, watchdog transitions, the last predicted target pose."""

    t_end_s: float = math.nan
    q_cmd: np.ndarray | None = None
    qd_cmd: np.ndarray | None = None
    n_frames: int = 0
    n_dropped: int = 0
    n_found: int = 0
    n_accepted: int = 0
    n_errors: int = 0
    transitions: tuple = ()
    T_base_obj: np.ndarray | None = None
    errors: tuple = ()
    wall_s: float = 0.0
    qdd_cmd: np.ndarray | None = None  # the stream's last acceleration (hand it to the next phase)

    @property
    def loop_status(self) -> str:
        """The loop's word for ``status`` as logs before the outcome convention wrote it:
        "completed", "robot_error" or "interrupted" (the inverse of :meth:`Status.from_loop`)."""
        return {Status.SUCCEEDED: "completed", Status.INTERRUPTED: "interrupted"}.get(self.status, "robot_error")


@dataclass(frozen=True)
class TrajectoryResult:
    """What :func:`follow_trajectory` did: ``status`` "completed", "robot_error" or "interrupted"
    (a string still: ``labarm.skills.motion`` compares it; :meth:`labarm.outcome.Status.from_loop`
    maps it), ``reason``, the end time and the last command."""

    status: str
    reason: str
    t_end_s: float
    q_cmd: np.ndarray
    qd_cmd: np.ndarray

    @property
    def ok(self) -> bool:
        """True exactly when the trajectory was played to its end."""
        return self.status == "completed"


def _safe_record(recorder, event, errors: list) -> None:
    if recorder is None:
        return
    try:
        recorder(event)
    except Exception as exc:  # a full disk must not stop the arm
        if len(errors) < 20:
            errors.append(f"recorder: {type(exc).__name__}: {exc}")


def follow_trajectory(
    robot: Robot,
    trajectory,
    control_dt_s: float = 0.01,
    recorder: Recorder | None = None,
    phase: str = "approach",
    progress: Callable[[str, float, Mapping[str, Any]], None] | None = None,
) -> TrajectoryResult:
    """Play a timed joint trajectory (``duration_s`` and ``sample(t) → (q, qd, qdd)``, e.g.
    :class:`labarm.trajectory.Trajectory`) on the robot at ``control_dt_s``.

    The samples are sent as they are: the trajectory must start in the state the previous
    command stream ended in (at rest for the rest-to-rest generators) for the limits to hold
    across the hand-over."""
    n = robot.model.dof
    T_dur = float(trajectory.duration_s)
    t0 = robot.read().t_s
    k_end = int(math.ceil(T_dur / control_dt_s - 1e-9))
    errors: list = []
    st = robot.read()
    q, qd = st.q, np.zeros(n)
    # one "control" event per command, stamped when it applies (no event before the first:
    # it would repeat the previous phase's last timestamp)
    try:
        for k in range(1, k_end + 1):
            tk = min(k * control_dt_s, T_dur)
            s = trajectory.sample(tk)
            q = np.asarray(s[0], float).reshape(n)
            qd = np.asarray(s[1], float).reshape(n)
            q = np.clip(q, robot.model.q_lower, robot.model.q_upper)
            robot.command(q, qd, control_dt_s)
            st = robot.read()
            _safe_record(recorder, {"kind": "control", "phase": phase, "t": st.t_s, "q_cmd": q, "qd_cmd": qd, "q": st.q, "qd": st.qd}, errors)
            if progress is not None and k % max(1, int(round(1.0 / control_dt_s))) == 0:
                progress(phase, st.t_s - t0, {"of_s": T_dur})
    except KeyboardInterrupt as exc:
        return TrajectoryResult("interrupted", interrupt_reason(exc), robot.read().t_s, q, qd)
    except Exception as exc:
        return TrajectoryResult("robot_error", f"{type(exc).__name__}: {exc}", robot.read().t_s, q, qd)
    return TrajectoryResult("completed", "trajectory played", robot.read().t_s, q, qd)


class _JointHistory:
    """The measured joints of the last ``maxlen`` reads, for the joints at a frame's capture
    stamp: a wrist camera's pose is carried to the base with the arm where it was when the
    image was taken, not where it is when the frame arrives (a ROS camera's frame can be tens
    of milliseconds old; a simulator's is stamped now and gets the newest read unchanged)."""

    def __init__(self, maxlen: int = 512) -> None:
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._maxlen = maxlen

    def add(self, t_s: float, q: np.ndarray) -> None:
        if self._t and t_s <= self._t[-1]:  # the same read again (or a clock step back): keep the newest
            self._t[-1], self._q[-1] = float(t_s), np.asarray(q, float)
            return
        self._t.append(float(t_s))
        self._q.append(np.asarray(q, float))
        if len(self._t) > self._maxlen:
            del self._t[0], self._q[0]

    def at(self, t_s: float) -> np.ndarray:
        """q at ``t_s``: linear between the two reads around it; the newest read at or after
        the newest stamp (within 1 ns), the oldest one before the oldest."""
        ts = self._t
        if t_s >= ts[-1] - 1e-9:
            return self._q[-1]
        if t_s <= ts[0]:
            return self._q[0]
        k = bisect.bisect_right(ts, t_s)  # ts[k - 1] <= t_s < ts[k]
        w = (t_s - ts[k - 1]) / (ts[k] - ts[k - 1])
        return (1.0 - w) * self._q[k - 1] + w * self._q[k]


def run_servo(
    robot: Robot,
    camera: Camera,
    mount: CameraMount,
    pose_source: PoseSource,
    servo: PBVSServo,
    duration_s: float,
    *,
    config: LoopConfig | None = None,
    target_filter: TargetFilter | None = None,
    watchdog: Watchdog | None = None,
    q_start=None,
    qd_start=None,
    qdd_start=None,
    recorder: Recorder | None = None,
    stop: Callable[[float, str], bool] | None = None,
    phase: str = "track",
    progress: Callable[[str, float, Mapping[str, Any]], None] | None = None,
) -> LoopResult:
    """Servo on the camera's pose stream for ``duration_s`` of robot time.

    Args:
        robot, camera, pose_source: the Protocol implementations.
        mount: where the camera is (T_base_cam fixed or T_flange_cam on the wrist).
        servo: the PBVS law with its target offset T_obj_tcp.
        duration_s: run length [s]; ``stop(t_s, state)`` returning True ends it earlier.
        target_filter, watchdog: pass existing ones to keep their state across phases.
        q_start, qd_start, qdd_start: set-point, joint velocity and acceleration of the
            command stream at the hand-over (default: measured q, rest); pass the previous
            phase's (``LoopResult.q_cmd``, ``qd_cmd``, ``qdd_cmd``) to keep the jerk limit.
        recorder: receives "control" events every period and "frame" events per frame.
        progress: ``progress(phase, t_s, info)`` about every ``config.progress_every_s``.

    Returns:
        :class:`LoopResult`; never raises for failures during the run.
    """
    cfg = config or LoopConfig()
    if not (math.isfinite(duration_s) and duration_s >= 0):
        raise InputError(f"duration_s: expected a finite value >= 0, got {duration_s}")
    model = robot.model
    n = model.dof
    filt = target_filter or TargetFilter()
    wd = watchdog or Watchdog()
    st = robot.read()
    q_cmd = st.q.copy() if q_start is None else check_q("q_start", q_start, n).copy()
    qd0 = np.zeros(n) if qd_start is None else check_q("qd_start", qd_start, n)
    qdd0 = np.zeros(n) if qdd_start is None else check_q("qdd_start", qdd_start, n)
    servo.reset(qd0=qd0, q_rest=q_cmd if servo.q_rest is None else None, qdd0=qdd0)
    dt = cfg.control_dt_s
    t0 = st.t_s
    t = t0
    next_capture = t0
    history = _JointHistory()
    history.add(st.t_s, st.q)
    pending: list[tuple[float, CameraFrame, np.ndarray]] = []
    counts = {"frames": 0, "dropped": 0, "found": 0, "accepted": 0}
    errors: list[str] = []
    n_errors = 0
    status, reason = Status.SUCCEEDED, "duration reached"
    last_progress = t0
    wall0 = time.perf_counter()
    qd_cmd = servo.qd_prev.copy()
    k_end = int(math.floor(duration_s / dt + 1e-9))

    def note(msg: str) -> None:
        nonlocal n_errors
        n_errors += 1
        if len(errors) < 50:
            errors.append(f"t={t:.3f}s {msg}")

    try:
        for _k in range(k_end):
            # 1. camera
            if t >= next_capture - 1e-9:
                next_capture += cfg.camera_period_s
                st_now = robot.read()
                history.add(st_now.t_s, st_now.q)
                try:
                    frame = camera.capture()
                except Exception as exc:
                    frame = None
                    note(f"camera: {type(exc).__name__}: {exc}")
                if frame is None:
                    counts["dropped"] += 1
                    wd.on_pose(t, False)
                    _safe_record(recorder, {"kind": "frame", "phase": phase, "t": t, "t_capture": t, "dropped": True, "found": False, "accepted": False, "reason": "frame dropped"}, errors)
                else:
                    counts["frames"] += 1
                    pending.append((float(frame.t_s) + cfg.latency_s, frame, history.at(float(frame.t_s))))
            # 2. estimates that are ready
            while pending and pending[0][0] <= t + 1e-9:
                _, frame, q_capture = pending.pop(0)
                found, accepted, why, conf = False, False, "", 0.0
                T_base_obj = None
                w0 = time.perf_counter()
                try:
                    est = pose_source.update(frame)
                    found = bool(getattr(est, "found", False))
                    conf = float(getattr(est, "confidence", 1.0) if found else 0.0)
                    why = str(getattr(est, "reason", "") or "")
                    if found and conf >= cfg.min_confidence:
                        T_base_obj = mount.T_base_cam(model, q_capture) @ np.asarray(est.T_cam_obj, float)
                        accepted = filt.update(T_base_obj, frame.t_s, t_now=t)
                        if not accepted:
                            why = "gated out (inconsistent with the track)"
                    elif found:
                        why = f"confidence {conf:.2f} < {cfg.min_confidence:.2f}"
                except Exception as exc:
                    found, accepted = False, False
                    why = f"pose source: {type(exc).__name__}: {exc}"
                    note(why)
                vision_s = time.perf_counter() - w0
                counts["found"] += int(found)
                counts["accepted"] += int(accepted)
                wd.on_pose(frame.t_s, accepted)
                ev = {"kind": "frame", "phase": phase, "t": t, "t_capture": frame.t_s, "camera": frame.camera, "dropped": False, "found": found, "accepted": accepted, "confidence": conf, "reason": why, "vision_wall_s": vision_s, "q_capture": q_capture}
                if T_base_obj is not None:
                    ev["T_base_obj_meas"] = T_base_obj
                if found:
                    ev["T_cam_obj"] = np.asarray(est.T_cam_obj, float)
                    corners = getattr(est, "corners_px", None)
                    if corners is not None:
                        ev["corners_px"] = np.asarray(corners, float)
                _safe_record(recorder, ev, errors)
            # 3. watchdog + servo
            weight = wd.tick(t)
            T_pred = None
            try:
                if wd.state == TRACKING and filt.initialized:
                    T_pred, tw = filt.predict(t + dt, cfg.horizon_s)
                    acc = filt.acceleration(t + dt, cfg.horizon_s) if servo.config.accel_feedforward else None
                    step = servo.step(q_cmd, T_pred, tw, dt, weight, accel_obj=acc)
                else:
                    step = servo.brake(q_cmd, dt)
            except Exception as exc:
                note(f"servo: {type(exc).__name__}: {exc}")
                step = servo.brake(q_cmd, dt)
            # 4. robot
            try:
                robot.command(step.q_next, step.qd, dt)
            except Exception as exc:
                status, reason = Status.ERROR, f"robot.command: {type(exc).__name__}: {exc}"
                note(reason)
                break
            q_cmd, qd_cmd = step.q_next, step.qd
            st = robot.read()
            t = st.t_s
            history.add(t, st.q)
            ev = {"kind": "control", "phase": phase, "t": t, "q_cmd": q_cmd, "qd_cmd": qd_cmd, "q": st.q, "qd": st.qd, "state": wd.state, "weight": weight, "twist": step.twist, "error": step.error}
            if T_pred is not None:
                ev["T_base_obj_est"] = T_pred
            _safe_record(recorder, ev, errors)
            if progress is not None and t - last_progress >= cfg.progress_every_s:
                last_progress = t
                progress(phase, t - t0, {"of_s": duration_s, "state": wd.state, "frames": counts["frames"], "accepted": counts["accepted"]})
            if stop is not None:
                try:
                    if stop(t, wd.state):
                        reason = "stop condition reached"
                        break
                except Exception as exc:
                    note(f"stop: {type(exc).__name__}: {exc}")
    except KeyboardInterrupt as exc:
        status, reason = Status.INTERRUPTED, interrupt_reason(exc)
    return LoopResult(
        status=status,
        reason=reason,
        t_end_s=t,
        q_cmd=q_cmd,
        qd_cmd=qd_cmd,
        n_frames=counts["frames"],
        n_dropped=counts["dropped"],
        n_found=counts["found"],
        n_accepted=counts["accepted"],
        n_errors=n_errors,
        transitions=tuple(wd.transitions),
        T_base_obj=filt.predict(t, cfg.horizon_s)[0] if filt.initialized else None,
        errors=tuple(errors),
        wall_s=time.perf_counter() - wall0,
        qdd_cmd=servo.qdd_prev.copy(),
    )
