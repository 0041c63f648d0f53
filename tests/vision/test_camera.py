"""Camera model and frame I/O against OpenCV (projectPoints/undistortPoints) and MuJoCo's renderer."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm.errors import InputError
from labarm.vision import Intrinsics, back_project, load_rgbd, project, save_rgbd

K0 = Intrinsics(615.0, 612.0, 321.3, 238.7, 640, 480)
KD = Intrinsics(600.0, 600.0, 320.0, 240.0, 640, 480, (-0.12, 0.05, 0.001, -0.002, 0.0))

pts = st.tuples(st.floats(-0.5, 0.5), st.floats(-0.4, 0.4), st.floats(0.2, 3.0))


@given(pts)
def test_project_matches_opencv_and_back_project_inverts(p):
    p = np.array(p)
    for K in (K0, KD):
        uv = project(K, p)
        ref, _ = cv2.projectPoints(p[None], np.zeros(3), np.zeros(3), K.K, K.dist)
        np.testing.assert_allclose(uv, ref.reshape(2), atol=1e-6)
    q = back_project(K0, project(K0, p), p[2])
    np.testing.assert_allclose(q, p, atol=1e-9)
    q = back_project(KD, project(KD, p), p[2])
    np.testing.assert_allclose(q, p, atol=1e-6)  # iterative undistortion


def test_project_behind_camera_is_nan_and_batches():
    P = np.array([[[0.1, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    uv = project(K0, P)
    assert uv.shape == (1, 2, 2)
    assert np.isfinite(uv[0, 0]).all() and np.isnan(uv[0, 1]).all()
    np.testing.assert_allclose(uv[0, 0], [615.0 * 0.1 + 321.3, 238.7])


def test_intrinsics_validation_and_equality():
    assert Intrinsics(1, 2, 3, 4, 5, 6) == Intrinsics(1.0, 2.0, 3.0, 4.0, 5, 6, ())
    assert hash(K0) == hash(Intrinsics(**{k: v for k, v in K0.to_dict().items()}))
    with pytest.raises(InputError, match="fx"):
        Intrinsics(0, 1, 0, 0, 10, 10)
    with pytest.raises(InputError, match="width"):
        Intrinsics(1, 1, 0, 0, -3, 10)
    with pytest.raises(InputError, match="dist"):
        Intrinsics(1, 1, 0, 0, 10, 10, (0.1, 0.2, 0.3))
    with pytest.raises(InputError, match="fovy"):
        Intrinsics.from_fov(640, 480, 4.0)
    assert KD.dist.flags.writeable is False
    np.testing.assert_array_equal(K0.K, [[615, 0, 321.3], [0, 612, 238.7], [0, 0, 1]])


def test_from_file_json_yaml_ros_opencv(tmp_path):
    p = tmp_path / "k.json"
    KD.save(p)
    assert Intrinsics.from_file(p) == KD
    y = tmp_path / "k.yaml"
    KD.save(y)
    assert Intrinsics.from_file(y) == KD
    ros = tmp_path / "ros.yaml"
    ros.write_text("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                   "  data: [600, 0, 320, 0, 600, 240, 0, 0, 1]\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
                   "  data: [-0.12, 0.05, 0.001, -0.002, 0.0]\n")
    assert Intrinsics.from_file(ros) == KD
    fs = cv2.FileStorage(str(tmp_path / "cv.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", KD.K)
    fs.write("distortion_coefficients", KD.dist.reshape(1, -1))
    fs.release()
    assert Intrinsics.from_file(tmp_path / "cv.yaml") == KD
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"fx": 1}))
    with pytest.raises(InputError, match="width"):
        Intrinsics.from_file(bad)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="parse"):
        Intrinsics.from_file(bad)
    with pytest.raises(InputError, match="does not exist"):
        Intrinsics.from_file(tmp_path / "missing.json")
    with pytest.raises(InputError, match="extension"):
        Intrinsics.from_file(tmp_path / "cv.yaml").save(tmp_path / "x.txt") or Intrinsics.from_file(_touch(tmp_path / "x.txt"))


def _touch(p):
    p.write_text("x")
    return p


def test_scaled_keeps_pixel_centre_convention():
    K2 = K0.scaled(0.5)
    p = np.array([0.13, -0.07, 0.9])
    # a point's pixel in the half-size image = (pixel + 0.5) / 2 − 0.5
    np.testing.assert_allclose(project(K2, p), (project(K0, p) + 0.5) * 0.5 - 0.5, atol=1e-9)


def test_rgbd_png16_and_npy_roundtrip(tmp_path, rng):
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (48, 64)).astype(np.float32)
    depth[5:9, 5:9] = 0.0
    save_rgbd(rgb, depth, tmp_path / "c.png", tmp_path / "d.png")
    f = load_rgbd(tmp_path / "c.png", tmp_path / "d.png", depth_scale=0.001)
    np.testing.assert_array_equal(f.rgb, rgb)
    np.testing.assert_allclose(f.depth_m, depth, atol=0.0005 + 1e-6)
    assert (f.depth_m[5:9, 5:9] == 0).all()
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    np.save(tmp_path / "d.npy", depth)
    f2 = load_rgbd(tmp_path / "c.png", tmp_path / "d.npy")
    np.testing.assert_array_equal(f2.depth_m, depth)
    np.save(tmp_path / "small.npy", depth[:10])
    with pytest.raises(InputError, match="differs"):
        load_rgbd(tmp_path / "c.png", tmp_path / "small.npy")
    with pytest.raises(InputError, match="does not exist"):
        load_rgbd(tmp_path / "nope.png")


def test_from_fov_matches_mujoco_render():
    """Intrinsics.from_fov must describe the pinhole MuJoCo renders: a small sphere at a known
    camera-frame position appears (blob centroid) where project() puts it."""
    mujoco = pytest.importorskip("mujoco")
    W, H, fovy = 320, 240, 50.0
    p_cam = np.array([0.12, -0.05, 1.0])  # OpenCV optical frame
    # MuJoCo camera looks along −z with y up: optical (x, y, z) → mujoco (x, −y, −z)
    xml = f"""<mujoco><visual><global offwidth="{W}" offheight="{H}"/><headlight ambient="1 1 1" diffuse="0 0 0"/></visual>
    <worldbody><camera name="c" pos="0 0 0" fovy="{fovy}"/>
    <geom type="sphere" size="0.01" pos="{p_cam[0]} {-p_cam[1]} {-p_cam[2]}" rgba="1 1 1 1"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    try:
        r = mujoco.Renderer(m, H, W)
    except Exception as exc:  # no GL context on this machine
        pytest.skip(f"MuJoCo offscreen rendering unavailable: {exc}")
    r.update_scene(d, camera="c")
    img = r.render().astype(float).sum(-1)
    r.close()
    v, u = np.nonzero(img > 0.5 * img.max())
    w = img[v, u]
    centroid = np.array([np.sum(u * w) / w.sum(), np.sum(v * w) / w.sum()])
    K = Intrinsics.from_fov(W, H, math.radians(fovy))
    np.testing.assert_allclose(centroid, project(K, p_cam), atol=0.35)


