"""Pure geometry of radioscopic imaging: poses, imaging models, epipolar geometry.

No files and no images here: see :mod:`epiray.io` for those.
"""

from .cubic import CubicModel
from .epipolar import IdealLines, epipolar_curve, epipolar_distances, ideal_epipolar_lines
from .fundamental import camera_centre, epipolar_lines, fundamental_matrix, point_line_distances
from .hyperbolic import HyperbolicModel
from .linear import LinearModel, fit_homography
from .model import OutsideModelError, OutsideModelWarning, ProjectionModel
from .pose import Pose, manipulator_rotation
from .triangulation import predict_in_view, triangulate, triangulate_linear
from .volume import Box, Cylinder

__all__ = [
    "Box", "CubicModel", "Cylinder", "HyperbolicModel", "IdealLines", "LinearModel",
    "OutsideModelError", "OutsideModelWarning", "Pose", "ProjectionModel", "camera_centre",
    "epipolar_curve", "epipolar_distances", "epipolar_lines", "fit_homography",
    "fundamental_matrix", "ideal_epipolar_lines", "manipulator_rotation", "point_line_distances",
    "predict_in_view", "triangulate", "triangulate_linear",
]
