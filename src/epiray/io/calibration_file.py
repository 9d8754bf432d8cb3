"""calib.json (a calibration with all its diagnostics) and GDXray's HyperbolicModel.txt."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry.hyperbolic import HyperbolicModel
from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .atomic import write_text_atomic
from .gdxray import read_hyperbolic_model, write_hyperbolic_model
from .json_file import read_json

FORMAT = "epiray-calibration"
VERSION = 1


@dataclass
class Calibration:
    """A calibration read from calib.json (or a bare HyperbolicModel.txt).

    Attributes
    ----------
    model : ProjectionModel
    plate_pose : Pose or None
        Plate -> X-ray transform of the calibration image.
    holes : Holes-like object or None
        ``.pixel (N, 2)``, ``.grid (N, 2)``, ``.plate_mm (N, 3)``, ``.residual (N, 2)``.
    data : dict
        The whole file (parameters with units and std, covariance, statistics, hashes, ...).
    """

    model: ProjectionModel
    plate_pose: Pose | None = None
    holes: object | None = None
    data: dict = field(default_factory=dict)


def _pose_dict(pose: Pose) -> dict:
    return {"rotation": pose.rotation.tolist(), "translation_mm": pose.translation.tolist(),
            "manipulator": dict(zip(("tx_mm", "ty_mm", "tz_mm", "wx_rad", "wy_rad", "wz_rad"),
                                    pose.to_manipulator().tolist(), strict=True))}


def calibration_to_dict(calibration) -> dict:
    """The JSON document of a :class:`~epiray.calibration.PlateCalibration`.

    Parameters
    ----------
    calibration : PlateCalibration
        A calibration from one plate image.

    Returns
    -------
    dict
        calib.json's content: format and version, the model, the requested fit's parameters,
        covariance and residuals, the plate pose and plate, the other fits' statistics and
        one entry per hole.
    """
    holes = calibration.holes
    fit = calibration.fit
    return {
        "format": FORMAT, "version": VERSION,
        "model_type": calibration.kind,
        "model": calibration.model.to_dict(),
        "parameters": fit.parameters,
        "covariance": fit.covariance,
        "plate_pose": _pose_dict(calibration.plate_pose),
        "plate": calibration.spec.to_dict(),
        "residuals": {**fit.statistics(), "centroid_std_px": calibration.centroid_std},
        "unsharpness": (None if calibration.unsharpness is None
                        else calibration.unsharpness.to_dict()),
        "comparison": {k: f.statistics() for k, f in calibration.fits.items()},
        "detection": {"detected": calibration.detected, "unindexed": calibration.unindexed},
        "images": calibration.images,
        "notes": calibration.notes,
        "holes": [{"pixel": p, "grid": g, "plate_mm": m, "residual": r, "outlier": o}
                  for p, g, m, r, o in zip(holes.pixel.tolist(), holes.grid.tolist(),
                                           holes.plate_mm.tolist(), holes.residual.tolist(),
                                           fit.outliers.tolist(), strict=True)],
    }


def save_calibration(path, calibration) -> None:
    """Write a calibration as calib.json (atomically).

    Parameters
    ----------
    path : str or Path
    calibration : PlateCalibration

    Examples
    --------
    >>> # see load_calibration
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise OSError(f"{path}: the folder {path.parent} does not exist")
    text = json.dumps(calibration_to_dict(calibration), indent=1, allow_nan=True)
    write_text_atomic(path, text + "\n")


def load_calibration(path) -> Calibration:
    """Read a calibration: calib.json, or GDXray's HyperbolicModel.txt (model only).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Calibration
        With ``.model``, ``.plate_pose`` and ``.holes``.

    Raises
    ------
    ValueError
        Naming the file, when it is not a calibration.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from epiray import HyperbolicModel
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> export_hyperbolic_model(folder / "HyperbolicModel.txt", HyperbolicModel.c0001())
    >>> cal = load_calibration(folder / "HyperbolicModel.txt")
    >>> round(cal.model.f, 5), cal.plate_pose is None
    (883.82366, True)
    """
    from ..calibration.model_fits import model_from_dict
    from ..calibration.pipeline import Holes

    path = Path(path)
    if path.suffix.lower() == ".txt" and path.is_file():
        return Calibration(model=import_hyperbolic_model(path))
    data = read_json(path, "calibration file")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path}: not an epiray calibration (missing format {FORMAT!r})")
    try:
        model = model_from_dict(data["model"])
        pose = data.get("plate_pose")
        plate_pose = None if pose is None else Pose(pose["rotation"], pose["translation_mm"])
        rows = data.get("holes") or []
        holes = Holes(
            pixel=np.array([h["pixel"] for h in rows], float).reshape(-1, 2),
            grid=np.array([h["grid"] for h in rows], np.int64).reshape(-1, 2),
            plate_mm=np.array([h["plate_mm"] for h in rows], float).reshape(-1, 3),
            residual=np.array([h["residual"] for h in rows], float).reshape(-1, 2))
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{path}: malformed calibration ({type(error).__name__}: "
                         f"{error})") from None
    return Calibration(model=model, plate_pose=plate_pose, holes=holes, data=data)


def export_hyperbolic_model(path, model) -> None:
    """Write a hyperbolic model (or a calibration holding one) as GDXray's HyperbolicModel.txt.

    GDXray's file has no mount: a model with a non-identity ``mount`` is refused.

    Parameters
    ----------
    path : str or Path
        The file to write.
    model : HyperbolicModel or Calibration
        The model, or any object whose ``.model`` is one.

    Raises
    ------
    ValueError
        When the model is not hyperbolic or its ``mount`` is not the identity.
    OSError
        When the folder of ``path`` does not exist.
    """
    model = getattr(model, "model", model)
    if not isinstance(model, HyperbolicModel):
        raise ValueError(f"{path}: only a hyperbolic model can be written as "
                         f"HyperbolicModel.txt, got {type(model).__name__}")
    if not np.allclose(model.mount.as_matrix(), np.hstack([np.eye(3), np.zeros((3, 1))])):
        raise ValueError(f"{path}: HyperbolicModel.txt cannot hold a mount transform")
    write_hyperbolic_model(Path(path), model)


def import_hyperbolic_model(path) -> HyperbolicModel:
    """Read GDXray's HyperbolicModel.txt.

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
        A ValueError naming the file, when it is missing, does not hold 8 numbers or they
        are not a valid model.
    """
    return read_hyperbolic_model(Path(path))
