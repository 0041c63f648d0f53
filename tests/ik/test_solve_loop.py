"""The IK solve loop (``labarm.ik._kernels.solve_one`` / ``solve_many``) iteration by iteration
against a numpy re-derivation of paper §4, plus the kernels' fast validity checks.

The reference below takes nothing from labarm.ik: FK and the point Jacobian come from pinocchio,
the orientation error from scipy's rotation vector, each step rule from its formula with numpy's
LAPACK (``solve``, ``svd``, ``pinv``, ``lstsq``), and the loop control (stall window, restarts,
β_h, clipping, active-set clamping, the time budget) from the description in
:func:`labarm.ik.solve` / :class:`labarm.ik.IKOptions`. Every test is a few dozen iterations, so
the file stays quick with the JIT off (``make mutate``'s ik_kernels run).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from labarm import kinematics
from labarm.ik import _kernels as K
from labarm.ik.common import model_constants
from labarm.robots import IIWA_REFERENCE_URDF
from tests.ik.test_kernels import _sdls_reference

pin = pytest.importorskip("pinocchio")

DEFAULTS = {  # the kernel's float parameters (IKOptions' defaults, the damping constant L/100)
    K.P_TOL_POS: 1e-6, K.P_TOL_ROT: 1e-5, K.P_MAX_STEP: math.radians(5.0), K.P_DAMP_GAIN: 1.0,
    K.P_DAMP_CONST: 0.01306, K.P_DAMP_MODE: 0.0, K.P_PINV_CUTOFF: 1e-9, K.P_SDLS_GAMMA: math.pi / 4,
    K.P_AD_SIGMA: 0.02, K.P_AD_LAMBDA: 0.02, K.P_NS_GAIN: 0.0, K.P_LIM_GAIN: 0.0, K.P_STALL_WINDOW: 10.0,
    K.P_MIN_PROGRESS: 0.05, K.P_TIME_BUDGET: math.inf, K.P_USE_REST: 0.0, K.P_AD_LMIN: 1e-4, K.P_POLISH: 1e-3,
    K.P_CLAMP: 1.0, K.P_CLOCK: 0.0,
}


def _prm(**kw) -> np.ndarray:
    p = np.zeros(K.N_PARAMS)
    for i, x in DEFAULTS.items():
        p[i] = x
    for name, x in kw.items():
        p[getattr(K, "P_" + name.upper())] = x
    return p


class Reference:
    """Paper §4's iteration for the iiwa, written with pinocchio, scipy and numpy."""

    def __init__(self, model):
        self.model = model
        m = pin.buildModelFromUrdf(str(IIWA_REFERENCE_URDF))
        parent = m.getFrameId("lbr_iiwa_link_7")
        pl = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.045]))  # labarm's flange = link 7 · Tz(0.045)
        self.fid = m.addFrame(pin.Frame("flange", m.frames[parent].parentJoint, parent,
                                        m.frames[parent].placement * pl, pin.FrameType.OP_FRAME))
        self.m, self.d = m, m.createData()
        self.lo, self.hi = np.asarray(model.q_lower, float), np.asarray(model.q_upper, float)
        self.mid, self.half = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
        self.clamp_events = 0  # passes in which a joint at a limit was taken out of J

    def fk_jacobian(self, q):
        pin.computeJointJacobians(self.m, self.d, q)
        pin.updateFramePlacements(self.m, self.d)
        J = pin.getFrameJacobian(self.m, self.d, self.fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return self.d.oMf[self.fid].homogeneous.copy(), J.copy()

    @staticmethod
    def error(T, Tt):
        dp = Tt[:3, 3] - T[:3, 3]
        dr = Rotation.from_matrix(Tt[:3, :3] @ T[:3, :3].T).as_rotvec()
        return np.concatenate([dp, dr]), float(np.linalg.norm(dp)), float(np.linalg.norm(dr))

    @staticmethod
    def step(method, J, e, en, p):
        U, S, Vt = np.linalg.svd(J, full_matrices=False)
        if method == K.DLS:  # eq. 44 with the damping paragraph of §4
            if p[K.P_DAMP_MODE] == 0.0:
                alpha = p[K.P_DAMP_GAIN] * en + (p[K.P_DAMP_CONST] if en > p[K.P_POLISH] else 1e-9)
            else:
                alpha = p[K.P_DAMP_CONST]
            return J.T @ np.linalg.solve(J @ J.T + alpha**2 * np.eye(6), e)
        if method == K.PINV:  # truncated pseudoinverse
            keep = S > p[K.P_PINV_CUTOFF]
            return Vt[keep].T @ ((U[:, keep].T @ e) / S[keep])
        if method == K.TRANSPOSE:  # β Jᵀe, β the least-squares minimiser of |e − β J Jᵀ e|
            jt = J.T @ e
            return np.linalg.lstsq((J @ jt)[:, None], e, rcond=None)[0][0] * jt
        if method == K.SDLS:
            return _sdls_reference(J, e, p[K.P_SDLS_GAMMA])
        lam2 = p[K.P_AD_LMIN] ** 2  # adaptive: λ² = λ_min² + λ_max² (1 − (σ_min/σ₀)²) below σ₀
        if S.min() < p[K.P_AD_SIGMA]:
            lam2 += p[K.P_AD_LAMBDA] ** 2 * (1.0 - (S.min() / p[K.P_AD_SIGMA]) ** 2)
        return J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), e)

    def secondary(self, q, q_rest, p):
        z = np.zeros_like(q)
        if p[K.P_USE_REST] > 0:
            z += p[K.P_NS_GAIN] * (q_rest - q)
        if p[K.P_LIM_GAIN] > 0:
            z -= p[K.P_LIM_GAIN] * (q - self.mid) / self.half**2  # Liégeois' joint-range gradient
        return z

    def solve(self, q0, Tt, method, p, max_iter, max_restarts=0, pool=None, pool_start=0, q_rest=None):
        pool = np.zeros((0, q0.size)) if pool is None else pool
        q = q0.astype(float).copy()
        trace_q, trace_e, attempt = [], [], []
        best, best_p, best_r, q_out = math.inf, math.inf, math.inf, q.copy()
        it = restarts = 0
        window, use_ns = int(p[K.P_STALL_WINDOW]), p[K.P_NS_GAIN] > 0 or p[K.P_LIM_GAIN] > 0
        while True:
            T, J = self.fk_jacobian(q)
            e, pe, re = self.error(T, Tt)
            en = float(np.linalg.norm(e))
            del trace_q[it:], trace_e[it:]  # after a restart the iteration is recorded again
            trace_q.append(q.copy())
            trace_e.append(en)
            done = pe <= p[K.P_TOL_POS] and re <= p[K.P_TOL_ROT]
            if en < best or done:
                best, best_p, best_r, q_out = en, pe, re, q.copy()
            if done:
                status = K.CONVERGED
                break
            if it >= max_iter:
                status = K.MAX_ITERATIONS
                break
            if math.isfinite(p[K.P_TIME_BUDGET]) and it % 8 == 7 and p[K.P_TIME_BUDGET] < 0:
                status = K.TIME_BUDGET  # the budget is checked every 8th iteration
                break
            k = len(attempt)
            if window > 0:
                if k >= window and en > (1.0 - p[K.P_MIN_PROGRESS]) * attempt[k - window]:
                    if restarts >= max_restarts or len(pool) == 0:
                        status = K.LOCAL_MINIMUM
                        break
                    q = pool[(pool_start + restarts) % len(pool)].copy()
                    restarts += 1
                    attempt = []
                    continue
                attempt.append(en)
            Jw = J.copy()
            for _ in range(3 if p[K.P_CLAMP] > 0 else 1):
                dq = self.step(method, Jw, e, en, p)
                if use_ns:
                    # rcond: without the elbow (joint 3) the other six columns have rank 5 (σ = 1e-16)
                    P = np.linalg.pinv(Jw, rcond=1e-10) @ Jw
                    dq = dq + (np.eye(q.size) - P) @ self.secondary(q, q_rest, p)
                if p[K.P_CLAMP] <= 0:
                    break
                out = ((q <= self.lo) & (dq < 0)) | ((q >= self.hi) & (dq > 0))
                newly = out & np.any(Jw != 0, axis=0)
                Jw[:, newly] = 0.0
                dq[out] = 0.0
                if not newly.any():
                    break
                self.clamp_events += 1
            beta = p[K.P_MAX_STEP] / max(p[K.P_MAX_STEP], np.abs(dq).max())  # eq. 49
            q = np.clip(q + beta * dq, self.lo, self.hi)  # eq. 50
            it += 1
        return dict(status=status, it=it, restarts=restarts, pe=best_p, re=best_r, q=q_out,
                    trace_q=np.array(trace_q), trace_e=np.array(trace_e))


