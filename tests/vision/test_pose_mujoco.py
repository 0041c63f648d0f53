"""labarm.vision.pose: the estimator on frames rendered by MuJoCo (the simulator's renderer, used here directly as
an independent oracle): a textured slab at known poses, RGB uint8 and depth float32 metres
from ``mujoco.Renderer``, camera intrinsics from ``Intrinsics.from_fov``."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labarm.lie import matrix_from_rpy, rotation_distance
from labarm.vision import Intrinsics, PlanarPoseEstimator, PlanarTracker
from labarm.vision.synthetic import photo

mujoco = pytest.importorskip("mujoco")

W, H, FOVY = 640, 480, 55.0
SW, SH, HALF_T = 0.18, 0.12, 0.001  # face size (m) and half-thickness of the slab


def _xml(texdir, poses):
    # slab symmetric about z = 0 so MuJoCo's mesh re-centring leaves it in place; the printed
    # face is z = +HALF_T with texcoords (0, 1) at the top-left corner (MuJoCo's v runs upward)
    v = (f"{-SW/2} {-SH/2} {HALF_T}  {SW/2} {-SH/2} {HALF_T}  {SW/2} {SH/2} {HALF_T}  {-SW/2} {SH/2} {HALF_T}  "
         f"{-SW/2} {-SH/2} {-HALF_T}  {SW/2} {-SH/2} {-HALF_T}  {SW/2} {SH/2} {-HALF_T}  {-SW/2} {SH/2} {-HALF_T}")
    faces = "0 1 2  0 2 3  4 6 5  4 7 6  0 4 5  0 5 1  1 5 6  1 6 2  2 6 7  2 7 3  3 7 4  3 4 0"
    tc = "0 1  1 1  1 0  0 0  0 0  0 0  0 0  0 0"
    geoms = ""
    for i, (R, p) in enumerate(poses):
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())
        geoms += (f'<body name="b{i}" pos="{p[0]} {p[1]} {p[2]}" quat="{q[0]} {q[1]} {q[2]} {q[3]}">'
                  f'<geom name="g{i}" type="mesh" mesh="slab" material="m"/></body>')
    return f"""<mujoco><compiler texturedir="{texdir}"/>
    <visual><global offwidth="{W}" offheight="{H}"/><map znear="0.05" zfar="20"/>
      <headlight ambient="0.9 0.9 0.9" diffuse="0.1 0.1 0.1" specular="0 0 0"/></visual>
    <asset><texture name="t" type="2d" file="t.png"/><material name="m" texture="t" specular="0" shininess="0"/>
      <texture name="floor" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.5 0.5 0.45" width="256" height="256"/>
      <material name="fm" texture="floor" texrepeat="8 8"/>
      <mesh name="slab" vertex="{v}" face="{faces}" texcoord="{tc}"/></asset>
    <worldbody><camera name="c" pos="0 0 0" fovy="{FOVY}"/>
      <geom type="plane" size="3 3 0.1" pos="0 0 -1.8" material="fm"/>{geoms}</worldbody></mujoco>"""


def _render(tmp_path, R, p):
    tex = cv2.resize(photo("chelsea"), (360, 240), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(tmp_path / "t.png"), cv2.cvtColor(tex, cv2.COLOR_RGB2BGR))
    m = mujoco.MjModel.from_xml_string(_xml(str(tmp_path), [(R, p)]))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    try:
        r = mujoco.Renderer(m, H, W)
    except Exception as exc:  # no GL context on this machine
        pytest.skip(f"MuJoCo offscreen rendering unavailable: {exc}")
    r.update_scene(d, camera="c")
    rgb = r.render().copy()
    r.enable_depth_rendering()
    r.update_scene(d, camera="c")
    depth = r.render().astype(np.float32)
    r.close()
    # ground truth from MuJoCo: the face frame = body frame shifted by HALF_T along its z; the
    # camera sits at the world origin with MuJoCo's (x right, y up, z back) axes → OpenCV flips y, z
    R_w = d.xmat[1].reshape(3, 3)
    p_w = d.xpos[1] + R_w[:, 2] * HALF_T
    F = np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = F @ R_w, F @ p_w
    return tex, rgb, depth, T


# Bounds per pose ≈ 1.2× the worst of 8 FLANN index seeds (FeatureMatcher(seed=0…7); the
# pipeline is deterministic for one seed, so these cover the choice of seed, not luck):
# fused mm / fused ° / RGB-only mm — measured maxima 0.344 / 0.015 / 0.473, 0.546 / 0.154 / 1.372
# (the 60° tilt at 0.75 m without affine views), 0.304 / 0.036 / 0.345; the tracker ≤ 0.403 mm.
@pytest.mark.parametrize("rpy, p, fused_mm, fused_deg, rgb_mm", [
    ((0.5, 0.3, 0.4), (0.03, 0.02, -0.6), 0.42, 0.05, 0.57),
    ((0.9, -0.4, 2.5), (-0.08, 0.05, -0.75), 0.66, 0.19, 1.65),  # ~60° tilt
    ((0.1, 0.2, -1.2), (0.1, -0.06, -0.4), 0.37, 0.05, 0.42),
])
def test_pose_on_mujoco_render(tmp_path, rpy, p, fused_mm, fused_deg, rgb_mm):
    R = matrix_from_rpy(np.array(rpy))
    tex, rgb, depth, T = _render(tmp_path, R, np.array(p))
    K = Intrinsics.from_fov(W, H, math.radians(FOVY))
    fused = PlanarPoseEstimator(tex, (SW, SH), K).estimate(rgb, depth)
    assert fused.found, fused.reason
    assert fused.depth_used
    # Without template_to_object's +0.5 px on x the fused error of the second pose is 0.68 mm,
    # the tracker's 0.61 mm: both bounds below catch it.
    # (These renders keep a +0.14 to +0.36 mm offset along the object's x in every pose, with
    # and without depth; the seeded synthetic frames of test_pose.py show none, so the bias
    # check lives there.)
    assert np.linalg.norm(fused.T_cam_obj[:3, 3] - T[:3, 3]) < fused_mm * 1e-3
    assert math.degrees(rotation_distance(fused.T_cam_obj[:3, :3], T[:3, :3])) < fused_deg
    rgb_only = PlanarPoseEstimator(tex, (SW, SH), K, pose_method="pnp", affine_tilts=()).estimate(rgb, None)
    assert rgb_only.found
    assert np.linalg.norm(rgb_only.T_cam_obj[:3, 3] - T[:3, 3]) < rgb_mm * 1e-3
    assert math.degrees(rotation_distance(rgb_only.T_cam_obj[:3, :3], T[:3, :3])) < 0.4  # measured ≤ 0.321° over the seeds
    tracker = PlanarTracker(PlanarPoseEstimator(tex, (SW, SH), K, affine_tilts=()))
    for k in range(3):  # a static object: detection then tracking frames agree with the truth
        r = tracker.update(rgb, depth, k / 30)
        assert r.found and np.linalg.norm(r.T_cam_obj[:3, 3] - T[:3, 3]) < 0.5e-3
    assert r.mode == "track"
