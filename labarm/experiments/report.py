"""The demo's report from its run log: metrics.json, the paper's tables, plots, video, HTML.

Everything is computed from ``log.jsonl`` (:mod:`labarm.experiments.log`), so a report can
be (re)made for an interrupted run: sections whose data are missing say so instead of
failing. Ground-truth "truth" events are used here, for evaluation only.

Files written into the run folder:
``metrics.json`` · ``tables.md`` (the paper's values beside ours) · ``joints.png`` (q, q̇, q̈,
q⃛ over time) · ``path.png`` (tool path vs the target offset) · ``pose_error.png`` ·
``demo.mp4`` (or ``demo.gif``) of the camera views with estimated (thick) and ground-truth
(thin) pose axes · ``report.html`` showing it all.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from labarm import lie
from labarm.experiments.log import events_array, read_log, to_jsonable

__all__ = ["GOALS", "compute_metrics", "write_report", "draw_axes", "goal_rows", "failed_goals", "run_line"]

# (key, label, threshold, direction, unit for printing, paper value text)
GOALS = (
    ("approach_position_mm", "Cartesian error at the approach goal, position", 0.1, "<=", "mm", "max 1.11 mm, RMSE 0.97 mm"),
    ("approach_rotation_deg", "Cartesian error at the approach goal, rotation", 0.05, "<=", "deg", "max 1.75°"),
    ("tracking_rmse_mm", "tracking: tool position RMSE vs the target offset while the book moves", 5.0, "<=", "mm", "—"),
    ("tracking_accuracy_pct", "tracking accuracy (frames with a pose within 1 cm)", 99.0, ">=", "%", "96.7 %"),
    ("lift_cm", "grasp: book lifted", 5.0, ">=", "cm", "—"),
    ("held_s", "grasp: book held", 2.0, ">=", "s", "—"),
    ("jerk_below_paper", "approach: per-joint jerk below the paper's table (same definition)", 1.0, ">=", "bool", "0.19–0.41 deg/s³"),
    ("snap_below_paper", "approach: per-joint snap below the paper's table (same definition)", 1.0, ">=", "bool", "0.24–0.46 deg/s⁴"),
    ("wall_min", "whole demo wall-clock time", 3.0, "<=", "min", "—"),
    ("command_limits_ok", "commands within position/velocity/acceleration/jerk limits (every command sent)", 1.0, ">=", "bool", "—"),
)

# the phase whose end record a goal needs in a run that did not complete ("run": the whole run)
_GOAL_PHASE = {"approach_position_mm": "approach", "approach_rotation_deg": "approach", "tracking_rmse_mm": "track", "tracking_accuracy_pct": "track",
               "lift_cm": "grasp", "held_s": "grasp", "jerk_below_paper": "approach", "snap_below_paper": "approach", "wall_min": "run",
               # the runner checks every command it sent, also in a run that stopped early: a violation is a FAIL then too
               "command_limits_ok": "command_limits"}

_AXIS_COLORS = ((230, 40, 40), (40, 200, 40), (40, 90, 240))  # x red, y green, z blue (RGB)


def draw_axes(img: np.ndarray, K, T_cam_obj, length_m: float = 0.05, thickness: int = 2, style: str = "estimate") -> np.ndarray:
    """Draw the object frame's axes (x red, y green, z blue) projected through K (3, 3) into
    an RGB image (in place, returned). ``style`` "estimate" (solid) or "truth" (thin,
    with white end dots). Axes behind the camera are skipped."""
    import cv2

    from labarm.vision import project

    T = np.asarray(T_cam_obj, float)
    P = np.array([[0, 0, 0], [length_m, 0, 0], [0, length_m, 0], [0, 0, length_m]], float)
    Pc = P @ T[:3, :3].T + T[:3, 3]
    if np.any(Pc[:, 2] <= 1e-3):
        return img
    uv = project(K, Pc)
    if not np.all(np.isfinite(uv)) or np.abs(uv).max() > 1e5:
        return img
    o = tuple(int(round(v)) for v in uv[0])
    for i in range(3):
        e = tuple(int(round(v)) for v in uv[i + 1])
        cv2.line(img, o, e, _AXIS_COLORS[i], thickness, cv2.LINE_AA)
        if style == "truth":
            cv2.circle(img, e, 3, (255, 255, 255), -1, cv2.LINE_AA)
    return img


# ------------------------------------------------------------------------------------------
# metrics
# ------------------------------------------------------------------------------------------


def _split(events: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for e in events:
        out.setdefault(e.get("kind", "?"), []).append(e)
    return out


def _phase_end(events: list[dict], name: str) -> dict | None:
    for e in events:
        if e.get("kind") == "phase" and e.get("phase") == name and e.get("event") == "end":
            return e
    return None


def _phase_start(events: list[dict], name: str) -> dict | None:
    for e in events:
        if e.get("kind") == "phase" and e.get("phase") == name and e.get("event") == "start":
            return e
    return None


def _truth_at(truth_t: np.ndarray, truth_T: np.ndarray, t: float) -> np.ndarray:
    i = int(np.clip(np.searchsorted(truth_t, t), 0, len(truth_t) - 1))
    if i > 0 and abs(truth_t[i - 1] - t) < abs(truth_t[i] - t):
        i -= 1
    return truth_T[i]


def _safe(fn, *a, **kw):
    try:
        return fn(*a, **kw)
    except Exception as exc:  # a section of a partial run must not kill the report
        return {"unavailable": f"{type(exc).__name__}: {exc}"}


def _motion_section(ctl: list[dict], phases: tuple[str, ...], q_key: str, qd_key: str | None) -> dict:
    from labarm import metrics

    ev = [e for e in ctl if e.get("phase") in phases and e.get(q_key) is not None]
    if len(ev) < 8:
        return {"unavailable": f"{len(ev)} control samples in phase(s) {phases}"}
    t = events_array(ev, "t")
    q = events_array(ev, q_key)
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    t, q = t[keep], q[keep]
    qd = events_array(ev, qd_key)[keep] if qd_key else None
    rep = metrics.motion_report(t, q, qd=qd)
    rep["phases"] = list(phases)
    rep["signal"] = q_key
    return rep


def _approach_section(events: list[dict]) -> dict:
    e = _phase_end(events, "approach")
    if e is None:
        return {"unavailable": "the approach did not finish"}
    return {k: e[k] for k in ("goal_position_error_m", "goal_rotation_error_rad", "goal_error_xyz_m", "ik_position_error_m", "ik_rotation_error_rad", "standoff_vs_true_book_m", "standoff_vs_true_book_rad", "duration_s") if k in e}


def _tracking_section(events: list[dict], kinds: dict[str, list[dict]], meta: dict) -> dict:
    from labarm import metrics

    start = _phase_start(events, "track")
    end = _phase_end(events, "track")
    truth = [e for e in kinds.get("truth", []) if e.get("phase") == "track"]
    if start is None or len(truth) < 5:
        return {"unavailable": "no tracking phase in the log"}
    t = events_array(truth, "t")
    T_obj = events_array(truth, "T_base_obj")
    T_tcp = events_array(truth, "T_base_tcp")
    T_off = np.asarray(meta["T_obj_tcp_track"], float)
    T_des = T_obj @ T_off
    t0, t1 = float(start["t_motion_start"]), float(start["t_motion_end"])
    moving = (t >= t0) & (t <= t1)
    if t1 <= t0:  # no motion: the whole phase after 1 s
        moving = t >= t[0] + 1.0
    if not moving.any():
        return {"unavailable": "the tracking phase ended before the target moved"}
    err = np.linalg.norm(T_tcp[:, :3, 3] - T_des[:, :3, 3], axis=1)
    rep = metrics.pose_error_report(T_tcp[moving], T_des[moving])
    rep["position_rmse_moving_m"] = float(np.sqrt(np.mean(err[moving] ** 2)))
    rep["position_max_moving_m"] = float(err[moving].max())
    rep["position_rmse_all_m"] = float(np.sqrt(np.mean(err ** 2)))
    rep["window_s"] = [t0, t1]
    rep["target_travel_m"] = float(np.ptp(T_obj[:, :3, 3], axis=0).max())
    if end is not None:
        rep["transitions"] = end.get("transitions", [])
        rep["frames"] = end.get("frames")
        rep["dropped"] = end.get("dropped")
        rep["errors"] = end.get("errors", [])
    return rep


def _vision_section(events: list[dict], kinds: dict[str, list[dict]], meta: dict) -> dict:
    from labarm import metrics

    cfg = meta.get("config", {})
    start = _phase_start(events, "track")
    frames = [f for f in kinds.get("frame", []) if f.get("phase") == "track" and not f.get("dropped")]
    truth = [e for e in kinds.get("truth", []) if e.get("phase") == "track"]
    if not frames or not truth:
        return {"unavailable": "no wrist-camera frames in the log"}
    tt = events_array(truth, "t")
    TT = events_array(truth, "T_base_obj")
    pe, ae, det = [], [], []
    occl = cfg.get("occlusion_s")
    t_track0 = float(start["t"]) if start else 0.0
    present = []
    for f in frames:
        tc = float(f["t_capture"])
        present.append(not (occl is not None and t_track0 + occl[0] <= tc < t_track0 + occl[1]))
        if f.get("found") and f.get("T_base_obj_meas") is not None:
            T_true = _truth_at(tt, TT, tc)
            T_m = np.asarray(f["T_base_obj_meas"], float)
            pe.append(float(np.linalg.norm(T_m[:3, 3] - T_true[:3, 3])))
            ae.append(float(lie.rotation_distance(T_m[:3, :3], T_true[:3, :3])))
            det.append(True)
        else:
            pe.append(math.nan)
            ae.append(math.nan)
            det.append(False)
    pe, ae, det, present = np.array(pe), np.array(ae), np.array(det), np.array(present)
    tol = 0.01
    correct = det & (np.nan_to_num(pe, nan=np.inf) <= tol)
    counts = metrics.detection_counts(present, det, correct)
    prec, rec = metrics.precision_recall(counts["tp"], counts["fp"], counts["fn"])
    lat = [float(f["vision_wall_s"]) for f in frames if f.get("vision_wall_s")]
    out = {
        "frames": int(len(frames)),
        "tracking_accuracy": metrics.tracking_accuracy(pe, det, position_tol_m=tol, considered=present if present.any() else None),
        "tracking_accuracy_definition": "share of wrist frames (target in view) whose estimate is within 1 cm of the ground truth",
        "pose_error_mean_m": float(np.nanmean(pe)) if det.any() else math.nan,
        "pose_error_max_m": float(np.nanmax(pe)) if det.any() else math.nan,
        "rotation_error_mean_rad": float(np.nanmean(ae)) if det.any() else math.nan,
        "counts": counts,
        "precision": prec,
        "recall": rec,
        "latency": metrics.latency_report(lat) if lat else {"unavailable": "no timings"},
    }
    det_ev = [f for f in kinds.get("frame", []) if f.get("phase") == "detect" and f.get("found")]
    d_end = _phase_end(events, "detect")
    if d_end is not None and "position_error_m" in d_end:
        out["scene_camera_detection"] = {"position_error_m": d_end["position_error_m"], "rotation_error_rad": d_end["rotation_error_rad"], "attempts": d_end.get("attempts", len(det_ev))}
    return out


def _grasp_section(events: list[dict]) -> dict:
    e = _phase_end(events, "grasp")
    if e is None:
        return {"unavailable": "the grasp phase did not run to its end"}
    return {k: e[k] for k in ("status", "reason", "lift_m", "held_s", "drift_m", "gripper_closed_m") if k in e}


def _limits_section(ctl: list[dict], meta: dict) -> dict:
    ev = [e for e in ctl if e.get("q_cmd") is not None]
    if not ev:
        return {"unavailable": "no control samples"}
    q = events_array(ev, "q_cmd")
    qd = events_array(ev, "qd_cmd")
    lo, hi, vmax = (np.asarray(meta[k], float) for k in ("q_lower", "q_upper", "qd_max"))
    return {
        "min_margin_to_position_limit_rad": float(np.min(np.minimum(q - lo, hi - q))),
        "max_velocity_fraction": float(np.max(np.abs(qd) / vmax)),
        "position_limits_respected": bool(np.all((q >= lo) & (q <= hi))),
        "velocity_limits_respected": bool(np.all(np.abs(qd) <= vmax * (1 + 1e-9))),
    }


def _command_limits_section(events: list[dict]) -> dict:
    """The runner's check of every command it sent (its ``command_limits`` phase record)."""
    e = _phase_end(events, "command_limits")
    if e is None:
        return {"unavailable": "no command_limits record (the run was killed before its end)"}
    return {k: v for k, v in e.items() if k not in ("kind", "phase", "event")}


