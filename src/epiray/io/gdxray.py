"""GDXray series folders: images, hyperbolic calibration, manipulator poses, ground truth.

GDXray stores 1-based MATLAB (row, column) calibration values and ``frame x1 x2 y1 y2`` boxes
(x = column); this module converts them once, so everything past it is in epiray's 0-based
``(x, y) = (column, row)`` convention.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..geometry import HyperbolicModel, Pose
from .atomic import write_text_atomic
from .images import read_image

MODEL_FILE = "HyperbolicModel.txt"
POSES_FILE = "ManipulatorPosition.txt"
TRUTH_FILE = "ground_truth.txt"
RESPONSE_FILE = "camera_response.json"  # optional: epiray.inspection.radiometry
FRAME_PATTERN = re.compile(r"^(?P<name>.+)_(?P<frame>\d{4})\.(png|tif|tiff|bmp|jpg)$", re.I)


class SeriesFormatError(ValueError):
    """A file of a series is missing or malformed; the message names the file and line."""


def _read_table(path: Path, columns: int | None, *, with_lines: bool = False):
    """Numeric rows of a whitespace-separated text file, checking each line.

    With ``with_lines``, also the file's line number of each row (for messages).
    """
    if not path.is_file():
        raise SeriesFormatError(f"{path}: file not found")
    rows, lines = [], []
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith(("#", "%")):
            continue
        try:
            values = [float(v) for v in text.replace(",", " ").split()]
        except ValueError:
            raise SeriesFormatError(f"{path}, line {number}: not a number in {text!r}") from None
        if columns is not None and len(values) != columns:
            raise SeriesFormatError(f"{path}, line {number}: expected {columns} values, "
                                    f"found {len(values)}")
        if not np.isfinite(values).all():
            raise SeriesFormatError(f"{path}, line {number}: NaN or infinite value")
        rows.append(values)
        lines.append(number)
    if with_lines:
        return np.array(rows, dtype=np.float64).reshape(len(rows), columns), lines
    if columns is None:  # free layout: the values in file order, one row
        return np.array([v for row in rows for v in row], dtype=np.float64).reshape(1, -1)
    return np.array(rows, dtype=np.float64).reshape(len(rows), columns)  # (0, columns): empty


def read_hyperbolic_model(path) -> HyperbolicModel:
    """Read GDXray's HyperbolicModel.txt (8 values: alpha u0 v0 f a b kx ky).

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    HyperbolicModel
        With the identity ``mount``.

    Raises
    ------
    SeriesFormatError
        Naming the file (and line), when it is missing, a value is not a finite number, there
        are not 8 values or they are not a valid model.
    """
    path = Path(path)
    values = _read_table(path, None).ravel()
    if values.size != 8:
        raise SeriesFormatError(f"{path}: expected 8 parameters (alpha u0 v0 f a b kx ky), "
                                f"found {values.size}")
    try:
        return HyperbolicModel.from_parameters(values)
    except ValueError as error:
        raise SeriesFormatError(f"{path}: {error}") from None


def read_manipulator_positions(path) -> np.ndarray:
    """Read ManipulatorPosition.txt: row p = tx ty tz wx wy wz (mm, rad), shape (P, 6).

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    ndarray, shape (P, 6)
        Row ``p - 1`` is the pose of frame ``p``; (0, 6) for a file without rows.

    Raises
    ------
    SeriesFormatError
        Naming the file and line, when it is missing, or a row has not 6 finite numbers.
    """
    return _read_table(Path(path), 6)


def read_ground_truth(path) -> dict[int, np.ndarray]:
    """Read ground_truth.txt (``frame x1 x2 y1 y2``, 1-based) as epiray boxes per frame.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    dict
        frame -> ndarray (K, 4) of ``[x1, y1, x2, y2]``, 0-based pixels.

    Raises
    ------
    SeriesFormatError
        Naming the file and line, when it is missing, a row has not 5 finite
        numbers, its frame is not a whole number >= 1, or its box has ``x2 < x1`` or
        ``y2 < y1``.
    """
    path = Path(path)
    table, lines = _read_table(path, 5, with_lines=True)
    boxes: dict[int, list] = {}
    for number, (frame, x1, x2, y1, y2) in zip(lines, table, strict=True):
        if frame != int(frame) or frame < 1 or x2 < x1 or y2 < y1:
            raise SeriesFormatError(f"{path}, line {number}: bad box "
                                    f"(frame {frame}, x {x1}..{x2}, y {y1}..{y2})")
        boxes.setdefault(int(frame), []).append([x1 - 1, y1 - 1, x2 - 1, y2 - 1])
    return {k: np.array(v) for k, v in boxes.items()}


def write_hyperbolic_model(path, model: HyperbolicModel) -> None:
    """Write a model as GDXray's HyperbolicModel.txt.

    The ``mount`` is not written (:func:`~epiray.io.calibration_file.export_hyperbolic_model`
    refuses a model that has one).

    Parameters
    ----------
    path : str or Path
        The file to write.
    model : HyperbolicModel
        Its 8 parameters are written one per line.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist.
    """
    write_text_atomic(Path(path), "".join(f"{v:16.7e}\n" for v in model.parameters))


def write_manipulator_positions(path, poses: Sequence[Pose]) -> None:
    """Write poses as ManipulatorPosition.txt rows ``tx ty tz wx wy wz``.

    Parameters
    ----------
    path : str or Path
        The file to write.
    poses : sequence of Pose
        Pose of frame ``p`` at index ``p - 1``; written in mm and radians.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist.
    """
    rows = [" ".join(f"{v:16.7e}" for v in pose.to_manipulator()) for pose in poses]
    write_text_atomic(Path(path), "\n".join(rows) + "\n")


def write_ground_truth(path, boxes: dict[int, np.ndarray]) -> None:
    """Write epiray boxes ``{frame: (K, 4) [x1, y1, x2, y2]}`` as GDXray ground_truth.txt.

    Parameters
    ----------
    path : str or Path
        The file to write.
    boxes : dict
        frame -> array_like (K, 4) of ``[x1, y1, x2, y2]``, 0-based pixels; written as
        1-based ``frame x1 x2 y1 y2`` rows in frame order.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist.
    """
    lines = []
    for frame in sorted(boxes):
        for x1, y1, x2, y2 in np.asarray(boxes[frame]).reshape(-1, 4):
            values = (frame, x1 + 1, x2 + 1, y1 + 1, y2 + 1)
            lines.append(" ".join(f"{v:16.7e}" for v in values))
    write_text_atomic(Path(path), "\n".join(lines) + ("\n" if lines else ""))


@dataclass
class GDXraySeries:
    """A GDXray series folder (see :func:`load_gdxray`).

    Attributes
    ----------
    path : Path
        The folder.
    name : str
        The series name, e.g. ``"C0001"``.
    files : dict
        frame number -> image path.
    model : HyperbolicModel
        The calibration from HyperbolicModel.txt.
    """

    path: Path
    name: str
    files: dict[int, Path]
    model: HyperbolicModel
    positions: np.ndarray = field(repr=False)
    truth: dict[int, np.ndarray] | None = field(default=None, repr=False)

    @property
    def frames(self) -> list[int]:
        """The sorted frame numbers found in the folder."""
        return sorted(self.files)

    @property
    def has_ground_truth(self) -> bool:
        """Whether the folder has a ground_truth.txt."""
        return self.truth is not None

    def pose(self, frame: int) -> Pose:
        """The manipulator pose of a frame: row ``frame`` of ManipulatorPosition.txt.

        Parameters
        ----------
        frame : int
            Frame number, 1-based.

        Returns
        -------
        Pose

        Raises
        ------
        SeriesFormatError
            When the file has no row ``frame``.
        """
        if not 1 <= frame <= len(self.positions):
            raise SeriesFormatError(
                f"{self.path / POSES_FILE}: no row {frame} for frame {frame} "
                f"(the file has {len(self.positions)} rows)")
        return Pose.from_manipulator(*self.positions[frame - 1])

    def poses(self, frames: Sequence[int] | None = None) -> list[Pose]:
        """Poses of several frames (all frames by default).

        Parameters
        ----------
        frames : sequence of int, optional
            Frame numbers; default :attr:`frames`.

        Returns
        -------
        list of Pose
            In the order of ``frames``.

        Raises
        ------
        SeriesFormatError
            When ManipulatorPosition.txt has no row for one of the frames.
        """
        return [self.pose(f) for f in (self.frames if frames is None else frames)]

    def ground_truth(self, frame: int) -> np.ndarray:
        """Ground-truth boxes of a frame, ``(K, 4)`` ``[x1, y1, x2, y2]``, 0-based pixels.

        Parameters
        ----------
        frame : int
            Frame number, 1-based.

        Returns
        -------
        ndarray, shape (K, 4)
            (0, 4) for a frame without boxes.

        Raises
        ------
        SeriesFormatError
            When the series has no ground_truth.txt.
        """
        if self.truth is None:
            raise SeriesFormatError(f"{self.path / TRUTH_FILE}: the series has no ground truth")
        return self.truth.get(frame, np.zeros((0, 4)))

    def image(self, frame: int) -> np.ndarray:
        """The image of a frame, read from disk on each call (uint8 or uint16).

        Parameters
        ----------
        frame : int
            Frame number, 1-based.

        Returns
        -------
        ndarray, shape (rows, columns)

        Raises
        ------
        KeyError
            When the folder has no image for ``frame``.
        ImageReadError
            When the image cannot be read (see :func:`~epiray.io.images.read_image`).
        """
        if frame not in self.files:
            raise KeyError(f"{self.path}: no image for frame {frame}")
        return read_image(self.files[frame])

    @cached_property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the first frame, pixels."""
        rows, cols = self.image(self.frames[0]).shape
        return cols, rows


