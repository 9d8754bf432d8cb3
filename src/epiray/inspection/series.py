"""Inspecting a GDXray-layout series from disk: reading frames robustly, the casting volume.

A frame that cannot be read is reported and skipped; frames whose size differs from the
series' usual size are reported and skipped; the inspection fails with a clear message only
when fewer than two frames remain.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..geometry.volume import Box, Cylinder
from ..io.gdxray import RESPONSE_FILE, GDXraySeries, load_gdxray
from ..io.json_file import read_json
from .concurrency import thread_map
from .parameters import C0001_VOLUME, InspectionParameters, volume_from_dict
from .pipeline import InspectionResult, inspect_sequence
from .radiometry import CameraResponse

VOLUME_FILE = "casting_volume.json"
# When nothing is known about the part: a cylinder on the rotation axis large enough for any
# casting the manipulator of C0001's geometry can hold (the inside test then only rejects
# points far off the part).
GENERIC_VOLUME = Cylinder(radius=300.0, z_min=-200.0, z_max=200.0)


class _PartFile(NamedTuple):
    """What a series' casting_volume.json says of its part."""

    volume: Box | Cylinder
    symmetry_order: int  # 0 without the entry
    path: str


def series_volume(series: GDXraySeries) -> tuple[Box | Cylinder, str]:
    """The casting volume of a series and where it comes from.

    Order: ``casting_volume.json`` in the series folder (``{"box": {...}}`` or
    ``{"cylinder": {...}}``, see :func:`~epiray.inspection.parameters.volume_from_dict`;
    optionally ``"symmetry_order": n`` for a part that repeats every 360/n degrees),
    then the documented C0001 volume for a series named C0001, then a generic cylinder.

    Parameters
    ----------
    series : GDXraySeries

    Returns
    -------
    volume : Box or Cylinder
    source : str
        A short description for messages and results.

    Raises
    ------
    ValueError
        When casting_volume.json is not a casting volume or its ``symmetry_order`` is not a
        whole number >= 0, naming the file.
    OSError
        When it cannot be read, naming it.
    """
    return _series_volume(series, _part_file(series))


def _series_volume(series: GDXraySeries, part: _PartFile | None
                   ) -> tuple[Box | Cylinder, str]:
    """:func:`series_volume` from the part's file already read (:func:`_part_file`)."""
    if part is not None:
        return part.volume, part.path
    if series.name.upper() == "C0001":
        return C0001_VOLUME, "documented C0001 wheel volume"
    return GENERIC_VOLUME, "generic cylinder (no casting_volume.json)"


def read_frames(series: GDXraySeries, frames=None, *, threads: int | None = None
                ) -> tuple[dict, list]:
    """Read a series' images, skipping those that cannot be read or differ in size.

    Parameters
    ----------
    series : GDXraySeries
    frames : list of int, optional
        Default: all of the series' frames.
    threads : int, optional
        Threads reading and decoding (:func:`~epiray.inspection.concurrency.thread_map`).

    Returns
    -------
    images : dict frame -> ndarray
    skipped : list of (frame, reason)
    """
    def read(frame):
        try:
            return series.image(frame), None
        except (OSError, KeyError) as error:
            return None, str(error)

    wanted = list(series.frames if frames is None else frames)
    images, skipped = {}, []
    for frame, (image, error) in zip(wanted, thread_map(read, wanted, threads=threads),
                                     strict=True):
        if error is None:
            images[frame] = image
        else:
            skipped.append((frame, error))
    if images:
        shapes = [im.shape for im in images.values()]
        values, counts = np.unique(np.array(shapes), axis=0, return_counts=True)
        usual = tuple(int(v) for v in values[np.argmax(counts)])
        for frame in [f for f, im in images.items() if im.shape != usual]:
            skipped.append((frame, f"{series.files[frame]}: size {images[frame].shape[1]} x "
                                   f"{images[frame].shape[0]} differs from the series' "
                                   f"{usual[1]} x {usual[0]}"))
            del images[frame]
    return images, sorted(skipped)


