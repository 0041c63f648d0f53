"""The demo, end to end: see → plan → approach → track → grasp, in the MuJoCo world.

Phases (the paper's §4 experiment, extended with the grasp):

1. **detect** — the scene camera (a fixed RealSense-like camera; its T_world_cam is a
   calibration constant) sees the book; ``labarm.vision`` estimates T_cam_obj; the pose is
   carried to the robot base frame.
2. **plan + approach** — RRT* (``labarm.planning``) to the stand-off pose 15 cm in front of
   the cover, face to face (goal configurations by DLS IK), timed under velocity/
   acceleration/jerk limits (``labarm.trajectory``) and played on the arm.
3. **track** — the wrist camera takes over: PBVS with the DLS step on every new estimate
   (``labarm.control.run_servo``) while the book moves (a scripted motion of the scene's
   "hand"), without re-planning.
4. **grasp** — the arm swings above the book's top edge (fingers across the thickness),
   descends, closes the Hand-E, the scene hand lets go, the arm lifts the book ≥ 5 cm and
   holds it for 2 s. The book pose for this phase is the last visual estimate, used only
   when it is fresh and confirmed (``DemoConfig.grasp_*``: the arm holds and re-detects for
   a bounded time first, else the grasp is refused with the reason); every Cartesian move
   is checked against the wrist-singularity guard along its whole line before it starts
   (refused above condition number 30, slowed above 17).

Every command of the run goes through one stream that stays within the model's velocity,
acceleration and jerk limits (each phase starts from the previous one's full command state;
the servo and its brake are jerk-limited); the run checks it by finite differences of the
commanded positions (``phases["command_limits"]`` of the result and the log).

The controller only sees camera images and joint encoders. Ground truth from the simulator
is logged separately ("truth" events) for the evaluation. Everything is logged as it
happens (:class:`labarm.experiments.log.RunLog`), so an interrupted run keeps its record.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labarm import lie
from labarm.cell import CommandTap
from labarm.cell.sim import scaled_scenario as _scaled_scenario  # (labarm.bench.soak imports this name)
from labarm.control import (
    TRACKING,
    CameraMount,
    LoopConfig,
    PBVSServo,
    ServoConfig,
    TargetFilter,
    Watchdog,
    WatchdogConfig,
    follow_trajectory,
    interrupt_reason,
    run_servo,
)
from labarm.errors import InputError, ScenarioError
from labarm.experiments.adapters import SimCamera, SimRobot, VisionPoseSource
from labarm.experiments.log import RunLog
from labarm.trajectory import rest_to_rest

__all__ = ["DemoConfig", "DemoResult", "run_demo", "book_motion", "min_jerk"]


@dataclass(frozen=True)
class DemoConfig:
    """Knobs of the demo (SI units). The defaults are the README's ``labarm demo``.

    target: scenario object to detect, follow and grasp; scene_camera / wrist_camera: names.
    standoff_m: approach and tracking distance in front of the face (the paper's 15 cm).
    control_dt_s: control period; camera_fps: frame rate of the wrist camera (and vision).
    plan_budget_s: RRT* wall-clock budget; seed: the run's random seed (planner).
    speed_m_s, travel_m, motion_axis: scripted motion of the target during tracking — it
        goes ``travel_m`` along ``motion_axis`` (world), back 2·travel_m and returns, at
        ``speed_m_s`` with smooth 0.5 s speed ramps; ``motion_axis`` None = no motion.
    settle_s: pause before the target starts moving / after it stopped.
    lift_m, hold_s, grasp_depth_m: grasp — lift height, hold time, TCP depth below the top edge.
    render_scale: scale of every camera's resolution (and intrinsics) for fast runs.
    video: write the camera video; video_scene_every: render the scene camera for the
        video every k-th wrist frame.
    drop_rate: fraction of wrist frames dropped at random (robustness);
    occlusion_s: (start, end) times relative to the start of tracking during which the wrist
        camera is covered; None = never.
    grasp: run the grasp phase.
    track_s: length of the tracking phase [s]; None = until ``settle_s`` after the motion ends.
    vision_latency_s: simulated time from capture until the estimate reaches the servo (the
        paper's 75 ms per frame); the target filter works on capture timestamps.
    grasp_pose_max_age_s, grasp_min_confidence, grasp_confirm_frames: the grasp acts only on
        a fresh, confirmed pose — the last ``grasp_confirm_frames`` delivered wrist frames
        all accepted, each with confidence ≥ ``grasp_min_confidence``, the newest captured at
        most ``grasp_pose_max_age_s`` before the grasp commits, and the watchdog tracking;
    grasp_redetect_s: when that does not hold as tracking ends, the arm holds and re-detects
        for at most this long; then the grasp is refused (status "failed" with the reason).

    Every field is checked (type, range, shape, finite): :class:`~labarm.errors.InputError`
    names the field and the allowed values.
    """

    target: str = "book"
    scene_camera: str = "scene"
    wrist_camera: str = "wrist"
    standoff_m: float = 0.15
    control_dt_s: float = 0.01
    camera_fps: float = 15.0
    plan_budget_s: float = 3.0
    seed: int = 0
    speed_m_s: float = 0.05
    travel_m: float = 0.08
    motion_axis: tuple[float, float, float] | None = (0.0, 1.0, 0.0)
    settle_s: float = 1.0
    lift_m: float = 0.08
    hold_s: float = 2.0
    grasp_depth_m: float = 0.04
    render_scale: float = 1.0
    video: bool = True
    video_scene_every: int = 3
    drop_rate: float = 0.0
    occlusion_s: tuple[float, float] | None = None
    grasp: bool = True
    track_s: float | None = None
    vision_latency_s: float = 0.075
    grasp_pose_max_age_s: float = 0.3
    grasp_min_confidence: float = 0.8
    grasp_confirm_frames: int = 3
    grasp_redetect_s: float = 2.0
    servo: ServoConfig = field(default_factory=ServoConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> InputError:
            return InputError(f"DemoConfig.{name}: expected {allowed}, got {getattr(self, name)!r}")

        for name in ("target", "scene_camera", "wrist_camera"):
            if not (isinstance(getattr(self, name), str) and getattr(self, name)):
                raise bad(name, "a non-empty name (str)")
        ranges = {  # name: (low, low inclusive, high, high inclusive)
            "standoff_m": (0.0, False, 2.0, True), "control_dt_s": (0.0, False, 0.1, True), "camera_fps": (0.0, False, 240.0, True),
            "plan_budget_s": (0.0, False, 600.0, True), "speed_m_s": (0.0, False, 2.0, True), "render_scale": (0.0, False, 4.0, True),
            "hold_s": (0.0, False, 600.0, True), "travel_m": (0.0, True, 2.0, True), "settle_s": (0.0, True, 60.0, True),
            "lift_m": (0.0, True, 0.5, True), "grasp_depth_m": (0.0, True, 0.2, True), "vision_latency_s": (0.0, True, 1.0, True),
            "drop_rate": (0.0, True, 1.0, False), "grasp_pose_max_age_s": (0.0, False, 10.0, True), "grasp_min_confidence": (0.0, True, 1.0, True),
            "grasp_redetect_s": (0.0, True, 60.0, True),
        }
        for name, (lo, lo_in, hi, hi_in) in ranges.items():
            v = getattr(self, name)
            allowed = f"a finite number in {'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"
            if not _is_real(v) or not math.isfinite(v) or not ((v >= lo) if lo_in else (v > lo)) or not ((v <= hi) if hi_in else (v < hi)):
                raise bad(name, allowed)
        for name, lo in (("seed", 0), ("video_scene_every", 0), ("grasp_confirm_frames", 1)):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= lo):
                raise bad(name, f"an int >= {lo}")
        for name in ("video", "grasp"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise bad(name, "True or False")
        if self.motion_axis is not None:
            ax = self.motion_axis
            if not (isinstance(ax, (tuple, list, np.ndarray)) and len(ax) == 3 and all(_is_real(x) and math.isfinite(x) for x in ax) and math.fsum(float(x) ** 2 for x in ax) > 0):
                raise bad("motion_axis", "None or a non-zero 3-vector (x, y, z) of finite numbers (world frame)")
        if self.occlusion_s is not None:
            oc = self.occlusion_s
            if not (isinstance(oc, (tuple, list, np.ndarray)) and len(oc) == 2 and all(_is_real(x) and math.isfinite(x) for x in oc) and 0 <= oc[0] < oc[1]):
                raise bad("occlusion_s", "None or (start, end) in s after the start of tracking, finite, 0 <= start < end")
        if self.track_s is not None and not (_is_real(self.track_s) and math.isfinite(self.track_s) and self.track_s > 0):
            raise bad("track_s", "None or a finite number > 0")
        if not isinstance(self.servo, ServoConfig):
            raise bad("servo", "a labarm.control.ServoConfig")
        if not isinstance(self.watchdog, WatchdogConfig):
            raise bad("watchdog", "a labarm.control.WatchdogConfig")


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


@dataclass
class DemoResult:
    """What the run did: ``status`` "completed" / "failed" / "interrupted", the phase where it
    stopped, per-phase records, and the output folder."""

    status: str
    reason: str
    out_dir: Path
    phases: dict[str, dict] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_s: float = 0.0


def min_jerk(s: float) -> float:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ on [0, 1] (clamped)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _min_jerk_d(s: float) -> float:
    if s <= 0.0 or s >= 1.0:
        return 0.0
    return 30.0 * s * s * (1.0 - s) ** 2


def book_motion(T_world_start, t0_s: float, axis, speed_m_s: float, travel_m: float, ramp_s: float = 0.5):
    """(motion(t) → T_world_obj, t_end_s): out ``travel_m`` along ``axis``, back 2·travel_m,
    and home again at ``speed_m_s``; every leg starts and ends at rest with smoothstep speed
    ramps of ``ramp_s`` (so the target's acceleration is bounded)."""
    T0 = np.array(T_world_start, float)
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    legs = [travel_m, -2.0 * travel_m, travel_m]
    # each leg: ramp up (ramp_s, covers v·ramp/2), cruise, ramp down (covers v·ramp/2)
    segs = []
    t = float(t0_s)
    for d in legs:
        L = abs(d)
        cruise = max(L / speed_m_s - ramp_s, 0.0)
        dur = cruise + 2 * ramp_s if L > 0 else 0.0
        segs.append((t, dur, math.copysign(1.0, d), L))
        t += dur
    t_end = t

    def leg_dist(tau: float, dur: float, L: float) -> float:
        if dur <= 0:
            return 0.0
        v = L / (dur - ramp_s)  # the speed giving exactly L with the two half-ramps

        def s_int(x):
            if x <= 0:
                return 0.0
            if x >= ramp_s:
                return ramp_s / 2 + (x - ramp_s)
            z = x / ramp_s
            return ramp_s * (z ** 3 - z ** 4 / 2)

        return v * (s_int(tau) - s_int(tau - (dur - ramp_s)))

    def motion(t_s: float) -> np.ndarray:
        off = 0.0
        for ts, dur, sgn, L in segs:
            if t_s >= ts + dur:
                off += sgn * L
            elif t_s > ts:
                off += sgn * leg_dist(t_s - ts, dur, L)
        T = T0.copy()
        T[:3, 3] = T0[:3, 3] + u * off
        return T

    return motion, t_end


class _Truth:
    """Ground-truth sampler for the evaluation (never seen by the controller)."""

    def __init__(self, sim, target: str, log: RunLog, phase: list[str]):
        self.sim, self.target, self.log, self.phase = sim, target, log, phase
        self.T_base_world = lie.inverse(sim.T_world_base)

    def T_base_obj(self) -> np.ndarray:
        return self.T_base_world @ self.sim.T_world_obj(self.target)

    def __call__(self) -> None:
        self.log({"kind": "truth", "phase": self.phase[0], "t": float(self.sim.time_s), "T_base_obj": self.T_base_obj(), "T_base_tcp": self.T_base_world @ self.sim.T_world_tcp(), "gripper_m": float(self.sim.gripper_width_m)})


def peak_speed(motion, t0_s: float, t1_s: float, dt_s: float = 1e-3) -> float:
    """Largest speed [m/s] of a scripted object motion ``motion(t) → T`` on [t0_s, t1_s],
    by finite differences of its positions every ``dt_s``."""
    if not t1_s > t0_s:
        return 0.0
    ts = np.arange(t0_s, t1_s + dt_s, dt_s)
    p = np.array([np.asarray(motion(float(t)))[:3, 3] for t in ts])
    return float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) / dt_s)


def motion_message(target: str, speed_m_s: float, peak_m_s: float) -> str:
    """What the run prints about the target's motion: the speed it really reaches."""
    if abs(peak_m_s - speed_m_s) <= 0.01 * speed_m_s:
        return f"the {target} moves at {peak_m_s * 100:.1f} cm/s"
    return f"the {target} moves at up to {peak_m_s * 100:.1f} cm/s (asked for {speed_m_s * 100:.1f} cm/s: its legs are too short to reach that with the 0.5 s speed ramps)"


class _Ticker:
    """Progress reports of a phase without a loop of its own (the grasp), about every
    ``every_s`` of simulated time, called after each command. The CLI raises a pending
    SIGINT/SIGTERM again at each report, so an interrupt swallowed somewhere (e.g. in a
    finalizer) stops the grasp within ``every_s`` instead of at its end."""

    def __init__(self, say: Callable[[str, str], None], robot, phase: str, every_s: float = 1.0) -> None:
        self.say, self.robot, self.phase, self.every_s = say, robot, phase, every_s
        self.t0 = float(robot.read().t_s)
        self.next = self.t0 + every_s
        self.stage = ""

    def __call__(self, stage: str | None = None) -> None:
        if stage is not None:
            self.stage = stage
        t = float(self.robot.read().t_s)
        if t >= self.next - 1e-9:
            self.next = t + self.every_s
            self.say(self.phase, f"t = {t - self.t0:4.1f} s  {self.stage}")


def _servo_path(robot: SimRobot, servo: PBVSServo, path: Callable[[float], tuple[np.ndarray, np.ndarray]], duration_s: float, dt_s: float, q_cmd, log: RunLog, phase: str, tick: Callable[[], None] | None = None):
    """Follow a Cartesian path ``path(τ) → (T_base_tcp, twist)`` with the servo (T_obj_tcp = I);
    ``tick()`` after every command (progress)."""
    t0 = robot.read().t_s
    n_steps = int(math.ceil(duration_s / dt_s - 1e-9))
    q = np.array(q_cmd, float)
    for k in range(1, n_steps + 1):
        T, tw = path(min(k * dt_s, duration_s))
        st = servo.step(q, T, tw, dt_s)
        robot.command(st.q_next, st.qd, dt_s)
        q = st.q_next
        js = robot.read()
        log({"kind": "control", "phase": phase, "t": js.t_s, "q_cmd": q, "qd_cmd": st.qd, "q": js.q, "qd": js.qd, "state": "open_loop", "weight": 1.0, "twist": st.twist, "error": st.error, "T_base_tcp_des": T})
        if tick is not None:
            tick()
    return q, robot.read().t_s - t0


def _se3_min_jerk(T_a, T_b, duration_s: float):
    """Path τ ↦ (T, twist) from T_a to T_b: straight line + constant-axis rotation, min-jerk timing."""
    T_a = np.array(T_a, float)
    T_b = np.array(T_b, float)
    dp = T_b[:3, 3] - T_a[:3, 3]
    rv = lie.so3_log(T_b[:3, :3] @ T_a[:3, :3].T)

    def path(tau: float):
        s = tau / duration_s
        m, md = min_jerk(s), _min_jerk_d(s) / duration_s
        T = lie.make_transform(lie.so3_exp(rv * m) @ T_a[:3, :3], T_a[:3, 3] + dp * m)
        return T, np.concatenate([dp * md, rv * md])

    return path


def run_demo(
    scenario=None,
    out_dir: str | Path = "labarm-demo",
    config: DemoConfig | None = None,
    progress: Callable[[str, str], None] | None = None,
) -> DemoResult:
    """Run the whole demo and write ``log.jsonl`` (+ video frames) into ``out_dir``.

    Args:
        scenario: None (the default scene), a ``Scenario``, or a path to a scenario file.
        out_dir: output folder (created).
        config: :class:`DemoConfig`.
        progress: ``progress(phase, message)`` for a human (the CLI prints it to stderr).

    The report (metrics, tables, plots, video, HTML) is made by
    :func:`labarm.experiments.report.write_report` from the log.
    """
    from labarm.scenario import default_scenario, load_scenario

    cfg = config or DemoConfig()
    say = progress or (lambda phase, msg: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = RunLog(out / "log.jsonl", keep=())
    try:
        scn = _checked_scenario(scenario, cfg, default_scenario, load_scenario)
    except Exception as exc:
        log({"kind": "result", "status": "failed", "reason": f"{type(exc).__name__}: {exc}", "phase": "scenario", "wall_s": 0.0, "sim_s": 0.0, "phases": {}})
        log.close()
        raise
    obj = scn.object(cfg.target)
    wall0 = time.perf_counter()
    result = DemoResult("failed", "", out)
    phase = ["setup"]
    sim = None
    video = None
    try:
        from labarm import vision
        from labarm.collision import CollisionChecker, scene_from_scenario
        from labarm.planning import plan_rrt_star
        from labarm.sim import LabSim

        say("setup", f"building the MuJoCo world of scenario {scn.name!r}")
        sim = LabSim(scn)
        sim.reset()
        user_motion = obj.motion  # a scenario's own scripted motion runs during tracking only
        if user_motion is not None:
            sim.set_motion(cfg.target, None)  # the scene's hand holds the object still until then
        model = sim.robot
        truth = _Truth(sim, cfg.target, log, phase)

        def on_step() -> None:
            truth()
            if video is not None and phase[0] in ("approach", "grasp"):
                video.on_step_scene(phase[0])

        robot = tap = CommandTap(SimRobot(sim, on_step=on_step))  # keeps every command sent, for the run's limit check
        T_world_base = np.array(sim.T_world_base, float)
        T_base_world = lie.inverse(T_world_base)
        template = obj.texture.image()
        face = obj.face_size
        T_obj_tcp = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, cfg.standoff_m]))
        log({"kind": "meta", "scenario": scn.name, "scenario_source": str(scn.source) if scn.source else None, "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()},
             "robot": model.name, "dof": model.dof, "q_lower": model.q_lower, "q_upper": model.q_upper, "qd_max": model.qd_max, "qdd_max": model.qdd_max, "qddd_max": model.qddd_max,
             "T_world_base": T_world_base, "T_obj_tcp_track": T_obj_tcp, "target": cfg.target, "face_size_m": face, "physics_dt_s": getattr(sim, "physics_dt_s", None)})
        video = _Video(out, sim, cfg, T_base_world) if cfg.video else None

        # ---- 1. detect with the scene camera -------------------------------------------
        phase[0] = "detect"
        log({"kind": "phase", "phase": "detect", "event": "start", "t": sim.time_s})
        K_scene = sim.intrinsics(cfg.scene_camera)
        est_scene = vision.PlanarPoseEstimator(template, face, K_scene, name=cfg.target)
        T_world_cam = np.array(sim.T_world_cam(cfg.scene_camera), float)
        q_home = np.array(sim.q, float)
        def hold_home(k: int) -> None:  # every command is logged, the holds too
            for _ in range(k):
                robot.command(q_home, np.zeros(model.dof), cfg.control_dt_s)
                log({"kind": "control", "phase": "detect", "t": sim.time_s, "q_cmd": q_home, "qd_cmd": np.zeros(model.dof), "q": np.array(sim.q), "qd": np.array(sim.qd)})

        hold_home(int(round(0.3 / cfg.control_dt_s)))  # let the arm settle on its servos
        T_base_obj0 = None
        for attempt in range(10):  # noqa: B007 - the count is reported after the loop
            rgb, depth = sim.render(cfg.scene_camera)
            r = est_scene.estimate(rgb, depth)
            if video is not None:
                video.scene_frame(rgb, r, cfg.scene_camera)
            log({"kind": "frame", "phase": "detect", "t": sim.time_s, "t_capture": sim.time_s, "camera": cfg.scene_camera, "dropped": False, "found": bool(r.found), "accepted": bool(r.found), "reason": r.reason, "confidence": float(r.confidence),
                 "T_cam_obj": r.T_cam_obj if r.found else None, "T_base_cam": T_base_world @ T_world_cam, "vision_wall_s": float(r.timings_s.get("total", float("nan")))})
            if r.found:
                T_base_obj0 = T_base_world @ T_world_cam @ r.T_cam_obj
                break
            hold_home(10)
        if T_base_obj0 is None:
            result.reason = f"the scene camera did not find {cfg.target!r} in 10 frames ({r.reason})"
            log({"kind": "phase", "phase": "detect", "event": "end", "t": sim.time_s, "status": "failed", "reason": result.reason})
            return result
        e = lie.pose_error(truth.T_base_obj(), T_base_obj0)
        rec = {"status": "completed", "attempts": attempt + 1, "position_error_m": float(np.linalg.norm(e[:3])), "rotation_error_rad": float(np.linalg.norm(e[3:])), "T_base_obj": T_base_obj0}
        result.phases["detect"] = rec
        log({"kind": "phase", "phase": "detect", "event": "end", "t": sim.time_s, **rec})
        say("detect", f"{cfg.target} found by the scene camera (vision error {rec['position_error_m'] * 1e3:.1f} mm, {math.degrees(rec['rotation_error_rad']):.2f}°)")

        # ---- 2. plan (RRT*) and approach -----------------------------------------------
        phase[0] = "approach"
        log({"kind": "phase", "phase": "plan", "event": "start", "t": sim.time_s})
        T_goal = T_base_obj0 @ T_obj_tcp
        checker = CollisionChecker(model, scene_from_scenario(scn))
        rng = np.random.default_rng(cfg.seed)
        w0 = time.perf_counter()
        q_now = q_home.copy()  # the commanded state (the measured one differs by the servos' error)
        goal_q, goal_info = approach_goal(model, checker, T_goal, q_now, rng)
        plan = plan_rrt_star(model, checker, q_now, T_goal if goal_q is None else goal_q, time_budget_s=cfg.plan_budget_s, rng=rng)
        plan_wall = time.perf_counter() - w0
        rec = {"status": plan.status.value, "reason": plan.reason, "waypoints": int(len(plan.path)), "length_rad": float(getattr(plan, "length_rad", float("nan"))), "wall_s": plan_wall, **goal_info}
        result.phases["plan"] = rec
        log({"kind": "phase", "phase": "plan", "event": "end", "t": sim.time_s, **rec, "path": plan.path})
        if not plan.status.solved:
            result.reason = f"RRT* did not reach the stand-off pose: {plan.status.value} ({plan.reason})"
            return result
        say("plan", f"RRT*: {plan.status.value}, {len(plan.path)} waypoints, {rec['length_rad']:.2f} rad in {plan_wall:.2f} s")
        traj = smooth_timing(model, plan.path, cfg.control_dt_s)
        say("approach", f"rest-to-rest 9th-order timing through {len(traj.segment_s) + 1} waypoints: {traj.duration_s:.1f} s")
        log({"kind": "phase", "phase": "approach", "event": "start", "t": sim.time_s, "duration_s": float(traj.duration_s)})
        tr = follow_trajectory(robot, traj, cfg.control_dt_s, recorder=log, phase="approach", progress=lambda p, t, i: say("approach", f"t = {t:4.1f}/{i['of_s']:.1f} s"))
        if tr.status != "completed":
            result.reason = f"approach: {tr.status} ({tr.reason})"
            result.status = "interrupted" if tr.status == "interrupted" else "failed"
            return result
        q_goal = np.array(plan.path[-1], float)
        for _ in range(int(round(0.5 / cfg.control_dt_s))):  # settle at the goal
            robot.command(q_goal, np.zeros(model.dof), cfg.control_dt_s)
            log({"kind": "control", "phase": "settle", "t": sim.time_s, "q_cmd": q_goal, "qd_cmd": np.zeros(model.dof), "q": np.array(sim.q), "qd": np.array(sim.qd)})
        T_tcp_true = T_base_world @ np.array(sim.T_world_tcp(), float)
        e_true = lie.pose_error(T_tcp_true, T_goal)
        e_kin = lie.pose_error(model.fk(q_goal), T_goal)
        e_obj = lie.pose_error(T_tcp_true, truth.T_base_obj() @ T_obj_tcp)
        rec = {"status": "completed", "duration_s": float(traj.duration_s), "goal_position_error_m": float(np.linalg.norm(e_true[:3])), "goal_rotation_error_rad": float(np.linalg.norm(e_true[3:])),
               "goal_error_xyz_m": e_true[:3], "ik_position_error_m": float(np.linalg.norm(e_kin[:3])), "ik_rotation_error_rad": float(np.linalg.norm(e_kin[3:])),
               "standoff_vs_true_book_m": float(np.linalg.norm(e_obj[:3])), "standoff_vs_true_book_rad": float(np.linalg.norm(e_obj[3:])), "T_goal": T_goal}
        result.phases["approach"] = rec
        log({"kind": "phase", "phase": "approach", "event": "end", "t": sim.time_s, **rec})
        say("approach", f"at the stand-off pose: {rec['goal_position_error_m'] * 1e3:.3f} mm / {math.degrees(rec['goal_rotation_error_rad']):.4f}° from the goal")

        # ---- 3. track with the wrist camera (PBVS) -------------------------------------
        phase[0] = "track"
        K_wrist = sim.intrinsics(cfg.wrist_camera)
        est_wrist = vision.PlanarPoseEstimator(template, face, K_wrist, name=cfg.target)
        tracker = vision.PlanarTracker(est_wrist, filter=False)
        src = VisionPoseSource(tracker)
        mount = CameraMount("flange", np.array(sim.T_flange_cam(cfg.wrist_camera), float))
        t_track0 = float(sim.time_s)
        rng_drop = np.random.default_rng(cfg.seed + 1)
        drop = (lambda t: rng_drop.random() < cfg.drop_rate) if cfg.drop_rate > 0 else None
        occl = None
        if cfg.occlusion_s is not None:
            a, b = cfg.occlusion_s
            occl = lambda t: t_track0 + a <= t < t_track0 + b  # noqa: E731
        cam = SimCamera(sim, cfg.wrist_camera, drop=drop, occlude=occl)
        if video is not None:
            src = video.wrap(src, mount, model, robot)
        t_motion0 = t_track0 + cfg.settle_s
        T_world_obj_start = np.array(sim.T_world_obj(cfg.target), float)
        stop = None
        if user_motion is not None:
            # the scenario's motion (offsets from here, from now), stopped settle_s before the end
            track_s = (12.0 + 2 * cfg.settle_s) if cfg.track_s is None else float(cfg.track_s)
            t_motion0 = t_track0
            t_motion_end = t_track0 + max(track_s - cfg.settle_s, 0.0)
            sim.set_motion(cfg.target, user_motion)
            motion_on = [True]

            def stop(t_s: float, state: str) -> bool:
                if motion_on[0] and t_s >= t_motion_end:
                    sim.set_motion(cfg.target, None)  # the hand stops and holds the object
                    motion_on[0] = False
                return False
        else:
            if cfg.motion_axis is not None and cfg.travel_m > 0:
                # LabSim calls a motion with the time since set_motion (now = t_track0)
                motion, t_end_rel = book_motion(T_world_obj_start, cfg.settle_s, cfg.motion_axis, cfg.speed_m_s, cfg.travel_m)
                sim.set_motion(cfg.target, motion)
                t_motion_end = t_track0 + t_end_rel
                v_peak = peak_speed(motion, cfg.settle_s, t_end_rel)
            else:
                t_motion_end = t_motion0
                v_peak = 0.0
            track_s = (t_motion_end - t_track0) + cfg.settle_s if cfg.track_s is None else float(cfg.track_s)
        log({"kind": "phase", "phase": "track", "event": "start", "t": t_track0, "t_motion_start": t_motion0, "t_motion_end": t_motion_end, "speed_m_s": cfg.speed_m_s if user_motion is None else None,
             "speed_peak_m_s": v_peak if user_motion is None else None,
             "travel_m": cfg.travel_m if user_motion is None else None, "motion": "scenario: " + type(user_motion).__name__ if user_motion is not None else "book_motion"})
        how = f"the scenario's {type(user_motion).__name__} motion" if user_motion is not None else (motion_message(cfg.target, cfg.speed_m_s, v_peak) if v_peak > 0 else f"the {cfg.target} stays still")
        say("track", f"wrist camera PBVS for {track_s:.1f} s of simulated time; {how}")
        filt = TargetFilter()
        wd = Watchdog(cfg.watchdog)
        servo = PBVSServo(model, T_obj_tcp, cfg.servo)
        loop_cfg = LoopConfig(control_dt_s=cfg.control_dt_s, camera_period_s=1.0 / cfg.camera_fps, latency_s=cfg.vision_latency_s)
        seen: list[tuple[float, bool, float]] = []  # delivered wrist frames: (t_capture, accepted, confidence)

        def rec_track(ev: dict) -> None:
            if ev.get("kind") == "frame" and not ev.get("dropped"):
                seen.append((float(ev["t_capture"]), bool(ev["accepted"]), float(ev.get("confidence", 0.0))))
            log(ev)

        lr = run_servo(robot, cam, mount, src, servo, track_s, config=loop_cfg, target_filter=filt, watchdog=wd, q_start=q_goal, recorder=rec_track, phase="track", stop=stop,
                       progress=lambda p, t, i: say("track", f"t = {t:4.1f}/{track_s:.1f} s  {i['state']:9s} frames {i['frames']}, poses {i['accepted']}"))
        rec = {"status": lr.status, "reason": lr.reason, "frames": lr.n_frames, "dropped": lr.n_dropped, "found": lr.n_found, "accepted": lr.n_accepted, "errors": list(lr.errors), "transitions": [list(x) for x in lr.transitions],
               "t_motion_start": t_motion0, "t_motion_end": t_motion_end, "wall_s": lr.wall_s}
        result.phases["track"] = rec
        log({"kind": "phase", "phase": "track", "event": "end", "t": sim.time_s, **rec})
        if lr.status != "completed":
            result.reason = f"tracking: {lr.status} ({lr.reason})"
            result.status = "interrupted" if lr.status == "interrupted" else "failed"
            return result
        if lr.T_base_obj is None:
            result.reason = "tracking: the wrist camera never found the target"
            return result

        # ---- 4. grasp from above and lift ----------------------------------------------
        if cfg.grasp:
            # act only on a fresh, confirmed pose: hold and re-detect for a bounded time
            def fresh(t_s: float) -> tuple[bool, str]:
                last = seen[-cfg.grasp_confirm_frames:]
                if wd.state != TRACKING:
                    return False, f"the watchdog is {wd.state!r}"
                if len(last) < cfg.grasp_confirm_frames or not all(a for _, a, _ in last):
                    return False, f"fewer than {cfg.grasp_confirm_frames} consecutive accepted wrist frames"
                if min(c for _, _, c in last) < cfg.grasp_min_confidence:
                    return False, f"confidence {min(c for _, _, c in last):.2f} < {cfg.grasp_min_confidence:.2f}"
                if t_s - last[-1][0] > cfg.grasp_pose_max_age_s:
                    return False, f"the newest pose is {t_s - last[-1][0]:.2f} s old (limit {cfg.grasp_pose_max_age_s:.2f} s)"
                return True, "fresh"

            ok_pose, why_pose = fresh(float(sim.time_s))
            confirm = {"status": "completed", "fresh_at_track_end": ok_pose, "reason_at_track_end": why_pose, "redetect_s": 0.0}
            if not ok_pose:
                phase[0] = "confirm"
                say("grasp", f"pose not fresh ({why_pose}): holding and re-detecting for up to {cfg.grasp_redetect_s:.1f} s")
                log({"kind": "phase", "phase": "confirm", "event": "start", "t": sim.time_s, "reason": why_pose})
                t_c0 = float(sim.time_s)
                lr = run_servo(robot, cam, mount, src, servo, cfg.grasp_redetect_s, config=loop_cfg, target_filter=filt, watchdog=wd, q_start=lr.q_cmd, qd_start=lr.qd_cmd, qdd_start=lr.qdd_cmd,
                               recorder=rec_track, phase="confirm", stop=lambda t_s, state: fresh(t_s)[0], progress=lambda p, t, i: say("grasp", f"re-detecting, t = {t:4.1f} s  {i['state']}"))
                if lr.status == "interrupted":
                    raise KeyboardInterrupt(lr.reason)
                ok_pose, why_pose = fresh(float(sim.time_s))
                age = float(sim.time_s) - wd.last_fresh_t if wd.last_fresh_t is not None else float("inf")
                confirm.update({"status": "completed" if ok_pose else "failed", "reason": why_pose, "redetect_s": float(sim.time_s) - t_c0, "last_pose_age_s": age})
                log({"kind": "phase", "phase": "confirm", "event": "end", "t": sim.time_s, **confirm})
            result.phases["confirm"] = confirm
            phase[0] = "grasp"
            log({"kind": "phase", "phase": "grasp", "event": "start", "t": sim.time_s})
            tick = _Ticker(say, robot, "grasp")
            if not ok_pose:
                age = confirm.get("last_pose_age_s", float("nan"))
                rec = {"status": "failed", "reason": f"refused: no fresh, confirmed pose of the {cfg.target} after {confirm['redetect_s']:.1f} s of re-detection ({why_pose}; last accepted pose {age:.1f} s old)",
                       "lift_m": 0.0, "held_s": 0.0, "drift_m": float("nan"), "gripper_closed_m": float(sim.gripper_width_m)}
                tick("brake (grasp refused)")
                _brake_to_rest(robot, servo, lr.q_cmd, cfg.control_dt_s, log, "grasp", tick=tick)  # and stay there
            else:
                say("grasp", "from above onto the top edge; close the Hand-E; lift")
                rec = _grasp(sim, robot, model, cfg, lr, truth, log, checker, tick=tick)
            result.phases["grasp"] = rec
            log({"kind": "phase", "phase": "grasp", "event": "end", "t": sim.time_s, **rec})
            say("grasp", f"lifted {rec['lift_m'] * 100:.1f} cm, held {rec['held_s']:.1f} s" + ("" if rec["status"] == "completed" else f" ({rec['reason']})"))
            if rec["status"] != "completed":
                result.reason = f"grasp: {rec['reason']}"
                return result
        result.status, result.reason = "completed", "all phases completed"
        return result
    except KeyboardInterrupt as exc:  # the signal's name when the handler gave one (cmd_demo does)
        result.status, result.reason = "interrupted", f"{interrupt_reason(exc)} during {phase[0]}"
        return result
    except (ImportError, ModuleNotFoundError) as exc:
        result.reason = f"a labarm part is missing: {exc}"
        return result
    except Exception as exc:  # record what broke; the folder keeps the log of what ran
        import traceback

        result.reason = f"{type(exc).__name__} during {phase[0]}: {exc}"
        result.phases["error"] = {"traceback": traceback.format_exc(limit=8)}
        return result
    finally:
        result.wall_s = time.perf_counter() - wall0
        result.sim_s = float(sim.time_s) if sim is not None else 0.0
        try:  # the limit check of every command of the run (positions, v, a, j by finite differences)
            if sim is not None and "tap" in locals():
                chk = {**tap.limit_check(), "definition": "backward divided differences of the commanded positions on their timestamps, every command of the run"}
                result.phases["command_limits"] = chk
                log({"kind": "phase", "phase": "command_limits", "event": "end", "t": float(sim.time_s), **chk})
        except Exception as exc:
            result.phases["command_limits"] = {"ok": None, "reason": f"{type(exc).__name__}: {exc}"}
        try:
            log({"kind": "result", "status": result.status, "reason": result.reason, "phase": phase[0], "wall_s": result.wall_s, "sim_s": result.sim_s, "phases": result.phases})
        except Exception:
            pass
        log.close()