@pytest.fixture(scope="module")
def ref(iiwa):
    return Reference(iiwa)


def _kernel(model, q0, Tt, method, p, max_iter, max_restarts=0, pool=None, pool_start=0, q_rest=None):
    c = model_constants(model)
    n = model.dof
    pool = np.zeros((0, n)) if pool is None else np.ascontiguousarray(pool)
    q_rest = np.zeros(n) if q_rest is None else q_rest
    q_out, tq, te = np.empty(n), np.full((max_iter + 1, n), np.nan), np.full(max_iter + 1, np.nan)
    status, it, rs, pe, re, nt = K.solve_one(np.asarray(q0, float), np.ascontiguousarray(Tt), c.v, c.w, c.M, c.lo, c.hi,
                                             c.mid, c.half_range, q_rest, method, p, max_iter, max_restarts, pool,
                                             pool_start, q_out, tq, te)
    return dict(status=status, it=it, restarts=rs, pe=pe, re=re, q=q_out, trace_q=tq[:nt], trace_e=te[:nt], nt=nt)


def _compare(got, want, atol_q):
    assert (got["status"], got["it"], got["restarts"]) == (want["status"], want["it"], want["restarts"])
    assert got["trace_q"].shape == want["trace_q"].shape
    np.testing.assert_allclose(got["trace_q"], want["trace_q"], rtol=0, atol=atol_q)
    np.testing.assert_allclose(got["trace_e"], want["trace_e"], rtol=1e-7, atol=1e-11)
    np.testing.assert_allclose(got["q"], want["q"], rtol=0, atol=atol_q)
    assert got["pe"] == pytest.approx(want["pe"], rel=1e-6, abs=1e-12)
    assert got["re"] == pytest.approx(want["re"], rel=1e-6, abs=1e-11)