def compute_metrics(events: list[dict]) -> dict:
    """All figures of a run (JSON-ready), the goals with pass/fail, and the paper's values."""
    from labarm import metrics

    kinds = _split(events)
    meta = (kinds.get("meta") or [{}])[0]
    ctl = kinds.get("control", [])
    res = (kinds.get("result") or [None])[-1]
    sig = (kinds.get("signal") or [None])[-1]
    m: dict[str, Any] = {
        "run": {"status": res["status"] if res else "incomplete (no result record: the run was killed)", "reason": res.get("reason") if res else "", "phase_reached": res.get("phase") if res else (events[-1].get("phase") if events else None),
                "wall_s": res.get("wall_s") if res else None, "sim_s": res.get("sim_s") if res else (events[-1].get("t") if events else None), "events": len(events), "scenario": meta.get("scenario")},
        "approach": _approach_section(events),
        "motion_approach": _safe(_motion_section, ctl, ("approach", "settle"), "q_cmd", "qd_cmd"),
        "motion_tracking": _safe(_motion_section, ctl, ("track",), "q_cmd", "qd_cmd"),
        "motion_all_measured": _safe(_motion_section, ctl, ("approach", "settle", "track", "grasp", "lift", "hold"), "q", None),
        "tracking": _safe(_tracking_section, events, kinds, meta) if meta else {"unavailable": "no meta record"},
        "vision": _safe(_vision_section, events, kinds, meta) if meta else {"unavailable": "no meta record"},
        "grasp": _grasp_section(events),
        "limits": _safe(_limits_section, ctl, meta) if meta else {"unavailable": "no meta record"},
        "command_limits": _command_limits_section(events),
        "paper": metrics.PAPER_VALUES,
    }
    run = m["run"]
    run["signal"] = sig.get("signal") if sig else None
    run["interrupted"] = run["status"] == "interrupted" or run["signal"] is not None
    run["completed"] = run["status"] == "completed" and not run["interrupted"]
    # phases that ran to their end (a tracking phase cut short logs an end record "interrupted")
    run["phases_ended"] = [e["phase"] for e in events if e.get("kind") == "phase" and e.get("event") == "end" and e.get("status") != "interrupted"]
    m["goals"] = _goals(m)
    return to_jsonable(m)