def approach_goal(model, checker, T_goal, q_start, rng, n_seeds: int = 24):
    """The goal configuration for the stand-off pose: DLS IK from ``q_start`` and random
    seeds around it; among the collision-free solutions, the one farthest from the joint
    limits (normalised), ties broken by closeness to ``q_start`` — tracking starts there and
    needs room to move. (None, info) when no seed converges (the planner's own IK then tries).

    The seeds stay local (normal, σ = 0.6 rad around ``q_start``): ``planning.resolve_goals``
    seeds over the whole joint space and picks another IK branch here, with which the demo's
    dropped-frames run misses its tracking goal (8.4 mm > 8 mm); see docs/tasks.md."""
    from labarm import ik

    n = model.dof
    span = model.q_upper - model.q_lower
    best, best_score, n_ok = None, -np.inf, 0
    seeds = [np.array(q_start, float)] + [model.clip(q_start + rng.normal(0.0, 0.6, n)) for _ in range(n_seeds - 1)]
    for q0 in seeds:
        r = ik.solve(model, T_goal, q0=q0, method="dls", rng=rng)
        if not r.success or not bool(checker.is_valid(r.q)):
            continue
        n_ok += 1
        margin = float(np.min(np.minimum(r.q - model.q_lower, model.q_upper - r.q) / span))
        score = margin - 0.02 * float(np.linalg.norm(r.q - q_start))
        if score > best_score:
            best, best_score = r.q.copy(), score
    info = {"goal_ik_seeds": len(seeds), "goal_ik_solutions": n_ok}
    if best is not None:
        info["goal_q"] = best
        info["goal_min_limit_margin"] = float(np.min(np.minimum(best - model.q_lower, model.q_upper - best) / span))
    return best, info


