"""Writing command outputs atomically: a failed command never leaves a partial file."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_output(path: Path):
    """Yield a temporary path beside ``path`` (same suffix); rename it into place on success.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist.
    """
    path = Path(path)
    if not path.parent.exists():
        raise OSError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, prefix=f".{path.stem}-", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
