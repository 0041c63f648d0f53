"""``labarm bench kinematics``: FK + Jacobian speed, labarm vs pinocchio in the same process.

    labarm bench kinematics [--n 100000] [--repeats 7] [--json]

Prints medians over repeats and the ratios the foundation issue sets as goals:
batched FK + point Jacobian throughput ≥ 2× a Python loop calling pinocchio, and one
FK + Jacobian call ≤ 50 µs.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

from labarm import kinematics
from labarm.robots import IIWA_REFERENCE_URDF, iiwa14


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def add_arguments(p) -> None:
    p.add_argument("--n", type=int, default=100_000, help="batch size (default 10^5)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--json", action="store_true")


def run(args) -> int:
    robot = iiwa14()
    rng = np.random.default_rng(0)
    Q = robot.random_q(rng, args.n)
    kinematics.fk_jacobian(robot, Q[:2], kind="point")  # compile / load numba cache

    single_q = Q[: min(args.n, 2000)]

    def ours_single():
        for q in single_q:
            kinematics.fk_jacobian(robot, q, kind="point")

    def ours_batch():
        kinematics.fk_jacobian(robot, Q, kind="point")

    def ours_fk_batch():
        kinematics.fk(robot, Q)

    res = {
        "n": args.n,
        "labarm_single_fk_jac_us": _median_time(ours_single, args.repeats) / len(single_q) * 1e6,
        "labarm_batch_fk_jac_s": _median_time(ours_batch, args.repeats),
        "labarm_batch_fk_s": _median_time(ours_fk_batch, args.repeats),
    }
    res["labarm_batch_configs_per_s"] = args.n / res["labarm_batch_fk_jac_s"]

    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    if pin is not None:
        model = pin.buildModelFromUrdf(str(IIWA_REFERENCE_URDF))
        data = model.createData()
        fid = model.getFrameId("lbr_iiwa_link_7")
        Qp = Q[: min(args.n, 20_000)]

        def pin_loop():
            for q in Qp:
                pin.computeJointJacobians(model, data, q)
                pin.framesForwardKinematics(model, data, q)
                pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)

        t = _median_time(pin_loop, args.repeats)
        res["pinocchio_loop_us_per_config"] = t / len(Qp) * 1e6
        res["pinocchio_loop_configs_per_s"] = len(Qp) / t
        res["ratio_batch_vs_pinocchio_loop"] = res["labarm_batch_configs_per_s"] / res["pinocchio_loop_configs_per_s"]
        res["ratio_single_vs_pinocchio_call"] = res["labarm_single_fk_jac_us"] / res["pinocchio_loop_us_per_config"]

    if args.json:
        json.dump(res, sys.stdout, indent=2)
        print()
        return 0
    print(f"FK + point Jacobian, KUKA iiwa 14, median of {args.repeats} runs")
    print(f"  labarm single call           {res['labarm_single_fk_jac_us']:8.2f} µs   (goal ≤ 50 µs)")
    print(f"  labarm batched N={args.n:<9d} {res['labarm_batch_fk_jac_s'] * 1e3:8.2f} ms = {res['labarm_batch_configs_per_s']:,.0f} configs/s")
    print(f"  labarm batched FK only       {res['labarm_batch_fk_s'] * 1e3:8.2f} ms")
    if "pinocchio_loop_us_per_config" in res:
        print(f"  pinocchio Python loop        {res['pinocchio_loop_us_per_config']:8.2f} µs/config = {res['pinocchio_loop_configs_per_s']:,.0f} configs/s")
        print(f"  ratio batched / pinocchio loop throughput: {res['ratio_batch_vs_pinocchio_loop']:.2f}×  (goal ≥ 2×)")
        print(f"  ratio single call / pinocchio call time:   {res['ratio_single_vs_pinocchio_call']:.2f}×")
    else:
        print("  pinocchio not installed: install the 'bench' extra for the side-by-side ratios")
    return 0