def _seed_and_target(iiwa, seed, offset):
    rng = np.random.default_rng(seed)
    q0 = iiwa.random_q(rng) * 0.6
    q_t = q0 + rng.uniform(-offset, offset, iiwa.dof)
    return q0, kinematics.fk(iiwa, q_t)


# (method, damping mode, iterations, status): a target 0.25 rad per joint away, so the first
# steps are scaled down by β_h (5°) and the last are full steps; DLS reaches the polish radius
CASES = [
    (K.DLS, 0.0, 12, K.CONVERGED), (K.DLS, 1.0, 20, K.CONVERGED), (K.PINV, 0.0, 12, K.CONVERGED),
    (K.TRANSPOSE, 0.0, 12, K.MAX_ITERATIONS), (K.SDLS, 0.0, 12, K.MAX_ITERATIONS),
    (K.ADAPTIVE, 0.0, 12, K.MAX_ITERATIONS),
]


@pytest.mark.parametrize(("method", "mode", "max_iter", "status"), CASES)
def test_each_method_follows_the_reference_iteration(iiwa, ref, method, mode, max_iter, status):
    """The whole trace (q and |e| of every iteration), the status, the iteration count and the
    best configuration agree with the reference; measured |Δq| ≤ 1.5e-10 rad (pinv; the others
    ≤ 5.8e-11), asserted 1e-9."""
    q0, Tt = _seed_and_target(iiwa, 3, 0.25)
    p = _prm(damp_mode=mode, stall_window=0)
    want = ref.solve(q0, Tt, method, p, max_iter)
    assert want["status"] == status
    _compare(_kernel(iiwa, q0, Tt, method, p, max_iter), want, 1e-9)
    steps = np.abs(np.diff(want["trace_q"], axis=0)).max(axis=1)
    assert steps[0] == pytest.approx(math.radians(5.0), abs=1e-12)  # the first step is scaled to T exactly
    if status == K.CONVERGED:
        assert steps[-1] < math.radians(5.0) - 1e-3  # the last ones are not
    else:  # the best of the trace, not the last configuration
        assert want["trace_e"].min() <= want["trace_e"][-1]


