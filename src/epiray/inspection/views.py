"""Fast projection and triangulation over the views of one sequence.

Tracking projects a handful of points into tens of views many times; calling
``model.project`` view by view costs more in Python overhead than in arithmetic. A
:class:`ViewSet` precomputes every view's ideal-plane projection matrix once and then
projects N points into V views with one matrix product and one call of the model's 2-D map.
It uses only the public :class:`~epiray.geometry.model.ProjectionModel` interface, so it
works for every imaging model.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from ..geometry.triangulation import triangulate_linear


class ViewSet:
    """The views of a sequence under one imaging model.

    Parameters
    ----------
    model : ProjectionModel
    poses : sequence of Pose, length F

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> model = HyperbolicModel.c0001()
    >>> poses = [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, w) for w in (0.0, 0.1)]
    >>> views = ViewSet(model, poses)
    >>> p = np.array([[-40.0, 10.0, -15.0]])
    >>> bool(np.allclose(views.project(p)[1], model.project(p, poses[1])))
    True
    """

    def __init__(self, model: ProjectionModel, poses: Sequence[Pose]):
        self.model = model
        self.poses = list(poses)
        self.matrices = np.stack([model.ideal_projection_matrix(p) for p in self.poses])

    def __len__(self) -> int:
        return len(self.poses)

    def project(self, points: np.ndarray, views=None) -> np.ndarray:
        """Pixels of points in views, shape (V, N, 2); NaN where a point has no image.

        Parameters
        ----------
        points : ndarray, (N, 3)
            Casting coordinates, mm.
        views : array_like of int, optional
            View indices (default: all).

        Returns
        -------
        ndarray, (V, N, 2)
            ``(x, y)``, px.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        mats = self.matrices if views is None else self.matrices[np.asarray(views, int)]
        h = np.einsum("vij,nj->vni", mats[:, :, :3], points) + mats[:, None, :, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            ideal = h[..., :2] / h[..., 2:3]
        ideal[h[..., 2] <= 0] = np.nan
        flat = ideal.reshape(-1, 2)
        ok = np.isfinite(flat).all(axis=1)
        ok[ok] = self.model.ideal_domain(flat[ok])
        pixels = np.full_like(flat, np.nan)
        if ok.any():
            pixels[ok] = self.model.ideal_to_pixels(flat[ok])
        return pixels.reshape(ideal.shape)

    def triangulate(self, views: np.ndarray, pixels: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Linear triangulation in the ideal plane, with pixel residuals.

        Parameters
        ----------
        views : ndarray of int, (V,)
        pixels : ndarray, (V, 2) or (V, N, 2)
            NaN where a view does not see a point.

        Returns
        -------
        points : ndarray, (3,) or (N, 3), mm
        residuals : ndarray, (V,) or (N, V), px
        """
        pixels = np.asarray(pixels, dtype=np.float64)
        single = pixels.ndim == 2
        x = pixels[:, None, :] if single else pixels
        v, n = x.shape[:2]
        flat = x.reshape(-1, 2)
        seen = np.isfinite(flat).all(axis=1)
        ideal = np.full_like(flat, np.nan)
        ideal[seen] = self.model.pixels_to_ideal(flat[seen])
        points = triangulate_linear(self.matrices[np.asarray(views, int)], ideal.reshape(v, n, 2))
        residuals = np.linalg.norm(self.project(points, views) - x, axis=2).T  # (N, V)
        if single:
            return points[0], residuals[0]
        return points, residuals

    def project_with_jacobian(self, point: np.ndarray, views: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of one point in views and their derivatives by the point.

        Central differences (1 um), all evaluations in one projection call.

        Parameters
        ----------
        point : ndarray, (3,), mm
        views : ndarray of int, (V,)

        Returns
        -------
        pixels : ndarray, (V, 2), px
        jacobian : ndarray, (2 V, 3), px per mm
            Rows ``x`` then ``y`` of each view in turn.
        """
        step = 1e-3  # mm
        probes = np.concatenate([np.zeros((1, 3)), step * np.eye(3), -step * np.eye(3)])
        x = self.project(point + probes, views)  # (V, 7, 2)
        jac = ((x[:, 1:4] - x[:, 4:7]) / (2 * step)).transpose(0, 2, 1).reshape(-1, 3)
        return x[:, 0], jac

    def back_project_to_plane(self, views: np.ndarray, pixels: np.ndarray, z_mm: float
                              ) -> np.ndarray:
        """Where the rays through pixels meet the casting's plane ``Z = z_mm``.

        The inverse of :meth:`project` for points of that plane, through the full model
        (the intensifier's distortion included), not its first-order Jacobian.

        Parameters
        ----------
        views : ndarray of int, (V,)
        pixels : ndarray, (V, N, 2)
            Pixels of each view, px.
        z_mm : float
            The plane, casting Z, mm.

        Returns
        -------
        ndarray, (V, N, 2)
            Casting X, Y of the plane's points, mm.

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> model = HyperbolicModel.c0001()
        >>> views = ViewSet(model, [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.5)])
        >>> x = views.project(np.array([[-40.0, 10.0, -15.0]]))
        >>> views.back_project_to_plane(np.array([0]), x, -15.0).round(9).tolist()
        [[[-40.0, 10.0]]]
        """
        views = np.asarray(views, int)
        pixels = np.asarray(pixels, dtype=np.float64)
        ideal = self.model.pixels_to_ideal(pixels.reshape(-1, 2)).reshape(pixels.shape)
        mats = self.matrices[views]
        # the plane's points (X, Y, 1) to homogeneous ideal points, one homography a view
        plane = np.stack([mats[:, :, 0], mats[:, :, 1], mats[:, :, 2] * z_mm + mats[:, :, 3]],
                         axis=2)
        h = np.concatenate([ideal, np.ones(ideal.shape[:2] + (1,))], axis=2)
        back = np.einsum("vij,vnj->vni", np.linalg.inv(plane), h)
        with np.errstate(divide="ignore", invalid="ignore"):
            return back[..., :2] / back[..., 2:3]

    def refine(self, views: np.ndarray, pixels: np.ndarray, start: np.ndarray,
               iterations: int = 6, weights: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Minimise the pixel reprojection error of one point through the full model.

        Gauss-Newton from ``start`` with the central-difference Jacobian of
        :meth:`project_with_jacobian`.

        Parameters
        ----------
        views : ndarray of int, (V,)
        pixels : ndarray, (V, 2)
        start : ndarray, (3,)
            Initial point, mm (e.g. from :meth:`triangulate`).
        iterations : int
        weights : ndarray, (V,), optional
            Weight of each view's squared residual (default 1).

        Returns
        -------
        point : ndarray, (3,), mm
        residuals : ndarray, (V,), px
        """
        views = np.asarray(views, int)
        root = np.ones(len(views)) if weights is None else np.sqrt(np.asarray(weights, float))
        root = np.repeat(root, 2)
        target = np.asarray(pixels, dtype=np.float64)
        point = np.asarray(start, dtype=np.float64).copy()
        for _ in range(iterations):
            x, jac = self.project_with_jacobian(point, views)
            r = (x - target).reshape(-1)
            ok = np.isfinite(r) & np.isfinite(jac).all(axis=1)
            if ok.sum() < 3:
                break
            delta = np.linalg.lstsq(jac[ok] * root[ok, None], -r[ok] * root[ok], rcond=None)[0]
            point += delta
            if np.abs(delta).max() < 1e-6:
                break
        residuals = np.linalg.norm(self.project(point[None], views)[:, 0] - target, axis=1)
        return point, residuals

    def position_sigma(self, views: np.ndarray, point: np.ndarray, residuals: np.ndarray,
                       floor_px: float = 0.3) -> np.ndarray:
        """Standard deviation of a triangulated point along X, Y and Z, mm.

        First-order propagation ``sigma^2 (J^T J)^-1`` of the pixel noise through the
        geometry of the views, ``sigma`` estimated from the reprojection residuals
        (``sum r^2 / (2 V - 3)``, at least ``floor_px``). With a rotation axis almost
        parallel to the beam the depth is the weak direction: this says by how much.

        Parameters
        ----------
        views : ndarray of int, (V,)
        point : ndarray, (3,), mm
        residuals : ndarray, (V,), px
        floor_px : float
            Smallest pixel noise assumed, px.

        Returns
        -------
        ndarray, (3,), mm
            NaN when fewer than two views see the point.

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> model = HyperbolicModel.c0001()
        >>> poses = [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.09 * k) for k in range(8)]
        >>> s = ViewSet(model, poses).position_sigma(np.arange(8), np.array([-40.0, 10, -15]),
        ...                                          np.full(8, 0.5))
        >>> bool(s[2] > 2 * max(s[0], s[1]))  # depth is the weak direction
        True
        """
        views = np.asarray(views, int)
        r = np.asarray(residuals, dtype=np.float64)
        r = r[np.isfinite(r)]
        if len(views) < 2 or r.size < 2:
            return np.full(3, np.nan)
        sigma = max(float(np.sqrt((r ** 2).sum() / max(2 * r.size - 3, 1))), floor_px)
        jac = self.project_with_jacobian(np.asarray(point, dtype=np.float64), views)[1]
        jac = jac[np.isfinite(jac).all(axis=1)]
        try:
            cov = sigma ** 2 * np.linalg.inv(jac.T @ jac)
        except np.linalg.LinAlgError:
            return np.full(3, np.nan)
        return np.sqrt(np.clip(np.diag(cov), 0.0, None))

    def robust_refine(self, views: np.ndarray, pixels: np.ndarray, start: np.ndarray,
                      scale_px: float = 1.0, rounds: int = 10
                      ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`refine` with Cauchy weights ``1 / (1 + (r / scale_px)^2)`` (IRLS).

        Depth is weakly determined when the rotation axis is nearly parallel to the beam, so
        a few views whose centre is pulled off by a neighbouring edge would shift the point
        by millimetres under plain least squares; the robust weights let the consistent
        majority of the views decide.

        Parameters
        ----------
        views : ndarray of int, (V,)
        pixels : ndarray, (V, 2)
            The point's centre in each view, px.
        start : ndarray, (3,)
            Initial point, mm.
        scale_px : float
            Residual at which a view's weight halves, px.
        rounds : int
            Reweighting rounds after the unweighted :meth:`refine`.

        Returns
        -------
        point : ndarray, (3,), mm
        residuals : ndarray, (V,), px

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> model = HyperbolicModel.c0001()
        >>> poses = [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.09 * k) for k in range(8)]
        >>> views = ViewSet(model, poses)
        >>> truth = np.array([-40.0, 10.0, -15.0])
        >>> x = views.project(truth[None])[:, 0]
        >>> x[:2] += 4.0  # two views pulled off by 5.7 px
        >>> plain, _ = views.refine(np.arange(8), x, truth + 2.0)
        >>> robust, _ = views.robust_refine(np.arange(8), x, truth + 2.0)
        >>> [round(float(np.linalg.norm(p - truth)), 1) for p in (plain, robust)]
        [8.7, 1.1]
        """
        point, residuals = self.refine(views, pixels, start)
        for _ in range(rounds):
            weights = 1.0 / (1.0 + (np.nan_to_num(residuals, nan=1e3) / scale_px) ** 2)
            point, residuals = self.refine(views, pixels, point, weights=weights)
        return point, residuals