# the paper's joint jerk and snap (max differences of successive samples) with the demo's margin
_PAPER_MARGIN = 0.7


def smooth_timing(model, path, dt_s: float, scale: float = 1.0, margin: float = _PAPER_MARGIN, paper_bounds: bool = True):
    """:func:`labarm.trajectory.rest_to_rest` of a (K, n) joint path within ``scale`` × the
    velocity, acceleration and jerk limits and, with ``paper_bounds``, the paper-definition
    jerk and snap below ``margin`` × the paper's table (as the skills time their moves)."""
    from labarm import metrics

    if not paper_bounds:
        return rest_to_rest(model, path, dt_s, scale=scale)
    pv = metrics.PAPER_VALUES["joint_motion"]
    return rest_to_rest(model, path, dt_s, scale=scale, sample_jerk_max=np.radians(pv["jerk"]) * margin, sample_snap_max=np.radians(pv["snap"]) * margin)


def _checked_scenario(scenario, cfg: DemoConfig, default_scenario, load_scenario):
    """The scenario to run (loaded and checked for what the demo needs), or ScenarioError."""
    if scenario is None:
        scn = default_scenario()
    elif isinstance(scenario, (str, Path)):
        scn = load_scenario(scenario)
    else:
        scn = scenario
    scn.object(cfg.target)
    for cam in (cfg.scene_camera, cfg.wrist_camera):
        scn.camera(cam)
    if scn.camera(cfg.wrist_camera).mount != "flange":
        raise ScenarioError(f"cameras: {cfg.wrist_camera!r} must have mount = 'flange' (eye-in-hand) for the tracking phase")
    if scn.camera(cfg.scene_camera).mount != "world":
        raise ScenarioError(f"cameras: {cfg.scene_camera!r} must have mount = 'world' (the fixed scene camera)")
    obj = scn.object(cfg.target)
    if obj.texture is None or obj.shape != "box":
        raise ScenarioError(f"objects: {cfg.target!r} must be a textured box (a planar target) for the demo")
    return _scaled_scenario(scn, cfg.render_scale)


