"""The ``epiray`` command line: parses arguments, calls the library, nothing else.

Each command group lives in its own module here and is registered on :data:`app`.
"""

from __future__ import annotations

from ._app import app, main

__all__ = ["app", "main"]
