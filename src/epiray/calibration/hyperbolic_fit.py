"""Non-linear least-squares fit of the hyperbolic model (and a rigid pose) to hole centres.

Parameters: the model's ``alpha, u0, v0, a, b, kx, ky`` (``f`` is the gauge: scaling f, a
and b together while scaling kx, ky inversely changes no pixel, so f is fixed to the known
source-to-intensifier distance), and one rigid pose: the plate's pose for a single image,
the manipulator-to-source transform (the model's ``mount``) when the points are given in
manipulator coordinates of known poses. Any of the 13 may be fixed. The Jacobian is a
central difference computed for all parameters in one vectorised evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

from ..geometry.pose import Pose

INTRINSIC_NAMES = ("alpha", "u0", "v0", "a", "b", "kx", "ky")
POSE_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")
NAMES = INTRINSIC_NAMES + POSE_NAMES
UNITS = {"alpha": "rad", "u0": "px", "v0": "px", "a": "mm", "b": "mm", "kx": "px/mm",
         "ky": "px/mm", "rx": "rad", "ry": "rad", "rz": "rad", "tx": "mm", "ty": "mm",
         "tz": "mm", "f": "mm"}


@dataclass
class HyperbolicFit:
    """Result of :func:`fit_hyperbolic_points`.

    Attributes
    ----------
    intrinsics : dict
        ``alpha, u0, v0, f, a, b, kx, ky`` (f as given).
    pose : Pose
        The fitted rigid transform (plate pose, or mount).
    residuals : ndarray, shape (N, 2)
        Observed minus predicted pixels.
    names, values, std : list, ndarray (P,), ndarray (P,)
        The free parameters (pose as manipulator angles ``Rx Ry Rz`` and a translation),
        their values and standard deviations (NaN when not determined).
    covariance : ndarray, shape (P, P)
        Covariance of the free parameters from the Jacobian at the solution.
    fixed : dict
        Fixed parameters and their values.
    sigma : float
        Estimated centroid noise per coordinate from the residuals, px.
    inliers : ndarray of bool, shape (N,)
        Points within 5 sigma (used for the covariance and statistics).
    notes : list of str
        What the data does not determine (near-degenerate parameter combinations).
    """

    intrinsics: dict
    pose: Pose
    residuals: np.ndarray
    names: list
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    fixed: dict
    sigma: float
    inliers: np.ndarray
    notes: list = field(default_factory=list)


def _forward(theta: np.ndarray, points: np.ndarray, f: float) -> np.ndarray:
    """Pixels (B, N, 2) of points (N, 3) for B full parameter vectors theta (B, 13).

    The pose's rotation is ``Rx(rx) Ry(ry) Rz(rz)``, the manipulator convention, so that
    ``rz`` is the rotation about the beam and can be held at a known value.
    """
    alpha, u0, v0, a, b, kx, ky = (theta[:, k, None] for k in range(7))
    rot = Rotation.from_euler("XYZ", theta[:, 7:10]).as_matrix()
    xr = np.einsum("bij,nj->bni", rot, points) + theta[:, None, 10:13]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = f * xr[..., 0] / xr[..., 2]
        y = f * xr[..., 1] / xr[..., 2]
        q = 1.0 - x * x / (a * a) - y * y / (b * b)
        # Off the screen the model has no image: push the point far away, smoothly.
        c = 1.0 / np.sqrt(np.maximum(q, 1e-4))
    xs, ys = c * x, c * y
    ca, sa = np.cos(alpha), np.sin(alpha)
    row = kx * ca * xs + ky * sa * ys + u0  # GDXray u (1-based row)
    col = -kx * sa * xs + ky * ca * ys + v0  # GDXray v (1-based column)
    return np.stack([col - 1.0, row - 1.0], axis=-1)


def _steps(theta: np.ndarray) -> np.ndarray:
    h = 1e-6 * np.maximum(np.abs(theta), 1.0)
    h[7:10] = 1e-7  # angles: absolute steps, rad
    return h


def fit_hyperbolic_points(pixels, points, *, f: float, initial: dict, initial_pose: Pose,
                          fixed=(), loss: str = "soft_l1", f_scale: float | None = None
                          ) -> HyperbolicFit:
    """Fit the hyperbolic model and one rigid pose to point correspondences.

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
        Measured image points, px.
    points : array_like, shape (N, 3)
        Their 3-D coordinates before the unknown pose, mm (plate coordinates, or manipulator
        coordinates ``P_k(M)`` of known view poses for the mount).
    f : float
        Source-to-intensifier distance, mm (the gauge).
    initial : dict
        Start values of ``alpha, u0, v0, a, b, kx, ky``.
    initial_pose : Pose
        Start value of the pose; the fitted rotation is parameterised relative to it.
    fixed : iterable of str
        Names (from :data:`NAMES`) held at their start values, e.g. ``("tz",)`` for a known
        plate distance.
    loss : str
        Robust loss of ``scipy.optimize.least_squares``.
    f_scale : float, optional
        Inlier residual scale, px; by default three times the noise estimated in a first pass.

    Returns
    -------
    HyperbolicFit

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> truth = HyperbolicModel.c0001()
    >>> g = np.stack(np.meshgrid(np.arange(-8, 9), np.arange(-6, 7)), -1).reshape(-1, 2)
    >>> plate = np.column_stack([12.0 * g, np.zeros(len(g))])
    >>> pose = Pose.from_manipulator(2.0, -1.0, 800.0, 0.02, -0.01, 0.03)
    >>> px = truth.project(plate, pose)
    >>> start = dict(alpha=4.7, u0=285.0, v0=375.0, a=350.0, b=350.0, kx=2.0, ky=2.0)
    >>> fit = fit_hyperbolic_points(px, plate, f=truth.f, initial=start, fixed=("tz",),
    ...     initial_pose=Pose(np.eye(3), [0, 0, 800.0]))
    >>> bool(np.abs(fit.residuals).max() < 1e-6)
    True
    """
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    fixed = tuple(fixed)
    for name in fixed:
        if name not in NAMES:
            raise ValueError(f"unknown parameter {name!r}; choose from {NAMES}")
    full0 = np.array([initial[k] for k in INTRINSIC_NAMES]
                     + list(initial_pose.to_manipulator()[3:])
                     + list(initial_pose.translation), dtype=np.float64)
    free = np.array([n not in fixed for n in NAMES])

    def expand(x):
        full = full0.copy()
        full[free] = x
        return full

    def residuals(x, mask):
        return (_forward(expand(x)[None], points[mask], f)[0] - pixels[mask]).ravel()

    def jacobian(x, mask):
        full = expand(x)
        h = _steps(full)[free]
        batch = np.repeat(full[None], 2 * len(h), axis=0)
        cols = np.nonzero(free)[0]
        batch[np.arange(len(h)), cols] += h
        batch[len(h) + np.arange(len(h)), cols] -= h
        out = _forward(batch, points[mask], f)
        return ((out[: len(h)] - out[len(h):]) / (2 * h[:, None, None])).reshape(len(h), -1).T

    everyone = np.ones(len(pixels), bool)
    x = full0[free]
    scales = [1.0] if f_scale is None else [f_scale]
    for scale in scales:
        sol = scipy.optimize.least_squares(residuals, x, jac=jacobian, args=(everyone,),
                                           loss=loss, f_scale=scale, x_scale="jac",
                                           method="trf", xtol=1e-10, ftol=1e-12, gtol=1e-12,
                                           max_nfev=100)
        x = sol.x
    if f_scale is None:  # second pass with the scale from the noise of the first
        r = residuals(x, everyone).reshape(-1, 2)
        sigma = 1.4826 * np.median(np.abs(r - np.median(r, axis=0)))
        sol = scipy.optimize.least_squares(residuals, x, jac=jacobian, args=(everyone,),
                                           loss=loss, f_scale=max(3 * sigma, 1e-6),
                                           x_scale="jac", method="trf", xtol=1e-12,
                                           ftol=1e-12, gtol=1e-12, max_nfev=100)
        x = sol.x
    r = residuals(x, everyone).reshape(-1, 2)
    sigma_r = 1.4826 * np.median(np.abs(r - np.median(r, axis=0)))
    inliers = np.linalg.norm(r, axis=1) < max(5 * sigma_r * np.sqrt(2), 1e-9)
    if inliers.sum() < len(x):
        inliers[:] = True
    jac = jacobian(x, inliers)
    dof = max(2 * int(inliers.sum()) - len(x), 1)
    sigma = float(np.sqrt(np.sum(r[inliers] ** 2) / dof))
    covariance, notes = _covariance(jac, sigma, [n for n, k in zip(NAMES, free, strict=True)
                                                 if k])
    full = expand(x)
    rotation = Rotation.from_euler("XYZ", full[7:10]).as_matrix()
    intrinsics = dict(zip(INTRINSIC_NAMES, full[:7].tolist(), strict=True))
    intrinsics["f"] = float(f)
    names = [n for n, k in zip(NAMES, free, strict=True) if k]
    with np.errstate(invalid="ignore"):
        std = np.sqrt(np.diag(covariance))
    return HyperbolicFit(intrinsics=intrinsics, pose=Pose(rotation, full[10:13]),
                         residuals=-r, names=names, values=x, std=std, covariance=covariance,
                         fixed={n: float(full0[k]) for k, n in enumerate(NAMES) if not free[k]},
                         sigma=sigma, inliers=inliers, notes=notes)


def _covariance(jac: np.ndarray, sigma: float, names: list) -> tuple[np.ndarray, list]:
    """``sigma² (JᵀJ)⁻¹`` via a scaled SVD; NaN along directions the data does not fix."""
    scale = np.linalg.norm(jac, axis=0)
    scale[scale == 0] = 1.0
    js = jac / scale
    _, s, vt = np.linalg.svd(js, full_matrices=False)
    notes = []
    weak = s < 1e-6 * s[0]
    inv = np.where(weak, 0.0, 1.0 / np.where(weak, 1.0, s) ** 2)
    cov = (vt.T * inv) @ vt * sigma ** 2 / np.outer(scale, scale)
    if weak.any():
        for v in vt[weak]:
            involved = [names[k] for k in np.argsort(-np.abs(v))[:4] if abs(v[k]) > 0.2]
            notes.append("not determined by the data: a combination of " + ", ".join(involved))
        bad = np.abs(vt[weak]).max(axis=0) > 0.05
        cov[bad, :] = np.nan
        cov[:, bad] = np.nan
    # Near-degenerate groups: parameters linked by strong correlations.
    std = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    linked = np.isfinite(corr) & (np.abs(corr) > 0.98)
    group = np.arange(len(names))
    for _ in range(len(names)):  # connected components by repeated min-propagation
        group = np.array([group[linked[k] | (np.arange(len(names)) == k)].min()
                          for k in range(len(names))])
    for g in np.unique(group):
        members = [names[k] for k in np.nonzero(group == g)[0]]
        if len(members) > 1:
            notes.append("strongly correlated (|r| > 0.98), only their combination is well "
                         "determined by these data: " + ", ".join(members))
    return cov, notes