def _brake_to_rest(robot, servo: PBVSServo, q_cmd, dt_s: float, log: RunLog, phase: str, max_s: float = 3.0, tick: Callable[[], None] | None = None) -> np.ndarray:
    """Jerk-limited brake from the servo's current command state to rest (velocity and
    acceleration zero); returns the final set-point. ``tick()`` after every command."""
    q = np.array(q_cmd, float)
    for _ in range(int(round(max_s / dt_s))):
        if np.abs(servo.qd_prev).max() < 1e-9 and np.abs(servo.qdd_prev).max() < 1e-7:
            break
        st = servo.brake(q, dt_s)
        robot.command(st.q_next, st.qd, dt_s)
        q = st.q_next
        js = robot.read()
        log({"kind": "control", "phase": phase, "t": js.t_s, "q_cmd": q, "qd_cmd": st.qd, "q": js.q, "qd": js.qd, "state": "brake", "weight": 0.0})
        if tick is not None:
            tick()
    return q


def _grasp(sim, robot: SimRobot, model, cfg: DemoConfig, lr, truth: _Truth, log: RunLog, checker=None, tick: _Ticker | None = None) -> dict:
    """Swing above the top edge, descend, close, let the scene hand go, lift, hold.

    The swing (tool from facing the cover to pointing down above its top edge) is a joint-
    space move to the IK solution of the pre-grasp pose — straight, or by RRT* when the
    straight line collides — timed rest-to-rest (9th order, 40 % of the limits) and
    collision-checked every 50 ms: a Cartesian interpolation of that 90° re-orientation
    drives the iiwa's wrist through its singularity (q6 = 0). Descent and lift are
    Cartesian; if no joint-space swing is found the Cartesian one is tried — every Cartesian
    move is checked along its whole line first (:func:`~labarm.planning.cartesian.check_cartesian_line`)
    and refused (status "failed" with the reason) when it passes a wrist singularity.
    ``tick(stage)`` reports progress after every command (an interrupt stops the grasp there).
    A grasp that did not hold the book has no slip figure: ``drift_m`` is NaN then (null in
    the log and metrics.json, "—" in the report)."""
    from labarm import ik

    tick = tick or (lambda stage=None: None)
    nan = float("nan")
    from labarm.planning.cartesian import check_cartesian_line

    dt = cfg.control_dt_s
    T_bo = np.array(lr.T_base_obj, float)  # last visual estimate of the (now still) book
    obj = sim.scenario.object(cfg.target) if hasattr(sim, "scenario") else None
    w, h = obj.face_size if obj is not None else (0.15, 0.21)
    thick = obj.size[2] if obj is not None else 0.03
    R_obj_grasp = lie.rot_x(math.pi / 2)  # tool z = −y_obj (down the cover), fingers close along z_obj
    def at(y, z):
        return T_bo @ lie.make_transform(R_obj_grasp, np.array([0.0, y, z]))
    T_above_front = T_bo @ lie.make_transform(R_obj_grasp, np.array([0.0, h / 2 + 0.10, cfg.standoff_m * 0.8]))
    T_pre = at(h / 2 + 0.08, -thick / 2)
    T_grasp = at(h / 2 - cfg.grasp_depth_m, -thick / 2)
    servo = PBVSServo(model, np.eye(4), dataclasses.replace(cfg.servo, feedforward=True, reference_hz=0.0, v_max_m_s=0.3, reach_fraction=None))
    servo.reset(qd0=lr.qd_cmd, q_rest=lr.q_cmd, qdd0=lr.qdd_cmd)  # the tracking stream's full state
    robot.set_gripper(float(model.tool_stroke_m or 0.05))
    tick("brake")
    q = _brake_to_rest(robot, servo, lr.q_cmd, dt, log, "grasp", tick=tick)  # come to rest from the tracking motion first
    T_now = model.fk(q)
    swing = "cartesian"
    r1 = ik.solve(model, T_above_front, q0=q, method="dls")
    r2 = ik.solve(model, T_pre, q0=r1.q, method="dls") if r1.success else r1
    if r1.success and r2.success:
        path = np.array([q, r1.q, r2.q])
        if checker is not None and not bool(np.all(checker.is_valid(smooth_timing(model, path, dt, scale=0.4, paper_bounds=False).q[::5]))):
            from labarm.planning import plan_rrt_star

            plan = plan_rrt_star(model, checker, q, r2.q, time_budget_s=1.0, rng=np.random.default_rng(cfg.seed + 2))
            path = np.asarray(plan.path, float) if plan.status.solved else None
        traj = smooth_timing(model, path, dt, scale=0.4, paper_bounds=False) if path is not None else None
        if traj is not None and (checker is None or bool(np.all(checker.is_valid(traj.q[::5])))):
            tick("swing (joint space)")
            def log_tick(ev: dict) -> None:  # a progress check after every command (an interrupt propagates)
                log(ev)
                tick()

            tr = follow_trajectory(robot, traj, dt, recorder=log_tick, phase="grasp")
            if tr.status == "interrupted":
                raise KeyboardInterrupt(tr.reason)  # the run's own interrupt handling names the phase
            if tr.status != "completed":
                return {"status": "failed", "reason": f"swing: {tr.status} ({tr.reason})", "lift_m": 0.0, "held_s": 0.0, "drift_m": nan, "gripper_closed_m": float(sim.gripper_width_m)}
            q = np.array(r2.q, float)
            servo.reset(qd0=np.zeros(model.dof), q_rest=q)
            T_now = T_pre
            swing = "joint"
    moves = ((T_grasp, 1.5, "descend"),) if swing == "joint" else ((T_above_front, 5.0, "swing"), (T_pre, 2.0, "pre-grasp"), (T_grasp, 1.5, "descend"))
    guard = []
    for T_to, dur, name in moves:
        # the singularity guard along the whole line, before moving (refuse, or slow down)
        chk = check_cartesian_line(model, q, T_to)
        guard.append({"move": name, "status": chk.status, "max_wrist_condition": chk.max_condition, "speed_scale": chk.speed_scale})
        if not chk.ok:
            _brake_to_rest(robot, servo, q, dt, log, "grasp", tick=tick)
            return {"status": "failed", "reason": f"refused the Cartesian {name} ({swing} swing): {chk.reason}", "swing": swing, "singularity_guard": guard,
                    "lift_m": 0.0, "held_s": 0.0, "drift_m": nan, "gripper_closed_m": float(sim.gripper_width_m), "T_base_obj_estimate": T_bo}
        dur = dur / chk.speed_scale
        tick(name)
        q, _ = _servo_path(robot, servo, _se3_min_jerk(T_now, T_to, dur), dur, dt, q, log, "grasp", tick=tick)
        T_now = T_to
    hold = lambda T: (lambda tau: (T, np.zeros(6)))  # noqa: E731
    z_before = float(truth.T_base_obj()[2, 3])
    robot.set_gripper(0.0)
    tick("close")
    q, _ = _servo_path(robot, servo, hold(T_now), 1.0, dt, q, log, "grasp", tick=tick)
    width_closed = float(sim.gripper_width_m)
    try:
        sim.release_object(cfg.target)
    except InputError:
        pass  # a static object: nothing holds it
    T_lift = T_now.copy()
    T_lift[2, 3] += cfg.lift_m
    chk = check_cartesian_line(model, q, T_lift)
    guard.append({"move": "lift", "status": chk.status, "max_wrist_condition": chk.max_condition, "speed_scale": chk.speed_scale})
    if not chk.ok:
        robot.set_gripper(float(model.tool_stroke_m or 0.05))
        return {"status": "failed", "reason": f"refused the Cartesian lift: {chk.reason}", "swing": swing, "singularity_guard": guard,
                "lift_m": 0.0, "held_s": 0.0, "drift_m": nan, "gripper_closed_m": width_closed, "T_base_obj_estimate": T_bo}
    tick("lift")
    q, _ = _servo_path(robot, servo, _se3_min_jerk(T_now, T_lift, 2.0 / chk.speed_scale), 2.0 / chk.speed_scale, dt, q, log, "lift", tick=tick)
    zs = []
    n_hold = int(round(cfg.hold_s / dt))
    tick("hold")
    for _ in range(n_hold):
        q, _ = _servo_path(robot, servo, hold(T_lift), dt, dt, q, log, "hold", tick=tick)
        zs.append(float(truth.T_base_obj()[2, 3]))
    zs = np.array(zs)
    lift = float(zs.min() - z_before) if len(zs) else 0.0
    held_s = round(float(np.count_nonzero(zs - z_before >= 0.05)) * dt, 6)
    drift = float(np.ptp(zs)) if len(zs) else float("nan")
    ok = lift >= 0.05 and drift < 0.01
    return {"status": "completed" if ok else "failed", "reason": "" if ok else (f"book lifted only {lift * 100:.1f} cm" if lift < 0.05 else f"book slipped {drift * 1000:.0f} mm while held"),
            "swing": swing, "singularity_guard": guard, "lift_m": lift, "held_s": held_s if ok else 0.0, "drift_m": drift, "gripper_closed_m": width_closed, "z_before_m": z_before, "T_base_obj_estimate": T_bo}