def test_intrinsics_reject_principal_point_outside_and_implausible_aspect():
    """Issue 11: intrinsics for another image size or a mistyped fy are refused at construction."""
    with pytest.raises(InputError) as e:
        Intrinsics(615.0, 612.0, 321.3, 238.7, 320, 240)  # K0's principal point on a 320×240 image
    assert str(e.value) == ("cx: principal point 321.3 px lies outside the 320×240 px image; expected "
                            "−0.5 ≤ cx ≤ 319.5 (intrinsics for another image size?)")
    with pytest.raises(InputError, match=r"cy: principal point -3 px"):
        Intrinsics(615.0, 615.0, 100.0, -3.0, 320, 240)
    with pytest.raises(InputError, match=r"pixel aspect fy/fx = 10"):
        Intrinsics(61.5, 615.0, 159.5, 119.5, 320, 240)
    # the borders of the pixel-centre convention are allowed
    K = Intrinsics(300.0, 1200.0, -0.5, 239.5, 320, 240)
    assert (K.cx, K.cy, K.fy / K.fx) == (-0.5, 239.5, 4.0)


@pytest.mark.parametrize("row, what", [((0.0, 0.0, 0.0), "last row"), ((1e-3, 0.0, 1.0), "last row"),
                                       ((0.0, 0.0, 2.0), "last row")])