def _goals(m: dict) -> dict:
    from labarm import metrics

    vals: dict[str, Any] = {}
    a = m["approach"]
    if "goal_position_error_m" in a:
        vals["approach_position_mm"] = a["goal_position_error_m"] * 1e3
        vals["approach_rotation_deg"] = math.degrees(a["goal_rotation_error_rad"])
    tr = m["tracking"]
    if "position_rmse_moving_m" in tr:
        vals["tracking_rmse_mm"] = tr["position_rmse_moving_m"] * 1e3
    v = m["vision"]
    if "tracking_accuracy" in v:
        vals["tracking_accuracy_pct"] = v["tracking_accuracy"] * 100
    g = m["grasp"]
    if "lift_m" in g:
        vals["lift_cm"] = g["lift_m"] * 100
        vals["held_s"] = g["held_s"]
    mo = m["motion_approach"]
    if "paper_deg" in mo:
        pv = metrics.PAPER_VALUES["joint_motion"]
        vals["jerk_below_paper"] = float(all(x < p for x, p in zip(mo["paper_deg"]["jerk"], pv["jerk"])))
        vals["snap_below_paper"] = float(all(x < p for x, p in zip(mo["paper_deg"]["snap"], pv["snap"])))
    if m["run"].get("wall_s") is not None:
        vals["wall_min"] = m["run"]["wall_s"] / 60
    detail: dict[str, str] = {}
    cl = m.get("command_limits", {})
    if cl.get("ok") is not None:
        vals["command_limits_ok"] = float(bool(cl["ok"]))
        parts = [f"{n} {_f(cl.get(f'max_{k}_fraction'), 2)}" for n, k in (("q", "position"), ("v", "velocity"), ("a", "acceleration"), ("j", "jerk"))]
        detail["command_limits_ok"] = "max " + ", ".join(parts) + " of the limits" + ("" if cl.get("monotonic", True) else ", timestamps not monotonic")
    run = m["run"]
    completed = run.get("completed", run.get("status") == "completed")
    ended = set(run.get("phases_ended", ()))
    out = {}
    for key, label, thr, op, unit, paper in GOALS:
        val = vals.get(key)
        need = _GOAL_PHASE.get(key, "run")
        if not completed and (need == "run" or need not in ended):
            # a run that stopped early (interrupted, failed, killed) did not reach this goal:
            # a partial figure (the wall clock of half a run, the RMSE of half a motion) is no pass
            ok, verdict = False, "NOT REACHED"
        elif val is None:
            ok, verdict = None, "n/a"
        else:
            ok = bool(val <= thr if op == "<=" else val >= thr)
            verdict = "PASS" if ok else "FAIL"
        out[key] = {"label": label, "value": val, "threshold": thr, "op": op, "unit": unit, "paper": paper, "pass": ok, "verdict": verdict}
        if key in detail:
            out[key]["detail"] = detail[key]
    return out


