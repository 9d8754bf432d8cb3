"""One-command calibration from one hole-plate image: detect, index, fit, compare models."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from ..geometry.hyperbolic import HyperbolicModel
from ..geometry.linear import fit_homography
from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .detection import PlateDetectionError, detect_holes
from .hyperbolic_fit import UNITS, HyperbolicFit, fit_hyperbolic_points
from .indexing import UNINDEXED, grow_grid
from .model_fits import ModelFit, fit_cubic_plate, fit_linear_plate
from .orientation import nominal_plate_pose, orient_grid
from .plate import PlateSpec
from .unsharpness import Unsharpness, hole_unsharpness

MODELS = ("hyperbolic", "cubic", "linear")
MIN_HOLES = 30  # a cubic (20 unknowns) plus a margin; the hyperbolic fit has 12-13


@dataclass
class Holes:
    """The holes used by a calibration, one row each.

    Attributes
    ----------
    pixel : ndarray, shape (N, 2)
        Detected centres, px.
    grid : ndarray of int, shape (N, 2)
        Plate indices ``(i, j)``.
    plate_mm : ndarray, shape (N, 3)
        Plate coordinates, mm.
    residual : ndarray, shape (N, 2)
        Observed minus modelled pixel under the calibration's model, px.
    """

    pixel: np.ndarray
    grid: np.ndarray
    plate_mm: np.ndarray
    residual: np.ndarray

    def __len__(self) -> int:
        return len(self.pixel)


@dataclass
class PlateCalibration:
    """A calibration from one plate image.

    Attributes
    ----------
    model : ProjectionModel
        The requested model.
    plate_pose : Pose
        Plate -> X-ray transform.
    holes : Holes
    fits : dict
        ``kind -> ModelFit`` for every model fitted (for the side-by-side comparison).
    kind : str
        The requested model's kind.
    spec : PlateSpec
    images : list of dict
        ``{"path", "sha256"}`` of the source images.
    detected, unindexed : int
        Holes detected, and detections left out by the indexing (dust, off-grid).
    centroid_std : float
        RMS centroid standard deviation predicted from the image noise, px per coordinate.
    unsharpness : Unsharpness or None
        The system's blur measured on the holes
        (:func:`~epiray.calibration.unsharpness.hole_unsharpness`).
    notes : list of str
    """

    model: ProjectionModel
    plate_pose: Pose
    holes: Holes
    fits: dict
    kind: str
    spec: PlateSpec
    images: list = field(default_factory=list)
    detected: int = 0
    unindexed: int = 0
    centroid_std: float = float("nan")
    unsharpness: Unsharpness | None = None
    notes: list = field(default_factory=list)

    @property
    def fit(self) -> ModelFit:
        """The fit of the requested model."""
        return self.fits[self.kind]


def image_hash(image: np.ndarray) -> str:
    """SHA-256 of an image's pixel buffer with its shape and dtype, hex.

    Parameters
    ----------
    image : ndarray

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    h = hashlib.sha256(f"{image.dtype}{image.shape}".encode())
    h.update(np.ascontiguousarray(image).tobytes())
    return h.hexdigest()


