"""Camera 2's vision-based contour estimator (Smits et al., iTASC, Sec. VI-B)."""

from itascc.vision.camera import CameraModel, CameraRenderer
from itascc.vision.estimator import VisionConfig, VisionContourEstimator, VisionResult
from itascc.vision.geometry import CameraRig, camera_geometry, seed_pixel

__all__ = ["CameraModel", "CameraRenderer", "CameraRig", "VisionConfig",
           "VisionContourEstimator", "VisionResult", "camera_geometry", "seed_pixel"]