def test_polish_radius_drops_the_damping_constant(iiwa, ref):
    """A DLS solve from close by: |e| falls below polish_below and the steps become Newton steps
    (α = |e| + 1e-9); with polish_below = 0 the constant stays and the trace differs."""
    q0, Tt = _seed_and_target(iiwa, 5, 2e-3)
    p = _prm(stall_window=0)
    want = ref.solve(q0, Tt, K.DLS, p, 8)
    assert want["trace_e"][0] > 1e-3 > want["trace_e"][1]
    _compare(_kernel(iiwa, q0, Tt, K.DLS, p, 8), want, 1e-10)
    p0 = _prm(stall_window=0, polish=0.0)
    want0 = ref.solve(q0, Tt, K.DLS, p0, 8)
    _compare(_kernel(iiwa, q0, Tt, K.DLS, p0, 8), want0, 1e-10)
    # the constant slows the last step: |e| after it measured 2.3e-9 (Newton) vs 6.8e-7
    assert want["trace_e"][2] < 1e-8 < 1e-7 < want0["trace_e"][2]


def test_limit_clamping_takes_blocked_joints_out_of_the_jacobian(iiwa, ref):
    """Joints 1 and 3 start at their upper and lower limits and the target lies beyond both
    (joint 5 starts at its lower limit and the target lies inside): with clamping, the kernel
    and the reference take 1 and 3 out of J (checked: it happens) and their traces agree, also
    with the null-space terms (projected with the reduced J); without clamping the joints are
    only clipped, and the two agree too."""
    c = model_constants(iiwa)
    q0 = np.array([0.2, c.hi[1], -0.3, c.lo[3], 0.4, c.lo[5], -0.2])
    q_t = q0.copy()
    q_t[1] += 0.15
    q_t[3] -= 0.15
    q_t[5] += 0.15
    Tt = kinematics.fk(iiwa, q_t)
    q_rest = np.array([0.5, -0.4, 0.3, -1.0, 0.2, 0.6, -0.5])
    for clamp, ns, lim in ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.2, 0.1)):
        p = _prm(stall_window=0, clamp=clamp, use_rest=1.0, ns_gain=ns, lim_gain=lim)
        ref.clamp_events = 0
        want = ref.solve(q0, Tt, K.DLS, p, 10, q_rest=q_rest)
        assert (ref.clamp_events > 0) == (clamp > 0)
        _compare(_kernel(iiwa, q0, Tt, K.DLS, p, 10, q_rest=q_rest), want, 1e-10)
        if ns == 0.0:  # (the null-space terms pull joints 1 and 3 back inside)
            assert want["trace_q"][-1][1] == c.hi[1] and want["trace_q"][-1][3] == c.lo[3]
        assert want["trace_q"][1][5] > c.lo[5] + 0.02  # joint 5 leaves its limit at once (measured ≥ 0.051)