def initial_intrinsics(pixels: np.ndarray, plate_xy: np.ndarray, f: float, distance: float,
                       reference: HyperbolicModel | None) -> dict:
    """Start values of the hyperbolic parameters from the plate-to-pixel homography.

    Near the plate's centre the distortion is negligible: with the plate nominally facing the
    source at ``distance``, the homography's Jacobian there is ``(f / distance)`` times the
    CCD matrix, whose columns give ``kx``, ``ky`` and ``alpha``; the centre's pixel gives
    ``(u0, v0)``. The hyperboloid starts at the reference model's ``a/f``, ``b/f`` (or 0.4).

    Parameters
    ----------
    pixels : ndarray, shape (N, 2)
        Hole centres, px.
    plate_xy : ndarray, shape (N, 2)
        Their plate coordinates ``(x, y)``, mm.
    f : float
        Source-to-intensifier distance, mm.
    distance : float
        Nominal source-to-plate distance, mm.
    reference : HyperbolicModel or None
        Gives ``a/f`` and ``b/f``; None: 0.4 each.

    Returns
    -------
    dict
        ``alpha`` (rad), ``u0, v0`` (GDXray's 1-based (row, column), px), ``a, b`` (mm),
        ``kx, ky`` (px/mm).

    Raises
    ------
    PlateDetectionError
        When the plate appears mirrored relative to the imaging model.
    """
    central = np.argsort(np.linalg.norm(plate_xy, axis=1))[: max(16, len(plate_xy) // 3)]
    h = fit_homography(plate_xy[central], pixels[central])
    p0 = h[:2, 2] / h[2, 2]
    jac = (h[:2, :2] - np.outer(p0, h[2, :2])) / h[2, 2]
    q = jac[::-1] * distance / f  # rows swapped: epiray (x, y) -> GDXray (u, v) = (row, col)
    if np.linalg.det(q) <= 0:
        raise PlateDetectionError("the plate appears mirrored relative to the imaging model "
                                  "(plate upside down?)")
    kx, ky = np.linalg.norm(q, axis=0)
    alpha = float(np.arctan2(-q[1, 0], q[0, 0]) % (2 * np.pi))
    ra = reference.a / reference.f if reference is not None else 0.4
    rb = reference.b / reference.f if reference is not None else 0.4
    return dict(alpha=alpha, u0=p0[1] + 1.0, v0=p0[0] + 1.0, a=ra * f, b=rb * f,
                kx=float(kx), ky=float(ky))


def hyperbolic_parameters(fit: HyperbolicFit) -> dict:
    """``name -> {value, std, unit}`` for the model's 8 parameters and the plate pose.

    Parameters
    ----------
    fit : HyperbolicFit

    Returns
    -------
    dict
        ``alpha, u0, v0, f, a, b, kx, ky`` and ``plate_rx ... plate_tz``, each
        ``{"value", "std", "unit", "fixed"}``; ``std`` is 0 for a fixed parameter.
    """
    out = {}
    std = dict(zip(fit.names, fit.std, strict=True))
    for name, value in fit.intrinsics.items():
        out[name] = {"value": float(value), "std": float(std.get(name, 0.0)),
                     "unit": UNITS[name], "fixed": name not in std}
    pose = dict(zip(("tx", "ty", "tz", "rx", "ry", "rz"), fit.pose.to_manipulator(),
                    strict=True))
    for name in ("rx", "ry", "rz", "tx", "ty", "tz"):
        out["plate_" + name] = {"value": float(pose[name]), "std": float(std.get(name, 0.0)),
                                "unit": UNITS[name], "fixed": name not in std}
    return out


def determined_combinations(fit: HyperbolicFit) -> dict:
    """The scale-free combinations one plate determines, with standard deviations.

    With the plate distance free, pixels depend on ``a``, ``b``, ``kx``, ``ky`` and ``tz``
    only through (nearly) ``a tz / f`` and ``b tz / f`` (the hyperboloid parameters referred
    to the plate's plane, mm) and ``kx f / tz``, ``ky f / tz`` (pixels per plate mm), besides
    the ratios ``a / b`` and ``kx / ky``. Their standard deviations follow from the
    covariance by linear propagation.

    Parameters
    ----------
    fit : HyperbolicFit
        A fit of one plate (the combinations matter when its ``tz`` is free).

    Returns
    -------
    dict
        ``name -> {"value", "std", "unit"}``.
    """
    names = list(fit.names)
    values = {**fit.fixed, **dict(zip(names, fit.values, strict=True))}
    f = fit.intrinsics["f"]
    exprs = {"a_at_plate": (lambda v: v["a"] * v["tz"] / f, "mm"),
             "b_at_plate": (lambda v: v["b"] * v["tz"] / f, "mm"),
             "kx_at_plate": (lambda v: v["kx"] * f / v["tz"], "px/mm"),
             "ky_at_plate": (lambda v: v["ky"] * f / v["tz"], "px/mm"),
             "a_over_b": (lambda v: v["a"] / v["b"], "1"),
             "kx_over_ky": (lambda v: v["kx"] / v["ky"], "1")}
    cov = np.nan_to_num(fit.covariance, nan=0.0)
    out = {}
    for key, (fn, unit) in exprs.items():
        value = fn(values)
        grad = np.zeros(len(names))
        for k, name in enumerate(names):
            step = 1e-7 * max(abs(values[name]), 1.0)
            grad[k] = (fn({**values, name: values[name] + step}) - value) / step
        out[key] = {"value": float(value), "std": float(np.sqrt(grad @ cov @ grad)),
                    "unit": unit}
    return out


def index_plate_holes(image: np.ndarray, spec: PlateSpec, reference: ProjectionModel,
                      expected: Pose | float, *, polarity: str = "auto"):
    """Detect a plate's holes, index the grid and orient it: the shared first step.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8 or uint16
    spec : PlateSpec
    reference : ProjectionModel
        An approximate model of the system.
    expected : Pose or float
        The plate's expected pose, or its distance from the source in mm (see
        :func:`orient_grid`).
    polarity : {"auto", "bright", "dark"}

    Returns
    -------
    holes : HoleDetections
        Every detection.
    ok : ndarray of bool, shape (N,)
        Detections on the plate's grid.
    ij : ndarray of int, shape (N, 2)
        Plate indices (:data:`UNINDEXED` where not ``ok``).

    Raises
    ------
    PlateDetectionError
        With fewer than ``MIN_HOLES`` holes detected, or on the grid.
    """
    holes = detect_holes(image, polarity=polarity)
    if len(holes) < MIN_HOLES:
        raise PlateDetectionError(f"too few holes: {len(holes)} found, at least {MIN_HOLES} "
                                  "are needed")
    ij, steps = grow_grid(holes.centroids)
    ij = orient_grid(ij, holes.areas, steps, spec, reference, expected)
    ok = ij[:, 0] != UNINDEXED
    if ok.sum() < MIN_HOLES:
        raise PlateDetectionError(f"too few holes on a regular grid: {int(ok.sum())} of "
                                  f"{len(holes)} detections, at least {MIN_HOLES} needed")
    return holes, ok, ij


def calibrate_plate(image: np.ndarray, spec: PlateSpec, *, model: str = "hyperbolic",
                    source_distance: float = HyperbolicModel.c0001().f,
                    plate_distance: float | None = None,
                    plate_angle: float | None = None,
                    reference: HyperbolicModel | None = None,
                    polarity: str = "auto", source: str | None = None) -> PlateCalibration:
    """Calibrate an imaging model from one X-ray image of a hole plate.

    Parameters
    ----------
    image : ndarray, shape (rows, cols), uint8 or uint16
    spec : PlateSpec
        The plate (pitch, size, marker).
    model : {"hyperbolic", "cubic", "linear"}
        The model returned as ``.model``; all three are fitted and compared.
    source_distance : float
        Source-to-intensifier distance f, mm: the gauge of the hyperbolic model.
    plate_distance : float, optional
        Source-to-plate distance, mm. When given it is held fixed (then a, b, kx, ky are
        determined); otherwise it is fitted, and only the scale-free combinations of those
        are well determined (see the notes).
    plate_angle : float, optional
        The plate's known rotation about the central beam, rad (held fixed). One plate
        separates it from the CCD rotation ``alpha`` only through the small anisotropy of
        the screen (a != b, kx != ky); when the plate is mounted square to a known angle,
        giving it makes ``alpha`` (and the epipolar geometry) several times more accurate.
    reference : HyperbolicModel, optional
        An approximate model of the system, for the nominal plate orientation and the start
        of the hyperboloid (default: C0001's).
    polarity : {"auto", "bright", "dark"}
    source : str, optional
        Name of the image file, recorded with its hash.

    Returns
    -------
    PlateCalibration

    Raises
    ------
    PlateDetectionError
        No plate, too few holes, plate mirrored or rotated, saturated image.

    Examples
    --------
    >>> from epiray.simulation import HolePlate, render
    >>> truth = HyperbolicModel.c0001()
    >>> pose = Pose.from_manipulator(0.0, 0.0, 800.0, 0.0, 0.0, 0.0)
    >>> img = render(truth, HolePlate(12.0, 4.0, 2.0, 21, 29), pose, seed=0)
    >>> cal = calibrate_plate(img, PlateSpec(12.0, 21, 29, marker=None), plate_distance=800.0)
    >>> bool(cal.fit.rms < 0.2)
    True
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    reference = reference or HyperbolicModel.c0001()
    distance = plate_distance if plate_distance is not None else 0.9 * source_distance
    holes, ok, ij = index_plate_holes(image, spec, reference, distance, polarity=polarity)
    pixels, grid = holes.centroids[ok], ij[ok]
    plate = spec.plate_points(grid)
    start = initial_intrinsics(pixels, plate[:, :2], source_distance, distance, reference)
    fixed = ("tz",) if plate_distance is not None else ()
    start_pose = nominal_plate_pose(distance)
    if plate_angle is not None:
        fixed += ("rz",)
        start_pose = Pose.from_manipulator(0, 0, distance, 0, 0, plate_angle)  # rz = angle
        start["alpha"] = (start["alpha"] + plate_angle) % (2 * np.pi)
    hfit = fit_hyperbolic_points(pixels, plate, f=source_distance, initial=start,
                                 initial_pose=start_pose, fixed=fixed)
    hmodel = HyperbolicModel(**hfit.intrinsics)
    fits = {"hyperbolic": ModelFit("hyperbolic", hmodel, hfit.residuals,
                                   hyperbolic_parameters(hfit),
                                   {"names": hfit.names, "matrix": hfit.covariance.tolist()},
                                   hfit.notes),
            "cubic": fit_cubic_plate(pixels, plate, hfit.pose, source_distance),
            "linear": fit_linear_plate(pixels, plate, hfit.pose, source_distance)}
    chosen = fits[model]
    notes = list(chosen.notes)
    if plate_distance is None:
        notes.append("plate distance fitted, not given: with one plate it trades off against "
                     "the scale of a, b, kx, ky (see their correlation); give "
                     "--plate-distance for a metric model")
        combos = determined_combinations(hfit)
        fits["hyperbolic"].parameters["determined"] = combos
        notes.append("well determined nonetheless: " + ", ".join(
            f"{k} = {c['value']:.5g} ± {c['std']:.2g} {c['unit']}" for k, c in combos.items()))
    if plate_angle is None:
        notes.append("plate rotation about the beam fitted: it trades off against alpha "
                     "(correlation above); give --plate-angle when the plate is mounted square")
    if model != "hyperbolic":
        notes.append("the plate pose is not identifiable for this model from one plate; "
                     "the hyperbolic fit's pose is used")
    table = Holes(pixel=pixels, grid=grid, plate_mm=plate, residual=chosen.residuals)
    return PlateCalibration(model=chosen.model, plate_pose=hfit.pose, holes=table, fits=fits,
                            kind=model, spec=spec,
                            images=[{"path": source, "sha256": image_hash(image)}],
                            detected=len(holes), unindexed=int((~ok).sum()),
                            centroid_std=float(np.sqrt(np.mean(holes.centroid_std[ok] ** 2))),
                            unsharpness=hole_unsharpness(image, holes.centroids[ok],
                                                         holes.areas[ok]),
                            notes=notes)
