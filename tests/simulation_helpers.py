"""Shared pieces of the simulation tests."""

import numpy as np

from epiray import LinearModel

# a pinhole camera: f = 1000 mm, 5 px per mm on the ideal plane, principal point (64, 48)
PINHOLE = LinearModel(1000.0, np.array([[5.0, 0.0, 64.0], [0.0, 5.0, 48.0], [0.0, 0.0, 1.0]]))


def unit(v):
    """Vectors scaled to unit length along the last axis."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
