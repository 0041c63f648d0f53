"""Textures shipped with labarm, generated deterministically at run time (no downloads).

Built-in textures (``"builtin:<name>"`` in a scenario):

* ``book_cover`` (500 × 700 px, portrait 5:7 like a 15 × 21 cm cover): the astronaut
  photograph bundled with scikit-image (NASA, public domain), title text, a coffee-cup photo
  strip and a barcode — dense, non-repetitive SIFT features.
* ``reagent_label`` (720 × 300 px): a chemical label — name, formula, hazard pictogram,
  lot number, barcode, a small photo.
* ``microplate`` (640 × 428 px): the top of a 96-well SBS plate with row/column labels and
  coloured wells.
* ``checker`` (512 × 512 px): a black/white checkerboard (for calibration-style tests).
* ``apriltag_36h11_0`` … ``apriltag_36h11_3`` (360 × 360 px): one AprilTag 36h11 marker, the black
  square 2/3 of the side on a white quiet zone (a 6 cm print carries a 4 cm marker).
* ``apriltag_board_36h11`` (720 × 720 px): four of them in a 2 × 2 grid, ids 0 1 / 2 3 (top row
  first); on a 12 cm face the 4 cm markers sit at (±3 cm, ±3 cm) (:data:`APRILTAG_BOARD_LAYOUT`).

The microplate texture marks the A1 corner with a dark chamfer triangle (real plates cut one
corner; the simulated plate is a plain box, so the mark is printed) — the asymmetric feature
that resolves the plate's 180° ambiguity.

:func:`load_texture` returns any texture (built-in, file or array) as (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from labarm.errors import ScenarioError

__all__ = ["BUILTIN_TEXTURES", "APRILTAG_BOARD_LAYOUT", "builtin_texture", "load_texture"]


def _cv2():
    import cv2

    return cv2


def _text(img, s, org, scale, color, thick=2, font=None):
    cv2 = _cv2()
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_DUPLEX if font is None else font, scale, color, thick, cv2.LINE_AA)


def _barcode(img, x0, y0, w, h, code: int) -> None:
    """Deterministic 1-D barcode-like stripes from the integer ``code``."""
    rng = np.random.default_rng(code)
    x = x0
    while x < x0 + w:
        bw = int(rng.integers(2, 7))
        if rng.random() < 0.55:
            img[y0 : y0 + h, x : min(x + bw, x0 + w)] = 15
        x += bw + int(rng.integers(1, 4))


def _book_cover() -> np.ndarray:
    from skimage import data as skdata

    cv2 = _cv2()
    W, H = 500, 700
    img = np.full((H, W, 3), (28, 46, 92), np.uint8)  # navy cover
    # title band
    cv2.rectangle(img, (0, 0), (W, 150), (236, 200, 64), -1)
    _text(img, "SELF-DRIVING", (28, 62), 1.45, (20, 20, 40), 3)
    _text(img, "LABORATORIES", (22, 122), 1.45, (20, 20, 40), 3)
    # photograph
    astro = cv2.resize(skdata.astronaut(), (440, 380), interpolation=cv2.INTER_AREA)
    img[170:550, 30:470] = astro
    cv2.rectangle(img, (28, 168), (471, 551), (240, 240, 240), 2)
    # bottom strip: second photo, barcode, author text
    coffee = cv2.resize(skdata.coffee(), (170, 120), interpolation=cv2.INTER_AREA)
    img[565:685, 30:200] = coffee
    img[570:680, 220:470] = 250
    _barcode(img, 232, 578, 226, 70, 97815)
    _text(img, "978-1-5 LABARM", (236, 670), 0.55, (20, 20, 20), 1)
    _text(img, "S. Sulaiman et al.", (32, 162), 0.5, (240, 240, 240), 1)
    return img


def _reagent_label() -> np.ndarray:
    from skimage import data as skdata

    cv2 = _cv2()
    W, H = 720, 300
    img = np.full((H, W, 3), 246, np.uint8)
    cv2.rectangle(img, (0, 0), (W, 64), (180, 30, 40), -1)
    _text(img, "SIGMA-LAB  REAGENT GRADE", (18, 44), 1.05, (255, 255, 255), 2)
    _text(img, "Sodium chloride", (18, 112), 1.3, (10, 10, 10), 2)
    _text(img, "NaCl  M = 58.44 g/mol", (18, 152), 0.8, (30, 30, 30), 2)
    _text(img, "Purity >= 99.5 %   500 g", (18, 190), 0.8, (30, 30, 30), 2)
    _text(img, "LOT 24B-0731  EXP 2028-07", (18, 226), 0.7, (60, 60, 60), 1)
    # hazard diamond
    c = np.array([[560, 90], [620, 150], [560, 210], [500, 150]], np.int32)
    cv2.fillPoly(img, [c], (255, 255, 255))
    cv2.polylines(img, [c], True, (200, 0, 0), 6)
    _text(img, "!", (548, 178), 2.0, (0, 0, 0), 5)
    cam = cv2.resize(skdata.chelsea(), (80, 64), interpolation=cv2.INTER_AREA)
    img[228:292, 630:710] = cam
    _barcode(img, 18, 240, 420, 50, 4711)
    return img


def _microplate() -> np.ndarray:
    cv2 = _cv2()
    W, H = 640, 428  # 127.76 × 85.48 mm
    img = np.full((H, W, 3), 232, np.uint8)
    cv2.rectangle(img, (4, 4), (W - 5, H - 5), (120, 120, 130), 3)
    pitch = 9.0 / 127.76 * W
    x0, y0 = 14.38 / 127.76 * W, 11.24 / 85.48 * H
    r = int(0.42 * pitch)
    rng = np.random.default_rng(96)
    palette = np.array([[230, 60, 60], [60, 160, 230], [250, 200, 40], [90, 200, 90], [170, 80, 200], [250, 250, 250]])
    for i in range(8):
        _text(img, "ABCDEFGH"[i], (3, int(y0 + i * pitch + 6)), 0.45, (40, 40, 40), 1)
        for j in range(12):
            cx, cy = int(x0 + j * pitch), int(y0 + i * pitch)
            col = palette[rng.integers(0, len(palette))] * rng.uniform(0.5, 1.0)
            cv2.circle(img, (cx, cy), r, tuple(int(v) for v in col), -1, cv2.LINE_AA)
            cv2.circle(img, (cx, cy), r, (70, 70, 70), 1, cv2.LINE_AA)
    for j in range(12):
        _text(img, str(j + 1), (int(x0 + j * pitch - 6), 10), 0.35, (40, 40, 40), 1)
    # A1 corner chamfer (5 mm legs), printed dark: the plate's asymmetric feature
    c = int(round(5.0 / 127.76 * W))
    cv2.fillConvexPoly(img, np.array([[0, 0], [c, 0], [0, c]], np.int32), (40, 40, 48), cv2.LINE_AA)
    return img


def _checker() -> np.ndarray:
    n, sq = 8, 64
    b = (np.add.outer(np.arange(n * sq) // sq, np.arange(n * sq) // sq) % 2).astype(np.uint8) * 255
    return np.repeat(b[:, :, None], 3, axis=2)


def _apriltag(marker_id: int, side_px: int = 240) -> np.ndarray:
    """One AprilTag 36h11 marker (black square ``side_px``) on a quiet zone of side/4 each edge."""
    cv2 = _cv2()
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    img = cv2.aruco.generateImageMarker(d, int(marker_id), int(side_px), borderBits=1)
    q = side_px // 4
    img = cv2.copyMakeBorder(img, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    return np.repeat(img[:, :, None], 3, axis=2)


# (id, centre x, centre y) in units of the board's side (x right, y up, origin at the centre),
# marker side = board side / 3: the layout of ``apriltag_board_36h11``
APRILTAG_BOARD_LAYOUT = ((0, -0.25, 0.25), (1, 0.25, 0.25), (2, -0.25, -0.25), (3, 0.25, -0.25))


def _apriltag_board() -> np.ndarray:
    tiles = {i: _apriltag(i) for i, _, _ in APRILTAG_BOARD_LAYOUT}
    return np.vstack([np.hstack([tiles[0], tiles[1]]), np.hstack([tiles[2], tiles[3]])])


BUILTIN_TEXTURES: dict[str, Callable[[], np.ndarray]] = {
    "book_cover": _book_cover,
    "reagent_label": _reagent_label,
    "microplate": _microplate,
    "checker": _checker,
    **{f"apriltag_36h11_{i}": functools.partial(_apriltag, i) for i in range(4)},
    "apriltag_board_36h11": _apriltag_board,
}


@functools.cache
def _builtin_cached(name: str) -> np.ndarray:
    img = BUILTIN_TEXTURES[name]()
    img.setflags(write=False)
    return img


def builtin_texture(name: str) -> np.ndarray:
    """A built-in texture as a read-only (H, W, 3) uint8 RGB array."""
    if name not in BUILTIN_TEXTURES:
        raise ScenarioError(f"texture: unknown built-in {name!r}; available: {sorted(BUILTIN_TEXTURES)}")
    return _builtin_cached(name)


def _as_rgb(a: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype != np.uint8:
        raise ScenarioError(f"{what}: texture arrays must be uint8, got {a.dtype}")
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    elif a.ndim == 3 and a.shape[2] == 4:
        a = a[:, :, :3]
    elif not (a.ndim == 3 and a.shape[2] == 3):
        raise ScenarioError(f"{what}: texture array must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    return np.ascontiguousarray(a)


def load_texture(texture) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a :class:`labarm.scenario.Texture`, a path, "builtin:<name>",
    or an array."""
    src = getattr(texture, "source", texture)
    path = getattr(texture, "path", None)
    if isinstance(src, np.ndarray):
        return _as_rgb(src, "texture")
    if isinstance(src, str) and src.startswith("builtin:"):
        return builtin_texture(src.split(":", 1)[1])
    cv2 = _cv2()
    p = str(path if path is not None else src)
    img = cv2.imread(p, cv2.IMREAD_COLOR)
    if img is None:
        raise ScenarioError(f"texture: cannot read image file {p!r}")
    return np.ascontiguousarray(img[:, :, ::-1])