def test_a_configuration_with_every_joint_blocked_does_not_move(iiwa, ref):
    """Every joint at a limit and the target beyond all of them: every column is taken out
    of J and q stays where it is, so |e| repeats exactly. min_progress = 0 never declares that
    a local minimum (|e| must *exceed* (1 − 0)·|e| of `window` iterations ago), 0.05 does."""
    c = model_constants(iiwa)
    q0 = np.where(np.arange(7) % 2 == 0, c.hi, c.lo)
    Tt = kinematics.fk(iiwa, q0 + np.where(np.arange(7) % 2 == 0, 0.1, -0.1))
    for prog, status in ((0.0, K.MAX_ITERATIONS), (0.05, K.LOCAL_MINIMUM)):
        p = _prm(stall_window=2, min_progress=prog)
        want = ref.solve(q0, Tt, K.DLS, p, 6)
        got = _kernel(iiwa, q0, Tt, K.DLS, p, 6)
        assert want["status"] == status
        _compare(got, want, 0.0)
        assert np.all(got["trace_q"] == q0) and np.all(got["trace_e"] == got["trace_e"][0])


@pytest.mark.parametrize(("rest", "ns", "lim", "clamp"),
                         [(1.0, 0.3, 0.0, 1.0), (0.0, 0.0, 0.2, 1.0), (1.0, 0.2, 0.1, 1.0), (0.0, 0.3, 0.1, 1.0),
                          (1.0, 0.2, 0.1, 0.0)])
def test_null_space_terms_follow_the_reference(iiwa, ref, rest, ns, lim, clamp):
    """Rest-posture pull (only with use_rest) and joint-range push through I − J⁺J (numpy's
    pinv), with and without clamping."""
    q0, Tt = _seed_and_target(iiwa, 11, 0.2)
    q_rest = np.array([0.5, -0.4, 0.3, -1.0, 0.2, 0.6, -0.5])
    p = _prm(stall_window=0, use_rest=rest, ns_gain=ns, lim_gain=lim, clamp=clamp)
    want = ref.solve(q0, Tt, K.DLS, p, 10, q_rest=q_rest)
    _compare(_kernel(iiwa, q0, Tt, K.DLS, p, 10, q_rest=q_rest), want, 1e-10)
    plain = ref.solve(q0, Tt, K.DLS, _prm(stall_window=0), 10)
    assert np.abs(want["trace_q"][3] - plain["trace_q"][3]).max() > 1e-4  # the terms do act


def _unreachable(iiwa, seed, n_pool, position):
    """A restart pool, a target position 3 m from the base (out of reach) and a seed."""
    rng = np.random.default_rng(seed)
    pool = iiwa.random_q(rng, n_pool) * 0.5
    Tt = kinematics.fk(iiwa, np.zeros(7))
    Tt[:3, 3] = position
    return pool, Tt, iiwa.random_q(rng) * 0.5


def test_stalls_restart_from_the_pool_in_order(iiwa, ref):
    """An unreachable target (3 m away): the error stops falling, a local minimum is declared
    after `stall_window` iterations with less than `min_progress`, and the search restarts from
    pool rows (pool_start + k) mod len(pool) until the restarts are used up."""
    pool, Tt, q0 = _unreachable(iiwa, 2, 3, [3.0, 0.5, 0.4])
    p = _prm(stall_window=3, min_progress=0.05)
    want = ref.solve(q0, Tt, K.DLS, p, 200, max_restarts=2, pool=pool, pool_start=1)
    assert want["status"] == K.LOCAL_MINIMUM and want["restarts"] == 2
    got = _kernel(iiwa, q0, Tt, K.DLS, p, 200, max_restarts=2, pool=pool, pool_start=1)
    _compare(got, want, 1e-9)
    starts = [i for i in range(len(got["trace_q"])) if any(np.array_equal(got["trace_q"][i], r) for r in pool)]
    assert [int(np.flatnonzero((pool == got["trace_q"][i]).all(axis=1))[0]) for i in starts] == [1, 2]
    # a window of one iteration
    p1 = _prm(stall_window=1, min_progress=0.05)
    want1 = ref.solve(q0, Tt, K.DLS, p1, 200, max_restarts=2, pool=pool, pool_start=1)
    assert want1["status"] == K.LOCAL_MINIMUM and want1["it"] < want["it"]
    _compare(_kernel(iiwa, q0, Tt, K.DLS, p1, 200, max_restarts=2, pool=pool, pool_start=1), want1, 1e-9)
    # no pool: a local minimum at once, no restart
    got0 = _kernel(iiwa, q0, Tt, K.DLS, p, 200, max_restarts=5)
    want0 = ref.solve(q0, Tt, K.DLS, p, 200, max_restarts=5)
    assert want0["restarts"] == 0 and want0["status"] == K.LOCAL_MINIMUM
    _compare(got0, want0, 1e-9)


