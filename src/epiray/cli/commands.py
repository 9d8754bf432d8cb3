"""Imports every command module so that each registers its commands on the root app."""

from . import epipolar  # noqa: F401