def test_singular_or_scaled_camera_matrix_is_refused(row, what):
    """Issue 11: from_matrix read only fx, fy, cx, cy, so a singular K (last row 0 0 0) became a
    valid camera; both entry points now check the whole matrix."""
    Kbad = K0.K.copy()
    Kbad[2] = row
    with pytest.raises(InputError, match=what):
        Intrinsics.from_matrix(Kbad, 640, 480)
    with pytest.raises(InputError, match=what):
        project(Kbad, [0.0, 0.0, 1.0])
    Kskew = K0.K.copy()
    Kskew[0, 1] = 2.0
    with pytest.raises(InputError, match="skew"):
        Intrinsics.from_matrix(Kskew, 640, 480)
    Knan = K0.K.copy()
    Knan[0, 2] = np.nan
    with pytest.raises(InputError, match="NaN"):
        Intrinsics.from_matrix(Knan, 640, 480)
    assert Intrinsics.from_matrix(K0.K, 640, 480) == K0


def test_from_file_non_utf8_and_folder_are_input_errors(tmp_path):
    """Issue 11: a Latin-1 file gave UnicodeDecodeError."""
    p = tmp_path / "k.json"
    p.write_bytes(b'{"fx": 615, "name": "cam\xe9ra"}')
    with pytest.raises(InputError) as e:
        Intrinsics.from_file(p)
    assert str(e.value) == f"intrinsics: {p} is not UTF-8 text (byte 0xe9 at offset 24)"
    with pytest.raises(InputError, match="is a folder"):
        Intrinsics.from_file(tmp_path)
    with pytest.raises(InputError, match=r"^--intrinsics: .* does not exist$"):
        Intrinsics.from_file(tmp_path / "missing.yaml", name="--intrinsics")
    # a value problem names the file
    p.write_text(json.dumps({"fx": 615, "fy": 615, "cx": 700, "cy": 239.5, "width": 640, "height": 480}))
    with pytest.raises(InputError, match=r"^intrinsics: '.*k.json': cx: principal point 700 px lies outside"):
        Intrinsics.from_file(p)


def test_load_rgbd_names_the_argument_and_checks_sizes(tmp_path):
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[10:20, 10:30] = 200
    save_rgbd(rgb, np.full((48, 64), 0.5, np.float32), tmp_path / "c.png", tmp_path / "d.png")
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(InputError, match=r"^--template: '.*missing.png' does not exist$"):
        load_rgbd(tmp_path / "missing.png", rgb_name="--template")
    with pytest.raises(InputError, match=r"^--rgb: OpenCV cannot decode '.*text.png' as an image"):
        load_rgbd(tmp_path / "text.png", rgb_name="--rgb")
    with pytest.raises(InputError, match=r"^--depth: '.*' is a folder, not an image file$"):
        load_rgbd(tmp_path / "c.png", tmp_path, depth_name="--depth")
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(InputError, match=r"^depth: cannot load '.*bad.npy' as a .npy array"):
        load_rgbd(tmp_path / "c.png", tmp_path / "bad.npy")
    with pytest.raises(InputError) as e:
        load_rgbd(tmp_path / "c.png", intrinsics=Intrinsics(60.0, 60.0, 31.5, 23.5, 32, 24))
    assert str(e.value) == "rgb: image is 64×48 px but the intrinsics are for 32×24 px"
    f = load_rgbd(tmp_path / "c.png", tmp_path / "d.png", intrinsics=Intrinsics(60.0, 60.0, 31.5, 23.5, 64, 48))
    assert f.rgb.shape == (48, 64, 3) and float(f.depth_m[0, 0]) == 0.5