def part_symmetry(series: GDXraySeries) -> int:
    """``symmetry_order`` from the series' casting_volume.json (knowledge of the part), or 0.

    Parameters
    ----------
    series : GDXraySeries

    Returns
    -------
    int
        n for a part that repeats every 360/n degrees about its axis; 0 without the file
        or the entry (1 says the same: no symmetry).

    Raises
    ------
    ValueError
        When the file is not a casting volume or the entry is not a whole number >= 0.
    OSError
        When it cannot be read, naming it.

    Examples
    --------
    >>> # {"cylinder": {...}, "symmetry_order": 5} for a 5-spoke wheel
    """
    part = _part_file(series)
    return 0 if part is None else part.symmetry_order


def camera_response(series: GDXraySeries) -> CameraResponse | None:
    """The camera's response from the series' ``camera_response.json``, or None without it.

    Parameters
    ----------
    series : GDXraySeries

    Returns
    -------
    CameraResponse or None
        ``{"dark_grey", "gamma", "glare", "glare_sigma_px"}``
        (:class:`~epiray.inspection.radiometry.CameraResponse`); the simulator writes it.

    Raises
    ------
    ValueError
        When the file is not JSON or not a camera response, naming it.
    OSError
        When it cannot be read, naming it.
    """
    path = Path(series.path) / RESPONSE_FILE
    if not path.is_file():
        return None
    data = read_json(path, "camera response")
    try:
        return CameraResponse.from_dict(data)
    except ValueError as error:
        raise ValueError(f"{path}: not a camera response ({error})") from None


def _part_file(series: GDXraySeries) -> _PartFile | None:
    """casting_volume.json read and checked, or None without the file. Raises a ValueError
    (OSError) naming the file when it is not a casting volume (cannot be read)."""
    path = Path(series.path) / VOLUME_FILE
    if not path.is_file():
        return None
    data = read_json(path, "casting volume")
    try:
        volume = volume_from_dict(data)
    except ValueError as error:
        raise ValueError(f"{path}: not a casting volume ({error})") from None
    order = data.get("symmetry_order", 0)
    # JSON's true is an int to Python, and 5.0 or "5" say more than the file should.
    if isinstance(order, bool) or not isinstance(order, int) or order < 0:
        raise ValueError(f"{path}: symmetry_order must be a whole number >= 0 (0 or 1: no "
                         f"symmetry), got {order!r}")
    return _PartFile(volume, order, str(path))


def inspect_series(series, params: InspectionParameters | None = None, *, volume=None,
                   frames=None, threads: int | None = None
                   ) -> tuple[InspectionResult, list, str]:
    """Inspect a series folder (or loaded series).

    The series' ``camera_response.json``, where there is one (:func:`camera_response`),
    places the flaws on their missing metal (:mod:`epiray.inspection.radiometry`).

    Parameters
    ----------
    series : GDXraySeries or path
    params : InspectionParameters, optional
    volume : Box or Cylinder, optional
        Default: :func:`series_volume`.
    frames : list of int, optional
        A subset of frames (default: all).
    threads : int, optional
        Threads for reading and the per-frame stages (default: one per available core; 1
        for none). The result does not depend on it.

    Returns
    -------
    result : InspectionResult
    skipped : list of (frame, reason)
    volume_source : str

    Raises
    ------
    ValueError
        When fewer than two frames can be inspected, or a frame has no pose; when
        casting_volume.json or camera_response.json is bad (:func:`series_volume`,
        :func:`camera_response`), naming it.
    OSError
        When one of those cannot be read, naming it.
    """
    if not isinstance(series, GDXraySeries):
        series = load_gdxray(series)
    # the series' own files first: a bad one is named before any frame is read
    part = _part_file(series)
    source = "given"
    if volume is None:
        volume, source = _series_volume(series, part)
    response = camera_response(series)
    params = params or InspectionParameters()
    if params.symmetry_order == 0 and part is not None and part.symmetry_order > 1:
        params = replace(params, symmetry_order=part.symmetry_order)
    images, skipped = read_frames(series, frames, threads=threads)
    if len(images) < 2:
        reasons = "; ".join(r for _, r in skipped[:3])
        raise ValueError(f"{series.path}: fewer than two readable frames of one size "
                         f"({len(images)} left){': ' + reasons if reasons else ''}")
    poses = {f: series.pose(f) for f in images}
    result = inspect_sequence(images, poses, series.model, volume, params, threads=threads,
                              response=response)
    result.messages.extend(f"frame {f} skipped: {r}" for f, r in skipped)
    return result, skipped, source