def load_gdxray(path) -> GDXraySeries:
    """Read a GDXray series folder.

    The folder holds ``NAME_0001.png ...``, ``HyperbolicModel.txt``,
    ``ManipulatorPosition.txt`` and optionally ``ground_truth.txt``. Frame numbers come from the
    file names; images are read lazily by :meth:`GDXraySeries.image`.

    Parameters
    ----------
    path : str or Path
        The series folder.

    Returns
    -------
    GDXraySeries

    Raises
    ------
    SeriesFormatError
        When the folder, a frame's pose or a calibration file is missing or malformed; the
        message names the file and line.

    Examples
    --------
    >>> import os
    >>> root = os.environ.get("EPIRAY_GDXRAY")
    >>> if root:  # doctest: +SKIP
    ...     series = load_gdxray(f"{root}/C0001")
    ...     series.frames[:3], series.ground_truth(7).shape
    """
    path = Path(path)
    if not path.is_dir():
        raise SeriesFormatError(f"{path}: not a folder")
    files: dict[int, Path] = {}
    names = set()
    for entry in sorted(path.iterdir()):
        match = FRAME_PATTERN.match(entry.name)
        if match and entry.is_file():
            frame = int(match["frame"])
            if frame == 0:  # frame p is row p of the poses, counted from 1
                raise SeriesFormatError(f"{entry}: frame numbers start at 1 (_0001), "
                                        "as the rows of ManipulatorPosition.txt")
            if frame in files:
                raise SeriesFormatError(f"{entry}: a second image for frame {frame}")
            files[frame] = entry
            names.add(match["name"])
    if not files:
        raise SeriesFormatError(f"{path}: no images named NAME_0001.png etc.")
    if len(names) > 1:
        raise SeriesFormatError(f"{path}: images of several series: {sorted(names)}")
    model = read_hyperbolic_model(path / MODEL_FILE)
    positions = read_manipulator_positions(path / POSES_FILE)
    missing = [f for f in files if f > len(positions)]
    if missing:
        raise SeriesFormatError(
            f"{path / POSES_FILE}: {len(positions)} rows, but frames up to {max(missing)} "
            f"need a pose (missing for frames {missing[:5]}{'...' if len(missing) > 5 else ''})")
    truth_path = path / TRUTH_FILE
    truth = read_ground_truth(truth_path) if truth_path.exists() else None
    return GDXraySeries(path, names.pop(), files, model, positions, truth)
