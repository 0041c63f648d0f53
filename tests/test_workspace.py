"""Workspace analysis: reference points and Jacobians vs kinematics and finite differences,
reach vs the analytic bound, voxel volume vs exact volumes, plots and the CLI."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from labarm import cli, kinematics
from labarm import workspace as ws
from labarm.errors import InputError, ModelError
from labarm.robots import HAND_E_TCP_Z_M

A_UPPER, B_FORE = 0.42, 0.40  # datasheet: axis 2 → axis 4, axis 4 → axis 6
R_MAX = A_UPPER + B_FORE
R_MIN = math.sqrt(A_UPPER**2 + B_FORE**2 + 2 * A_UPPER * B_FORE * math.cos(math.radians(120)))


def test_reference_points_of_the_iiwa(iiwa, iiwa_hand_e):
    np.testing.assert_allclose(ws.wrist_centre_in_flange(iiwa), [0, 0, -0.126], atol=1e-12)
    np.testing.assert_allclose(ws.shoulder_point(iiwa), [0, 0, 0.36], atol=1e-12)
    np.testing.assert_allclose(ws.reference_offset(iiwa_hand_e, "tcp"), [0, 0, HAND_E_TCP_Z_M], atol=1e-12)
    np.testing.assert_allclose(ws.reference_offset(iiwa, "flange"), 0.0)


def test_wrist_is_joint_frame_6_origin(iiwa, rng):
    q = iiwa.random_q(rng, 200)
    p, _ = ws.point_kinematics(iiwa, q, "wrist")
    np.testing.assert_allclose(p, kinematics.link_frames(iiwa, q)[:, 6, :3, 3], atol=1e-12)


def test_point_jacobians_match_kinematics(iiwa_hand_e, rng):
    q = iiwa_hand_e.random_q(rng, (4, 25))
    p, J = ws.point_kinematics(iiwa_hand_e, q, "flange")
    assert p.shape == (4, 25, 3) and J.shape == (4, 25, 6, 7)
    np.testing.assert_allclose(J, kinematics.jacobian_point(iiwa_hand_e, q, frame="flange"), atol=1e-12)
    np.testing.assert_allclose(p, kinematics.fk(iiwa_hand_e, q, frame="flange")[..., :3, 3], atol=1e-12)
    p, J = ws.point_kinematics(iiwa_hand_e, q, "tcp")
    np.testing.assert_allclose(J, kinematics.jacobian_point(iiwa_hand_e, q, frame="tool"), atol=1e-12)
    np.testing.assert_allclose(p, kinematics.fk(iiwa_hand_e, q, frame="tool")[..., :3, 3], atol=1e-12)


def test_wrist_jacobian_by_finite_differences(iiwa, rng):
    eps = 1e-6
    for q in iiwa.random_q(rng, 10):
        _, J = ws.point_kinematics(iiwa, q, "wrist")
        cols = []
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            cols.append((ws.point_kinematics(iiwa, q + dq, "wrist")[0] - ws.point_kinematics(iiwa, q - dq, "wrist")[0]) / (2 * eps))
        np.testing.assert_allclose(J[:3], np.array(cols).T, atol=1e-8)
        # the wrist centre does not move with joints 5–7
        np.testing.assert_allclose(J[:3, 4:], 0.0, atol=1e-12)
        np.testing.assert_allclose(J[3:], kinematics.jacobian_space(iiwa, q)[3:], atol=1e-12)


_ENTRIES = st.floats(-2, 2).map(lambda x: 0.0 if abs(x) < 1e-6 else x)  # no sub-1e-6 scales: σ² would underflow


@given(arrays(np.float64, (5, 3, 7), elements=_ENTRIES) | arrays(np.float64, (5, 6, 7), elements=_ENTRIES))
def test_jacobian_measures_match_svd(J):
    w, k = ws.jacobian_measures(J)
    s = np.linalg.svd(J, compute_uv=False)
    np.testing.assert_allclose(w, np.prod(s, axis=-1), rtol=1e-6, atol=1e-6 * max(1.0, float(s.max()) ** J.shape[-2]))
    ok = s[..., -1] > 1e-3 * s[..., 0]
    np.testing.assert_allclose(k[ok], s[ok, 0] / s[ok, -1], rtol=1e-6)
    assert np.all(k[~ok] > 500)


def test_jacobian_measures_at_a_singularity(iiwa):
    # stretched arm (q4 = 0): the wrist cannot move along the arm
    w, k = ws.jacobian_measures(ws.point_kinematics(iiwa, np.zeros(7), "wrist")[1][:3])
    assert w == pytest.approx(0.0, abs=1e-12)
    assert k > 1e6
    with pytest.raises(InputError, match="m ≤ n"):
        ws.jacobian_measures(np.zeros((7, 3)))


def test_wrist_distance_is_the_law_of_cosines(iiwa, rng):
    """r(shoulder → wrist) depends on q4 alone: r² = a² + b² + 2ab cos q4, per sample."""
    q = iiwa.random_q(rng, 20_000)
    p, _ = ws.point_kinematics(iiwa, q, "wrist")
    r = np.linalg.norm(p - [0, 0, 0.36], axis=1)
    np.testing.assert_allclose(r, np.sqrt(A_UPPER**2 + B_FORE**2 + 2 * A_UPPER * B_FORE * np.cos(q[:, 3])), atol=1e-12)


def test_reach_never_exceeds_the_analytic_bound(iiwa):
    a = ws.analyze_workspace(iiwa, 60_000, np.random.default_rng(1), point="wrist", voxel_m=0.08)
    s = a.summary
    assert s["max_reach_m"] <= R_MAX + 1e-12
    assert s["max_reach_m"] > R_MAX - 1e-3  # q4 near 0 is common; r falls off as 0.1·q4²
    assert s["min_reach_m"] >= R_MIN - 1e-12
    assert s["min_reach_m"] < R_MIN + 5e-3
    assert s["max_reach_from_base_m"] <= 0.36 + R_MAX + 1e-12
    assert s["max_horizontal_reach_m"] <= R_MAX + 1e-12
    assert s["samples"] == 60_000
    fl = ws.analyze_workspace(iiwa, 20_000, np.random.default_rng(1), point="flange", voxel_m=0.1).summary
    assert R_MAX < fl["max_reach_m"] <= R_MAX + 0.126 + 1e-12


def test_samples_do_not_depend_on_chunk_size(iiwa):
    a = ws.sample_workspace(iiwa, 2_500, np.random.default_rng(3), chunk_size=1_000)
    b = ws.sample_workspace(iiwa, 2_500, np.random.default_rng(3), chunk_size=100_000)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.condition_6d, b.condition_6d)
    calls = []
    ws.sample_workspace(iiwa, 2_500, np.random.default_rng(3), chunk_size=1_000, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(1000, 2500), (2000, 2500), (2500, 2500)]


def test_voxel_volume_of_a_ball_and_a_box(rng):
    """Dense uniform samples of a ball of radius 0.5 m: the raw occupancy over-counts by
    about area · voxel / 2, the boundary-corrected count stays within the documented bias
    (+2 % at 40 voxels per diameter, +6 % at 20)."""
    u = rng.normal(size=(400_000, 3))
    pts = 0.5 * u / np.linalg.norm(u, axis=1, keepdims=True) * rng.random((400_000, 1)) ** (1 / 3)
    exact = 4 / 3 * math.pi * 0.5**3
    fine, coarse = ws.voxel_volume(pts, 0.025), ws.voxel_volume(pts, 0.05)
    assert fine.volume_m3 == pytest.approx(exact, rel=0.03)
    assert exact < fine.volume_m3 < coarse.volume_m3 < 1.08 * exact
    assert coarse.occupied_m3 > 1.15 * exact
    surface_bias = 4 * math.pi * 0.5**2 * 0.05 / 2 / exact
    assert coarse.occupied_m3 / exact - 1 == pytest.approx(surface_bias, rel=0.35)
    assert coarse.n_points == 400_000 and 0 < coarse.n_boundary < coarse.n_occupied
    box = rng.uniform([0.0, 0.0, 0.0], [0.6, 0.3, 0.2], size=(200_000, 3))
    assert ws.convex_hull_volume(box) == pytest.approx(0.036, rel=0.01)
    assert ws.convex_hull_volume(pts) == pytest.approx(exact, rel=0.01)
    assert ws.convex_hull_volume(np.zeros((3, 3))) == 0.0


def test_srs_wrist_volume_limits():
    shell = 4 / 3 * math.pi * (R_MAX**3 - R_MIN**3)
    assert ws.srs_wrist_volume(A_UPPER, B_FORE, math.pi, math.radians(120)) == pytest.approx(shell, rel=1e-9)
    full = 4 / 3 * math.pi * (R_MAX**3 - abs(A_UPPER - B_FORE) ** 3)
    assert ws.srs_wrist_volume(A_UPPER, B_FORE, math.pi, math.pi) == pytest.approx(full, rel=1e-6)
    v = ws.srs_wrist_volume(A_UPPER, B_FORE, math.radians(120), math.radians(120))
    assert 1.8 < v < shell


def test_wrist_set_matches_the_srs_description(iiwa, rng):
    """The shape srs_wrist_volume integrates, checked on FK samples: at distance r from the
    shoulder the wrist reaches polar angles up to min(π, 120° + α(r)) from the vertical, and
    every azimuth."""
    q = iiwa.random_q(rng, 200_000)
    p, _ = ws.point_kinematics(iiwa, q, "wrist")
    d = p - [0, 0, 0.36]
    r = np.linalg.norm(d, axis=1)
    theta = np.arccos(np.clip(d[:, 2] / r, -1, 1))
    phi = np.arctan2(d[:, 1], d[:, 0])

    def theta_max(rr):
        alpha = np.arccos(np.clip((A_UPPER**2 + rr**2 - B_FORE**2) / (2 * A_UPPER * rr), -1, 1))
        return np.minimum(np.pi, math.radians(120) + alpha)

    edges = np.linspace(R_MIN, R_MAX, 9)
    for r0, r1 in zip(edges[:-1], edges[1:]):
        sel = (r >= r0) & (r < r1)
        assert theta[sel].max() <= theta_max(r0) + 1e-9
        assert theta[sel].max() >= theta_max(r1) - 0.03
        assert theta[sel].min() < 0.1
        assert np.all(np.histogram(phi[sel], bins=36, range=(-np.pi, np.pi))[0] > 0)


def test_volume_converges_to_the_exact_wrist_volume(iiwa):
    """Monte Carlo voxel volume of the wrist point vs the exact SRS integral (1.884 m³)."""
    exact = ws.srs_wrist_volume(A_UPPER, B_FORE, float(iiwa.q_upper[1]), float(iiwa.q_upper[3]))
    s = ws.sample_workspace(iiwa, 240_000, np.random.default_rng(7))
    conv = ws.volume_convergence(s.positions, voxel_m=0.05, voxel_sizes_m=(0.05, 0.1), n_halvings=3)
    vols = [r["volume_m3"] for r in conv["vs_samples"]]
    steps = np.diff(vols)
    assert np.all(steps > 0) and np.all(np.diff(steps) < 0)  # increasing, with shrinking increments
    assert conv["converged"] == (abs(conv["relative_change_last_doubling"]) <= 0.02)
    assert vols[-1] == pytest.approx(exact, rel=0.05)
    assert ws.convex_hull_volume(s.positions) > exact  # the hull fills the hollow
    raw = [r["occupied_m3"] for r in conv["vs_voxel"]]
    assert raw[1] > raw[0] > exact  # raw occupancy grows with the voxel


def test_section_grid_by_hand():
    P = np.array([[0.01, 0.0, 0.01], [0.03, 0.0, 0.01], [0.11, 0.01, 0.05], [0.11, 0.5, 0.05], [0.09, -0.02, 0.09]])
    v = np.array([1.0, 3.0, 5.0, 100.0, 7.0])
    g, xe, ze = ws.section_grid(P, v, cell_m=0.04, half_width_m=0.03, stat="max")
    np.testing.assert_allclose(xe[0], 0.0)
    np.testing.assert_allclose(ze[0], 0.0)
    assert g[0, 0] == 3.0 and g[2, 1] == 5.0 and g[2, 2] == 7.0  # the y = 0.5 sample is outside the slab
    assert np.isnan(g[1, 1])
    gm, _, _ = ws.section_grid(P, v, cell_m=0.04, stat="mean")
    assert gm[0, 0] == 2.0
    gc, _, _ = ws.section_grid(P, v, cell_m=0.04, stat="count")
    assert np.nansum(gc) == 4


def test_bad_arguments_raise_clear_errors(iiwa, rng):
    with pytest.raises(InputError, match="n_samples.*≥ 1"):
        ws.sample_workspace(iiwa, -5, rng)
    with pytest.raises(InputError, match="n_samples"):
        ws.sample_workspace(iiwa, 2.5, rng)
    with pytest.raises(InputError, match=r"point: expected one of \('wrist', 'flange', 'tcp'\), got 'elbow'"):
        ws.sample_workspace(iiwa, 10, rng, point="elbow")
    with pytest.raises(InputError, match="no tool"):
        ws.sample_workspace(iiwa, 10, rng, point="tcp")
    with pytest.raises(InputError, match="rng"):
        ws.sample_workspace(iiwa, 10, 42)
    with pytest.raises(InputError, match="voxel_m"):
        ws.voxel_volume(np.zeros((3, 3)), -0.1)
    with pytest.raises(InputError, match="points"):
        ws.voxel_volume(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="singular_condition"):
        ws.analyze_workspace(iiwa, 10, rng, singular_condition=0.5)
    with pytest.raises(InputError, match="stat"):
        ws.section_grid(np.zeros((2, 3)), np.zeros(2), stat="median")


def test_wrist_needs_meeting_axes():
    from labarm.robot import JointSpec, chain_model

    j = [JointSpec(f"j{i}", "revolute", (0.0, 0.1 * i, 0.2), (0.0, 0.0, 0.0), ax, -1.0, 1.0, 1.0) for i, ax in
         enumerate([(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 0, 1)])]
    with pytest.raises(ModelError, match="do not meet"):
        ws.wrist_centre_in_flange(chain_model("offset_wrist", j))


def test_cli_json_and_plots(tmp_path, capsys):
    out = tmp_path / "ws"
    rc = cli.main(["workspace", "--samples", "20000", "--voxel", "0.08", "--out", str(out), "--json"])
    assert rc == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    for key in ("max_reach_m", "volume_m3", "voxel_m", "volume_convergence", "max_reach_from_base_m",
                "manipulability_pos", "manipulability_6d", "condition_6d", "near_singular", "plots", "analytic_volume_m3"):
        assert key in s
    assert s["point"] == "wrist" and s["samples"] == 20000 and s["voxel_m"] == 0.08
    assert 0.8 < s["max_reach_m"] <= R_MAX + 1e-12
    assert "sampling 20,000/20,000" in cap.err
    for name in ("workspace_views.png", "manipulability_xz.png", "volume_convergence.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert json.loads((out / "summary.json").read_text())["volume_m3"] == s["volume_m3"]


def test_cli_table_and_tcp(tmp_path, capsys):
    rc = cli.main(["workspace", "--point", "tcp", "--samples", "5000", "--voxel", "0.1", "--no-plots", "--out", str(tmp_path / "x")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "point: tcp" in text and "max reach from the shoulder" in text and "volume, boundary-corrected" in text
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--samples", "-5"], "expected a whole number of samples ≥ 1, got -5"),
        (["--samples", "many"], "expected a whole number of samples"),
        (["--point", "elbow"], "invalid choice: 'elbow'"),
        (["--voxel", "0"], "expected a positive number"),
    ],
)
def test_cli_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["workspace", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_tcp_without_tool(capsys):
    assert cli.main(["workspace", "--point", "tcp", "--tool", "none", "--no-plots"]) == 2
    assert "--point tcp needs a tool" in capsys.readouterr().err


# -- honest convergence, absurd voxels, the output folder (issue 11) ------------------------


def test_one_sample_is_not_converged(iiwa, rng):
    # used to report volume 0 and "converged" (the 1-point prefixes repeat: change 0 %)
    conv = ws.analyze_workspace(iiwa, 1, rng).summary["volume_convergence"]
    assert conv["relative_change_last_doubling"] == 0.0
    assert [r["samples"] for r in conv["vs_samples"]] == [1, 1, 1, 1, 1]
    assert conv["converged"] is False
    assert conv["reasons"] == [
        "1 sample(s): at least 1,000 are needed to judge convergence",
        "all points coincide: they span no volume to resolve",
        "100 % of the 1 occupied voxels are boundary voxels (at most 50 %): too few samples for the voxel, or a voxel too coarse for the shape",
        "the voxel volume 3.2e-05 m³ exceeds the convex hull volume 0 m³, its upper bound, by more than 2 %",
    ]


def test_coarse_voxel_is_not_converged(iiwa):
    P = ws.sample_workspace(iiwa, 20_000, np.random.default_rng(3)).positions
    hull = ws.convex_hull_volume(P)
    conv = ws.volume_convergence(P, voxel_m=1.0, voxel_sizes_m=(1.0,))
    vol = conv["vs_samples"][-1]["volume_m3"]
    assert vol > hull  # the voxel measures itself: more than the bound
    assert abs(conv["relative_change_last_doubling"]) <= 0.02  # the old criterion alone said "converged"
    assert conv["converged"] is False
    extent = float((P.max(axis=0) - P.min(axis=0)).max())
    assert conv["voxels_across"] == pytest.approx(extent)
    assert conv["reasons"][0] == f"voxel 1 m is coarse for points spanning {extent:.3g} m ({extent:.3g} voxels across, at least 20 needed: voxel ≤ {extent / 20:.3g} m)"
    assert f"the voxel volume {vol:.4g} m³ exceeds the convex hull volume {hull:.4g} m³, its upper bound, by more than 2 %" in conv["reasons"]


def test_dense_uniform_box_converges():
    # positive control: 400k uniform points in a 1 m cube at 4 cm voxels pass every check
    P = np.random.default_rng(5).uniform(0.013, 1.013, size=(400_000, 3))
    conv = ws.volume_convergence(P, voxel_m=0.04, voxel_sizes_m=(0.04,))
    assert conv["reasons"] == [] and conv["converged"] is True
    assert conv["voxels_across"] == pytest.approx(25.0, rel=1e-3)
    assert 0.2 < conv["boundary_fraction"] < 0.3  # ≈ 1 − (24/26)³ for a 26-voxel-wide grid
    assert abs(conv["relative_change_last_doubling"]) < 0.01
    vol, hull = conv["vs_samples"][-1]["volume_m3"], conv["convex_hull_volume_m3"]
    assert vol == pytest.approx(1.0, rel=0.01) and hull == pytest.approx(1.0, rel=0.01)
    assert hull < vol < 1.02 * hull  # slightly above the hull: why the hull check has a tolerance


def test_voxel_larger_than_the_reach_is_rejected(iiwa, rng):
    with pytest.raises(InputError) as exc:
        ws.analyze_workspace(iiwa, 10, rng, voxel_m=10.0)
    assert str(exc.value) == (
        f"voxel_m: 10 m is larger than the arm's reach (kuka_iiwa14_r820: chain length {iiwa.chain_length_m:.3f} m bounds it); "
        f"expected a voxel edge in (0, {iiwa.chain_length_m:.3f}] m, well below it for a meaningful volume (default 0.04 m)"
    )
    assert ws.check_voxel_size(iiwa, iiwa.chain_length_m) == iiwa.chain_length_m


def test_cli_voxel_10_is_an_error_before_sampling(capsys):
    assert cli.main(["workspace", "--samples", "20000", "--voxel", "10", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("labarm: error: --voxel: 10 m is larger than the arm's reach (kuka_iiwa14_r820: chain length 1.452 m")
    assert "sampling" not in err and err.count("\n") == 1


def test_cli_one_sample_says_not_converged(capsys):
    assert cli.main(["workspace", "--samples", "1", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "  converged (|change| ≤ 2 %)" in out and out.split("converged (|change| ≤ 2 %)")[1].split("\n")[0].strip() == "NO"
    assert "    not converged: 1 sample(s): at least 1,000 are needed to judge convergence" in out


def _out_path(case: str, tmp_path: Path) -> tuple[Path, str]:
    """(--out, the expected error line) for a file, a path under a file, an unwritable folder."""
    f = tmp_path / "a_file"
    if case == "file":
        return f, f"output folder '{f}' is an existing file, not a folder; give a folder path (it is created if missing)"
    if case == "under_file":
        return f / "sub", f"cannot create output folder '{f / 'sub'}': a part of the path is a file, not a folder"
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    if os.access(d, os.W_OK):  # root ignores permission bits; sysfs refuses even root
        d = Path("/sys/kernel")
        if not d.is_dir():
            pytest.skip("running as root without /sys: no unwritable folder to test with")
    return d, f"cannot write into output folder '{d}': Permission denied; give a folder you can write"


@pytest.mark.parametrize("case", ["file", "under_file", "unwritable"])
def test_cli_bad_out_fails_before_sampling(case, tmp_path, capsys):
    (tmp_path / "a_file").write_text("not a folder")
    out, message = _out_path(case, tmp_path)
    try:
        rc = cli.main(["workspace", "--samples", "50000", "--out", str(out)])
    finally:
        if (tmp_path / "ro").exists():
            (tmp_path / "ro").chmod(0o755)
    assert rc == 2
    # one line, and no "sampling ..." progress before it: the folder is checked first
    assert capsys.readouterr().err == f"labarm: error: {message}\n"
    assert (tmp_path / "a_file").read_text() == "not a folder"


def test_voxel_volume_refuses_an_edge_whose_volume_overflows():
    from labarm.errors import InputError
    from labarm.workspace import voxel_volume

    with pytest.raises(InputError, match=r"voxel_m: expected a voxel edge in \(0, 1000\] m"):
        voxel_volume(np.zeros((1, 3)), 5.643803094122362e102)  # found by tests/test_fuzz.py: h**3 overflowed
    assert voxel_volume(np.zeros((1, 3)), 1e3).occupied_m3 == pytest.approx(1e9)


def test_an_edge_too_small_for_int64_voxel_indices_is_refused(iiwa, rng):
    """Found by tests/test_fuzz.py: a 1e-300 m voxel put points 1 m out at index 1e300, which
    np.int64 wraps to -2**63 (an IndexError deep in numpy). Now an InputError naming the
    argument; the same for radial_profile's shell width."""
    from labarm.errors import InputError
    from labarm.workspace import radial_profile, sample_workspace, voxel_volume

    with pytest.raises(InputError, match=r"voxel_m: 1e-300 m is too small for points up to 1 m from the origin"):
        voxel_volume(np.array([[0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), 1e-300)
    assert voxel_volume(np.array([[0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), 0.5).occupied_m3 == pytest.approx(2 * 0.125)
    samples = sample_workspace(iiwa, 200, rng)
    with pytest.raises(InputError, match=r"bin_m: 1e-300 m is too small"):
        radial_profile(samples, 1e-300)
    assert sum(row["samples"] for row in radial_profile(samples, 0.05)) == 200
