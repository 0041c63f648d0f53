"""Hand-eye calibration from robot poses and ChArUco detections.

Two set-ups (camera frames OpenCV optical, ``T_a_b`` maps b-coordinates to a):

* **eye-in-hand** (wrist camera): unknown ``X = T_flange_cam`` and the fixed board ``Z = T_base_board``;
  view i sees ``T_cam_board_i = (F_i X)⁻¹ Z`` with ``F_i = T_base_flange_i``;
* **eye-to-hand** (scene camera, board on the flange): unknown ``X = T_base_cam`` and
  ``Z = T_flange_board``; ``T_cam_board_i = X⁻¹ F_i Z``.

Pipeline (:func:`calibrate_hand_eye`):

1. per view, the board pose by PnP (IPPE + Levenberg–Marquardt);
2. the pose-diversity verdict (:func:`pose_diversity`): enough views, rotations between views
   large enough and about more than one axis — otherwise REFUSED with the reason;
3. OpenCV's five ``cv2.calibrateHandEye`` methods (Tsai, Park, Horaud, Andreff, Daniilidis) and
   both ``cv2.calibrateRobotWorldHandEye`` methods (Shah, Li) side by side, and their spread;
4. the joint refinement: ``scipy.optimize.least_squares`` over X and Z (12 parameters) on every
   corner's reprojection error, soft-L1 robust loss, started from the best OpenCV result;
5. views whose reprojection error is far above the rest (a wrong robot pose) are dropped one at a
   time with the reason (how far the robot pose disagrees with what the camera saw) and 3–4 rerun.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from labarm import lie
from labarm._validate import check_rigid
from labarm.calibration.board import BoardDetection
from labarm.errors import InputError
from labarm.outcome import Outcome, Status

__all__ = [
    "HandEyeView",
    "HandEyeOptions",
    "PoseDiversity",
    "HandEyeResult",
    "pose_diversity",
    "calibrate_hand_eye",
    "board_pose",
    "opencv_hand_eye",
    "pose_difference",
    "HAND_EYE_METHODS",
]

HAND_EYE_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
ROBOT_WORLD_METHODS = ("shah", "li")
MODES = ("eye_in_hand", "eye_to_hand")


@dataclass(frozen=True, eq=False)
class HandEyeView:
    """One view: the robot's flange pose ``T_base_flange`` (4, 4) (from the encoders) and the
    board ``detection`` in that view's image."""

    T_base_flange: np.ndarray
    detection: BoardDetection
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_base_flange", check_rigid("T_base_flange", self.T_base_flange, atol=1e-5).copy())
        if not isinstance(self.detection, BoardDetection):
            raise InputError(f"detection: expected a BoardDetection, got {type(self.detection).__name__}")


@dataclass(frozen=True)
class HandEyeOptions:
    """Thresholds (named, with units).

    min_views: fewer usable views are refused. min_angle_deg: the largest rotation between two
    views must reach this. min_axis_spread: second/first eigenvalue of the rotation axes'
    scatter; below it the rotations are about one axis only. outlier_px / outlier_factor: a view
    whose reprojection RMS exceeds both (px, × the median view) is dropped. max_outlier_fraction:
    more dropped views than this fraction fail the calibration. loss / f_scale_px: the robust loss.
    """

    min_views: int = 6
    min_angle_deg: float = 10.0
    min_axis_spread: float = 0.05
    marginal_axis_spread: float = 0.15
    outlier_px: float = 1.5
    outlier_factor: float = 5.0
    max_outlier_fraction: float = 0.3
    loss: str = "soft_l1"
    f_scale_px: float = 0.5
    robot_sigma_m: float = 0.0002  # the robot's pose accuracy (1-σ per axis) for the final refinement
    robot_sigma_rad: float = math.radians(0.02)
    errors_in_variables: bool = True
    min_corners: int = 6


@dataclass(frozen=True)
class PoseDiversity:
    """``n_views``; ``max_angle_deg`` the largest rotation between two views; ``axis_spread``
    (λ2/λ1 of the scatter of the inter-view rotation axes: 0 = one axis only, 1 = two axes
    equally) and ``axis_spread3`` (λ3/λ1); ``verdict`` "good", "marginal" or "degenerate"."""

    n_views: int = 0
    max_angle_deg: float = 0.0
    median_angle_deg: float = 0.0
    axis_spread: float = 0.0
    axis_spread3: float = 0.0
    main_axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    verdict: str = "degenerate"
    reason: str = ""


