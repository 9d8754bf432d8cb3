"""epiray: multiple-view geometry and automated inspection for industrial radioscopy."""

from .geometry import *  # noqa: F403
from .geometry import __all__ as _geometry_all
from .io import GDXraySeries, load_gdxray
from .io.calibration_file import load_calibration

__version__ = "0.1.0"
__all__ = [*_geometry_all, "GDXraySeries", "load_calibration", "load_gdxray"]
