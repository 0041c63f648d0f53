"""Vision: 6-DoF pose of textured planar objects from RGB-D (the paper's §3.6) and tracking.

Depends only on :mod:`labarm.lie` (+ OpenCV, numpy). Camera frame = OpenCV optical frame
(x right, y down, z forward). Object frame: origin at the template centre, x toward the
template's right edge, y toward its top edge, z out of the printed face.
"""

from labarm.vision.camera import (
    Intrinsics,
    RealSenseSource,
    RGBDFrame,
    as_camera_matrix,
    back_project,
    load_rgbd,
    project,
    save_rgbd,
)
from labarm.vision.cylinder import CylinderDetector, CylinderEstimate, CylinderOptions, fit_cylinder
from labarm.vision.features import FeatureMatcher, Features, SiftDetector, detect_affine, to_gray
from labarm.vision.fiducials import FiducialDetector, FiducialEstimate, FiducialOptions, Marker, marker_image
from labarm.vision.filters import SE3Filter
from labarm.vision.homography import (
    HOMOGRAPHY_METHODS,
    apply_homography,
    corner_error_px,
    find_homography,
    quad_reason,
    template_corners_px,
)
from labarm.vision.microplate import MicroplateDetector, MicroplateEstimate, MicroplateOptions, well_grid_template
from labarm.vision.pose import (
    EstimatorOptions,
    PlanarPoseEstimator,
    PoseEstimate,
    detect_all,
    fit_plane,
    pose_from_reference_points,
    to_base,
)
from labarm.vision.tracker import PlanarTracker, TrackerOptions

__all__ = [
    "Intrinsics",
    "RGBDFrame",
    "RealSenseSource",
    "as_camera_matrix",
    "project",
    "back_project",
    "load_rgbd",
    "save_rgbd",
    "Features",
    "SiftDetector",
    "FeatureMatcher",
    "detect_affine",
    "to_gray",
    "HOMOGRAPHY_METHODS",
    "find_homography",
    "apply_homography",
    "quad_reason",
    "corner_error_px",
    "template_corners_px",
    "PoseEstimate",
    "EstimatorOptions",
    "PlanarPoseEstimator",
    "detect_all",
    "fit_plane",
    "pose_from_reference_points",
    "to_base",
    "SE3Filter",
    "PlanarTracker",
    "TrackerOptions",
    "Marker",
    "FiducialOptions",
    "FiducialEstimate",
    "FiducialDetector",
    "marker_image",
    "MicroplateOptions",
    "MicroplateEstimate",
    "MicroplateDetector",
    "well_grid_template",
    "CylinderOptions",
    "CylinderEstimate",
    "CylinderDetector",
    "fit_cylinder",
]
