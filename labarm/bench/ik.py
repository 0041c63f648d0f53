"""``labarm bench ik``: IK success and time on random targets, the protocol of the TRAC-IK
paper (Beeson & Ames 2015), labarm's five methods side by side with TRAC-IK and a pinocchio
CLIK loop on the same targets in the same run, one thread.

Protocol: N configurations uniform within the joint limits → FK → solve from a seed
(mid-range by default, ``--seed-mode random`` for a random configuration per target). A
solve counts as a success only when the returned q is within the limits and, checked
independently with labarm's batched FK (not the IK kernel), |Δp| ≤ 1e-5 m and the rotation
angle ≤ 1e-4 rad. Timing is wall-clock per single solve call (median/mean/p95), plus the
batched solver's throughput for labarm.

A second table (``--singular``) solves targets next to the iiwa's singularities (stretched
elbow, shoulder + wrist alignment, upright) from seeds perturbed around the answer and
compares the joint-step smoothness of the methods.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import numpy as np

from labarm import ik, lie
from labarm.kinematics import fk
from labarm.robots import IIWA_REFERENCE_URDF, iiwa14

STRICT_POS_M = 1e-5
STRICT_ROT_RAD = 1e-4
# pytracik keeps the joint limits in float32 (2.0943952 for 120° = 2.0943951024) and returns
# solutions on those rounded limits, up to 6e-8 rad outside: the check allows 2e-7 rad
LIMIT_TOL_RAD = 2e-7
URDF_BASE, URDF_TIP = "lbr_iiwa_link_0", "lbr_iiwa_link_7"
LINK7_TO_FLANGE_M = 0.045


def add_arguments(p) -> None:
    p.add_argument("--n", type=int, default=1000, help="random targets (default 1000; the docs use 10000)")
    p.add_argument("--methods", default=",".join(ik.METHODS), help=f"comma-separated labarm methods (default all: {','.join(ik.METHODS)})")
    p.add_argument("--seed-mode", choices=("mid", "random"), default="mid", help="solver seed: mid-range (default) or a random configuration per target")
    p.add_argument("--seed", type=int, default=0, help="random seed for targets and random seeds (default 0)")
    p.add_argument("--time-budget-ms", type=float, default=5.0, help="per-solve time budget for every solver (default 5 ms, TRAC-IK's default)")
    p.add_argument("--clik-n", type=int, default=2000, help="pinocchio's Python CLIK loop runs on the first min(n, CLIK_N) targets (default 2000; it takes ~30 ms a target)")
    p.add_argument("--budget-clock", choices=("wall", "cpu"), default="wall", help="labarm's time budget on wall-clock (default, as TRAC-IK) or thread CPU time (immune to preemption on a loaded machine)")
    p.add_argument("--no-reference", action="store_true", help="skip TRAC-IK and pinocchio even when installed")
    p.add_argument("--no-batch", action="store_true", help="skip the batched-throughput runs")
    p.add_argument("--singular", type=int, default=0, metavar="K", help="also solve K targets near each singularity class and compare smoothness (default 0: off)")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def make_targets(robot, n: int, rng: np.random.Generator):
    """N configurations uniform within the limits and their poses (N, 4, 4)."""
    Q = robot.random_q(rng, n)
    return Q, fk(robot, Q)


def strict_check(robot, T_targets, Q, ran) -> np.ndarray:
    """(N,) bool: q finite, within limits (± 2e-7 rad, see LIMIT_TOL_RAD), and FK within 1e-5 m / 1e-4 rad of the target."""
    Q = np.where(ran[:, None], Q, 0.0)
    finite = np.all(np.isfinite(Q), axis=1)
    Qf = np.where(finite[:, None], Q, 0.0)
    Tq = fk(robot, Qf)
    pe = np.linalg.norm(Tq[:, :3, 3] - T_targets[:, :3, 3], axis=1)
    re = lie.rotation_distance(Tq[:, :3, :3], T_targets[:, :3, :3])
    return ran & finite & robot.within_limits(Qf, tol=LIMIT_TOL_RAD) & (pe <= STRICT_POS_M) & (re <= STRICT_ROT_RAD)


def _summary(name: str, ok: np.ndarray, times_s: np.ndarray, extra: dict | None = None) -> dict:
    t = np.asarray(times_s) * 1e3
    d = {
        "solver": name,
        "n": int(ok.size),
        "success_rate": float(np.mean(ok)) if ok.size else 0.0,
        "failures": int(ok.size - np.count_nonzero(ok)),
        "median_ms": float(np.median(t)) if t.size else math.nan,
        "mean_ms": float(np.mean(t)) if t.size else math.nan,
        "p95_ms": float(np.percentile(t, 95)) if t.size else math.nan,
        "median_ms_success": float(np.median(t[ok])) if np.any(ok) else math.nan,
    }
    if extra:
        d.update(extra)
    return d


def bench_labarm(robot, T, seeds, method: str, budget_s: float, batch: bool, clock: str = "wall") -> dict:
    n = len(T)
    Q = np.empty((n, robot.dof))
    times = np.empty(n)
    iters = np.empty(n)
    reasons = np.empty(n, dtype=object)
    step = max(1, n // 5)
    for i in range(n):
        t0 = time.perf_counter()
        r = ik.solve(robot, T[i], q0=seeds[i], method=method, time_budget_s=budget_s, budget_clock=clock)
        times[i] = time.perf_counter() - t0
        Q[i] = r.q
        iters[i] = r.iterations
        reasons[i] = r.reason
        if (i + 1) % step == 0:
            _progress(f"  labarm {method}: {i + 1}/{n}")
    ok = strict_check(robot, T, Q, np.ones(n, bool))
    fail_reasons = {str(k): int(v) for k, v in zip(*np.unique(reasons[~ok].astype(str), return_counts=True))} if np.any(~ok) else {}
    extra = {"median_iterations": float(np.median(iters)), "mean_iterations": float(np.mean(iters)), "failure_reasons": fail_reasons}
    if batch:
        t0 = time.perf_counter()
        b = ik.solve_batch(robot, T, q0=seeds, method=method, time_budget_s=budget_s, budget_clock=clock)
        dt = time.perf_counter() - t0
        okb = strict_check(robot, T, b.q, np.ones(n, bool))
        extra.update({"batch_solves_per_s": n / dt, "batch_success_rate": float(np.mean(okb))})
    return _summary(f"labarm {method}", ok, times, extra)


class _QuietStdout:
    """Silence C-level writes to fd 1 (KDL prints a URDF warning on stdout, which would
    corrupt ``--json``)."""

    def __enter__(self):
        sys.stdout.flush()
        self._saved = os.dup(1)
        self._null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._null, 1)
        return self

    def __exit__(self, *exc):
        os.dup2(self._saved, 1)
        os.close(self._saved)
        os.close(self._null)
        return False


def _urdf_path() -> str:
    return str(IIWA_REFERENCE_URDF)


def bench_tracik(robot, T, seeds, budget_s: float, eps: float = 1e-5) -> dict | None:
    """TRAC-IK (pytracik), Speed mode, timeout = the budget, tolerance ``eps`` (its default
    1e-5 bounds each component of the error twist, so |Δp| can reach √3·1e-5 and fail the
    1e-5 m check; 1e-6 is tighter than the check, like labarm's tolerance). The target of its
    chain tip (link 7) is labarm's flange pose · Tz(−0.045)."""
    try:
        import pytracik
    except ImportError:
        return None
    with open(_urdf_path()) as f:
        urdf = f.read()
    with _QuietStdout():
        solver = pytracik.TRAC_IK(URDF_BASE, URDF_TIP, urdf, budget_s, eps, pytracik.SolveType.Speed)
    T_f_l7 = np.eye(4)
    T_f_l7[2, 3] = -LINK7_TO_FLANGE_M
    n = len(T)
    Q = np.zeros((n, robot.dof))
    ran = np.zeros(n, bool)
    times = np.empty(n)
    step = max(1, n // 5)
    for i in range(n):
        T7 = T[i] @ T_f_l7
        w, x, y, z = lie.quat_from_matrix(T7[:3, :3])
        p = T7[:3, 3]
        t0 = time.perf_counter()
        r = pytracik.ik(solver, seeds[i], p[0], p[1], p[2], x, y, z, w)
        times[i] = time.perf_counter() - t0
        if r[0] >= 0:
            Q[i] = r[1:]
            ran[i] = True
        if (i + 1) % step == 0:
            _progress(f"  TRAC-IK ε={eps:g}: {i + 1}/{n}")
    ok = strict_check(robot, T, Q, ran)
    return _summary(f"TRAC-IK (Speed, ε={eps:g})", ok, times, {"reported_success_rate": float(np.mean(ran)), "epsilon": eps})


def bench_pinocchio(robot, T, seeds) -> dict | None:
    """The CLIK loop of pinocchio's documentation: e = log6(T_cur⁻¹ T_des), J = −Jlog6 · J_local,
    v = −Jᵀ(JJᵀ + 1e-12 I)⁻¹e, q ← integrate(q, 0.1·v), clamped to the limits, no restarts;
    stops at |e| < 1e-6 or after 1000 iterations (the documentation's loop; no time budget)."""
    try:
        import pinocchio as pin
    except ImportError:
        return None
    m = pin.buildModelFromUrdf(_urdf_path())
    d = m.createData()
    parent = m.getFrameId(URDF_TIP)
    pl = pin.SE3(np.eye(3), np.array([0.0, 0.0, LINK7_TO_FLANGE_M]))
    fid = m.addFrame(pin.Frame("flange", m.frames[parent].parentJoint, parent, m.frames[parent].placement * pl, pin.FrameType.OP_FRAME))
    d = m.createData()
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    n = len(T)
    Q = np.zeros((n, robot.dof))
    times = np.empty(n)
    step = max(1, n // 5)
    eye6 = np.eye(6)
    for i in range(n):
        oMdes = pin.SE3(T[i][:3, :3].copy(), T[i][:3, 3].copy())
        q = seeds[i].copy()
        t0 = time.perf_counter()
        for _ in range(1000):
            pin.forwardKinematics(m, d, q)
            pin.updateFramePlacement(m, d, fid)
            iMd = d.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < 1e-6:
                break
            J = pin.computeFrameJacobian(m, d, q, fid)
            J = -pin.Jlog6(iMd.inverse()) @ J
            v = -J.T @ np.linalg.solve(J @ J.T + 1e-12 * eye6, err)
            q = np.clip(pin.integrate(m, q, 0.1 * v), lo, hi)
        times[i] = time.perf_counter() - t0
        Q[i] = q
        if (i + 1) % step == 0:
            _progress(f"  pinocchio CLIK: {i + 1}/{n}")
    ok = strict_check(robot, T, Q, np.ones(n, bool))
    return _summary("pinocchio CLIK (no restarts)", ok, times)


SINGULAR_CLASSES = {
    # name: (joint index → value range) defining configurations next to a singularity
    "elbow stretched (|q4| < 0.01)": {3: 0.01},
    "shoulder + wrist (|q2|, |q6| < 0.01)": {1: 0.01, 5: 0.01},
    "upright (|q2|, |q4|, |q6| < 0.01)": {1: 0.01, 3: 0.01, 5: 0.01},
}


def _smoothness(trace_q: np.ndarray, max_step: float):
    """(max |Δθ|, path ratio, reversal share) over the first attempt of a trace (up to the
    first restart jump). Path ratio = Σ|Δθ_k| / |θ_last − θ_0| (1 for a straight joint path);
    reversal share = fraction of consecutive steps with a negative cosine (zig-zag)."""
    dq = np.diff(trace_q, axis=0)
    if len(dq) == 0:
        return None
    jump = np.nonzero(np.abs(dq).max(axis=1) > max_step * (1 + 1e-9))[0]
    if len(jump):
        dq = dq[: jump[0]]
    if len(dq) < 2:
        return None
    norms = np.linalg.norm(dq, axis=1)
    chord = np.linalg.norm(dq.sum(axis=0))
    ratio = float(norms.sum() / chord) if chord > 1e-12 else math.inf
    cos = np.sum(dq[1:] * dq[:-1], axis=1) / np.maximum(norms[1:] * norms[:-1], 1e-300)
    live = (norms[1:] > 1e-9) & (norms[:-1] > 1e-9)
    rev = float(np.mean(cos[live] < 0)) if np.any(live) else 0.0
    return float(np.abs(dq).max()), ratio, rev


def singular_suite(robot, methods, k: int, rng: np.random.Generator, budget_s: float, clock: str = "wall") -> list[dict]:
    """Targets next to each singularity class, seeds = the answer + N(0, 0.3 rad) clipped: the
    local behaviour near the singular set. Smoothness over the first attempt of every solve
    (see :func:`_smoothness`) and the share of iterations where |e| increased (oscillation)."""
    rows = []
    max_step = math.radians(5.0)
    for cname, spec in SINGULAR_CLASSES.items():
        Q = robot.random_q(rng, k) * 0.8
        for j, r in spec.items():
            Q[:, j] = rng.uniform(-r, r, k)
        T = fk(robot, Q)
        seeds = np.clip(Q + rng.normal(0.0, 0.3, Q.shape), robot.q_lower, robot.q_upper)
        for method in methods:
            sols, its, times, dmax, ratio, rev, inc, rs = [], [], [], [], [], [], [], []
            for i in range(k):
                t0 = time.perf_counter()
                res = ik.solve(robot, T[i], q0=seeds[i], method=method, trace=True, time_budget_s=budget_s, budget_clock=clock)
                times.append(time.perf_counter() - t0)
                sols.append(res.q)
                its.append(res.iterations)
                rs.append(res.restarts)
                sm = _smoothness(res.trace_q, max_step)
                if sm is not None:
                    dmax.append(sm[0])
                    ratio.append(sm[1])
                    rev.append(sm[2])
                e = res.trace_error
                if len(e) > 1:
                    inc.append(np.mean(np.diff(e) > 1e-12 * e[:-1]))
            sols = np.array(sols)
            ok = strict_check(robot, T, sols, np.ones(k, bool))
            rows.append({
                "class": cname, "solver": method, "n": k, "success_rate": float(np.mean(ok)),
                "median_iterations": float(np.median(its)), "mean_restarts": float(np.mean(rs)),
                "median_ms": float(np.median(times) * 1e3),
                "max_step_deg": float(np.degrees(np.max(dmax))) if dmax else math.nan,
                "median_path_ratio": float(np.median(ratio)) if ratio else math.nan,
                "step_reversal_share": float(np.mean(rev)) if rev else math.nan,
                "error_increase_share": float(np.mean(inc)) if inc else math.nan,
                "all_finite": bool(np.all(np.isfinite(sols))),
            })
        _progress(f"  near-singular {cname}: done")
    return rows


def run_benchmark(n: int = 1000, methods=ik.METHODS, seed_mode: str = "mid", seed: int = 0, time_budget_s: float = 0.005,
                  reference: bool = True, batch: bool = True, singular: int = 0, clik_n: int = 2000, budget_clock: str = "wall") -> dict:
    robot = iiwa14()
    rng = np.random.default_rng(seed)
    _, T = make_targets(robot, n, rng)
    seeds = np.broadcast_to(robot.q_mid, (n, robot.dof)).copy() if seed_mode == "mid" else robot.random_q(rng, n)
    # compile/warm every path outside the timed loops
    for m in methods:
        ik.solve(robot, T[0], method=m)
        ik.solve_batch(robot, T[:2], method=m)
    rows = []
    for m in methods:
        _progress(f"labarm {m} on {n} targets …")
        rows.append(bench_labarm(robot, T, seeds, m, time_budget_s, batch, budget_clock))
    if reference:
        for eps in (1e-5, 1e-6):
            _progress(f"TRAC-IK ε={eps:g} on {n} targets …")
            r = bench_tracik(robot, T, seeds, time_budget_s, eps)
            if r is not None:
                rows.append(r)
        nc = max(1, min(n, clik_n))
        _progress(f"pinocchio CLIK on the first {nc} targets …")
        r = bench_pinocchio(robot, T[:nc], seeds[:nc])
        if r is not None:
            rows.append(r)
    out = {
        "robot": robot.name, "n": n, "seed_mode": seed_mode, "seed": seed, "time_budget_s": time_budget_s, "budget_clock": budget_clock,
        "load_average": list(os.getloadavg()), "cpu_count": os.cpu_count(),
        "check": {"position_m": STRICT_POS_M, "rotation_rad": STRICT_ROT_RAD, "fk": "labarm.kinematics.fk (independent of the IK kernel)"},
        "results": rows,
    }
    tracs = [r for r in rows if r["solver"].startswith("TRAC-IK")]
    trac = min(tracs, key=lambda r: r["median_ms"]) if tracs else None  # the faster TRAC-IK setting
    dls = next((r for r in rows if r["solver"] == "labarm dls"), None)
    if trac is not None and dls is not None:
        out["goals"] = {
            "dls_success_rate": dls["success_rate"], "dls_success_goal": 0.999,
            "median_ratio_dls_over_tracik": dls["median_ms"] / trac["median_ms"], "median_ratio_goal": 2.0,
            "tracik_reference": trac["solver"],
            "batch_solves_per_s": dls.get("batch_solves_per_s"), "batch_goal": 5000,
        }
    if singular > 0:
        out["near_singular"] = singular_suite(robot, [m for m in methods], singular, np.random.default_rng(seed + 1), time_budget_s, budget_clock)
    return out


def _table(out: dict) -> str:
    lines = [f"IK on {out['n']} random {out['robot']} targets, seed {out['seed_mode']}, budget {out['time_budget_s'] * 1e3:.1f} ms ({out['budget_clock']} clock for labarm), "
             f"load average {out['load_average'][0]:.1f} on {out['cpu_count']} cores; "
             f"success = within limits and FK error ≤ {STRICT_POS_M:g} m / {STRICT_ROT_RAD:g} rad",
             f"{'solver':30s} {'success %':>10s} {'fail':>5s} {'median ms':>10s} {'mean ms':>8s} {'p95 ms':>8s} {'iters':>6s} {'batch/s':>8s}"]
    for r in out["results"]:
        it = f"{r['median_iterations']:6.0f}" if "median_iterations" in r else f"{'':>6s}"
        bs = f"{r['batch_solves_per_s']:8.0f}" if r.get("batch_solves_per_s") else f"{'':>8s}"
        fr = ", ".join(f"{k} {v}" for k, v in r.get("failure_reasons", {}).items())
        lines.append(f"{r['solver']:30s} {100 * r['success_rate']:10.2f} {r['failures']:5d} {r['median_ms']:10.3f} {r['mean_ms']:8.3f} {r['p95_ms']:8.3f} {it} {bs}  {fr}")
    g = out.get("goals")
    if g:
        lines.append("")
        lines.append(f"goals: DLS success {100 * g['dls_success_rate']:.2f} % (≥ 99.9 %), median DLS/TRAC-IK = "
                     f"{g['median_ratio_dls_over_tracik']:.2f} (≤ 2; vs the faster {g['tracik_reference']}), batched {g['batch_solves_per_s'] or 0:.0f} solves/s (≥ 5000)")
    if out.get("near_singular"):
        lines.append("")
        lines.append("near singularities (seed = answer + N(0, 0.3 rad)); smoothness over each solve's first attempt")
        lines.append(f"{'class':38s} {'solver':9s} {'succ %':>7s} {'iters':>6s} {'restarts':>8s} {'ms':>7s} {'max step°':>9s} {'path ratio':>10s} {'reversals':>9s} {'|e|↑ share':>10s}")
        for r in out["near_singular"]:
            lines.append(f"{r['class']:38s} {r['solver']:9s} {100 * r['success_rate']:7.1f} {r['median_iterations']:6.0f} {r['mean_restarts']:8.2f} {r['median_ms']:7.3f} "
                         f"{r['max_step_deg']:9.2f} {r['median_path_ratio']:10.3f} {r['step_reversal_share']:9.3f} {r['error_increase_share']:10.3f}")
    return "\n".join(lines)


def run(args) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in ik.METHODS]
    if bad:
        from labarm.errors import InputError

        raise InputError(f"--methods: unknown {bad}; allowed: {', '.join(ik.METHODS)}")
    if args.n < 1:
        from labarm.errors import InputError

        raise InputError(f"--n: expected ≥ 1, got {args.n}")
    if not args.time_budget_ms > 0:
        from labarm.errors import InputError

        raise InputError(f"--time-budget-ms: expected > 0, got {args.time_budget_ms}")
    out = run_benchmark(args.n, methods, args.seed_mode, args.seed, args.time_budget_ms / 1e3,
                        reference=not args.no_reference, batch=not args.no_batch, singular=args.singular, clik_n=args.clik_n, budget_clock=args.budget_clock)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(_table(out))
    return 0
