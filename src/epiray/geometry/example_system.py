"""The built-in example system: C0001's calibration with C0001-like manipulator poses."""

from __future__ import annotations

import numpy as np

from .hyperbolic import HyperbolicModel
from .pose import Pose

# Mean manipulator row of C0001 (mm, rad); only the rotation about the wheel axis changes.
C0001_TRANSLATION = (1.2677528, 88.005380, 510.00017)
C0001_TILT = (0.031939525, 0.0)
C0001_IMAGE_SIZE = (768, 572)
# Real flaws of the wheel, casting coordinates in mm (design notes, section 2).
C0001_FLAWS = np.array([[-48.1, -0.9, -20.0], [-96.9, -109.6, -25.9], [-45.9, 52.1, -12.9]])


def example_model() -> HyperbolicModel:
    """C0001's hyperbolic model."""
    return HyperbolicModel.c0001()


def example_points() -> np.ndarray:
    """Points of the example wheel for demonstrations, (6, 3) mm in casting coordinates.

    The wheel's axis projects above the image; the field of view sees an annulus of radius
    about 90 mm around it, at -90 degrees minus the rotation. These points lie there for the
    first ten or so 5-degree frames, in the plane ``Z = -20 mm`` of C0001's flaws.
    """
    radius = np.array([70.0, 95.0, 120.0, 70.0, 95.0, 120.0])
    angle = np.radians([-125.0, -118.0, -111.0, -95.0, -88.0, -81.0])
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), np.full(6, -20.0)])


def example_pose(frame: int, step_deg: float = 5.0) -> Pose:
    """A C0001-like pose: frame 1 at 0 degrees, then ``step_deg`` per frame about the axis.

    Parameters
    ----------
    frame : int
        Frame number, 1-based.
    step_deg : float
        Rotation about the wheel axis (``wz``) from one frame to the next, degrees.

    Returns
    -------
    Pose
        C0001's mean translation and tilt, ``wz = step_deg * (frame - 1)`` in radians.

    Examples
    --------
    >>> example_pose(3).to_manipulator()[5].round(4)
    np.float64(0.1745)
    """
    wz = np.radians(step_deg * (frame - 1))
    return Pose.from_manipulator(*C0001_TRANSLATION, *C0001_TILT, wz)
