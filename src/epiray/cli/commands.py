"""Imports every command module so that each registers its commands on the root app."""

from . import calibrate, demo, epipolar, inspect, simulate  # noqa: F401