@dataclass(frozen=True, eq=False)
class HandEyeResult(Outcome):
    """``T`` = T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand), refined; ``T_target`` =
    T_base_board or T_flange_board; ``methods``: OpenCV's results by name (same views);
    ``method_spread_mm`` / ``method_spread_deg``: the largest difference between two of them;
    ``rms_px`` and ``view_rms_px`` after refinement; ``std_mm`` / ``std_deg``: 1-σ of the mount
    from the refinement's Jacobian; ``dropped``: (view, reason); ``diversity``."""

    mode: str = "eye_in_hand"
    T: np.ndarray | None = None
    T_target: np.ndarray | None = None
    methods: dict = field(default_factory=dict)
    method_spread_mm: float = math.nan
    method_spread_deg: float = math.nan
    rms_px: float = math.nan
    view_rms_px: tuple[float, ...] = ()
    views: tuple[str, ...] = ()
    std_mm: float = math.nan
    std_deg: float = math.nan
    dropped: tuple[tuple[str, str], ...] = ()
    diversity: PoseDiversity = field(default_factory=PoseDiversity)
    best_method: str = ""

    @property
    def mount_kind(self) -> str:
        """The :class:`labarm.control.CameraMount` kind of ``T``: "flange" or "fixed"."""
        return "flange" if self.mode == "eye_in_hand" else "fixed"


def pose_difference(T_a, T_b) -> tuple[float, float]:
    """(position difference [mm], rotation difference [deg]) of two poses."""
    T_a, T_b = np.asarray(T_a, float), np.asarray(T_b, float)
    return float(1000 * np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), float(np.degrees(lie.rotation_distance(T_a[:3, :3], T_b[:3, :3])))


# -- per-view board pose -------------------------------------------------------------------
def board_pose(detection: BoardDetection, intrinsics) -> tuple[np.ndarray, float]:
    """(T_cam_board (4, 4), reprojection RMS [px]) by IPPE + LM refinement."""
    import cv2

    K, d = intrinsics.K, np.asarray(intrinsics.dist, float)
    obj = detection.points_board.astype(np.float64)
    img = detection.corners_px.astype(np.float64)
    ok, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, d, flags=cv2.SOLVEPNP_IPPE)
    best = int(np.argmin(np.asarray(errs).ravel())) if ok else 0
    r, t = rvecs[best], tvecs[best]
    r, t = cv2.solvePnPRefineLM(obj, img, K, d, r, t)
    uv, _ = cv2.projectPoints(obj, r, t, K, d)
    rms = float(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - img) ** 2, 1))))
    return lie.make_transform(lie.so3_exp(r.ravel()), t.ravel()), rms


# -- diversity -------------------------------------------------------------------------------
def pose_diversity(T_base_flange: Sequence[np.ndarray], opts: HandEyeOptions | None = None) -> PoseDiversity:
    """The pose-diversity verdict of a set of flange poses (see :class:`PoseDiversity`)."""
    opts = opts or HandEyeOptions()
    F = np.asarray(T_base_flange, float).reshape(-1, 4, 4)
    n = len(F)
    if n < 2:
        return PoseDiversity(n, reason=f"{n} views, need at least {opts.min_views}")
    i, j = np.triu_indices(n, 1)
    R_rel = np.swapaxes(F[i, :3, :3], -1, -2) @ F[j, :3, :3]  # in the flange frame of view i
    rv = lie.so3_log(R_rel)
    ang = np.linalg.norm(rv, axis=-1)
    use = ang > math.radians(2.0)
    max_deg, med_deg = float(np.degrees(ang.max())), float(np.degrees(np.median(ang)))
    spread = spread3 = 0.0
    main = np.zeros(3)
    if use.any():
        a = rv[use] / ang[use, None]
        S = np.einsum("ki,kj->ij", a, a) / len(a)
        lam, vec = np.linalg.eigh(S)
        spread, spread3 = float(lam[1] / lam[2]), float(lam[0] / lam[2])
        main = vec[:, 2] * np.sign(vec[np.argmax(np.abs(vec[:, 2])), 2])
    why = []
    if n < opts.min_views:
        why.append(f"too few views: {n}, need at least {opts.min_views}")
    if max_deg < opts.min_angle_deg:
        why.append(f"views too similar: the largest rotation between two views is {max_deg:.1f}°, need {opts.min_angle_deg:g}°")
    elif spread < opts.min_axis_spread:
        ax = ", ".join(f"{v:.2f}" for v in main)
        why.append(f"rotations about one axis only (≈ [{ax}] in the flange frame; axis spread {spread:.3f} < {opts.min_axis_spread:g}): "
                   "the translation along that axis is not observable; rotate about a second axis")
    if why:
        verdict = "degenerate"
    elif spread < opts.marginal_axis_spread or max_deg < 2 * opts.min_angle_deg:
        verdict = "marginal"
    else:
        verdict = "good"
    return PoseDiversity(n, max_deg, med_deg, spread, spread3, tuple(float(v) for v in main), verdict, "; ".join(why))