def failed_goals(m: dict) -> list[str]:
    """Keys of the goals that failed or were not reached (``pass`` is False); n/a goals
    (e.g. the grasp with ``--no-grasp``) are not failures."""
    return [k for k, g in m["goals"].items() if g.get("pass") is False]


def run_line(m: dict) -> str:
    """One line about how the run ended, e.g. "interrupted by SIGTERM during track: goals
    after it not reached" or "completed (all phases completed)"."""
    r = m["run"]
    reason = r.get("reason") or ""
    if r.get("interrupted"):
        by = f" by {r['signal']}" if r.get("signal") else ""
        return f"INTERRUPTED{by} ({reason}): goals of the phases it did not finish are NOT REACHED"
    return f"{r['status']} ({reason})"


def goal_rows(m: dict) -> list[tuple[str, str, str, str, str]]:
    """(goal, ours, target, paper, verdict) rows for the summary table."""
    rows = []
    for _key, g in m["goals"].items():
        v = g["value"]
        if v is None:
            ours = "n/a"
        elif g["unit"] == "bool":
            ours = "yes" if v else "no"
        elif not _finite(v):
            ours = "—"
        else:
            ours = f"{v:.4g} {g['unit']}"
        if g.get("detail"):
            ours += f" ({g['detail']})"
        tgt = ("yes" if g["unit"] == "bool" else f"{g['op']} {g['threshold']:g} {g['unit']}")
        verdict = g.get("verdict") or ("n/a" if g["pass"] is None else ("PASS" if g["pass"] else "FAIL"))
        rows.append((g["label"], ours, tgt, g["paper"], verdict))
    return rows


