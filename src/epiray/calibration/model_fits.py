"""Fits of the linear and cubic models to a plate, and residual statistics shared by all."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.cubic import CubicModel, cubic_terms
from ..geometry.linear import LinearModel, fit_homography
from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose


@dataclass
class ModelFit:
    """One model fitted to one set of hole correspondences.

    Attributes
    ----------
    kind : str
        ``"hyperbolic"``, ``"cubic"`` or ``"linear"``.
    model : ProjectionModel
    residuals : ndarray, shape (N, 2)
        Observed minus predicted pixels.
    parameters : dict
        ``name -> {"value", "std", "unit"}``.
    covariance : dict
        ``{"names": [...], "matrix": (P, P) list}`` of the free parameters.
    notes : list of str
    """

    kind: str
    model: ProjectionModel
    residuals: np.ndarray
    parameters: dict
    covariance: dict
    notes: list = field(default_factory=list)

    @property
    def rms(self) -> float:
        """RMS length of the residual vectors, px."""
        return float(np.sqrt(np.nanmean(np.sum(self.residuals ** 2, axis=1))))

    @property
    def max(self) -> float:
        """Largest residual length, px."""
        return float(np.nanmax(np.linalg.norm(self.residuals, axis=1)))

    @property
    def outliers(self) -> np.ndarray:
        """Holes whose residual exceeds 5 robust sigmas (dust on a hole, say), (N,) bool."""
        length = np.linalg.norm(self.residuals, axis=1)
        return length > 5 * 1.4826 * np.median(length) + 1e-12

    def statistics(self) -> dict:
        """``{"rms_px", "max_px", "n", "outliers", "rms_inliers_px"}``."""
        inl = ~self.outliers
        return {"rms_px": self.rms, "max_px": self.max, "n": int(len(self.residuals)),
                "outliers": int((~inl).sum()),
                "rms_inliers_px": float(np.sqrt(np.mean(np.sum(self.residuals[inl] ** 2,
                                                               axis=1))))}


def _robust_lstsq(design: np.ndarray, targets: np.ndarray, rounds: int = 3):
    """Least squares with hard rejection of > 5 robust sigmas (a few rounds)."""
    keep = np.ones(len(design), bool)
    for _ in range(rounds):
        coef = np.linalg.lstsq(design[keep], targets[keep], rcond=None)[0]
        norm = np.linalg.norm(design @ coef - targets, axis=1)
        limit = 5 * 1.4826 * np.median(norm[keep]) + 1e-9
        new = norm < limit
        if new.sum() < design.shape[1] or (new == keep).all():
            break
        keep = new
    return coef, keep


def fit_cubic_plate(pixels, points, pose: Pose, f: float) -> ModelFit:
    """Cubic model (20 coefficients, linear least squares) given the plate's pose.

    One plate does not fix the plate's pose for a model whose 2-D map absorbs any smooth
    deformation; the pose is therefore given (from the hyperbolic fit, or nominal), and the
    polynomial maps the plate's ideal-plane points to pixels.

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
    points : array_like, shape (N, 3)
        Plate coordinates, mm.
    pose : Pose
        Plate -> X-ray transform.
    f : float
        Source to ideal-plane distance, mm.

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> truth = HyperbolicModel.c0001()
    >>> g = np.stack(np.meshgrid(np.arange(-8, 9), np.arange(-6, 7)), -1).reshape(-1, 2)
    >>> plate = np.column_stack([12.0 * g, np.zeros(len(g))])
    >>> pose = Pose(np.eye(3), [0, 0, 800.0])
    >>> fit = fit_cubic_plate(truth.project(plate, pose), plate, pose, truth.f)
    >>> bool(fit.rms < 0.2)
    True
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    ideal = _ideal(points, pose, f)
    scale = float(np.sqrt(np.mean(np.sum(ideal ** 2, axis=1))))
    design = cubic_terms(ideal[:, 0] / scale, ideal[:, 1] / scale)
    coef, keep = _robust_lstsq(design, pixels)
    model = CubicModel(f, coef.T, scale, float(np.linalg.norm(ideal, axis=1).max() * 1.05))
    residuals = pixels - design @ coef
    dof = max(int(keep.sum()) - design.shape[1], 1)
    sigma2 = np.sum(residuals[keep] ** 2, axis=0) / dof
    inv = np.linalg.pinv(design[keep].T @ design[keep])
    names = [f"{axis}{k}" for axis in ("cx", "cy") for k in range(design.shape[1])]
    cov = np.zeros((2 * design.shape[1],) * 2)
    n = design.shape[1]
    cov[:n, :n], cov[n:, n:] = sigma2[0] * inv, sigma2[1] * inv
    values = coef.T.ravel()
    params = {name: {"value": float(v), "std": float(np.sqrt(cov[k, k])), "unit": "px"}
              for k, (name, v) in enumerate(zip(names, values, strict=True))}
    return ModelFit("cubic", model, residuals, params, {"names": names, "matrix": cov.tolist()},
                    [f"coefficients of the monomials of ideal (x, y) / {scale:.3f} mm"])