def test_iteration_limit_counts_over_all_restarts(iiwa, ref):
    """max_iterations bounds the iterations of all attempts together; the result is the best
    configuration seen, with its errors."""
    pool, Tt, q0 = _unreachable(iiwa, 4, 4, [0.0, 3.0, 0.2])
    p = _prm(stall_window=2, min_progress=0.3)
    want = ref.solve(q0, Tt, K.TRANSPOSE, p, 25, max_restarts=50, pool=pool, pool_start=3)
    assert want["status"] == K.MAX_ITERATIONS and want["it"] == 25 and want["restarts"] >= 2
    _compare(_kernel(iiwa, q0, Tt, K.TRANSPOSE, p, 25, max_restarts=50, pool=pool, pool_start=3), want, 1e-9)
    assert want["trace_e"].min() < want["trace_e"][-1]  # the best is not the last
    # the position tolerance always met, the rotation one never: still the best |e|, not the last
    p2 = _prm(stall_window=2, min_progress=0.3, tol_pos=10.0, tol_rot=1e-15)
    want2 = ref.solve(q0, Tt, K.TRANSPOSE, p2, 25, max_restarts=50, pool=pool, pool_start=3)
    _compare(_kernel(iiwa, q0, Tt, K.TRANSPOSE, p2, 25, max_restarts=50, pool=pool, pool_start=3), want2, 1e-9)
    assert not np.array_equal(want2["q"], want2["trace_q"][-1])


@pytest.mark.parametrize("clock", [0.0, 1.0])
def test_time_budget_is_checked_every_eighth_iteration(iiwa, ref, clock):
    """A budget already spent (negative): the loop stops at iteration 7, the first check, with
    either clock; a budget that cannot run out (1e9 s) or none (inf) lets it run to the limit."""
    q0, Tt = _seed_and_target(iiwa, 3, 0.6)
    for budget, max_iter, status, it in ((-1.0, 20, K.TIME_BUDGET, 7), (1e9, 9, K.MAX_ITERATIONS, 9),
                                         (math.inf, 9, K.MAX_ITERATIONS, 9)):
        p = _prm(stall_window=0, time_budget=budget, clock=clock)
        got = _kernel(iiwa, q0, Tt, K.TRANSPOSE, p, max_iter)
        assert (got["status"], got["it"]) == (status, it)
        _compare(got, ref.solve(q0, Tt, K.TRANSPOSE, p, max_iter), 1e-10)


@pytest.mark.skipif(not numba.config.DISABLE_JIT, reason="the compiled kernel reads the real clocks")
@pytest.mark.parametrize("clock", [0.0, 1.0])
def test_time_budget_reads_the_chosen_clock(iiwa, monkeypatch, clock):
    """With the JIT off (make mutate) the clocks can be replaced: the chosen one stands still,
    the other advances 1 s per reading. A zero budget then never runs out (the deadline is
    passed only when the clock is *beyond* it), whichever clock was chosen; reading the other
    clock for the deadline or the check would stop the loop at iteration 7."""
    ticks = iter(range(1, 10**6))

    class Clocks:
        @staticmethod
        def thread_time():
            return 0.0 if clock else float(next(ticks))

        @staticmethod
        def perf_counter():
            return float(next(ticks)) if clock else 0.0

    monkeypatch.setattr(K, "time", Clocks)
    q0, Tt = _seed_and_target(iiwa, 3, 0.6)
    got = _kernel(iiwa, q0, Tt, K.TRANSPOSE, _prm(stall_window=0, time_budget=0.0, clock=clock), 9)
    assert (got["status"], got["it"]) == (K.MAX_ITERATIONS, 9)


