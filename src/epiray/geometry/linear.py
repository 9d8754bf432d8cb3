"""The linear (pinhole) model: central projection and a homography to pixels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize

from .arrays import from_homogeneous, to_homogeneous
from .model import ProjectionModel
from .pose import Pose


def _normalising_transform(points: np.ndarray) -> np.ndarray:
    """Hartley normalisation: centroid to 0, mean distance sqrt(2), shape (3, 3)."""
    centre = points.mean(axis=0)
    scale = np.sqrt(2.0) / max(np.linalg.norm(points - centre, axis=1).mean(), 1e-300)
    return np.array([[scale, 0.0, -scale * centre[0]], [0.0, scale, -scale * centre[1]],
                     [0.0, 0.0, 1.0]])


def fit_homography(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Homography minimising the target-side distance, shape (3, 3), ``H[2, 2] = 1``.

    Normalised DLT for the start, then Levenberg-Marquardt on the reprojection error.

    Parameters
    ----------
    source, target : ndarray, shape (N, 2)
        Corresponding points, N >= 4.

    Returns
    -------
    ndarray, shape (3, 3)
        Maps homogeneous ``source`` points to homogeneous ``target`` points.

    Raises
    ------
    ValueError
        From SciPy's Levenberg-Marquardt, when N < 4.

    Examples
    --------
    >>> src = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [0.5, 0.2]], float)
    >>> np.allclose(fit_homography(src, 2 * src + 3), [[2, 0, 3], [0, 2, 3], [0, 0, 1]])
    True
    """
    ts, tt = _normalising_transform(source), _normalising_transform(target)
    s = from_homogeneous(to_homogeneous(source) @ ts.T)
    t = from_homogeneous(to_homogeneous(target) @ tt.T)
    n = len(s)
    rows = np.zeros((2 * n, 9))
    sh = to_homogeneous(s)
    rows[0::2, 0:3] = sh
    rows[0::2, 6:9] = -t[:, :1] * sh
    rows[1::2, 3:6] = sh
    rows[1::2, 6:9] = -t[:, 1:] * sh
    h_norm = np.linalg.svd(rows, full_matrices=False)[2][-1].reshape(3, 3)
    h = np.linalg.inv(tt) @ h_norm @ ts
    h /= h[2, 2]

    def residuals(p):
        hh = np.append(p, 1.0).reshape(3, 3)
        return (from_homogeneous(to_homogeneous(source) @ hh.T) - target).ravel()

    sol = scipy.optimize.least_squares(residuals, h.ravel()[:8], method="lm",
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.append(sol.x, 1.0).reshape(3, 3)


@dataclass(frozen=True)
class LinearModel(ProjectionModel):
    """Pinhole model: pixels = ``H (x, y, 1)`` of the ideal-plane point ``(x, y) = f (X, Y)/Z``.

    With ``mount`` and ``f`` this represents any finite 3x4 projection matrix
    (see :meth:`from_projection_matrix`).

    Parameters
    ----------
    f : float
        Source to projection-plane distance, mm.
    homography : ndarray, shape (3, 3)
        Ideal plane (mm) to pixels; for a CCD the matrix of the hyperbolic model.
    mount : Pose
        Fixed transform applied after each view's pose.

    Examples
    --------
    >>> model = LinearModel(1000.0, np.array([[2.0, 0, 384], [0, 2.0, 286], [0, 0, 1]]))
    >>> model.project([[0.0, 0.0, 500.0]], Pose.identity()).tolist()
    [[384.0, 286.0]]
    """

    f: float
    homography: np.ndarray
    mount: Pose = field(default_factory=Pose.identity)

    def __post_init__(self):
        h = np.array(self.homography, dtype=np.float64)
        if h.shape != (3, 3) or not np.isfinite(h).all():
            raise ValueError(f"homography must be a finite (3, 3) matrix, got shape {h.shape}")
        if not (np.isfinite(self.f) and self.f > 0):
            raise ValueError(f"f must be a positive number, got {self.f}")
        if abs(np.linalg.det(h)) < 1e-300:
            raise ValueError("homography is singular")
        h.setflags(write=False)
        object.__setattr__(self, "homography", h)
        object.__setattr__(self, "_inverse", np.linalg.inv(h))

    @classmethod
    def from_projection_matrix(cls, matrix, f: float = 1000.0) -> LinearModel:
        """A linear model whose identity-pose projection matrix is ``matrix`` (3, 4).

        ``matrix = K [R | t]`` is split by an RQ decomposition; ``f`` only sets the scale of
        the ideal plane and changes no pixel.

        Parameters
        ----------
        matrix : array_like, shape (3, 4)
            Projection matrix, homogeneous casting mm -> homogeneous pixels, any scale or sign.
        f : float
            Source to projection-plane distance of the model, mm.

        Returns
        -------
        LinearModel
            ``[R | t]`` as ``mount``, ``K diag(1/f, 1/f, 1)`` as ``homography``.

        Raises
        ------
        ValueError
            When ``matrix`` is not a finite (3, 4) array or its left (3, 3) block is
            singular (condition number 1e12 or more).
        """
        p = np.asarray(matrix, dtype=np.float64)
        if p.shape != (3, 4) or not np.isfinite(p).all():
            raise ValueError(f"projection matrix must be a finite (3, 4) array, got {p.shape}")
        # A camera at infinity, or no camera: K [R | t] has an invertible left block. A
        # finite camera's condition number grows with its focal length in pixels (1e3-1e5).
        condition = np.linalg.cond(p[:, :3])
        if not condition < 1e12:
            raise ValueError(f"projection matrix: its left (3, 3) block is singular "
                             f"(condition number {condition:.3g}), not a finite camera")
        k, r = scipy.linalg.rq(p[:, :3])
        signs = np.sign(np.diag(k))
        signs[signs == 0] = 1.0
        k, r = k * signs, signs[:, None] * r
        t = np.linalg.solve(k, p[:, 3])
        if np.linalg.det(r) < 0:  # a mirrored camera: P and -P are the same projection
            r, t = -r, -t
            k = -k
        return cls(f, k @ np.diag([1.0 / f, 1.0 / f, 1.0]), Pose(r, t))

    def projection_matrix(self, pose: Pose) -> np.ndarray:
        """The 3x4 projection matrix of a view, homogeneous casting mm -> homogeneous pixels.

        Parameters
        ----------
        pose : Pose
            The view's manipulator pose.

        Returns
        -------
        ndarray, shape (3, 4)
            ``homography @`` :meth:`ideal_projection_matrix`.
        """
        return self.homography @ self.ideal_projection_matrix(pose)

    def to_dict(self) -> dict:
        """A JSON-serialisable description: ``"type": "linear"``, parameters and ``mount``."""
        return {"type": "linear", "f": float(self.f), "homography": self.homography.tolist(),
                "mount": self.mount.as_matrix().tolist()}

    def ideal_to_pixels(self, ideal: np.ndarray) -> np.ndarray:
        """Map ideal-plane points to pixels by the homography.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based; ``inf``/NaN on the homography's line at infinity.
        """
        h = self.homography
        x, y = ideal[:, 0], ideal[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = 1.0 / (h[2, 0] * x + h[2, 1] * y + h[2, 2])
            return np.column_stack([(h[0, 0] * x + h[0, 1] * y + h[0, 2]) * w,
                                    (h[1, 0] * x + h[1, 1] * y + h[1, 2]) * w])

    def pixels_to_ideal(self, pixels: np.ndarray) -> np.ndarray:
        """Map pixels to ideal-plane points by the inverse homography.

        Parameters
        ----------
        pixels : ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.

        Returns
        -------
        ndarray, shape (N, 2)
            Ideal-plane points, mm.
        """
        return from_homogeneous(to_homogeneous(pixels) @ self._inverse.T)

    def ideal_jacobian(self, ideal: np.ndarray) -> np.ndarray:
        """Jacobian d(pixel)/d(ideal) of the homography.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2, 2)
            ``[k, i, j]`` = d pixel_i / d ideal_j at point k, px/mm.
        """
        h = self.homography
        w = to_homogeneous(ideal) @ h[2]
        pixels = self.ideal_to_pixels(ideal)
        return (h[None, :2, :2] - pixels[:, :, None] * h[None, 2:3, :2]) / w[:, None, None]
