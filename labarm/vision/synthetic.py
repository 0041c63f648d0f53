"""Synthetic RGB-D frames of textured planar objects with exact ground truth.

The generator renders with homographies (exact for planes): every object is a textured
rectangle at a pose ``T_cam_obj``; the background is a photograph on a tilted plane behind it.
Layers are z-buffered; RGB gets lighting change (gain, bias, gradient, gamma), blur (Gaussian or
motion) and sensor noise; depth gets a RealSense-like model: σ_z = ``depth_noise_k`` · z²
(stereo disparity noise; 0.0015 m⁻¹ ≈ a D415 at 640×480), 1 mm quantization, holes (random
blobs, dropouts along depth edges, nothing beyond ``max_range_m``). Distractors are other
textured planes; occluders are untextured-ish blobs in front of the object; some frames have
no object at all.

Templates: real photographs bundled with scikit-image (``skimage.data``; never downloaded)
and procedural label-like textures (:func:`procedural_texture`).

Frames: OpenCV optical camera frame; object frame as in :mod:`labarm.vision.pose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from labarm.errors import InputError
from labarm.vision.camera import Intrinsics
from labarm.vision.homography import apply_homography, template_corners_px

__all__ = ["SyntheticFrame", "SceneOptions", "SceneGenerator", "procedural_texture", "photo",
           "PHOTOS", "default_intrinsics", "object_homography", "look_at_pose", "random_pose"]

PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "hubble_deep_field", "colorwheel")


def default_intrinsics(width: int = 640, height: int = 480) -> Intrinsics:
    """A RealSense-D435-like colour camera (fx = fy = 615 px at 640×480)."""
    s = width / 640.0
    return Intrinsics(615.0 * s, 615.0 * s, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def photo(name: str) -> np.ndarray:
    """A photograph bundled with scikit-image as (h, w, 3) uint8 RGB (never downloads)."""
    import skimage.data as sd

    if name not in PHOTOS:
        raise InputError(f"photo: unknown {name!r}; bundled photographs are {list(PHOTOS)}")
    img = getattr(sd, name)()
    if img.ndim == 2:
        img = np.stack([img] * 3, -1)
    return np.ascontiguousarray(img[..., :3].astype(np.uint8))


def procedural_texture(rng: np.random.Generator, width: int = 400, height: int = 280, kind: str = "label") -> np.ndarray:
    """A label-like texture (h, w, 3) uint8: coloured shapes, lines and text on a noisy base
    (``kind="label"``), or smooth coloured noise with blobs (``kind="noise"``)."""
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng: expected a numpy.random.Generator")
    base = rng.integers(0, 256, (max(2, height // 16), max(2, width // 16), 3)).astype(np.uint8)
    img = cv2.resize(base, (width, height), interpolation=cv2.INTER_CUBIC)
    img = cv2.addWeighted(img, 0.5, np.full_like(img, int(rng.integers(120, 230))), 0.5, 0)
    n_shapes = 25 if kind == "label" else 60
    for _ in range(n_shapes):
        col = tuple(int(c) for c in rng.integers(0, 256, 3))
        k = rng.integers(0, 4)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        r = int(rng.integers(4, max(6, min(width, height) // 6)))
        if k == 0:
            cv2.circle(img, (x, y), r, col, int(rng.choice([-1, 2, 3])), cv2.LINE_AA)
        elif k == 1:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(4, r + 5))), col, int(rng.choice([-1, 2])), cv2.LINE_AA)
        elif k == 2:
            pts = rng.integers(0, [width, height], (int(rng.integers(3, 6)), 2)).astype(np.int32)
            cv2.polylines(img, [pts], bool(rng.integers(0, 2)), col, int(rng.integers(1, 4)), cv2.LINE_AA)
        else:
            cv2.ellipse(img, (x, y), (r, max(3, r // 2)), float(rng.uniform(0, 180)), 0, 360, col, -1, cv2.LINE_AA)
    if kind == "label":
        letters = "ABCDEFGHJKLMNPQRSTUVWXYZ0123456789-%."
        for _ in range(int(rng.integers(6, 12))):
            txt = "".join(rng.choice(list(letters), int(rng.integers(3, 9))))
            col = tuple(int(c) for c in rng.integers(0, 120, 3))
            org = (int(rng.integers(0, max(1, width - 60))), int(rng.integers(15, height)))
            cv2.putText(img, txt, org, int(rng.choice([0, 2, 3, 4])), float(rng.uniform(0.5, 1.3)), col,
                        int(rng.integers(1, 3)), cv2.LINE_AA)
    return img


def object_homography(K, T_cam_obj, template_size_px, size_m) -> np.ndarray:
    """H (3, 3) mapping template pixels to image pixels for a plane at ``T_cam_obj``:
    H = K [r1 r2 t] A, with A the template-pixel → object-metre map of :mod:`labarm.vision.pose`."""
    w, h = template_size_px
    sw, sh = size_m
    A = np.array([[sw / w, 0.0, sw * (0.5 / w - 0.5)], [0.0, -sh / h, sh * (0.5 - 0.5 / h)], [0.0, 0.0, 1.0]])
    M = np.column_stack([T_cam_obj[:3, 0], T_cam_obj[:3, 1], T_cam_obj[:3, 3]])
    H = np.asarray(K, float) @ M @ A
    return H / H[2, 2]


def look_at_pose(p_cam, tilt_rad: float, tilt_dir_rad: float, inplane_rad: float) -> np.ndarray:
    """Object pose at camera-frame position ``p_cam`` whose face normal z is tilted by ``tilt_rad``
    away from the direction to the camera (about an axis at ``tilt_dir_rad``), then rotated by
    ``inplane_rad`` about its own z."""
    p = np.asarray(p_cam, float)
    to_cam = -p / np.linalg.norm(p)
    # frame with z = to_cam
    up = np.array([0.0, -1.0, 0.0])
    x0 = np.cross(up, to_cam)
    if np.linalg.norm(x0) < 1e-6:
        x0 = np.array([1.0, 0.0, 0.0])
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(to_cam, x0)
    R0 = np.column_stack([x0, y0, to_cam])
    axis = np.array([math.cos(tilt_dir_rad), math.sin(tilt_dir_rad), 0.0])
    Rt = cv2.Rodrigues(axis * tilt_rad)[0]
    Rz = cv2.Rodrigues(np.array([0.0, 0.0, inplane_rad]))[0]
    T = np.eye(4)
    T[:3, :3] = R0 @ Rt @ Rz
    T[:3, 3] = p
    return T


def random_pose(rng: np.random.Generator, K: Intrinsics, dist_range_m=(0.3, 1.0), max_tilt_rad=math.radians(60),
                margin_px: float = 60.0) -> np.ndarray:
    """A random object pose: depth uniform in ``dist_range_m``, centre uniformly in the image
    (``margin_px`` from the border), tilt uniform in [0, max_tilt] about a random axis,
    in-plane rotation uniform in [0, 2π)."""
    z = rng.uniform(*dist_range_m)
    u = rng.uniform(margin_px, K.width - 1 - margin_px)
    v = rng.uniform(margin_px, K.height - 1 - margin_px)
    p = np.array([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z])
    return look_at_pose(p, rng.uniform(0, max_tilt_rad), rng.uniform(0, 2 * math.pi), rng.uniform(0, 2 * math.pi))


@dataclass(frozen=True, eq=False)
class SyntheticFrame:
    """A rendered frame and its ground truth. ``T_cam_obj``/``corners_px`` are None when the
    target is absent; ``visible_fraction`` is the visible share of the target's face
    (inside the image and not occluded), 0 when absent."""

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    name: str
    T_cam_obj: np.ndarray | None
    corners_px: np.ndarray | None
    visible_fraction: float
    t_s: float = 0.0


@dataclass(frozen=True)
class SceneOptions:
    """Randomization ranges of :class:`SceneGenerator` (defaults: the benchmark's)."""

    dist_range_m: tuple = (0.3, 1.0)
    max_tilt_deg: float = 60.0
    p_absent: float = 0.1
    p_occluder: float = 0.35
    max_occlusion: float = 0.75
    n_distractors: tuple = (0, 2)
    gain_range: tuple = (0.6, 1.3)
    bias_range: tuple = (-25.0, 25.0)
    gamma_range: tuple = (0.8, 1.25)
    p_blur: float = 0.4
    max_blur_sigma_px: float = 1.2
    noise_sigma_range: tuple = (1.0, 4.0)
    depth_noise_k: float = 0.0015
    depth_quant_m: float = 0.001
    p_depth_hole: float = 0.5
    max_range_m: float = 4.0


class SceneGenerator:
    """Renders random RGB-D frames of the target among distractors.

    ``templates``: mapping name → (rgb (h, w, 3) uint8, (width_m, height_m)). ``backgrounds``:
    list of RGB images (default: the bundled photographs). ``rng``: a numpy Generator.
    """

    def __init__(self, templates: dict, rng: np.random.Generator, K: Intrinsics | None = None,
                 backgrounds=None, options: SceneOptions | None = None):
        if not isinstance(rng, np.random.Generator):
            raise InputError("rng: expected a numpy.random.Generator")
        if not templates:
            raise InputError("templates: expected at least one name → (rgb, size_m) entry")
        self.templates = {k: (np.ascontiguousarray(v[0][..., :3].astype(np.uint8)), tuple(float(s) for s in v[1]))
                          for k, v in templates.items()}
        self.rng = rng
        self.K = K or default_intrinsics()
        self.o = options or SceneOptions()
        if backgrounds is None:
            backgrounds = [photo(n) for n in ("coffee", "hubble_deep_field", "rocket", "immunohistochemistry")]
        self.backgrounds = list(backgrounds)
        W, H = self.K.width, self.K.height
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self._rays = np.stack([(uu - self.K.cx) / self.K.fx, (vv - self.K.cy) / self.K.fy, np.ones_like(uu)], -1)

    # -- layers ---------------------------------------------------------------------------
    def _plane_depth(self, n, d) -> np.ndarray:
        den = self._rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            z = d / den
        z[~np.isfinite(z) | (z <= 0)] = np.inf
        return z

    def _render_plane(self, tex, size_m, T):
        """(rgb float, alpha [0, 1], depth) of a textured rectangle at pose T."""
        W, H = self.K.width, self.K.height
        h, w = tex.shape[:2]
        Hm = object_homography(self.K.K, T, (w, h), size_m)
        corners = apply_homography(Hm, template_corners_px(w, h))
        if not np.isfinite(corners).all():
            return None
        # pre-filter the texture to its on-screen scale (no aliasing when it is small)
        area = 0.5 * abs(np.dot(corners[:, 0], np.roll(corners[:, 1], -1)) - np.dot(corners[:, 1], np.roll(corners[:, 0], -1)))
        s = math.sqrt(area / (w * h))
        if s < 0.7:
            f = max(s * 1.4, 8.0 / min(w, h))
            tex = cv2.resize(tex, (max(8, round(w * f)), max(8, round(h * f))), interpolation=cv2.INTER_AREA)
            fw, fh = tex.shape[1] / w, tex.shape[0] / h
            S = np.array([[fw, 0, 0.5 * fw - 0.5], [0, fh, 0.5 * fh - 0.5], [0, 0, 1.0]])
            Hm = Hm @ np.linalg.inv(S)
        th, tw = tex.shape[:2]
        rgb = cv2.warpPerspective(tex, Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        # alpha: exact coverage of the quad (antialiased polygon at 8× subpixel precision)
        alpha8 = np.zeros((H, W), np.uint8)
        cv2.fillConvexPoly(alpha8, np.round((corners) * 8).astype(np.int32), 255, cv2.LINE_AA, shift=3)
        alpha = alpha8.astype(np.float32) / 255.0
        n = T[:3, 2]
        z = self._plane_depth(n, float(n @ T[:3, 3]))
        return rgb.astype(np.float32), alpha, z, corners, area

    def _background(self):
        W, H = self.K.width, self.K.height
        rng = self.rng
        img = self.backgrounds[int(rng.integers(len(self.backgrounds)))]
        s = max(W / img.shape[1], H / img.shape[0]) * rng.uniform(1.0, 1.6)
        big = cv2.resize(img, (math.ceil(img.shape[1] * s), math.ceil(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
        x0 = int(rng.integers(0, big.shape[1] - W + 1))
        y0 = int(rng.integers(0, big.shape[0] - H + 1))
        bg = big[y0:y0 + H, x0:x0 + W]
        if rng.random() < 0.5:
            bg = bg[:, ::-1]
        n = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), -1.0])
        n /= np.linalg.norm(n)
        d = float(n @ np.array([0.0, 0.0, rng.uniform(1.2, 2.5)]))
        return bg.astype(np.float32), self._plane_depth(n, d)

    def _occluder(self, corners, z_obj):
        """A blob in front of the object covering part of its quad (rgb, alpha, depth)."""
        W, H = self.K.width, self.K.height
        rng = self.rng
        c = corners.mean(0)
        span = np.linalg.norm(corners[0] - corners[2])
        ang = rng.uniform(0, 2 * math.pi)
        reach = rng.uniform(0.1, self.o.max_occlusion) * span
        centre = c + (np.array([math.cos(ang), math.sin(ang)]) * (span * 0.7 - reach * 0.6))
        mask = np.zeros((H, W), np.uint8)
        axes = (max(4, int(reach * rng.uniform(0.5, 0.9))), max(4, int(reach * rng.uniform(0.3, 0.7))))
        cv2.ellipse(mask, (int(centre[0]), int(centre[1])), axes, float(rng.uniform(0, 180)), 0, 360, 255, -1, cv2.LINE_AA)
        col = rng.uniform(30, 220, 3).astype(np.float32)
        shade = cv2.GaussianBlur(rng.uniform(-25, 25, (H // 8 + 1, W // 8 + 1)).astype(np.float32), (0, 0), 1.5)
        shade = cv2.resize(shade, (W, H))
        rgb = np.clip(col[None, None, :] + shade[..., None], 0, 255)
        z = np.full((H, W), max(0.15, z_obj - rng.uniform(0.05, 0.2)), np.float64)
        return rgb, mask.astype(np.float32) / 255.0, z

    # -- frames ---------------------------------------------------------------------------
    def frame(self, target: str | None = None, T_cam_obj=None, present: bool | None = None, t_s: float = 0.0,
              static=None, photometric: dict | None = None, occluder: bool | None = None) -> SyntheticFrame:
        """One random frame of ``target`` (default: the first template). ``T_cam_obj`` fixes the
        pose; ``present=False`` renders the scene without it. ``static`` (from
        :meth:`static_scene`) fixes background and distractors (for sequences)."""
        rng, o = self.rng, self.o
        names = list(self.templates)
        target = names[0] if target is None else target
        if target not in self.templates:
            raise InputError(f"target: unknown template {target!r}; known: {names}")
        if present is None:
            present = rng.random() >= o.p_absent
        bg_rgb, bg_z, distractors = static if static is not None else self.static_scene(target)
        layers = [(bg_rgb, np.ones_like(bg_z, dtype=np.float32), bg_z)]
        for dtex, dsize, dT in distractors:
            r = self._render_plane(dtex, dsize, dT)
            if r is not None:
                layers.append(r[:3])
        T = corners = None
        vis = 0.0
        obj_alpha = None
        if present:
            tex, size_m = self.templates[target]
            T = np.array(T_cam_obj, float) if T_cam_obj is not None else random_pose(
                rng, self.K, o.dist_range_m, math.radians(o.max_tilt_deg))
            r = self._render_plane(tex, size_m, T)
            if r is None:
                present = False
                T = None
            else:
                orgb, obj_alpha, oz, corners, area = r
                layers.append((orgb, obj_alpha, oz))
                if (rng.random() < o.p_occluder) if occluder is None else occluder:
                    layers.append(self._occluder(corners, float(T[2, 3])))
        # z-buffer composite (nearest layer wins, antialiased edges blend over what is behind)
        Hh, Ww = bg_z.shape
        zbuf = np.full((Hh, Ww), np.inf)
        order = sorted(range(len(layers)), key=lambda i: -np.nanmedian(np.where(layers[i][1] > 0.5, layers[i][2], np.nan)) if (layers[i][1] > 0.5).any() else np.inf)
        rgb = np.zeros((Hh, Ww, 3), np.float32)
        for i in order:
            lr, la, lz = layers[i]
            front = lz < zbuf + 1e-9
            a = la * front
            rgb = rgb * (1 - a[..., None]) + lr * a[..., None]
            zbuf = np.where((la > 0.5) & front, lz, zbuf)
        if present:
            # visible share: object pixels that won the z-test, over the full (possibly off-image) area
            obj_layer = [ly for ly in layers if ly[1] is obj_alpha][0]
            won = (obj_alpha > 0.5) & (np.abs(zbuf - obj_layer[2]) < 1e-9)
            vis = float(won.sum() / max(area, 1.0))
        rgb = self._photometric(rgb, photometric)
        depth = self._depth_noise(zbuf)
        return SyntheticFrame(rgb, depth, self.K, target, T, corners, min(1.0, vis), t_s)

    def static_scene(self, target: str, min_depth_m: float | None = None):
        """Background (rgb, depth) and distractor planes [(texture, size_m, T)], reusable across
        frames; ``min_depth_m`` keeps the distractors behind that depth (no occlusion)."""
        rng, o = self.rng, self.o
        bg_rgb, bg_z = self._background()
        others = [k for k in self.templates if k != target]
        distractors = []
        for _ in range(int(rng.integers(o.n_distractors[0], o.n_distractors[1] + 1))):
            if others and rng.random() < 0.5:
                tex, size = self.templates[others[int(rng.integers(len(others)))]]
            else:
                tex = procedural_texture(rng, 320, 240, kind=str(rng.choice(["label", "noise"])))
                size = (rng.uniform(0.1, 0.25), rng.uniform(0.08, 0.2))
            lo = o.dist_range_m[0] + 0.2 if min_depth_m is None else min_depth_m
            distractors.append((tex, size, random_pose(rng, self.K, (lo, max(lo + 0.1, 1.3)), math.radians(50), 0.0)))
        return bg_rgb, bg_z, distractors

    def photometric_params(self) -> dict:
        """Random lighting and blur parameters (a sequence keeps one set)."""
        rng, o = self.rng, self.o
        blur = None
        if rng.random() < o.p_blur:
            if rng.random() < 0.5:
                blur = ("gauss", float(rng.uniform(0.3, o.max_blur_sigma_px)))
            else:
                blur = ("motion", int(rng.integers(3, 8)), float(rng.uniform(0, 180)))
        return dict(gain=rng.uniform(*o.gain_range), ramp=rng.uniform(-0.3, 0.3, 2), bias=rng.uniform(*o.bias_range),
                    gamma=rng.uniform(*o.gamma_range), blur=blur, noise=rng.uniform(*o.noise_sigma_range))

    def _photometric(self, rgb: np.ndarray, p: dict | None = None) -> np.ndarray:
        rng = self.rng
        p = self.photometric_params() if p is None else p
        H, W = rgb.shape[:2]
        gx, gy = p["ramp"]
        ramp = 1.0 + gx * np.linspace(-0.5, 0.5, W)[None, :] + gy * np.linspace(-0.5, 0.5, H)[:, None]
        img = rgb * (p["gain"] * ramp)[..., None] + p["bias"]
        img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** p["gamma"]
        blur = p["blur"]
        if blur is not None:
            if blur[0] == "gauss":
                img = cv2.GaussianBlur(img, (0, 0), blur[1])
            else:
                L = blur[1]
                k = np.zeros((L, L), np.float32)
                k[L // 2, :] = 1.0 / L
                M = cv2.getRotationMatrix2D(((L - 1) / 2, (L - 1) / 2), blur[2], 1.0)
                k = cv2.warpAffine(k, M, (L, L))
                img = cv2.filter2D(img, -1, k / max(k.sum(), 1e-6))
        img = img + rng.normal(0.0, p["noise"], img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def _depth_noise(self, z: np.ndarray) -> np.ndarray:
        rng, o = self.rng, self.o
        zf = np.where(np.isfinite(z), z, 0.0)
        noisy = zf + rng.normal(0.0, 1.0, z.shape) * o.depth_noise_k * zf * zf
        if o.depth_quant_m > 0:
            noisy = np.rint(noisy / o.depth_quant_m) * o.depth_quant_m
        noisy[(zf <= 0) | (zf > o.max_range_m)] = 0.0
        # dropouts along depth discontinuities (stereo occlusion shadows)
        gz = np.maximum(np.abs(np.diff(zf, axis=1, prepend=zf[:, :1])), np.abs(np.diff(zf, axis=0, prepend=zf[:1, :])))
        edge = cv2.dilate((gz > 0.03).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        noisy[edge & (rng.random(z.shape) < 0.6)] = 0.0
        if rng.random() < o.p_depth_hole:
            H, W = z.shape
            holes = np.zeros((H, W), np.uint8)
            for _ in range(int(rng.integers(1, 6))):
                cv2.ellipse(holes, (int(rng.integers(0, W)), int(rng.integers(0, H))),
                            (int(rng.integers(3, 30)), int(rng.integers(3, 20))), float(rng.uniform(0, 180)), 0, 360, 1, -1)
            noisy[holes > 0] = 0.0
        return noisy.astype(np.float32)

    def sequence(self, n: int, target: str | None = None, dt_s: float = 1.0 / 30.0, speed_mps: float = 0.05,
                 spin_radps: float = 0.3):
        """``n`` frames of the target moving smoothly (out and back along a random direction at up
        to ``speed_mps``, slow rotation) over a fixed background, lighting and blur, without
        occluders: for tracking. Yields SyntheticFrame."""
        rng, o = self.rng, self.o
        target = list(self.templates)[0] if target is None else target
        T0 = random_pose(rng, self.K, (o.dist_range_m[0] + 0.1, min(o.dist_range_m[1], 0.8)), math.radians(40), 120.0)
        v = rng.normal(size=3)
        v *= speed_mps / np.linalg.norm(v)
        static = self.static_scene(target, min_depth_m=T0[2, 3] + speed_mps * n * dt_s + 0.1)
        photo_p = self.photometric_params()
        w = rng.normal(size=3)
        w *= spin_radps / np.linalg.norm(w)
        for k in range(int(n)):
            t = k * dt_s
            phase = math.sin(2 * math.pi * t / max(n * dt_s, 1e-9))  # go out and come back
            T = T0.copy()
            T[:3, 3] = T0[:3, 3] + v * phase * (n * dt_s) / (2 * math.pi)
            T[:3, :3] = cv2.Rodrigues(w * phase * (n * dt_s) / (2 * math.pi))[0] @ T0[:3, :3]
            yield self.frame(target, T_cam_obj=T, present=True, t_s=t, static=static, photometric=photo_p,
                             occluder=False)