def test_now_reads_the_clock_it_is_asked_for():
    t0c, t0w = time.thread_time(), time.perf_counter()
    c, w = K._now(True), K._now(False)
    t1c, t1w = time.thread_time(), time.perf_counter()
    assert t0c <= c <= t1c
    assert t0w <= w <= t1w


def test_solve_many_is_solve_one_per_target_with_its_own_pool_offset(iiwa, ref):
    """Target i restarts from pool rows (7 i + k) mod len(pool): checked against the reference
    for three targets (one reachable, two unreachable with restarts)."""
    rng = np.random.default_rng(6)
    pool = iiwa.random_q(rng, 5) * 0.5
    q0s = iiwa.random_q(rng, 3) * 0.5
    Tts = kinematics.fk(iiwa, q0s + 0.1)
    Tts[1, :3, 3] = [2.5, 0.0, 0.5]
    Tts[2, :3, 3] = [0.0, -2.5, 0.5]
    p = _prm(stall_window=3, use_rest=1.0, ns_gain=0.2, lim_gain=0.1)  # with the null-space terms
    q_rest = np.array([0.5, -0.4, 0.3, -1.0, 0.2, 0.6, -0.5])
    c = model_constants(iiwa)
    N, n = 3, iiwa.dof
    out = dict(q=np.empty((N, n)), status=np.empty(N, dtype=np.int64), it=np.empty(N, dtype=np.int64),
               restarts=np.empty(N, dtype=np.int64), pe=np.empty(N), re=np.empty(N))
    K.solve_many(np.ascontiguousarray(q0s), np.ascontiguousarray(Tts), c.v, c.w, c.M, c.lo, c.hi, c.mid,
                 c.half_range, q_rest, K.DLS, p, 60, 2, pool, out["q"], out["status"], out["it"],
                 out["restarts"], out["pe"], out["re"])
    for i in range(N):
        want = ref.solve(q0s[i], Tts[i], K.DLS, p, 60, max_restarts=2, pool=pool, pool_start=7 * i, q_rest=q_rest)
        assert (out["status"][i], out["it"][i], out["restarts"][i]) == (want["status"], want["it"], want["restarts"])
        np.testing.assert_allclose(out["q"][i], want["q"], rtol=0, atol=1e-9)
        assert out["pe"][i] == pytest.approx(want["pe"], rel=1e-6, abs=1e-12)
        assert out["re"][i] == pytest.approx(want["re"], rel=1e-6, abs=1e-11)
    assert list(out["status"]) == [K.CONVERGED, K.LOCAL_MINIMUM, K.LOCAL_MINIMUM]


# ---- the fast validity checks -------------------------------------------------------------


def _rigid_reference(T, atol):
    """The definition: finite, last row (0, 0, 0, 1), RᵀR = I and det R > 0, each within atol."""
    T = np.asarray(T, float)
    if not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(np.all(np.abs(T[3] - [0, 0, 0, 1]) <= atol) and np.all(np.abs(R.T @ R - np.eye(3)) <= atol)
                and np.linalg.det(R) > 0)