# -- OpenCV --------------------------------------------------------------------------------------
def _split(T):
    T = np.asarray(T, float)
    return [t[:3, :3] for t in T], [t[:3, 3:4] for t in T]


def opencv_hand_eye(mode: str, T_base_flange, T_cam_board) -> dict[str, np.ndarray]:
    """OpenCV's hand-eye results by method name → X (T_flange_cam or T_base_cam)."""
    import cv2

    F = np.asarray(T_base_flange, float)
    C = np.asarray(T_cam_board, float)
    # eye-in-hand: gripper2base = F, target2cam = C → cam2gripper = X
    # eye-to-hand: pass base2gripper = F⁻¹ → the result is cam2base = T_base_cam
    Rg, tg = _split(F if mode == "eye_in_hand" else lie.inverse(F))
    Rc, tc = _split(C)
    out = {}
    for name in HAND_EYE_METHODS:
        flag = getattr(cv2, f"CALIB_HAND_EYE_{name.upper()}")
        try:
            R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=flag)
        except cv2.error:
            continue
        if np.all(np.isfinite(R)) and np.all(np.isfinite(t)):
            out[name] = lie.make_transform(lie.project_to_so3(R), t.ravel())
    # robot-world-hand-eye: A_i = Y B_i X with A = T_cam_board; eye-in-hand: B = T_flange_base,
    # Y = T_cam_flange; eye-to-hand: B = T_base_flange ("base" ↔ flange), Y = T_cam_base
    Rb, tb = _split(lie.inverse(F) if mode == "eye_in_hand" else F)
    for name in ROBOT_WORLD_METHODS:
        flag = getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{name.upper()}")
        try:
            _Rx, _tx, Ry, ty = cv2.calibrateRobotWorldHandEye(Rc, tc, Rb, tb, method=flag)
        except cv2.error:
            continue
        Y = lie.make_transform(lie.project_to_so3(Ry), np.asarray(ty).ravel())
        if np.all(np.isfinite(Y)):
            out[f"rwhe_{name}"] = lie.inverse(Y)
    return out


def _target_from(mode: str, X, F, C) -> np.ndarray:
    """The robust mean target pose Z implied by X and every view."""
    Zs = F @ X[None] @ C if mode == "eye_in_hand" else lie.inverse(F) @ X[None] @ C
    p = np.median(Zs[:, :3, 3], axis=0)
    R = lie.project_to_so3(np.mean(Zs[:, :3, :3], axis=0))
    return lie.make_transform(R, p)


# -- refinement ------------------------------------------------------------------------------------
def _undistorted_px(det: BoardDetection, intrinsics) -> np.ndarray:
    import cv2

    d = np.asarray(intrinsics.dist, float)
    if d.size == 0 or not np.any(d):
        return det.corners_px.astype(float)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    return cv2.undistortPoints(det.corners_px.reshape(-1, 1, 2).astype(np.float64), intrinsics.K, d, None, None, intrinsics.K, crit).reshape(-1, 2)


def _perturb(T0, x):
    return lie.make_transform(lie.so3_exp(x[:3]) @ T0[:3, :3], T0[:3, 3] + x[3:])


class _Problem:
    def __init__(self, mode, F, pts, obs, K):
        self.mode, self.F, self.pts, self.obs, self.K = mode, F, pts, obs, K
        self.sizes = [len(p) for p in pts]
        self.P = np.concatenate([np.c_[p, np.ones(len(p))] for p in pts])  # (N, 4) homogeneous board points
        self.view = np.repeat(np.arange(len(pts)), self.sizes)
        self.O = np.concatenate(obs)

    def T_cam_board(self, X, Z, F=None) -> np.ndarray:
        F = self.F if F is None else F
        if self.mode == "eye_in_hand":
            return lie.inverse(F @ X[None]) @ Z[None]
        return lie.inverse(X)[None] @ F @ Z[None]

    def residuals(self, X, Z, F=None) -> np.ndarray:
        C = self.T_cam_board(X, Z, F)  # (n, 4, 4)
        pc = np.einsum("nij,nj->ni", C[self.view, :3, :], self.P)
        K = self.K
        u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
        v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
        return np.stack([u - self.O[:, 0], v - self.O[:, 1]], -1)

    def view_rms(self, X, Z) -> np.ndarray:
        r2 = np.sum(self.residuals(X, Z) ** 2, 1)
        return np.sqrt(np.bincount(self.view, r2) / np.bincount(self.view))


