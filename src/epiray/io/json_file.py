"""Reading the project's JSON files with one clear message per failure."""

from __future__ import annotations

import json
from pathlib import Path


def read_json(path, what: str = "JSON file"):
    """Parse a JSON file, naming the file in every error.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the messages (``"calibration file"``...).

    Returns
    -------
    object
        The parsed value (dict, list, str, number, bool or None).

    Raises
    ------
    OSError
        When the file does not exist or cannot be read.
    ValueError
        When it is not valid JSON (or not text).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.json"
    >>> _ = p.write_text('{"a": 1}')
    >>> read_json(p)
    {'a': 1}
    """
    path = Path(path)
    if not path.is_file():
        raise OSError(f"{path}: no such {what}")
    try:
        return json.loads(path.read_text())
    except OSError as error:
        raise OSError(f"{path}: this {what} cannot be read ({error.strerror or error})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a JSON {what} (not valid JSON: {error})") from None