def test_rigid_ok_is_the_definition_at_every_entry():
    """Each entry of a rigid T pushed by ±0.5·atol, ±2·atol and NaN/inf, a reflection, and a
    rotation part scaled just inside and outside the tolerance: the kernel agrees with the
    definition (numpy) in every case, and both answers occur."""
    T0 = np.eye(4)
    T0[:3, :3] = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    T0[:3, 3] = [0.4, -0.2, 0.9]
    atol = 1e-6
    cases = [T0]
    for a in range(4):
        for b in range(4):
            for d in (0.5 * atol, -0.5 * atol, 3 * atol, -3 * atol, np.nan, np.inf, -np.inf):
                T = T0.copy()
                T[a, b] += d
                cases.append(T)
    mirror = T0.copy()
    mirror[:3, 0] *= -1
    cases.append(mirror)
    for s in (1 + 0.4 * atol, 1 + 0.6 * atol, 1 - 0.6 * atol):  # RᵀR = s² I: off by ≈ 2(s − 1)
        T = T0.copy()
        T[:3, :3] *= s
        cases.append(T)
    answers = [bool(K.rigid_ok(np.ascontiguousarray(T), atol)) for T in cases]
    assert answers == [_rigid_reference(T, atol) for T in cases]
    assert 20 < sum(answers) < len(cases) - 20


def test_rigid_ok_tells_rotations_from_reflections():
    """60 random rotations and the 24 signed permutation matrices of det +1 pass, the same
    matrices with one axis mirrored (det −1, still orthonormal) fail: the determinant's sign
    is read correctly for general rotations and for those with entries of exactly ±1."""
    import itertools

    perms = [np.eye(3)[list(p)] * np.array(s)[:, None] for p in itertools.permutations(range(3))
             for s in itertools.product((1.0, -1.0), repeat=3)]
    rots = list(Rotation.random(60, random_state=9).as_matrix()) + [P for P in perms if np.linalg.det(P) > 0]
    assert len(rots) == 84
    for k, R in enumerate(rots):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = [0.1 * k, -0.2, 0.3]
        assert K.rigid_ok(T, 1e-9)
        T[:3, k % 3] *= -1.0
        assert not K.rigid_ok(T, 1e-9)


def test_rigid_ok_accepts_deviations_of_exactly_atol():
    """The tolerance is inclusive (|deviation| ≤ atol passes): each last-row entry off by
    exactly atol = 2⁻²⁰, an off-diagonal of RᵀR equal to atol (R = I + x E_ab, x = atol), and
    a diagonal one (R_aa = s, atol = s² − 1 computed exactly), each at its boundary."""
    atol = 2.0**-20
    for b in range(4):
        T = np.eye(4)
        T[3, b] += atol  # 1 + 2⁻²⁰ − 1 is 2⁻²⁰ exactly
        assert K.rigid_ok(T, atol) and not K.rigid_ok(T, atol * (1 - 1e-6))
    for a in range(3):
        for b in range(3):
            T = np.eye(4)
            if a == b:
                T[a, a] = 1.0 + 2.0**-21
                tol = T[a, a] * T[a, a] - 1.0  # 2⁻²⁰ + 2⁻⁴², no rounding
            else:
                T[a, b] = atol  # (RᵀR)_ab = x, (RᵀR)_bb − 1 = x² ≪ atol
                tol = atol
            assert K.rigid_ok(T, tol) and not K.rigid_ok(T, tol * (1 - 1e-6))


def test_q_ok_is_the_definition_at_every_bound(iiwa):
    c = model_constants(iiwa)
    tol = 1e-3
    cases = [c.mid.copy()]
    for j in range(iiwa.dof):
        for base, d in ((c.lo[j], -0.5 * tol), (c.lo[j], -2 * tol), (c.hi[j], 0.5 * tol), (c.hi[j], 2 * tol),
                        (c.lo[j], -tol), (c.hi[j], tol), (np.nan, 0.0), (np.inf, 0.0)):
            q = c.mid.copy()
            q[j] = base + d
            cases.append(q)
    want = [bool(np.all(np.isfinite(q)) and np.all(q >= c.lo - tol) and np.all(q <= c.hi + tol)) for q in cases]
    assert [bool(K.q_ok(q, c.lo, c.hi, tol)) for q in cases] == want
    assert 20 < sum(want) < len(cases) - 10
