"""File formats: GDXray series, images, calibration files, results."""

from .gdxray import (
    GDXraySeries,
    SeriesFormatError,
    load_gdxray,
    read_ground_truth,
    read_hyperbolic_model,
    read_manipulator_positions,
    write_ground_truth,
    write_hyperbolic_model,
    write_manipulator_positions,
)
from .images import ImageReadError, read_image, write_image

__all__ = [
    "GDXraySeries", "ImageReadError", "SeriesFormatError", "load_gdxray", "read_ground_truth",
    "read_hyperbolic_model", "read_image", "read_manipulator_positions", "write_ground_truth",
    "write_hyperbolic_model", "write_image", "write_manipulator_positions",
]