class _Video:
    """Writes annotated camera views as JPEG frames while the run goes (crash-safe), and
    assembles them into ``demo.mp4`` (imageio-ffmpeg) at the end — see the report."""

    def __init__(self, out: Path, sim, cfg: DemoConfig, T_base_world) -> None:
        self.dir = out / "frames"
        self.dir.mkdir(parents=True, exist_ok=True)
        for old in self.dir.glob("*.jpg"):
            old.unlink()
        self.sim, self.cfg, self.T_base_world = sim, cfg, T_base_world
        self.k = 0
        self.last_scene = None
        self.last_scene_t = -1e9
        self.n_wrist = 0

    def _write(self, left, right, text: str) -> None:
        import cv2

        H = 240
        def fit(im):
            if im is None:
                return np.zeros((H, 320, 3), np.uint8)
            return cv2.resize(im, (int(round(im.shape[1] * H / im.shape[0])), H), interpolation=cv2.INTER_AREA)
        img = np.concatenate([fit(left), fit(right)], axis=1)
        cv2.rectangle(img, (0, 0), (img.shape[1], 18), (0, 0, 0), -1)
        cv2.putText(img, text + "   thick axes: estimate, thin: ground truth", (6, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.imwrite(str(self.dir / f"{self.k:05d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
        self.k += 1

    def _axes(self, img, K, T_cam_obj, thick: int, style: str):
        from labarm.experiments.report import draw_axes

        return draw_axes(img, K, T_cam_obj, length_m=0.06, thickness=thick, style=style)

    def _annotate_scene(self, rgb, est, camera):
        K = self.sim.intrinsics(camera).K
        T_world_cam = np.array(self.sim.T_world_cam(camera), float)
        T_true = lie.inverse(T_world_cam) @ np.array(self.sim.T_world_obj(self.cfg.target), float)
        img = self._axes(rgb.copy(), K, T_true, 1, "truth")
        if est is not None and getattr(est, "found", False):
            img = self._axes(img, K, est.T_cam_obj, 3, "estimate")
        return img

    def scene_frame(self, rgb, est, camera) -> None:
        self.last_scene = self._annotate_scene(rgb, est, camera)
        self.last_scene_t = float(self.sim.time_s)
        self._write(None, self.last_scene, f"t={self.sim.time_s:5.2f}s detect (scene camera)")

    def on_step_scene(self, phase: str) -> None:
        """Approach and grasp: a scene-camera frame every 1/5 s of simulated time."""
        t = float(self.sim.time_s)
        if t - self.last_scene_t >= 0.2:
            rgb, _ = self.sim.render(self.cfg.scene_camera)
            self.last_scene = self._annotate_scene(rgb, None, self.cfg.scene_camera)
            self.last_scene_t = t
            label = "approach (RRT*)" if phase == "approach" else "grasp and lift"
            wrist = None
            if phase == "grasp":  # the wrist view (no estimate: the cover faces away now)
                wrist, _ = self.sim.render(self.cfg.wrist_camera, depth=False)
            self._write(wrist, self.last_scene, f"t={t:5.2f}s {label}")

    def wrap(self, src, mount, model, robot):
        video = self

        class _Wrapped:
            def update(self_inner, frame):
                r = src.update(frame)
                try:
                    video.wrist_frame(frame, r)
                except Exception:
                    pass
                return r

        return _Wrapped()

    def wrist_frame(self, frame, est) -> None:
        cam = self.cfg.wrist_camera
        K = self.sim.intrinsics(cam).K
        T_world_cam = np.array(self.sim.T_world_cam(cam), float)
        T_true = lie.inverse(T_world_cam) @ np.array(self.sim.T_world_obj(self.cfg.target), float)
        img = self._axes(frame.rgb.copy(), K, T_true, 1, "truth")
        if est is not None and getattr(est, "found", False):
            img = self._axes(img, K, est.T_cam_obj, 3, "estimate")
        self.n_wrist += 1
        if self.cfg.video_scene_every > 0 and self.n_wrist % self.cfg.video_scene_every == 1:
            rgb, _ = self.sim.render(self.cfg.scene_camera)
            self.last_scene = self._annotate_scene(rgb, None, self.cfg.scene_camera)
        state = "found" if getattr(est, "found", False) else "lost"
        self._write(img, self.last_scene, f"t={frame.t_s:5.2f}s track (wrist camera: {state})")
