"""Simulated sequences written in GDXray's layout, readable by :func:`epiray.load_gdxray`.

A folder holds ``NAME_0001.png ...``, ``HyperbolicModel.txt``, ``ManipulatorPosition.txt``,
``ground_truth.txt`` (one box per visible flaw per frame) and ``flaws.json`` (the 3-D truth).
It is built in a temporary sibling folder and renamed into place at the end, so an interrupted
run never leaves a half-written series under the requested name.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry import HyperbolicModel, Pose
from ..io.atomic import temporary_folder_beside
from ..io.flaws import FLAWS_FILE, write_flaws
from ..io.gdxray import (
    MODEL_FILE,
    POSES_FILE,
    RESPONSE_FILE,
    TRUTH_FILE,
    write_ground_truth,
    write_hyperbolic_model,
    write_manipulator_positions,
)
from ..io.images import write_image
from .detector import Detector
from .flaws import FlawedPhantom
from .phantom import Phantom
from .physics import Spectrum
from .placement import Flaw, flaw_contrast, random_flaws, truth_boxes, visible
from .render import DEFAULT_IMAGE_SIZE, check_pose, default_spectrum, render
from .wheel import Wheel

# C0001's manipulator: the wheel 510 mm from the source, offset 88 mm, tilted 1.8 degrees.
C0001_TRANSLATION = (1.2677528, 88.005380, 510.00017)
C0001_TILT = (0.031939525, 0.0)
C0001_START = 0.0095469510

Progress = Callable[[int, int], None]


def rotation_poses(n_frames: int, step_deg: float = 5.0, *, start_rad: float = C0001_START,
                   translation=C0001_TRANSLATION, tilt=C0001_TILT) -> list[Pose]:
    """Manipulator poses of a rotation about the part's z axis in equal steps (as in C0001).

    Frame k (from 0) has ``wz = start_rad + k * step``; ``tx, ty, tz`` and ``(wx, wy)`` are
    fixed.

    Parameters
    ----------
    n_frames : int
        Number of poses (>= 1).
    step_deg : float
        Rotation between consecutive frames, degrees.
    start_rad : float
        ``wz`` of the first frame, rad (default C0001's).
    translation : tuple of float
        ``(tx, ty, tz)``, mm (default C0001's).
    tilt : tuple of float
        ``(wx, wy)``, rad (default C0001's).

    Returns
    -------
    list of Pose

    Raises
    ------
    ValueError
        When ``n_frames`` is not an integer >= 1 or ``step_deg`` is not finite.

    Examples
    --------
    >>> poses = rotation_poses(3, 5.0)
    >>> np.round(np.rad2deg([p.to_manipulator()[5] for p in poses]), 2).tolist()
    [0.55, 5.55, 10.55]
    """
    if int(n_frames) != n_frames or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames}")
    if not np.isfinite(step_deg):
        raise ValueError(f"step_deg must be finite, got {step_deg}")
    tx, ty, tz = translation
    wx, wy = tilt
    return [Pose.from_manipulator(tx, ty, tz, wx, wy, start_rad + np.deg2rad(step_deg) * k)
            for k in range(int(n_frames))]


@dataclass
class SimulatedSeries:
    """What :func:`simulate_sequence` wrote.

    Attributes
    ----------
    path : Path
        The series folder.
    poses : dict
        frame -> Pose.
    flaws : list of Flaw
    boxes : dict
        frame -> (K, 4) ground-truth boxes, 0-based ``[x1, y1, x2, y2]``.
    """

    path: Path
    poses: dict[int, Pose]
    flaws: list[Flaw]
    boxes: dict[int, np.ndarray]


def prepare_output(out_dir, overwrite: bool) -> tuple[Path, Path]:
    """Check the target folder and make a temporary sibling to build the series in.

    Parameters
    ----------
    out_dir : path
        Target folder; it may exist if it is empty, or with ``overwrite`` if it holds a
        series (a ``ManipulatorPosition.txt``).
    overwrite : bool
        Allow replacing an existing series.

    Returns
    -------
    out : Path
        The target folder.
    tmp : Path
        A new empty folder beside it (``.NAME.*``), with the default folder mode.

    Raises
    ------
    OSError
        When the target is not a folder, is not empty without ``overwrite``, or is not empty
        and not a series folder.
    """
    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise OSError(f"{out}: exists and is not a folder")
        if any(out.iterdir()) and not overwrite:
            raise OSError(f"{out}: folder exists and is not empty "
                          "(pass overwrite=True, or --overwrite)")
        if any(out.iterdir()) and not (out / POSES_FILE).exists():
            raise OSError(f"{out}: not empty and not a series folder; refusing to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_folder_beside(out)
    return out, tmp


def finish_output(tmp: Path, out: Path) -> None:
    """Move the finished series into place (replacing an old one).

    Parameters
    ----------
    tmp : Path
        The finished series (from :func:`prepare_output`).
    out : Path
        Target folder; an existing one is deleted first.
    """
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)


def simulate_sequence(out_dir, part: Phantom, poses: Sequence[Pose], *,
                      model: HyperbolicModel | None = None, flaws: Sequence[Flaw] = (),
                      name: str = "S0001", image_size=DEFAULT_IMAGE_SIZE,
                      detector: Detector | None = None, spectrum=None, energy_kev=None,
                      seed: int = 0, overwrite: bool = False,
                      progress: Progress | None = None,
                      extra_files: dict[str, str] | None = None) -> SimulatedSeries:
    """Render a part with flaws in a list of poses and write a GDXray-layout series.

    Beside the images, model, poses and truth, ``camera_response.json`` holds the detector's
    grey scale and glare (:meth:`~epiray.simulation.detector.Detector.camera_response`),
    which the inspection places flaws with (:mod:`epiray.inspection.radiometry`).

    Parameters
    ----------
    out_dir : path
        Target folder (created; must be empty or an older series with ``overwrite``).
    part : Phantom
        The flawless part.
    poses : sequence of Pose
        One per frame; frames are numbered from 1.
    model : HyperbolicModel, optional
        Imaging model (default C0001's).
    flaws : sequence of Flaw
        Flaws inside the part (see :func:`~epiray.simulation.placement.random_flaws`).
    name : str
        Series name: images are ``NAME_0001.png`` ...
    image_size, detector, spectrum, energy_kev :
        As for :func:`~epiray.simulation.render`.
    seed : int
        Noise seed (each frame draws from its own stream).
    overwrite : bool
        Replace an older series in ``out_dir``.
    progress : callable, optional
        ``progress(done, total)`` after each frame.
    extra_files : dict, optional
        File name -> text, written into the series folder too (e.g. ``casting_volume.json``).

    Returns
    -------
    SimulatedSeries

    Raises
    ------
    ValueError
        When the model is not a HyperbolicModel, there is no pose, the name is empty or holds
        ``/`` or ``_``, or a pose puts the part behind the source or past the detector.
    OSError
        When ``out_dir`` cannot take the series (:func:`prepare_output`).
    """
    model = HyperbolicModel.c0001() if model is None else model
    if not isinstance(model, HyperbolicModel):
        raise ValueError("the GDXray layout stores a HyperbolicModel; got "
                         f"{type(model).__name__}")
    if not poses:
        raise ValueError("need at least one pose")
    if not name or "/" in name or "_" in name:
        raise ValueError(f"series name must be non-empty without '/' or '_', got {name!r}")
    detector = Detector() if detector is None else detector
    voids = [v for flaw in flaws for v in flaw.voids]
    phantom = FlawedPhantom(part, voids) if voids else part
    frames = {k + 1: pose for k, pose in enumerate(poses)}
    for frame, pose in frames.items():
        try:
            check_pose(model, part, pose)
        except ValueError as error:
            raise ValueError(f"frame {frame}: {error}") from None
    boxes, flaw_frames, flaw_boxes = truth_boxes(flaws, model, frames, image_size, detector)
    out, tmp = prepare_output(out_dir, overwrite)
    try:
        streams = np.random.SeedSequence(seed).spawn(len(frames))
        for (frame, pose), stream in zip(frames.items(), streams, strict=True):
            image = render(model, phantom, pose, image_size, detector=detector,
                           spectrum=spectrum, energy_kev=energy_kev,
                           seed=int(stream.generate_state(1)[0]))
            write_image(tmp / f"{name}_{frame:04d}.png", image)
            if progress is not None:
                progress(frame, len(frames))
        write_hyperbolic_model(tmp / MODEL_FILE, model)
        write_manipulator_positions(tmp / POSES_FILE, list(frames.values()))
        write_ground_truth(tmp / TRUTH_FILE, boxes)
        write_flaws(tmp / FLAWS_FILE, [f.to_record(flaw_frames[f.flaw_id], flaw_boxes[f.flaw_id])
                                       for f in flaws])
        (tmp / RESPONSE_FILE).write_text(json.dumps(detector.camera_response()) + "\n")
        for file_name, text in (extra_files or {}).items():
            (tmp / file_name).write_text(text)
        finish_output(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SimulatedSeries(out, frames, list(flaws), boxes)


def simulate_wheel_sequence(out_dir, *, n_frames: int = 12, step_deg: float = 5.0,
                            n_flaws: int = 6, seed: int = 0,
                            model: HyperbolicModel | None = None, wheel: Wheel | None = None,
                            poses: Sequence[Pose] | None = None, size_mm=(1.0, 8.0),
                            shrinkage_fraction: float = 0.25, name: str = "S0001",
                            min_views: int = 5, min_contrast: float = 3.0,
                            **kwargs) -> SimulatedSeries:
    """Simulate a wheel rotating in steps, as in C0001, with random flaws of known truth.

    Parameters
    ----------
    out_dir : path
        Target folder.
    n_frames, step_deg : int, float
        Rotation about the wheel axis: ``n_frames`` frames ``step_deg`` apart (ignored when
        ``poses`` is given).
    n_flaws : int
        Flaws placed at random inside the metal, each *visible* in at least ``min_views``
        frames: its centre in the field of view and its expected contrast at least
        ``min_contrast`` grey levels (8-bit scale) and three times the pixel noise there
        (:func:`~epiray.simulation.placement.flaw_contrast`).
    seed : int
        Seeds the flaws and the noise.
    model, wheel, poses : optional
        Imaging model (C0001's), part (:class:`Wheel`), explicit poses.
    size_mm : (float, float)
        Range of flaw sizes, mm.
    shrinkage_fraction : float
        Fraction of flaws that are shrinkage clusters.
    name : str
        Series name: images are ``NAME_0001.png`` ...
    min_views : int
        Frames in which each flaw must be visible.
    min_contrast : float
        Smallest expected contrast of a visible flaw, grey levels (8-bit scale).
    **kwargs
        Passed to :func:`simulate_sequence` (detector, spectrum, image_size, overwrite,
        progress ...).

    Returns
    -------
    SimulatedSeries

    Examples
    --------
    >>> import tempfile, epiray
    >>> out = tempfile.mkdtemp() + "/wheel"
    >>> sim = simulate_wheel_sequence(out, n_frames=2, n_flaws=1)  # doctest: +SKIP
    >>> epiray.load_gdxray(out).frames  # doctest: +SKIP
    [1, 2]
    """
    model = HyperbolicModel.c0001() if model is None else model
    wheel = Wheel() if wheel is None else wheel
    poses = rotation_poses(n_frames, step_deg) if poses is None else list(poses)
    flaws = wheel_flaws(wheel, poses, n_flaws=n_flaws, seed=seed, model=model,
                        size_mm=size_mm, shrinkage_fraction=shrinkage_fraction,
                        min_views=min_views, min_contrast=min_contrast,
                        detector=kwargs.get("detector"), spectrum=kwargs.get("spectrum"),
                        energy_kev=kwargs.get("energy_kev"),
                        image_size=kwargs.get("image_size", DEFAULT_IMAGE_SIZE))
    return simulate_sequence(out_dir, wheel, poses, model=model, flaws=flaws, name=name,
                             seed=seed, extra_files={VOLUME_FILE: wheel_volume_json(wheel)},
                             **kwargs)


def wheel_flaws(wheel: Wheel, poses: Sequence[Pose], *, n_flaws: int = 6, seed: int = 0,
                model: HyperbolicModel | None = None, size_mm=(1.0, 8.0),
                shrinkage_fraction: float = 0.25, min_views: int = 5,
                min_contrast: float = 3.0, detector: Detector | None = None, spectrum=None,
                energy_kev: float | None = None, image_size=DEFAULT_IMAGE_SIZE) -> list[Flaw]:
    """The random flaws of :func:`simulate_wheel_sequence` for these arguments, without
    rendering anything: the same seed gives the same flaws (their voids included, which
    ``flaws.json`` does not hold), e.g. to render a flaw's own image without noise.

    Parameters
    ----------
    wheel : Wheel
    poses : sequence of Pose
    n_flaws, seed, size_mm, shrinkage_fraction, min_views, min_contrast :
        As for :func:`simulate_wheel_sequence`.
    model : HyperbolicModel, optional
        Default C0001's.
    detector, spectrum, energy_kev, image_size : optional
        As for :func:`simulate_sequence`.

    Returns
    -------
    list of Flaw
    """
    model = HyperbolicModel.c0001() if model is None else model
    rng = np.random.default_rng(seed)
    detector = detector or Detector()
    if spectrum is None:
        spectrum = (Spectrum.monochromatic(energy_kev) if energy_kev is not None
                    else default_spectrum())
    needed = min(min_views, len(poses))

    def shows(voids) -> bool:
        flaw = Flaw(0, tuple(voids))
        seen = [p for p in poses
                if visible(model, p, flaw.position_mm[None], image_size, detector)[0]]
        contrast, noise = flaw_contrast(flaw, wheel, model, seen, detector, spectrum)
        return int(((contrast >= min_contrast) & (contrast >= 3 * noise)).sum()) >= needed

    return random_flaws(wheel, n_flaws, rng, model=model, poses=poses, image_size=image_size,
                        detector=detector, size_mm=size_mm,
                        shrinkage_fraction=shrinkage_fraction, min_views=min_views,
                        accept=shows)


VOLUME_FILE = "casting_volume.json"


def wheel_volume_json(wheel: Wheel) -> str:
    """The ``casting_volume.json`` of a simulated wheel: its bounding cylinder and symmetry.

    The inspection reads it (:func:`epiray.inspection.series.series_volume`): flaws must lie
    in the cylinder, and a track that repeats every ``360 / symmetry_order`` degrees is a
    structure of the part (the spokes), not a flaw.

    Parameters
    ----------
    wheel : Wheel

    Returns
    -------
    str
        JSON text and a newline: ``{"cylinder": {"radius", "z_min", "z_max"} (mm, from
        :attr:`Wheel.bounds`), "symmetry_order": n_spokes}``.

    Examples
    --------
    >>> import json
    >>> json.loads(wheel_volume_json(Wheel()))["symmetry_order"]
    5
    """
    import json

    low, high = wheel.bounds
    return json.dumps({"cylinder": {"radius": float(high[0]), "z_min": float(low[2]),
                                    "z_max": float(high[2])},
                       "symmetry_order": int(wheel.n_spokes)}) + "\n"
