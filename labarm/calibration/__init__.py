"""Camera calibration: ChArUco intrinsics and hand-eye (eye-in-hand, eye-to-hand), and the
calibration routine on a Cell.

Layering: :mod:`~labarm.calibration.board`, :mod:`~labarm.calibration.intrinsics`,
:mod:`~labarm.calibration.handeye` and :mod:`~labarm.calibration.synthetic` are vision-only
math (``lie``, ``vision``, OpenCV, SciPy; no MuJoCo), re-exported here. The routine that drives a
:class:`labarm.cell.Cell` through views lives in :mod:`labarm.calibration.routine` (it uses the
cell and the skills, so the package sits at the skills' level, not inside ``vision``); import it
from there.
"""

from labarm.calibration.board import DEFAULT_BOARD, MIN_CORNERS, BoardDetection, CharucoSpec, detect_board
from labarm.calibration.handeye import (
    HAND_EYE_METHODS,
    HandEyeOptions,
    HandEyeResult,
    HandEyeView,
    PoseDiversity,
    board_pose,
    calibrate_hand_eye,
    opencv_hand_eye,
    pose_difference,
    pose_diversity,
)
from labarm.calibration.intrinsics import (
    Coverage,
    IntrinsicsOptions,
    IntrinsicsResult,
    calibrate_intrinsics,
    ros_camera_info,
    write_intrinsics,
)

__all__ = [
    "CharucoSpec",
    "BoardDetection",
    "detect_board",
    "DEFAULT_BOARD",
    "MIN_CORNERS",
    "IntrinsicsOptions",
    "IntrinsicsResult",
    "Coverage",
    "calibrate_intrinsics",
    "ros_camera_info",
    "write_intrinsics",
    "HandEyeView",
    "HandEyeOptions",
    "HandEyeResult",
    "PoseDiversity",
    "HAND_EYE_METHODS",
    "board_pose",
    "calibrate_hand_eye",
    "opencv_hand_eye",
    "pose_diversity",
    "pose_difference",
]
