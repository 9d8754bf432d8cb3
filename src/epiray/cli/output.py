"""Command outputs are checked first and written atomically (see :mod:`epiray.io.atomic`)."""

from ..io.atomic import atomic_output, check_output_path

__all__ = ["atomic_output", "check_output_paths"]


def check_output_paths(*paths) -> None:
    """Refuse a command's output files before any work is done for them.

    Parameters
    ----------
    *paths : Path or None
        The files the command will write; None for an output not asked for.

    Raises
    ------
    OSError
        As :func:`~epiray.io.atomic.check_output_path`: a folder given as a file, a folder
        that does not exist or is not writable.
    """
    for path in paths:
        if path is not None:
            check_output_path(path)
