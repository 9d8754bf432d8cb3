"""Synthetic 3-D flaws superimposed on a *real* sequence, consistently in every view.

Each pixel's grey value is corrected by the transmission of the void along that pixel's beam
(the beam given by the series' own model and pose), on the linearised grey scale: with
``signal = ((g - dark) / (white - dark)) ** (1 / gamma)`` the void multiplies the signal by
``exp(+mu l)``, so ``g' = dark + (g - dark) * exp(gamma * mu * l)`` (white cancels). This is how
multiple-view inspection was evaluated originally: real images, synthetic flaws, exact truth.

The real casting's geometry is unknown, so "inside the metal" is judged from the images: a
candidate must lie in a given volume of the part (by default the annulus and depth range where
C0001's own flaws are) and, in every frame where it is visible, its image must fall on metal
(grey clearly below the open beam).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry import Pose
from ..io.flaws import FLAWS_FILE, write_flaws
from ..io.gdxray import (
    MODEL_FILE,
    POSES_FILE,
    TRUTH_FILE,
    GDXraySeries,
    load_gdxray,
    write_ground_truth,
    write_hyperbolic_model,
    write_manipulator_positions,
)
from ..io.images import write_image
from .detector import Detector
from .physics import ALUMINIUM, Material
from .placement import Flaw, random_flaws, truth_boxes
from .render import default_spectrum
from .sequence import SimulatedSeries, finish_output, prepare_output


@dataclass(frozen=True)
class AnnulusRegion:
    """A volume ``r_in < hypot(x, y) < r_out``, ``z0 < z < z1`` (mm) that flaws may occupy.

    Only ``bounds`` and ``contains`` are used (the phantom interface for placement).
    """

    r_in: float = 25.0
    r_out: float = 160.0
    z0: float = -32.0
    z1: float = -8.0

    @property
    def bounds(self):
        """Axis-aligned bounding box ``(low (3,), high (3,))``, mm."""
        r = self.r_out
        return np.array([-r, -r, self.z0]), np.array([r, r, self.z1])

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm strictly inside the region.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Part coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        r = np.hypot(p[:, 0], p[:, 1])
        return (r > self.r_in) & (r < self.r_out) & (p[:, 2] > self.z0) & (p[:, 2] < self.z1)


def _box_pixels(box: np.ndarray, pad: int, size) -> tuple[slice, slice, np.ndarray]:
    w, h = size
    x1, y1 = max(int(box[0]) - pad, 0), max(int(box[1]) - pad, 0)
    x2, y2 = min(int(box[2]) + pad, w - 1), min(int(box[3]) + pad, h - 1)
    gx, gy = np.meshgrid(np.arange(x1, x2 + 1.0), np.arange(y1, y2 + 1.0))
    return slice(y1, y2 + 1), slice(x1, x2 + 1), np.column_stack([gx.ravel(), gy.ravel()])


def void_length_patch(flaw: Flaw, model, pose: Pose, box: np.ndarray, size, pad: int = 2):
    """Chord through a flaw's voids for the pixels of its box (+ pad): (rows, cols) slices, mm.

    Parameters
    ----------
    flaw : Flaw
    model : ProjectionModel
        Imaging model (gives the pixels' beams).
    pose : Pose
        Pose of the part in this frame.
    box : ndarray, shape (4,)
        The flaw's box ``[x1, y1, x2, y2]``, 0-based px (:meth:`Flaw.box`).
    size : tuple of int
        ``(width, height)`` of the image, pixels.
    pad : int
        Pixels added on each side of the box (clipped to the image).

    Returns
    -------
    rows, cols : slice
        The patch's rows and columns in the image.
    lengths : ndarray, shape (rows, cols)
        Chord through the flaw's voids along each pixel's beam, mm.
    """
    rows, cols, pixels = _box_pixels(box, pad, size)
    origin, directions = model.backproject(pixels, pose)
    total = np.zeros(len(pixels))
    for void in flaw.voids:
        total += void._chords(origin, directions)
    return rows, cols, total.reshape(rows.stop - rows.start, cols.stop - cols.start)


def superimpose_flaws(series, out_dir, n_flaws: int = 5, seed: int = 0, *,
                      flaws: Sequence[Flaw] | None = None, size_mm=(2.0, 6.0),
                      material: Material = ALUMINIUM, mu_per_mm: float | None = None,
                      energy_kev: float | None = None, gamma: float = 0.5,
                      dark: float | None = None, region=None, metal_fraction: float = 0.8,
                      shrinkage_fraction: float = 0.25, fov: Detector | None = None,
                      name: str | None = None, min_views: int = 5,
                      min_contrast: float = 3.0, blur_px: float = 0.0,
                      overwrite: bool = False, progress=None) -> SimulatedSeries:
    """Add synthetic 3-D flaws to a real GDXray series and write it as a new series.

    Parameters
    ----------
    series : GDXraySeries or path
        The real sequence (e.g. C0001).
    out_dir : path
        Target folder (GDXray layout; ground truth = the original boxes + the added flaws').
    n_flaws, seed : int
        Number of random flaws and their seed (ignored when ``flaws`` is given).
    flaws : sequence of Flaw, optional
        Explicit flaws (part coordinates of the series).
    size_mm : (float, float)
        Range of random flaw sizes, mm.
    material, mu_per_mm, energy_kev :
        Attenuation of the metal: ``mu_per_mm`` directly, or the material's mu at
        ``energy_kev``, or (default) its effective mu for :func:`default_spectrum` at 20 mm.
    gamma : float
        Camera gamma assumed to linearise the grey scale (1: linear grey values).
    dark : float, optional
        Grey value of no signal; default the 0.5th percentile of the first frame.
    region : object with ``bounds`` and ``contains``, optional
        Where random flaws may go; default :class:`AnnulusRegion` (C0001's wheel).
    metal_fraction : float
        A flaw's box must be darker than ``dark + metal_fraction * (open - dark)`` in every
        frame where it shows (``open`` = the frame's 99th percentile), and brighter than
        ``dark + 0.05 (open - dark)`` (off the field of view).
    shrinkage_fraction : float
        Fraction of the random flaws that are shrinkage clusters.
    fov : Detector, optional
        Its field of view decides where a flaw is visible (default: C0001's, ``Detector()``).
    name : str, optional
        Series name of the output images (default: the input's).
    min_views, min_contrast :
        A random flaw must show in at least ``min_views`` frames (the multiple-view
        inspection's minimum) with an expected contrast of at least ``min_contrast`` grey
        levels at its centre (``(g - dark) (exp(gamma mu l) - 1)``, ``g`` the median grey of
        its box, ``l`` the chord through its centre): flaws nobody could see are not placed.
    blur_px : float
        Blur each flaw's transmission by the system's unsharpness (a Gaussian sigma, px)
        before applying it, as the real flaws of the series are blurred; 0 (the default)
        adds them sharp. ``epiray simulate superimpose`` and the benchmark blur them by the
        simulated system's unsharpness (``Detector().intensifier_sigma_px``, 1.5 px).
    overwrite : bool
        Replace an older series in ``out_dir``.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    SimulatedSeries

    Raises
    ------
    ValueError
        When an explicit flaw does not fall on metal in some frame.
    """
    series = series if isinstance(series, GDXraySeries) else load_gdxray(series)
    model = series.model
    frames = series.frames
    poses = {f: series.pose(f) for f in frames}
    size = series.image_size
    images = {f: series.image(f) for f in frames}
    if mu_per_mm is None:
        mu_per_mm = (float(material.mu(energy_kev)[0]) if energy_kev is not None
                     else default_spectrum().effective_mu(material, 20.0))
    if not (np.isfinite(mu_per_mm) and mu_per_mm > 0 and gamma > 0):
        raise ValueError(f"need mu_per_mm > 0 and gamma > 0, got {mu_per_mm}, {gamma}")
    if not blur_px >= 0:
        raise ValueError(f"blur_px must be at least 0, got {blur_px}")
    first = images[frames[0]].astype(np.float64)
    dark = float(np.percentile(first, 0.5)) if dark is None else float(dark)
    opens = {f: float(np.percentile(im, 99)) for f, im in images.items()}
    fov = Detector() if fov is None else fov

    def on_metal(candidate: Flaw) -> tuple[bool, int | None]:
        boxes, seen, _ = truth_boxes([candidate], model, poses, size, fov)
        for frame in seen[candidate.flaw_id]:
            box = boxes[frame][0].astype(int)
            patch = images[frame][box[1]:box[3] + 1, box[0]:box[2] + 1]
            limit = dark + metal_fraction * (opens[frame] - dark)
            floor = dark + 0.05 * (opens[frame] - dark)  # no signal: off the field of view
            if patch.size == 0 or patch.max() >= limit or patch.min() <= floor:
                return False, frame
        return bool(seen[candidate.flaw_id]), None

    def shows(candidate: Flaw) -> bool:
        boxes, seen, _ = truth_boxes([candidate], model, poses, size, fov)
        visible = 0
        for frame in seen[candidate.flaw_id]:
            box = boxes[frame][0].astype(int)
            grey = float(np.median(images[frame][box[1]:box[3] + 1, box[0]:box[2] + 1]))
            source = model.view_pose(poses[frame]).source_in_casting
            d = candidate.position_mm - source
            d = d / np.linalg.norm(d)
            chord = sum(float(v.chords(source, d[None])[0]) for v in candidate.voids)
            visible += (grey - dark) * np.expm1(gamma * mu_per_mm * chord) >= min_contrast
        return visible >= min(min_views, len(frames))

    start = 1
    if flaws is None:
        rng = np.random.default_rng(seed)
        region = AnnulusRegion() if region is None else region
        flaws = random_flaws(
            region, n_flaws, rng, model=model, poses=list(poses.values()), image_size=size,
            detector=fov, size_mm=size_mm, shrinkage_fraction=shrinkage_fraction, start_id=start,
            min_views=min_views,
            accept=lambda voids: on_metal(Flaw(0, tuple(voids)))[0] and shows(
                Flaw(0, tuple(voids))))
    else:
        region = AnnulusRegion() if region is None else region
        for flaw in flaws:
            if not region.contains(flaw.position_mm[None])[0]:
                raise ValueError(f"flaw {flaw.flaw_id} at "
                                 f"{np.round(flaw.position_mm, 1).tolist()} mm is outside the "
                                 f"part's region {region}")
            ok, frame = on_metal(flaw)
            if not ok:
                where = "is visible in no frame" if frame is None else \
                    f"does not fall on metal in frame {frame}"
                raise ValueError(f"flaw {flaw.flaw_id} at "
                                 f"{np.round(flaw.position_mm, 1).tolist()} mm {where}")
    added, flaw_frames, flaw_boxes = truth_boxes(list(flaws), model, poses, size, fov)
    boxes = {}
    for f in frames:
        parts = list(series.ground_truth(f)) if series.has_ground_truth else []
        parts += list(added.get(f, []))
        if parts:
            boxes[f] = np.array(parts)
    name = series.name if name is None else name
    out, tmp = prepare_output(out_dir, overwrite)
    try:
        for k, frame in enumerate(frames, start=1):
            grey = images[frame].astype(np.float64)
            for flaw in flaws:
                if frame not in flaw_frames[flaw.flaw_id]:
                    continue
                box = flaw.box(model, poses[frame], size)
                rows, cols, length = void_length_patch(flaw, model, poses[frame], box, size,
                                                       pad=2 + int(np.ceil(4 * blur_px)))
                gain = np.exp(gamma * mu_per_mm * length)
                if blur_px > 0:  # the system blurs the intensity: so the flaw's gain
                    gain = cv2.GaussianBlur(gain, (0, 0), blur_px,
                                            borderType=cv2.BORDER_REPLICATE)
                g = grey[rows, cols]
                grey[rows, cols] = dark + (g - dark) * gain
            top = 255 if images[frame].dtype == np.uint8 else 65535
            out_image = np.clip(np.rint(grey), 0, top).astype(images[frame].dtype)
            write_image(tmp / f"{name}_{frame:04d}.png", out_image)
            if progress is not None:
                progress(k, len(frames))
        write_hyperbolic_model(tmp / MODEL_FILE, model)
        write_manipulator_positions(tmp / POSES_FILE,
                                    [series.pose(f) for f in range(1, max(frames) + 1)])
        write_ground_truth(tmp / TRUTH_FILE, boxes)
        write_flaws(tmp / FLAWS_FILE, [f.to_record(flaw_frames[f.flaw_id], flaw_boxes[f.flaw_id])
                                       for f in flaws])
        finish_output(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SimulatedSeries(out, poses, list(flaws), added)