# ------------------------------------------------------------------------------------------
# tables, plots, video, HTML
# ------------------------------------------------------------------------------------------


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _finite(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(float(x))


def _f(x, nd=3):
    """A number for a table: "—" when it is missing, NaN or infinite (a refused grasp has no slip)."""
    if not _finite(x):
        return "—"
    return f"{x:.{nd}f}"


def _scaled(x, k: float, nd: int) -> str:
    return _f(x * k if _finite(x) else None, nd)


def tables_markdown(m: dict) -> str:
    P = m["paper"]
    parts = ["# labarm demo — results beside the paper's", ""]
    parts += ["## Goals", "", f"run: {run_line(m)}", "", _md_table(["goal", "ours", "target", "paper", ""], [list(r) for r in goal_rows(m)]), ""]
    # Table 5: pose errors
    pe = P["pose_errors"]
    parts += ["## Cartesian pose errors (paper Table 5: DLS motions; ours: the tool vs the target offset while tracking)", ""]
    tr = m["tracking"]
    rows = []
    for i, ax in enumerate(pe["axes"]):
        u = pe["units"][i]
        ours_max = tr["table5_mm_deg"]["max_error"][i] if "table5_mm_deg" in tr else None
        ours_rmse = tr["table5_mm_deg"]["rmse"][i] if "table5_mm_deg" in tr else None
        rows.append([f"{ax} ({u})", _f(pe["max_error"][i], 2), _f(ours_max), _f(pe["rmse"][i], 2), _f(ours_rmse)])
    parts += [_md_table(["axis", "paper max", "ours max", "paper RMSE", "ours RMSE"], rows), ""]
    a = m["approach"]
    if "goal_position_error_m" in a:
        parts += [f"At the approach goal (RRT* + timed trajectory, measured by the simulator after 0.5 s settling): "
                  f"{a['goal_position_error_m'] * 1e3:.4f} mm, {math.degrees(a['goal_rotation_error_rad']):.5f}° "
                  f"(IK solution alone: {a['ik_position_error_m'] * 1e3:.2e} mm). Stand-off vs the true book (includes the scene camera's vision error): "
                  f"{a['standoff_vs_true_book_m'] * 1e3:.2f} mm, {math.degrees(a['standoff_vs_true_book_rad']):.3f}°.", ""]
    # joint motion
    jm = P["joint_motion"]
    for sec, title in (("motion_approach", "approach (RRT* path, timed)"), ("motion_tracking", "tracking (PBVS)")):
        mo = m[sec]
        parts += [f"## VC / AP / jerk / snap per joint — {title}", ""]
        if "paper_deg" not in mo:
            parts += [f"not available: {mo.get('unavailable', '?')}", ""]
            continue
        rows = []
        for key, unit in (("vc", "deg/s"), ("ap", "deg/s²"), ("jerk", "deg/s³"), ("snap", "deg/s⁴")):
            rows.append([f"{key.upper()} paper ({unit})"] + [_f(v, 2) for v in jm[key]])
            rows.append([f"{key.upper()} ours"] + [_f(v, 3) for v in mo["paper_deg"][key]])
        parts += [_md_table(["metric"] + [f"θ{i + 1}" for i in range(len(jm["vc"]))], rows), ""]
        parts += [f"Paper definition: max |x[k+1] − x[k]| of successive samples of q̇, q̈, q⃛, q⁗; ours sampled every {mo['dt_s']['mean'] * 1e3:.1f} ms "
                  "(the paper does not state its period; these values scale with it). Period-independent maxima: "
                  + ", ".join(f"max|{n}| = {max(mo['max'][n]):.3g}" for n in ("velocity", "acceleration", "jerk", "snap")) + " (rad-based SI).", ""]
        sm = P["smoothness"]
        parts += [_md_table(["S_func (eq. 22)"] + [f"θ{i + 1}" for i in range(len(sm["values"]))], [["paper"] + [_f(v, 2) for v in sm["values"]], ["ours"] + [_f(v, 3) for v in mo["smoothness"]]]), ""]
    # vision
    v = m["vision"]
    pv = P["vision"]
    parts += ["## Vision and tracking (paper's performance table)", ""]
    if "tracking_accuracy" in v:
        lat = v.get("latency", {})
        rows = [
            ["tracking accuracy", f"{pv['tracking_accuracy'] * 100:.1f} %", f"{_scaled(v['tracking_accuracy'], 100, 1)} %"],
            ["pose estimation error", f"±{pv['pose_estimation_error_m'] * 1e3:.1f} mm", f"mean {_scaled(v.get('pose_error_mean_m'), 1e3, 2)} mm, max {_scaled(v.get('pose_error_max_m'), 1e3, 2)} mm"],
            ["detection precision", f"{pv['detection_precision'] * 100:.1f} %", f"{_scaled(v.get('precision'), 100, 1)} %"],
            ["detection recall", f"{pv['detection_recall'] * 100:.1f} %", f"{_scaled(v.get('recall'), 100, 1)} %"],
            ["latency per frame", f"{pv['detection_latency_s'] * 1e3:.0f} ms", f"{_scaled(lat.get('mean_s'), 1e3, 1)} ms (median {_scaled(lat.get('median_s'), 1e3, 1)})"],
            ["frame rate", f"{pv['frame_rate_hz']:.1f} FPS", f"{_f(lat.get('fps', math.nan), 1)} FPS (wall clock; the loop runs at 15 simulated FPS)"],
        ]
        parts += [_md_table(["metric", "paper", "ours"], rows), "", v["tracking_accuracy_definition"] + ".", ""]
    else:
        parts += [f"not available: {v.get('unavailable', '?')}", ""]
    g = m["grasp"]
    parts += ["## Grasp", "", (f"lifted {_scaled(g.get('lift_m'), 100, 1)} cm, held {_f(g.get('held_s'), 1)} s, slip {_scaled(g.get('drift_m'), 1e3, 1)} mm, fingers at {_scaled(g.get('gripper_closed_m'), 1e3, 1)} mm"
                                + (f" ({g['status']}: {g['reason']})" if g.get("status") not in (None, "completed") and g.get("reason") else "")
                                if "lift_m" in g else f"not available: {g.get('unavailable', '?')}"), ""]
    cl = m.get("command_limits", {})
    parts += ["## Command limits (every command sent, finite differences of the commanded positions)", ""]
    if "max_jerk_fraction" in cl:
        rows = [[name, _f(cl.get(f"max_{key}_fraction"), 3)] + [_f(x, 3) for x in cl.get(f"max_{key}_fraction_per_joint", [])] for name, key in (("velocity", "velocity"), ("acceleration", "acceleration"), ("jerk", "jerk"))]
        n = len(cl.get("max_jerk_fraction_per_joint", []))
        parts += [_md_table(["max fraction of the limit", "all"] + [f"θ{i + 1}" for i in range(n)], rows), "",
                  f"{cl.get('samples')} commands, timestamps {'monotonic' if cl.get('monotonic') else 'NOT monotonic'}; closest to a position limit "
                  f"{_scaled(cl.get('min_margin_to_position_limit_rad'), 180 / math.pi, 1)}° (max {_f(cl.get('max_position_fraction'), 3)} of the half range); "
                  f"max jerk {_f(cl.get('max_jerk_rad_s3'), 2)} rad/s³ on θ{cl.get('max_jerk_joint')} at t = {_f(cl.get('max_jerk_at_s'), 2)} s; ok: {cl.get('ok')}.", ""]
    else:
        parts += [f"not available: {cl.get('unavailable') or cl.get('reason') or '?'}", ""]
    return "\n".join(parts)


def _plots(events: list[dict], m: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from labarm import metrics

    made = []
    kinds = _split(events)
    ctl = [e for e in kinds.get("control", []) if e.get("q_cmd") is not None]
    if len(ctl) >= 8:
        t = events_array(ctl, "t")
        keep = np.concatenate([[True], np.diff(t) > 1e-9])
        t = t[keep]
        q = events_array(ctl, "q_cmd")[keep]
        qd = events_array(ctl, "qd_cmd")[keep]
        d = metrics.derivatives(t, q, 3, qd=qd)
        fig, axs = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
        for ax, y, lab in zip(axs, d, ("q [rad]", "q̇ [rad/s]", "q̈ [rad/s²]", "q⃛ [rad/s³]")):
            ax.plot(t, y, lw=0.8)
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        for e in kinds.get("phase", []):
            if e.get("event") == "start" and e.get("phase") in ("approach", "track", "grasp"):
                for ax in axs:
                    ax.axvline(e["t"], color="k", lw=0.5, ls=":")
                axs[0].text(e["t"], axs[0].get_ylim()[1], e["phase"], fontsize=8, va="top")
        axs[0].legend([f"θ{i + 1}" for i in range(q.shape[1])], ncol=7, fontsize=7, loc="lower left")
        axs[-1].set_xlabel("simulated time [s]")
        fig.suptitle("commanded joint trajectory (approach, tracking, grasp)")
        fig.tight_layout()
        fig.savefig(out / "joints.png", dpi=90)
        plt.close(fig)
        made.append("joints.png")
    meta = (kinds.get("meta") or [None])[0]
    truth = [e for e in kinds.get("truth", []) if e.get("phase") == "track"]
    if meta and len(truth) > 5:
        t = events_array(truth, "t")
        T_obj = events_array(truth, "T_base_obj")
        T_tcp = events_array(truth, "T_base_tcp")
        T_des = T_obj @ np.asarray(meta["T_obj_tcp_track"], float)
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        axs[0].plot(T_des[:, 1, 3], T_des[:, 2, 3], "k--", lw=1.5, label="target offset (truth)")
        axs[0].plot(T_tcp[:, 1, 3], T_tcp[:, 2, 3], "C0", lw=1, label="tool (truth)")
        est = [e for e in kinds.get("control", []) if e.get("phase") == "track" and e.get("T_base_obj_est") is not None]
        if est:
            Te = events_array(est, "T_base_obj_est") @ np.asarray(meta["T_obj_tcp_track"], float)
            axs[0].plot(Te[:, 1, 3], Te[:, 2, 3], "C1", lw=0.6, alpha=0.7, label="target offset (estimate)")
        axs[0].set_xlabel("y base [m]")
        axs[0].set_ylabel("z base [m]")
        axs[0].axis("equal")
        axs[0].legend(fontsize=8)
        axs[0].set_title("end-effector path vs target (tracking)")
        for i, lab in enumerate("xyz"):
            axs[1].plot(t, T_tcp[:, i, 3] - T_des[:, i, 3], lw=0.8, label=f"{lab}")
        axs[1].set_xlabel("simulated time [s]")
        axs[1].set_ylabel("tool − target offset [m]")
        axs[1].grid(alpha=0.3)
        axs[1].legend(fontsize=8)
        axs[1].set_title("tracking error (ground truth)")
        fig.tight_layout()
        fig.savefig(out / "path.png", dpi=90)
        plt.close(fig)
        made.append("path.png")
        err = np.array([lie.pose_error(a, b) for a, b in zip(T_tcp, T_des)])
        fig, ax = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
        ax[0].plot(t, np.linalg.norm(err[:, :3], axis=1) * 1e3)
        ax[0].set_ylabel("position error [mm]")
        ax[1].plot(t, np.degrees(np.linalg.norm(err[:, 3:], axis=1)))
        ax[1].set_ylabel("rotation error [deg]")
        ax[1].set_xlabel("simulated time [s]")
        frames = [f for f in kinds.get("frame", []) if f.get("phase") == "track"]
        lost = [f["t_capture"] for f in frames if not f.get("accepted")]
        for tl in lost:
            ax[0].axvline(tl, color="r", alpha=0.15, lw=1)
        for a_ in ax:
            a_.grid(alpha=0.3)
        ax[0].set_title("pose error of the tool vs the target offset (red: frames without an accepted pose)")
        fig.tight_layout()
        fig.savefig(out / "pose_error.png", dpi=90)
        plt.close(fig)
        made.append("pose_error.png")
    return made


def _video(out: Path, fps: float = 15.0) -> str | None:
    frames = sorted((out / "frames").glob("*.jpg")) if (out / "frames").is_dir() else []
    if not frames:
        return None
    import imageio.v2 as imageio

    try:
        w = imageio.get_writer(out / "demo.mp4", fps=fps, codec="libx264", quality=7, macro_block_size=8, ffmpeg_log_level="error")
        with w:
            for p in frames:
                w.append_data(imageio.imread(p))
        return "demo.mp4"
    except Exception:
        imgs = [imageio.imread(p) for p in frames[::3]]
        imageio.mimsave(out / "demo.gif", imgs, duration=3 / fps)
        return "demo.gif"


_VERDICT_CLASS = {"PASS": "pass", "FAIL": "fail", "NOT REACHED": "fail"}


def _write_text(path: Path, text: str) -> None:
    """Write all of ``text`` or nothing: a run killed while writing keeps the old file (or none)."""
    from labarm.tasks.report import write_atomic  # one implementation for the demo's and the tasks' reports

    write_atomic(path, text)


def _html(m: dict, tables_md: str, images: list[str], video: str | None, out: Path) -> None:
    def img(name):
        data = base64.b64encode((out / name).read_bytes()).decode()
        return f'<figure><img src="data:image/png;base64,{data}" style="max-width:100%"><figcaption>{html.escape(name)}</figcaption></figure>'

    rows = "".join(
        f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td><td>{html.escape(c)}</td><td>{html.escape(d)}</td><td class='{_VERDICT_CLASS.get(e, '')}'>{e}</td></tr>" for a, b, c, d, e in goal_rows(m)
    )
    vid = ""
    if video:
        vid = '<h2>Camera views</h2><p>Left: wrist camera, right: scene camera. Thick axes: estimated pose; thin axes with white tips: ground truth.</p>' + (
            f'<video src="{video}" controls style="max-width:100%"></video>' if video.endswith(".mp4") else f'<img src="{video}" style="max-width:100%">'
        )
    r = m["run"]
    banner = f'<p class="fail">{html.escape(run_line(m))}</p>' if r.get("interrupted") else ""
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>labarm demo report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:3px 8px}}
.pass{{color:#080;font-weight:bold}} .fail{{color:#b00;font-weight:bold}} pre{{background:#f6f6f6;padding:1em;overflow-x:auto}}</style></head><body>
<h1>labarm demo</h1>{banner}<p>status: <b>{html.escape(str(r['status']))}</b> — {html.escape(str(r.get('reason') or ''))}; scenario {html.escape(str(r.get('scenario')))};
simulated {_f(r.get('sim_s'), 1)} s in {_f((r.get('wall_s') or math.nan) / 60, 2)} min wall clock.</p>
<h2>Goals</h2><table><tr><th>goal</th><th>ours</th><th>target</th><th>paper</th><th></th></tr>{rows}</table>
{vid}
<h2>Plots</h2>{''.join(img(i) for i in images)}
<h2>Tables (Markdown, also in tables.md)</h2><pre>{html.escape(tables_md)}</pre>
<p>All figures: <a href="metrics.json">metrics.json</a>; the raw record: <a href="log.jsonl">log.jsonl</a>.</p>
</body></html>"""
    _write_text(out / "report.html", doc)


def write_report(out_dir: str | Path, video: bool = True) -> dict:
    """Compute the metrics of the run in ``out_dir`` and write every report file; returns the metrics."""
    out = Path(out_dir)
    events = read_log(out / "log.jsonl")
    m = compute_metrics(events)
    _write_text(out / "metrics.json", json.dumps(m, indent=1, allow_nan=False))
    md = tables_markdown(m)
    _write_text(out / "tables.md", md)
    images = _plots(events, m, out)
    vid = _video(out) if video else None
    _html(m, md, images, vid, out)
    return m