def fit_linear_plate(pixels, points, pose: Pose, f: float) -> ModelFit:
    """Linear model (a homography from the ideal plane to pixels) given the plate's pose.

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
    points : array_like, shape (N, 3)
        Plate coordinates, mm.
    pose : Pose
    f : float

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(-3, 4), np.arange(-3, 4)), -1).reshape(-1, 2)
    >>> plate = np.column_stack([10.0 * g, np.zeros(len(g))])
    >>> truth = LinearModel(900.0, np.array([[2.0, 0.1, 380], [0, 2.1, 290], [0, 0, 1]]))
    >>> pose = Pose(np.eye(3), [0, 0, 800.0])
    >>> fit = fit_linear_plate(truth.project(plate, pose), plate, pose, 900.0)
    >>> bool(fit.rms < 1e-8)
    True
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    ideal = _ideal(points, pose, f)
    homography = fit_homography(ideal, pixels)
    model = LinearModel(f, homography)
    residuals = pixels - model.ideal_to_pixels(ideal)
    names = [f"h{r}{c}" for r in range(3) for c in range(3)][:8]
    params = {name: {"value": float(v), "std": float("nan"), "unit": "px/mm or px"}
              for name, v in zip(names, homography.ravel()[:8], strict=True)}
    return ModelFit("linear", model, residuals, params, {"names": names, "matrix": None},
                    ["homography from the ideal plane (mm) to pixels, h22 = 1"])


def _ideal(points, pose: Pose, f: float) -> np.ndarray:
    xray = pose.apply(points)
    return f * xray[:, :2] / xray[:, 2:3]


def model_from_dict(data: dict) -> ProjectionModel:
    """Rebuild a model from its ``to_dict()`` description.

    Parameters
    ----------
    data : dict
        ``"type"`` (``"hyperbolic"``, ``"cubic"`` or ``"linear"``), that model's parameters
        and, optionally, ``"mount"``: the (3, 4) matrix ``[R | t]`` (default identity).

    Returns
    -------
    ProjectionModel
        A :class:`~epiray.geometry.hyperbolic.HyperbolicModel`, :class:`CubicModel` or
        :class:`LinearModel`.

    Raises
    ------
    ValueError
        When the type is unknown.
    KeyError
        When a parameter of the model is missing.

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> m = HyperbolicModel.c0001()
    >>> bool(np.allclose(model_from_dict(m.to_dict()).parameters, m.parameters))
    True
    """
    from ..geometry.hyperbolic import HyperbolicModel

    kind = data.get("type")
    mount_m = np.asarray(data.get("mount", np.hstack([np.eye(3), np.zeros((3, 1))])), float)
    mount = Pose(mount_m[:, :3], mount_m[:, 3])
    if kind == "hyperbolic":
        return HyperbolicModel(*(float(data[k]) for k in
                                 ("alpha", "u0", "v0", "f", "a", "b", "kx", "ky")), mount=mount)
    if kind == "cubic":
        return CubicModel(float(data["f"]), np.asarray(data["coefficients"], float),
                          float(data["scale"]), float(data["valid_radius"]), mount)
    if kind == "linear":
        return LinearModel(float(data["f"]), np.asarray(data["homography"], float), mount)
    raise ValueError(f"unknown model type {kind!r} (expected hyperbolic, cubic or linear)")