def _refine(prob: _Problem, X0, Z0, opts: HandEyeOptions):
    from scipy.optimize import least_squares

    def fun(x):
        return prob.residuals(_perturb(X0, x[:6]), _perturb(Z0, x[6:])).ravel()

    sol = least_squares(fun, np.zeros(12), loss=opts.loss, f_scale=opts.f_scale_px, x_scale=np.r_[[0.01] * 3, [0.001] * 3, [0.01] * 3, [0.001] * 3],
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    X, Z = _perturb(X0, sol.x[:6]), _perturb(Z0, sol.x[6:])
    # 1-σ of X from the Gauss–Newton covariance with the residuals' own scale
    r = sol.fun
    dof = max(1, r.size - 12)
    s2 = float(np.sum(r ** 2) / dof)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        std_rot = math.degrees(math.sqrt(max(0.0, np.trace(cov[:3, :3]))))
        std_pos = 1000 * math.sqrt(max(0.0, np.trace(cov[3:6, 3:6])))
    except np.linalg.LinAlgError:
        std_rot = std_pos = math.inf
    return X, Z, std_pos, std_rot


def _refine_eiv(prob: _Problem, X0, Z0, sigma_px: float, opts: HandEyeOptions):
    """Errors in variables: X, Z and a correction of every robot pose (6 per view, a Gaussian
    prior of the robot's accuracy) against every corner's reprojection error (σ = ``sigma_px``)."""
    from scipy.optimize import least_squares

    n = len(prob.F)
    s_pos, s_rot = opts.robot_sigma_m, opts.robot_sigma_rad
    Fs = prob.F

    def corrected(d):
        d = d.reshape(n, 6)
        return lie.make_transform(lie.so3_exp(d[:, :3]) @ Fs[:, :3, :3], Fs[:, :3, 3] + d[:, 3:])

    def fun(x):
        r = prob.residuals(_perturb(X0, x[:6]), _perturb(Z0, x[6:12]), corrected(x[12:])).ravel() / sigma_px
        d = x[12:].reshape(n, 6)
        return np.concatenate([r, (d[:, :3] / s_rot).ravel(), (d[:, 3:] / s_pos).ravel()])

    scale = np.r_[[0.01] * 3, [0.001] * 3, [0.01] * 3, [0.001] * 3, np.tile(np.r_[[s_rot] * 3, [s_pos] * 3], n)]
    # outliers are gone by now: plain Gauss (Levenberg–Marquardt), the maximum-likelihood fit
    sol = least_squares(fun, np.zeros(12 + 6 * n), x_scale=scale, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    X, Z = _perturb(X0, sol.x[:6]), _perturb(Z0, sol.x[6:12])
    try:
        J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else sol.jac
        cov = np.linalg.inv(J.T @ J)[:12, :12]
        std_rot = math.degrees(math.sqrt(max(0.0, np.trace(cov[:3, :3]))))
        std_pos = 1000 * math.sqrt(max(0.0, np.trace(cov[3:6, 3:6])))
    except np.linalg.LinAlgError:
        std_rot = std_pos = math.inf
    return X, Z, std_pos, std_rot, corrected(sol.x[12:])


def _view_disagreement(mode, X, Z, F_i, C_i) -> tuple[float, float]:
    """How far view i's reported flange pose is from the one its camera view implies (mm, deg)."""
    F_pred = Z @ lie.inverse(C_i) @ lie.inverse(X) if mode == "eye_in_hand" else X @ C_i @ lie.inverse(Z)
    return pose_difference(F_pred, F_i)


def calibrate_hand_eye(views: Sequence[HandEyeView], intrinsics, mode: str = "eye_in_hand", opts: HandEyeOptions | None = None) -> HandEyeResult:
    """Hand-eye calibration of ``views`` (see the module doc) with the camera's ``intrinsics``.

    SUCCEEDED with the refined mount; REFUSED (with the reason and the verdict) for a
    degenerate set; FAILED when too many views disagree (wrong robot poses) to trust any."""
    opts = opts or HandEyeOptions()
    if mode not in MODES:
        raise InputError(f"mode: expected one of {MODES}, got {mode!r}")
    views = list(views)
    for i, v in enumerate(views):
        if not isinstance(v, HandEyeView):
            raise InputError(f"views[{i}]: expected a HandEyeView, got {type(v).__name__}")
    dropped: list[tuple[str, str]] = []
    names, F, C, pts, obs, pnp_rms = [], [], [], [], [], []
    for i, v in enumerate(views):
        name = v.name or v.detection.name or f"view {i}"
        d = v.detection
        if not d.ok or d.n < opts.min_corners:
            dropped.append((name, d.reason if not d.ok else f"{d.n} corners, need {opts.min_corners}"))
            continue
        T, rms = board_pose(d, intrinsics)
        pnp_rms.append(rms)
        names.append(name)
        F.append(v.T_base_flange)
        C.append(T)
        pts.append(d.points_board)
        obs.append(_undistorted_px(d, intrinsics))
    n_in = len(names)
    keep = list(range(n_in))
    while True:
        Fk, Ck = np.array([F[k] for k in keep]).reshape(-1, 4, 4), np.array([C[k] for k in keep]).reshape(-1, 4, 4)
        div = pose_diversity(Fk, opts)
        if div.verdict == "degenerate":
            return HandEyeResult(Status.REFUSED, f"degenerate pose set: {div.reason}", mode=mode, diversity=div, dropped=tuple(dropped), views=tuple(names[k] for k in keep))
        methods = opencv_hand_eye(mode, Fk, Ck)
        if not methods:
            return HandEyeResult(Status.FAILED, "no OpenCV hand-eye method gave a finite result", mode=mode, diversity=div, dropped=tuple(dropped))
        prob = _Problem(mode, Fk, [pts[k] for k in keep], [obs[k] for k in keep], intrinsics.K)
        # start from the OpenCV result with the lowest reprojection error
        scored = []
        for name, X in methods.items():
            Z = _target_from(mode, X, Fk, Ck)
            r = prob.residuals(X, Z)
            scored.append((float(np.median(np.abs(r))), name, X, Z))
        scored.sort(key=lambda s: s[0])
        _, best_name, X0, Z0 = scored[0]
        X, Z, std_mm, std_deg = _refine(prob, X0, Z0, opts)
        vr = prob.view_rms(X, Z)
        med = float(np.median(vr))
        worst = int(np.argmax(vr))
        if vr[worst] > max(opts.outlier_px, opts.outlier_factor * med):
            k = keep[worst]
            mm, deg = _view_disagreement(mode, X, Z, F[k], C[k])
            dropped.append((names[k], f"reprojection RMS {vr[worst]:.2f} px with the fitted mount (median view {med:.2f} px): its robot pose disagrees "
                                      f"with what the camera saw by {mm:.1f} mm / {deg:.2f}° (a wrong robot pose or a moved board)"))
            keep.pop(worst)
            if n_in - len(keep) > opts.max_outlier_fraction * n_in:
                return HandEyeResult(Status.FAILED, f"{n_in - len(keep)} of {n_in} views disagree with the rest (more than {opts.max_outlier_fraction:.0%}): "
                                     "the robot poses and images do not match", mode=mode, dropped=tuple(dropped), diversity=div)
            continue
        break
    spread_mm = spread_deg = 0.0
    vals = list(methods.values())
    for a in range(len(vals)):
        for b in range(a + 1, len(vals)):
            mm, deg = pose_difference(vals[a], vals[b])
            spread_mm, spread_deg = max(spread_mm, mm), max(spread_deg, deg)
    if opts.errors_in_variables:
        # pixel noise from the per-view PnP fits (they absorb the robot's errors); 6 dof per view
        n_pts = np.array([len(pts[k]) for k in keep], float)
        sigma = float(np.median(np.array([pnp_rms[k] for k in keep]) / math.sqrt(2) * np.sqrt(2 * n_pts / np.maximum(2 * n_pts - 6, 1))))
        X, Z, std_mm, std_deg, _ = _refine_eiv(prob, X, Z, max(sigma, 0.02), opts)
        vr = prob.view_rms(X, Z)
    rms = float(np.sqrt(np.mean(np.sum(prob.residuals(X, Z) ** 2, 1))))
    reason = f"RMS {rms:.3f} px over {len(keep)} views (±{std_mm:.2f} mm, ±{std_deg:.3f}° 1-σ); pose set {div.verdict}"
    if dropped:
        reason += f"; {len(dropped)} view(s) dropped"
    return HandEyeResult(Status.SUCCEEDED, reason, mode=mode, T=X, T_target=Z, methods=methods, method_spread_mm=spread_mm, method_spread_deg=spread_deg,
                         rms_px=rms, view_rms_px=tuple(float(v) for v in vr), views=tuple(names[k] for k in keep), std_mm=std_mm, std_deg=std_deg,
                         dropped=tuple(dropped), diversity=div, best_method=best_name)
