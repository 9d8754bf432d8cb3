"""The cubic model: a bivariate cubic polynomial from the ideal plane to pixels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arrays import as_points
from .model import ProjectionModel
from .pose import Pose

N_TERMS = 10  # 1, x, y, x², xy, y², x³, x²y, xy², y³


def cubic_terms(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The 10 monomials of a bivariate cubic, shape (N, 10).

    Parameters
    ----------
    x, y : ndarray, shape (N,)
        Coordinates, in the model's normalised units (ideal mm / ``scale``).

    Returns
    -------
    ndarray, shape (N, 10)
        Columns ``1, x, y, x², xy, y², x³, x²y, xy², y³``.
    """
    one = np.ones_like(x)
    return np.stack([one, x, y, x * x, x * y, y * y, x ** 3, x * x * y, x * y * y, y ** 3],
                    axis=1)


def cubic_term_derivatives(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d/dx and d/dy of :func:`cubic_terms`, each shape (N, 10).

    Parameters
    ----------
    x, y : ndarray, shape (N,)
        Coordinates, as for :func:`cubic_terms`.

    Returns
    -------
    dx, dy : ndarray, shape (N, 10)
        Derivatives of the monomials with respect to ``x`` and to ``y``.
    """
    zero, one = np.zeros_like(x), np.ones_like(x)
    dx = np.stack([zero, one, zero, 2 * x, y, zero, 3 * x * x, 2 * x * y, y * y, zero], axis=1)
    dy = np.stack([zero, zero, one, zero, x, 2 * y, zero, x * x, 2 * x * y, 3 * y * y], axis=1)
    return dx, dy


@dataclass(frozen=True)
class CubicModel(ProjectionModel):
    """Pixels as a cubic polynomial of the ideal-plane point (10 terms per image axis).

    The polynomial is evaluated on ideal coordinates divided by ``scale`` (mm) for
    conditioning. It is only trusted inside the disc of radius ``valid_radius`` (mm) of the
    ideal plane, the region it was fitted on; outside it gives NaN. The inverse map is a
    vectorised Newton iteration started from the inverse of the polynomial's affine part.

    Parameters
    ----------
    f : float
        Source to projection-plane distance, mm.
    coefficients : ndarray, shape (2, 10)
        Rows: pixel x and y; columns: the monomials of :func:`cubic_terms`.
    scale : float
        Normalisation of the ideal coordinates, mm.
    valid_radius : float
        Radius of the valid disc in the ideal plane, mm.
    mount : Pose
        Fixed transform applied after each view's pose.

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> truth = HyperbolicModel.c0001()
    >>> cubic = CubicModel.fit_to_model(truth, (768, 572))
    >>> bool(np.abs(cubic.ideal_to_pixels(np.array([[10.0, 20.0]]))
    ...             - truth.ideal_to_pixels(np.array([[10.0, 20.0]]))).max() < 1.0)
    True
    """

    f: float
    coefficients: np.ndarray
    scale: float = 100.0
    valid_radius: float = np.inf
    mount: Pose = field(default_factory=Pose.identity)

    def __post_init__(self):
        c = np.array(self.coefficients, dtype=np.float64)
        if c.shape != (2, N_TERMS) or not np.isfinite(c).all():
            raise ValueError(f"cubic coefficients must be a finite (2, 10) array, got {c.shape}")
        if not (self.f > 0 and self.scale > 0 and self.valid_radius > 0):
            raise ValueError("f, scale and valid_radius must be positive")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)
        affine = np.array([[c[0, 1], c[0, 2]], [c[1, 1], c[1, 2]]]) / self.scale
        if abs(np.linalg.det(affine)) < 1e-300:
            raise ValueError("the cubic model's linear part is singular")
        object.__setattr__(self, "_affine_inv", np.linalg.inv(affine))

    @classmethod
    def fit(cls, ideal, pixels, f: float, *, scale: float | None = None,
            mount: Pose | None = None) -> CubicModel:
        """Linear least-squares fit of the polynomial to correspondences.

        Parameters
        ----------
        ideal : array_like, shape (N, 2)
            Ideal-plane points, mm (N >= 10).
        pixels : array_like, shape (N, 2)
            Their pixels.
        f : float
            Source to projection-plane distance, mm.
        scale : float, optional
            Normalisation, mm; by default the RMS radius of ``ideal``.
        mount : Pose, optional
            Fixed transform applied after each view's pose; identity by default.

        Returns
        -------
        CubicModel
            Valid within 1.05 times the largest radius of ``ideal``.

        Raises
        ------
        ValueError
            When ``ideal`` and ``pixels`` differ in length, have fewer than 10 points, or
            contain NaN or infinite values.
        """
        ideal, pixels = as_points(ideal, 2, "ideal"), as_points(pixels, 2, "pixels")
        if len(ideal) != len(pixels) or len(ideal) < N_TERMS:
            raise ValueError(f"the cubic fit needs >= {N_TERMS} pairs of equal length, "
                             f"got {len(ideal)} and {len(pixels)}")
        radius = np.linalg.norm(ideal, axis=1)
        scale = float(scale or np.sqrt(np.mean(radius ** 2)) or 1.0)
        design = cubic_terms(ideal[:, 0] / scale, ideal[:, 1] / scale)
        coefficients = np.linalg.lstsq(design, pixels, rcond=None)[0].T
        return cls(f, coefficients, scale, float(radius.max() * 1.05), mount or Pose.identity())

    @classmethod
    def fit_to_model(cls, model: ProjectionModel, image_size, step: float = 8.0) -> CubicModel:
        """The cubic model closest to another model over a ``(width, height)`` image.

        Parameters
        ----------
        model : ProjectionModel
            The model to approximate; its ``f`` and ``mount`` are kept.
        image_size : tuple of int
            ``(width, height)``, pixels.
        step : float
            Spacing of the grid of pixels fitted on, px.

        Returns
        -------
        CubicModel
            The least-squares fit (:meth:`fit`) to the grid pixels and their ideal-plane points.

        Raises
        ------
        ValueError
            When fewer than 10 grid pixels have an ideal-plane point under ``model``.
        """
        w, h = image_size
        gx, gy = np.meshgrid(np.arange(0.0, w, step), np.arange(0.0, h, step))
        pixels = np.column_stack([gx.ravel(), gy.ravel()])
        ideal = model.pixels_to_ideal(pixels)
        ok = np.isfinite(ideal).all(axis=1)
        return cls.fit(ideal[ok], pixels[ok], model.f, mount=model.mount)

    def to_dict(self) -> dict:
        """A JSON-serialisable description: ``"type": "cubic"``, parameters and ``mount``."""
        return {"type": "cubic", "f": float(self.f), "coefficients": self.coefficients.tolist(),
                "scale": float(self.scale), "valid_radius": float(self.valid_radius),
                "mount": self.mount.as_matrix().tolist()}

    def ideal_domain(self, ideal: np.ndarray) -> np.ndarray:
        """Boolean mask of ideal-plane points in the valid disc (radius ``valid_radius``).

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
            False for NaN points.
        """
        with np.errstate(invalid="ignore"):
            return np.hypot(ideal[:, 0], ideal[:, 1]) <= self.valid_radius

    def ideal_line_interval(self, p0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parameter range ``(t_lo, t_hi)`` of lines ``p0 + t u`` inside the valid disc.

        Unbounded when ``valid_radius`` is infinite.

        Parameters
        ----------
        p0 : ndarray, shape (N, 2)
            A point of each line, mm.
        u : ndarray, shape (N, 2)
            Unit directions of the lines.

        Returns
        -------
        t_lo, t_hi : ndarray, shape (N,)
            mm along the lines; NaN where a line misses the disc.
        """
        # Where the line p0 + t u (u unit) crosses the valid disc.
        if not np.isfinite(self.valid_radius):
            return super().ideal_line_interval(p0, u)
        b = np.sum(p0 * u, axis=1)
        c = np.sum(p0 * p0, axis=1) - self.valid_radius ** 2
        with np.errstate(invalid="ignore"):
            root = np.sqrt(b * b - c)
        return -b - root, -b + root

    def ideal_to_pixels(self, ideal: np.ndarray) -> np.ndarray:
        """Map ideal-plane points to pixels by the polynomial; NaN outside the valid disc.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.
        """
        terms = cubic_terms(ideal[:, 0] / self.scale, ideal[:, 1] / self.scale)
        pixels = terms @ self.coefficients.T
        pixels[~self.ideal_domain(ideal)] = np.nan
        return pixels

    def ideal_jacobian(self, ideal: np.ndarray) -> np.ndarray:
        """Jacobian d(pixel)/d(ideal) of the polynomial (not masked outside the valid disc).

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2, 2)
            ``[k, i, j]`` = d pixel_i / d ideal_j at point k, px/mm.
        """
        dx, dy = cubic_term_derivatives(ideal[:, 0] / self.scale, ideal[:, 1] / self.scale)
        return np.stack([dx @ self.coefficients.T, dy @ self.coefficients.T],
                        axis=2) / self.scale

    def pixels_to_ideal(self, pixels: np.ndarray, *, tol: float = 1e-13,
                        max_iter: int = 50) -> np.ndarray:
        """Map pixels to ideal-plane points by Newton iteration on the polynomial.

        Parameters
        ----------
        pixels : ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.
        tol : float
            Stop when no Newton step exceeds ``tol * scale``, mm.
        max_iter : int
            Newton iterations at most.

        Returns
        -------
        ndarray, shape (N, 2)
            Ideal-plane points, mm; NaN where the iteration did not converge or the point
            lies outside the valid disc.
        """
        c = self.coefficients
        # Start from the inverse of the affine part, then Newton on the full polynomial.
        ideal = (pixels - c[:, 0]) @ self._affine_inv.T
        active = np.arange(len(pixels))
        for _ in range(max_iter):
            q = ideal[active]
            terms = cubic_terms(q[:, 0] / self.scale, q[:, 1] / self.scale)
            error = terms @ c.T - pixels[active]
            jac = self.ideal_jacobian(q)
            with np.errstate(invalid="ignore"):
                step = np.linalg.solve(jac, error[:, :, None])[:, :, 0]
            ideal[active] = q - step
            moving = ~(np.abs(step).max(axis=1) <= tol * self.scale)
            active = active[moving]
            if active.size == 0:
                break
        ideal[active] = np.nan  # did not converge: no trustworthy inverse there
        ideal[~self.ideal_domain(ideal)] = np.nan
        return ideal
