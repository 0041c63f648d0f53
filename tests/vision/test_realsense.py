"""RealSenseSource end to end without a camera: synthetic colour + depth frames recorded through
a pyrealsense2 software device into a .db3 file, played back through a normal pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from labarm.errors import InputError
from labarm.lie import make_transform, matrix_from_rpy, rotation_distance
from labarm.vision import Intrinsics, PlanarPoseEstimator, RealSenseSource
from labarm.vision.synthetic import SceneGenerator, SceneOptions, photo

try:
    import pyrealsense2  # noqa: F401
except ImportError as exc:  # the wheel is missing, or libusb-1.0 is (Debian: libusb-1.0-0)
    pytest.skip(f"pyrealsense2 cannot load ({exc}); it needs the system library libusb-1.0", allow_module_level=True)

K = Intrinsics(383.2, 382.7, 318.4, 241.9, 640, 480)  # a D435-like colour camera
SIZE_M = (0.15, 0.21)
CLEAN = SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 0), p_blur=0.0, noise_sigma_range=(1.0, 1.0), p_depth_hole=0.0, depth_noise_k=0.0)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    rng = np.random.default_rng(7)
    tmpl = photo("astronaut")
    gen = SceneGenerator({"book": (tmpl, SIZE_M)}, rng, K=K, options=CLEAN)
    poses = [make_transform(matrix_from_rpy(np.radians([170 + 5 * i, 10 - 4 * i, 3 * i])), [0.02 * i - 0.03, 0.01, 0.45 + 0.03 * i]) for i in range(4)]
    frames = [gen.frame("book", T_cam_obj=T) for T in poses]
    path = RealSenseSource.write_recording(tmp_path_factory.mktemp("rs") / "synthetic.db3", frames, K, depth_scale_m=0.0001)
    return path, frames, tmpl


def test_playback_frames_are_aligned_metres_with_the_colour_intrinsics(recorded):
    path, frames, _ = recorded
    src = RealSenseSource(recording=path)
    with src:
        assert np.allclose(src.intrinsics.K, K.K, atol=1e-4) and src.intrinsics.size == K.size  # float32 in librealsense
        assert src.depth_scale_m == pytest.approx(0.0001, rel=1e-6)
        got = list(src)
    assert len(got) >= len(frames) - 1
    by_t = {round(f.t_s * 30): f for f in got}
    for i, want in enumerate(frames):
        f = by_t.get(i + 1)
        if f is None:
            continue
        assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
        assert np.array_equal(f.rgb, want.rgb)
        assert f.depth_m.dtype == np.float32
        ok = (want.depth_m > 0) & np.isfinite(want.depth_m) & (f.depth_m > 0)
        assert ok.mean() > 0.9
        err = np.abs(f.depth_m[ok] - want.depth_m[ok])
        # 0.1 mm units, rounded; rs.align splats each depth pixel's footprint, so some pixels take a
        # neighbour's depth (measured: 95-96 % exact, 96.8-98.7 % within 1.1 mm; the rest at depth edges)
        assert np.mean(err <= 0.00005 + 1e-6) > 0.9 and np.mean(err <= 0.0011) > 0.95
        assert f.intrinsics is src.intrinsics


def test_pose_estimator_finds_the_object_in_the_playback(recorded):
    path, frames, tmpl = recorded
    est = None
    with RealSenseSource(recording=path) as src:
        est = PlanarPoseEstimator(tmpl, SIZE_M, src.intrinsics)
        got = {round(f.t_s * 30): f for f in src}
    checked = 0
    for i, want in enumerate(frames):
        f = got.get(i + 1)
        if f is None:
            continue
        r = est.estimate(f.rgb, f.depth_m)
        assert r.found, r.reason
        assert np.linalg.norm(r.T_cam_obj[:3, 3] - want.T_cam_obj[:3, 3]) < 0.003  # 3 mm at 0.45-0.54 m
        assert np.degrees(rotation_distance(r.T_cam_obj[:3, :3], want.T_cam_obj[:3, :3])) < 1.0
        checked += 1
    assert checked >= 3


def test_recording_errors_name_the_problem(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        RealSenseSource(recording=tmp_path / "none.db3")
    with pytest.raises(InputError, match=".db3"):
        RealSenseSource.write_recording(tmp_path / "x.bag", [], K)
