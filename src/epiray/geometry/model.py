"""The interface shared by every imaging model: X-ray source, ideal projection plane, pixels.

Every model factors the same way (design notes, section 2):

1. casting -> X-ray coordinates by the view's :class:`~epiray.geometry.pose.Pose`
   (then by the model's fixed ``mount`` pose, identity for GDXray);
2. central projection from the source onto the *ideal plane* ``Z = f``:
   ``(x, y) = f (X, Y) / Z`` in mm;
3. a model-specific map from the ideal plane to pixels (``ideal_to_pixels``), which is where the
   models differ: a homography (linear), the hyperbolic screen + CCD, or a cubic polynomial.

Because step 3 is a 2-D map that does not depend on the view, the epipolar geometry is linear in
the ideal plane; :mod:`epiray.geometry.epipolar` builds on that.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod

import numpy as np

from .arrays import as_points, rotate
from .pose import Pose

INVALID_POLICIES = ("warn", "nan", "raise")


class OutsideModelWarning(UserWarning):
    """Some points have no image under the model (behind the source or off the screen)."""


class OutsideModelError(ValueError):
    """Raised with ``on_invalid="raise"`` when points have no image under the model."""


class ProjectionModel(ABC):
    """Base class of the imaging models.

    Subclasses define ``f`` (mm), ``mount`` (a :class:`Pose`), :meth:`ideal_to_pixels`,
    :meth:`pixels_to_ideal`, :meth:`ideal_jacobian` and :meth:`to_dict`.
    """

    f: float
    mount: Pose

    # -- the model-specific 2-D map ----------------------------------------------------------
    @abstractmethod
    def ideal_to_pixels(self, ideal: np.ndarray) -> np.ndarray:
        """Map ideal-plane points (N, 2) mm to pixels (N, 2); NaN outside the model's domain.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.
        """

    @abstractmethod
    def pixels_to_ideal(self, pixels: np.ndarray) -> np.ndarray:
        """Map pixels (N, 2) to ideal-plane points (N, 2) mm (the inverse of the above).

        Parameters
        ----------
        pixels : ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.

        Returns
        -------
        ndarray, shape (N, 2)
            Ideal-plane points, mm; NaN where a model has no inverse.
        """

    @abstractmethod
    def ideal_jacobian(self, ideal: np.ndarray) -> np.ndarray:
        """Jacobian d(pixel)/d(ideal) at ideal-plane points, shape (N, 2, 2), px/mm.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2, 2)
            ``[k, i, j]`` = d pixel_i / d ideal_j at point k, px/mm.
        """

    @abstractmethod
    def to_dict(self) -> dict:
        """A JSON-serialisable description (``{"type": ..., parameters}``)."""

    def ideal_domain(self, ideal: np.ndarray) -> np.ndarray:
        """Boolean mask (N,) of ideal-plane points that have an image. All, by default.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
            By default True for every finite point.
        """
        return np.isfinite(ideal).all(axis=1)

    def ideal_line_interval(self, p0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parameter range ``(t_lo, t_hi)``, each (N,), of lines ``p0 + t u`` inside the domain.

        Unbounded by default; NaN where a line misses the domain.

        Parameters
        ----------
        p0 : ndarray, shape (N, 2)
            A point of each line, mm.
        u : ndarray, shape (N, 2)
            Unit directions of the lines.

        Returns
        -------
        t_lo, t_hi : ndarray, shape (N,)
            mm along the lines; by default ``-inf`` and ``inf``.
        """
        return np.full(len(p0), -np.inf), np.full(len(p0), np.inf)

    # -- the shared geometry -----------------------------------------------------------------
    def view_pose(self, pose: Pose) -> Pose:
        """The full casting -> model-frame transform of a view: ``mount ∘ pose``.

        Parameters
        ----------
        pose : Pose
            The view's manipulator pose.

        Returns
        -------
        Pose
            Casting -> X-ray coordinates of the model (source at the origin, Z along the beam).
        """
        return self.mount @ pose

    def ideal_projection_matrix(self, pose: Pose) -> np.ndarray:
        """(3, 4) matrix mapping homogeneous casting points to homogeneous ideal-plane points.

        Parameters
        ----------
        pose : Pose
            The view's manipulator pose.

        Returns
        -------
        ndarray, shape (3, 4)
            ``diag(f, f, 1) [R | t]`` of :meth:`view_pose`; casting mm -> ideal-plane mm.
        """
        return np.diag([self.f, self.f, 1.0]) @ self.view_pose(pose).as_matrix()

    def project_to_ideal(self, points, pose: Pose) -> np.ndarray:
        """Central projection of casting points (N, 3) mm onto the ideal plane, (N, 2) mm.

        Points on or behind the source plane (Z <= 0) give NaN.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Points in casting coordinates, mm; NaN allowed (gives NaN).
        pose : Pose
            The view's manipulator pose.

        Returns
        -------
        ndarray, shape (N, 2)
            Ideal-plane points ``f (X, Y) / Z``, mm.

        Raises
        ------
        ValueError
            When ``points`` does not have shape (N, 3) or (3,).
        """
        xray = self.view_pose(pose).apply(points)
        z = xray[:, 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            ideal = self.f * xray[:, :2] / z
        ideal[~(z[:, 0] > 0)] = np.nan
        return ideal

    def project(self, points, pose: Pose, *, on_invalid: str = "warn") -> np.ndarray:
        """Project casting points to pixels.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Points in casting coordinates, mm.
        pose : Pose
            The view's manipulator pose.
        on_invalid : {"warn", "nan", "raise"}
            What to do with points that have no image (behind the source, outside the
            model's domain): NaN rows plus an :class:`OutsideModelWarning` (default), NaN rows
            silently, or :class:`OutsideModelError`.

        Returns
        -------
        ndarray, shape (N, 2)
            Pixels ``(x, y) = (column, row)``, 0-based.

        Examples
        --------
        >>> from epiray import HyperbolicModel, Pose
        >>> model = HyperbolicModel.c0001()
        >>> model.project([0.0, 0.0, 0.0], Pose.from_manipulator(0, 0, 500, 0, 0, 0)).shape
        (1, 2)
        """
        if on_invalid not in INVALID_POLICIES:
            raise ValueError(f"on_invalid must be one of {INVALID_POLICIES}, got {on_invalid!r}")
        points = as_points(points, 3)
        ideal = self.project_to_ideal(points, pose)
        pixels = self.ideal_to_pixels(ideal)
        bad = ~np.isfinite(pixels).all(axis=1)
        if bad.any():
            pixels[bad] = np.nan
            if on_invalid != "nan":
                message = (f"{int(bad.sum())} of {len(points)} point(s) have no image under "
                           f"{type(self).__name__} (behind the source or off the screen)")
                if on_invalid == "raise":
                    raise OutsideModelError(message)
                warnings.warn(message, OutsideModelWarning, stacklevel=2)
        return pixels

    def backproject(self, pixels, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """The X-ray beams through pixels, in casting coordinates.

        Parameters
        ----------
        pixels : array_like, shape (N, 2) or (2,)
            Pixels ``(x, y)``, 0-based.
        pose : Pose
            The view's manipulator pose.

        Returns
        -------
        origin : ndarray, shape (3,)
            The X-ray source in casting coordinates, mm (common to all beams).
        directions : ndarray, shape (N, 3)
            Unit directions of the beams in casting coordinates.

        Examples
        --------
        >>> from epiray import HyperbolicModel, Pose
        >>> model, pose = HyperbolicModel.c0001(), Pose.from_manipulator(0, 0, 500, 0, 0, 0)
        >>> origin, d = model.backproject([[380.0, 280.0]], pose)
        >>> np.allclose(model.project(origin + 500 * d, pose), [[380.0, 280.0]])
        True
        """
        pixels = as_points(pixels, 2, "pixels")
        ideal = self.pixels_to_ideal(pixels)
        rays = np.concatenate([ideal, np.full((len(ideal), 1), float(self.f))], axis=1)
        rays /= np.sqrt(np.einsum("ij,ij->i", rays, rays))[:, None]
        view = self.view_pose(pose)
        return view.source_in_casting, rotate(rays, view.rotation)

    def linearized(self, *, image_size=None, pixels=None, points=None, poses=None,
                   step: float = 8.0):
        """The best linear (pinhole) model of this system over an image region or a volume.

        The linear model shares ``f`` and ``mount``; its 3x3 homography from the ideal plane
        to pixels minimises the pixel error (least squares, Levenberg-Marquardt) over the
        region. A 3-D volume seen in some views maps to a region of the ideal plane, so a
        volume is given as sample points and the views' poses.

        Parameters
        ----------
        image_size : tuple of int, optional
            ``(width, height)``: fit over a grid with spacing ``step`` px covering the image.
        pixels : array_like, shape (N, 2), optional
            Fit over these pixels.
        points : array_like, shape (N, 3), optional
            Fit over the projections of these casting points (mm) into the views ``poses``.
        poses : sequence of Pose, optional
            The views, with ``points``.
        step : float
            Grid spacing in pixels with ``image_size``.

        Returns
        -------
        LinearModel

        Raises
        ------
        ValueError
            When not exactly one region is given (``points`` needs ``poses``), or fewer than 8
            of its pixels have an ideal-plane point.

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> linear = HyperbolicModel.c0001().linearized(image_size=(768, 572))
        >>> linear.homography.shape
        (3, 3)
        """
        from .linear import LinearModel, fit_homography

        given = [image_size is not None, pixels is not None, points is not None]
        if sum(given) != 1 or (points is not None) != (poses is not None):
            raise ValueError("give exactly one of image_size, pixels, or points with poses")
        if image_size is not None:
            w, h = image_size
            gx, gy = np.meshgrid(np.arange(0.0, w, step), np.arange(0.0, h, step))
            pixels = np.column_stack([gx.ravel(), gy.ravel()])
        elif points is not None:
            points = as_points(points, 3)
            pixels = np.concatenate([self.project(points, p, on_invalid="nan") for p in poses])
            pixels = pixels[np.isfinite(pixels).all(axis=1)]
        pixels = as_points(pixels, 2, "pixels")
        ideal = self.pixels_to_ideal(pixels)
        ok = np.isfinite(ideal).all(axis=1)
        if ok.sum() < 8:
            raise ValueError("too few valid pixels to fit a linear model")
        homography = fit_homography(ideal[ok], pixels[ok])
        return LinearModel(self.f, homography, self.mount)
