"""Atomic file output: a failed write never leaves a partial or half-updated file behind."""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from pathlib import Path


def check_output_path(path) -> Path:
    """Refuse an output file that could not be written, before any work is done for it.

    Parameters
    ----------
    path : str or Path
        The file a command is to write.

    Returns
    -------
    Path

    Raises
    ------
    OSError
        Naming the path, when it is a folder, its folder does not exist, or that folder is
        not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise OSError(f"{path}: is a folder; give the name of the file to write")
    if not path.parent.is_dir():
        raise OSError(f"{path}: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise OSError(f"{path}: folder {path.parent} is not writable")
    return path


def temporary_folder_beside(path) -> Path:
    """Create a new empty folder with a unique hidden name beside ``path``.

    Unlike ``tempfile.mkdtemp`` (private, 0700), it gets the permissions a plain
    ``mkdir`` gives: 0o777 less the umask, applied by the system as the folder is made.

    Parameters
    ----------
    path : str or Path
        The folder that will take its place (:func:`os.replace` within one file system).

    Returns
    -------
    Path
        ``.NAME.XXXXXXXX`` in the folder of ``path``.

    Raises
    ------
    OSError
        Naming ``path``, when its folder refuses the new one.
    """
    return _create_beside(Path(path), folder=True)


def _create_beside(path: Path, *, folder: bool = False, mode: int | None = None) -> Path:
    """Create a new empty file (or folder) with a unique hidden name beside ``path``.

    The mode (default 0o666, or 0o777 for a folder) is given to the system call, which
    applies the umask: no umask is read or changed, so no other thread's new files are
    affected.
    """
    mode = (0o777 if folder else 0o666) if mode is None else mode
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}" if folder else
                             f".{path.stem}-{secrets.token_hex(4)}{path.suffix}")
        try:
            if folder:
                os.mkdir(tmp, mode)
            else:
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode))
        except FileExistsError:
            continue
        except OSError as error:
            raise OSError(f"{path}: cannot write in {path.parent} "
                          f"({error.strerror or error})") from None
        return tmp
    raise OSError(f"{path}: no free temporary name in {path.parent}")


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path`` (same suffix); rename it into place on success.

    A new file gets the permissions a plain ``open(path, "w")`` would give (0o666 less the
    umask, applied by the system as the file is made), not ``mkstemp``'s private 0600; a file
    replaced keeps its permissions. On any exception the temporary file is removed and
    ``path`` is left as it was.

    Parameters
    ----------
    path : str or Path
        The file to write.

    Yields
    ------
    Path
        The temporary file to write to, in the folder of ``path``.

    Raises
    ------
    OSError
        As :func:`check_output_path`, or when the folder refuses the temporary file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_output(target) as tmp:
    ...     _ = tmp.write_text("done")
    >>> target.read_text()
    'done'
    """
    path = check_output_path(path)
    try:
        kept = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        kept = None
    # A file replaced: writable by us while it is written, its own mode once it is done.
    tmp = _create_beside(path, mode=None if kept is None else 0o600)
    try:
        yield tmp
        if kept is not None:
            os.chmod(tmp, kept)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path, text: str) -> None:
    """Write a text file atomically (see :func:`atomic_output`).

    Parameters
    ----------
    path : str or Path
        The file to write.
    text : str
        The whole content.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist or cannot be written.
    """
    with atomic_output(path) as tmp:
        tmp.write_text(text)
