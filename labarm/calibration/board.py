"""The ChArUco board: its spec, its image, its frame, and its detection in an image.

Board frame (OpenCV's): origin at the board's top-left corner as printed, x to the right,
y down the printed image, z into the board (right-handed). The chessboard corners are at
``((j + 1) s, (i + 1) s, 0)``. As a scenario object (a textured box face, object frame x right,
y up, z out of the face, origin at the face centre) the board frame is :attr:`CharucoSpec.T_obj_board`.

A spec string reads ``"7x5:0.030:0.022:DICT_5X5_100"`` — squares across × down, square side [m],
marker side [m], ArUco dictionary (the ``DICT_`` prefix may be left out).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from labarm.errors import InputError
from labarm.outcome import Outcome, Status

__all__ = ["CharucoSpec", "BoardDetection", "detect_board", "DEFAULT_BOARD", "MIN_CORNERS"]

MIN_CORNERS = 6  # a view with fewer ChArUco corners gives no reliable pose


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board: ``squares`` (across, down), ``square_m`` and ``marker_m`` side lengths
    [m], ``dictionary`` an OpenCV ArUco predefined dictionary name (``DICT_5X5_100``)."""

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.03
    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        import cv2

        for k in ("squares_x", "squares_y"):
            v = getattr(self, k)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 2 <= v <= 64:
                raise InputError(f"board {k}: expected a whole number of squares in [2, 64], got {v!r}")
        for k in ("square_m", "marker_m"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or not 0 < v < 2:
                raise InputError(f"board {k}: expected a side length in metres in (0, 2), got {v!r}")
        if self.marker_m >= self.square_m:
            raise InputError(f"board: the marker ({self.marker_m} m) must be smaller than the square ({self.square_m} m)")
        name = self.dictionary if self.dictionary.startswith("DICT_") else f"DICT_{self.dictionary}"
        if not hasattr(cv2.aruco, name):
            known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
            raise InputError(f"board dictionary: unknown {self.dictionary!r}; OpenCV knows {', '.join(known)}")
        object.__setattr__(self, "dictionary", name)
        need = (self.squares_x * self.squares_y) // 2
        size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
        if need > size:
            raise InputError(f"board: {self.squares_x}x{self.squares_y} squares need {need} markers but {name} has {size}")

    @classmethod
    def parse(cls, spec: str) -> CharucoSpec:
        """From ``"7x5:0.030:0.022:DICT_5X5_100"`` (squares across x down : square m : marker m : dictionary)."""
        if isinstance(spec, CharucoSpec):
            return spec
        parts = str(spec).split(":")
        if len(parts) not in (3, 4) or "x" not in parts[0].lower():
            raise InputError(f"--board: expected 'NXxNY:SQUARE_M:MARKER_M[:DICT]' (e.g. '7x5:0.030:0.022:DICT_5X5_100'), got {spec!r}")
        try:
            sx, sy = (int(v) for v in parts[0].lower().split("x"))
            sq, mk = float(parts[1]), float(parts[2])
        except ValueError:
            raise InputError(f"--board: cannot read numbers in {spec!r}; expected e.g. '7x5:0.030:0.022:DICT_5X5_100'") from None
        return cls(sx, sy, sq, mk, parts[3] if len(parts) == 4 else "DICT_5X5_100")

    def __str__(self) -> str:
        return f"{self.squares_x}x{self.squares_y}:{self.square_m:g}:{self.marker_m:g}:{self.dictionary}"

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the board in metres."""
        return (self.squares_x * self.square_m, self.squares_y * self.square_m)

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def cv_board(self):
        return _cv_board(self.squares_x, self.squares_y, self.square_m, self.marker_m, self.dictionary)

    @property
    def corners_board(self) -> np.ndarray:
        """(n_corners, 3) chessboard corners in the board frame [m], indexed by ChArUco id."""
        return np.asarray(self.cv_board().getChessboardCorners(), float).reshape(-1, 3)

    def image(self, px_per_square: int = 100) -> np.ndarray:
        """The printable board as an (H, W, 3) uint8 RGB image, no margin (the image's edges
        are the board's edges, so it can texture a scenario face of :attr:`size_m`)."""
        n = int(px_per_square)
        if not 8 <= n <= 1000:
            raise InputError(f"px_per_square: expected 8 … 1000, got {px_per_square!r}")
        g = self.cv_board().generateImage((self.squares_x * n, self.squares_y * n), marginSize=0, borderBits=1)
        return np.repeat(g[:, :, None], 3, axis=2)

    @property
    def T_obj_board(self) -> np.ndarray:
        """Board frame in the scenario object frame of a face textured with :meth:`image`
        (object: centre of the face, x right, y up, z out; board: top-left corner, x right, y down, z in)."""
        w, h = self.size_m
        T = np.diag([1.0, -1.0, -1.0, 1.0])
        T[:3, 3] = (-w / 2, h / 2, 0.0)
        return T


DEFAULT_BOARD = CharucoSpec()


@functools.cache
def _cv_board(sx, sy, sq, mk, dictionary):
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return cv2.aruco.CharucoBoard((sx, sy), sq, mk, d)


@dataclass(frozen=True, eq=False)
class BoardDetection(Outcome):
    """The ChArUco corners seen in one image: ``ids`` (n,), ``corners_px`` (n, 2) (OpenCV pixel
    centres), ``points_board`` (n, 3) [m], ``n_markers`` ArUco markers decoded, ``image_size`` (W, H).
    FAILED with the reason when fewer than ``MIN_CORNERS`` corners were found."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    points_board: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    n_markers: int = 0
    image_size: tuple[int, int] = (0, 0)
    name: str = ""

    @property
    def n(self) -> int:
        return int(len(self.ids))


def detect_board(image, board: CharucoSpec = DEFAULT_BOARD, *, name: str = "", min_corners: int = MIN_CORNERS) -> BoardDetection:
    """Find the ChArUco corners of ``board`` in ``image`` ((H, W, 3) RGB or (H, W) grey uint8)
    with OpenCV's ``CharucoDetector`` (markers first, corners interpolated and refined to sub-pixel)."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise InputError(f"image: expected an (H, W) or (H, W, 3) uint8 image, got {img.dtype} {img.shape}")
    gray = img if img.ndim == 2 else cv2.cvtColor(img[:, :, :3], cv2.COLOR_RGB2GRAY)
    size = (int(gray.shape[1]), int(gray.shape[0]))
    det = _detector(board)
    cc, ci, _mc, mi = det.detectBoard(gray)
    n_markers = 0 if mi is None else len(mi)
    if ci is None or len(ci) < min_corners:
        n = 0 if ci is None else len(ci)
        why = "no ArUco marker of the board decoded" if n_markers == 0 else f"{n} ChArUco corners (from {n_markers} markers), need {min_corners}"
        return BoardDetection(Status.FAILED, f"board not found: {why}", n_markers=n_markers, image_size=size, name=name)
    ids = np.asarray(ci, int).ravel()
    px = np.asarray(cc, float).reshape(-1, 2)
    pts = board.corners_board[ids]
    return BoardDetection(Status.SUCCEEDED, f"{len(ids)} of {board.n_corners} corners", ids, px, pts, n_markers, size, name)


@functools.cache
def _detector_cached(board: CharucoSpec):
    import cv2

    params = cv2.aruco.CharucoParameters()
    dp = cv2.aruco.DetectorParameters()
    dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # the ChArUco corners are refined themselves
    return cv2.aruco.CharucoDetector(board.cv_board(), params, dp)


def _detector(board: CharucoSpec):
    return _detector_cached(board)
