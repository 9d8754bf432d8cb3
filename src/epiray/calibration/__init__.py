"""Calibration of the imaging model from X-ray images of a hole plate.

Pipeline: :func:`detect_holes` (sub-pixel centroids) -> :func:`grow_grid` (indices without
knowing the distortion) -> :func:`orient_grid` (marker, orientation checks) -> model fits
(:func:`fit_hyperbolic_points`, :func:`fit_cubic_plate`, :func:`fit_linear_plate`), all in
:func:`calibrate_plate`; :func:`calibrate_views` for several views in known poses.
"""

from .detection import HoleDetections, PlateDetectionError, detect_holes, field_of_view
from .hyperbolic_fit import HyperbolicFit, fit_hyperbolic_points
from .indexing import UNINDEXED, grow_grid
from .model_fits import ModelFit, fit_cubic_plate, fit_linear_plate, model_from_dict
from .multiview import ViewObservation, calibrate_views, observe_plate
from .orientation import nominal_plate_pose, orient_grid
from .pipeline import Holes, PlateCalibration, calibrate_plate
from .plate import DEFAULT_MARKER, PlateSpec

__all__ = [
    "DEFAULT_MARKER", "HoleDetections", "Holes", "HyperbolicFit", "ModelFit",
    "PlateCalibration", "PlateDetectionError", "PlateSpec", "UNINDEXED", "ViewObservation",
    "calibrate_plate", "calibrate_views", "detect_holes", "field_of_view",
    "fit_cubic_plate", "fit_hyperbolic_points", "fit_linear_plate", "grow_grid",
    "model_from_dict", "nominal_plate_pose", "observe_plate", "orient_grid",
]
