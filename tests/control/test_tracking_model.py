"""labarm.bench.demo.tracking_model: the Cartesian loop model of docs/control.md ("Issue 17, second
pass") on a synthetic run — a point swinging ±3 cm along y at 0.5 Hz, exact estimates every 1/15 s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labarm.bench.demo import tracking_model


def swing_run(latency_s=0.075, amp=0.03, hz=0.5, dur=6.0, dt=0.01):
    t = np.round(np.arange(0.0, dur, dt), 9)
    P = np.zeros((len(t), 3))
    P[:, 0] = 0.6
    P[:, 1] = amp * np.sin(2 * math.pi * hz * t)
    frames = [(float(tc), P[i].copy()) for i, tc in enumerate(t) if i % 7 == 0]  # ≈ 14 frames/s on the 10 ms grid
    return {"truth": list(zip(t.tolist(), P)), "frames": frames, "latency_s": latency_s, "control_dt_s": dt}


def test_tracking_model_orders_the_estimators():
    """Measured: with the lead (accel_feedforward) and the target's true state the point follows
    the swing to 0.92 mm RMS (the lead is exact for a constant acceleration; a sine's jerk leaves
    τ²ω² = 10 % of the velocity); extrapolating the exact state over the 75 ms latency with a
    constant jerk 1.51 mm, with a constant acceleration 3.84 mm, and the tracking preset's
    quadratic filter on the frames 10.7 mm — the order measured in the simulator. Asserted with
    ≈ 30 % margins."""
    run = swing_run()
    kw = dict(lead=True, v_max_m_s=0.5, a_max_m_s2=2.0)
    truth = tracking_model(run, "truth", **kw)
    ca = tracking_model(run, "exact_ca", **kw)
    cj = tracking_model(run, "exact_cj", **kw)
    filt = tracking_model(run, "filter", **kw)
    assert truth["rmse_mm"] < 1.2, truth
    assert truth["rmse_mm"] < cj["rmse_mm"] < 2.0 < ca["rmse_mm"] < 5.0, (truth, cj, ca)
    assert filt["rmse_mm"] > 2.0 * ca["rmse_mm"], filt
    # without the lead the 100 ms velocity filter lags the swing: 4.75 mm
    lag = tracking_model(run, "truth", lead=False, v_max_m_s=0.5, a_max_m_s2=2.0)
    assert lag["rmse_mm"] > 4 * truth["rmse_mm"], lag
    # the jerk of the swing followed closely ≈ the swing's own, A·ω³ = 0.03·π³ ≈ 0.93 m/s³ (measured max 1.15)
    assert truth["jerk_max"] < 1.5, truth
    with pytest.raises(ValueError, match="estimator"):
        tracking_model(run, "magic")
