"""Command outputs are written atomically (see :mod:`epiray.io.atomic`)."""

from ..io.atomic import atomic_output

__all__ = ["atomic_output"]
