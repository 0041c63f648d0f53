"""Typed results of the skills: each an :class:`labarm.outcome.Outcome` with its figures.

Every field has a default, so a failed result is built from ``status`` and ``reason`` alone;
poses are (4, 4) arrays in the robot base frame, times robot time [s], SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labarm.outcome import Outcome

__all__ = ["LocateResult", "FixtureResult", "MoveResult", "TrackResult", "GraspResult", "LiftResult", "PlaceResult", "VerifyPlaceResult", "HoldResult"]


@dataclass(frozen=True, eq=False)
class LocateResult(Outcome):
    """A confirmed pose: ``T_base_obj``, ``T_cam_obj`` of the newest detection, by ``camera``,
    captured at ``t_capture_s``, ``age_s`` old when the skill returned, ``confidence`` (the
    lowest of the confirming frames), ``inliers`` (newest frame), ``frames`` captured and
    ``detections`` (frames in which the object was found)."""

    obj: str = ""
    camera: str = ""
    T_base_obj: np.ndarray | None = None
    T_cam_obj: np.ndarray | None = None
    t_capture_s: float = math.nan
    age_s: float = math.inf
    confidence: float = 0.0
    inliers: int = 0
    frames: int = 0
    detections: int = 0


@dataclass(frozen=True, eq=False)
class FixtureResult(Outcome):
    """A rack or nest found by its markers: where it stands now (``T_base_fixture``; on its
    surface: the camera's position and yaw, the surface's height and level), where it was
    believed to stand (``T_base_fixture_before``), how far that moved it (``moved_mm``,
    ``turned_deg``), how far the raw estimate leaned from the surface's up (``tilt_deg``) and
    sat above or below it (``height_error_mm``), ``markers`` seen in the newest frame,
    ``confidence``, ``frames`` / ``detections``; ``view`` the move to the viewing pose."""

    fixture: str = ""
    camera: str = ""
    T_base_fixture: np.ndarray | None = None
    T_base_fixture_before: np.ndarray | None = None
    moved_mm: float = math.nan
    turned_deg: float = math.nan
    tilt_deg: float = math.nan
    height_error_mm: float = math.nan
    markers: int = 0
    confidence: float = 0.0
    frames: int = 0
    detections: int = 0
    view: MoveResult | None = None


@dataclass(frozen=True, eq=False)
class MoveResult(Outcome):
    """A planned, timed and executed joint move: goal ``q_goal`` (n,), the tool goal when one
    was asked (``T_base_tcp_goal``), ``plan_status`` (a PlanStatus value; "invalid_goal" when no
    goal configuration exists, "" when the move failed before planning), ``waypoints``,
    ``path_length_rad``, ``plan_wall_s``, ``duration_s`` of the motion, and the largest joint
    error ``final_error_rad`` of the measured configuration at the end."""

    q_goal: np.ndarray | None = None
    T_base_tcp_goal: np.ndarray | None = None
    plan_status: str = ""
    waypoints: int = 0
    path_length_rad: float = math.nan
    plan_wall_s: float = math.nan
    duration_s: float = 0.0
    final_error_rad: float = math.nan


@dataclass(frozen=True, eq=False)
class TrackResult(Outcome):
    """PBVS on the object: ``frames`` delivered, ``dropped``, ``accepted`` poses,
    watchdog ``transitions`` ((t, state, reason), …), whether it ``settled``, ``duration_s``
    and the last fresh pose (``T_base_obj``, captured at ``t_capture_s``, ``age_s`` old at
    the end, ``confidence``, by ``camera``) — None when none was fresh and confirmed at the end."""

    obj: str = ""
    frames: int = 0
    dropped: int = 0
    accepted: int = 0
    transitions: tuple = ()
    settled: bool = False
    duration_s: float = 0.0
    T_base_obj: np.ndarray | None = None
    t_capture_s: float = math.nan
    age_s: float = math.inf
    confidence: float = 0.0
    camera: str = ""


@dataclass(frozen=True, eq=False)
class GraspResult(Outcome):
    """The gripper closed on ``obj``: measured ``width_m``, the pose it acted on
    (``T_base_obj``, ``pose_age_s`` old when the grasp committed, from ``pose_source``),
    ``redetect_s`` spent re-detecting, the largest wrist condition number of the descent."""

    obj: str = ""
    width_m: float = math.nan
    T_base_obj: np.ndarray | None = None
    pose_age_s: float = math.inf
    pose_source: str = ""
    redetect_s: float = 0.0
    max_wrist_condition: float = math.nan


@dataclass(frozen=True, eq=False)
class LiftResult(Outcome):
    """The tool rose ``height_m`` (commanded); ``width_m`` measured after it."""

    height_m: float = 0.0
    width_m: float = math.nan


@dataclass(frozen=True, eq=False)
class PlaceResult(Outcome):
    """``obj`` was put down at ``T_base_obj_goal`` (``station`` when given), released or not,
    the tool retreated ``retreat_m``; ``transfer`` is the move's result."""

    obj: str = ""
    station: str = ""
    T_base_obj_goal: np.ndarray | None = None
    released: bool = False
    retreat_m: float = 0.0
    transfer: MoveResult | None = None


@dataclass(frozen=True, eq=False)
class VerifyPlaceResult(Outcome):
    """``obj`` re-located at ``station`` by ``camera`` (no ground truth): the located pose
    ``T_base_obj_seen`` against the station's ``T_base_obj_goal`` (the world model's),
    ``position_error_mm`` (a round object's at its axis), ``origin_error_mm``,
    ``rotation_error_deg`` (full), ``axis_error_deg`` / ``spin_deg`` (round objects, else
    None), ``judged_deg`` (the axis' angle for a round object, else the full rotation),
    ``tilt_deg``, the limits ``within_mm`` / ``within_deg``, ``confidence`` (the lowest of the
    confirming frames), ``frames`` / ``detections``; ``view`` the move to the viewing pose."""

    obj: str = ""
    station: str = ""
    camera: str = ""
    T_base_obj_seen: np.ndarray | None = None
    T_base_obj_goal: np.ndarray | None = None
    position_error_mm: float = math.nan
    origin_error_mm: float = math.nan
    rotation_error_deg: float = math.nan
    axis_error_deg: float | None = None
    spin_deg: float | None = None
    judged_deg: float = math.nan
    tilt_deg: float = math.nan
    within_mm: float = math.nan
    within_deg: float = math.nan
    confidence: float = 0.0
    frames: int = 0
    detections: int = 0
    view: MoveResult | None = None


@dataclass(frozen=True, eq=False)
class HoldResult(Outcome):
    """The arm was held still for ``duration_s``; ``width_m`` the gripper's measured opening
    at the start and ``width_end_m`` at the end (a slip shows as a change)."""

    duration_s: float = 0.0
    width_m: float = math.nan
    width_end_m: float = math.nan
