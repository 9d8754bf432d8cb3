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
        return self._image_of(h)[1]

    def _image_of(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where homogeneous ideal-plane points ``h`` (..., 3) have their image: the ideal
        points (..., 2) mm (NaN behind the source), the pixels (..., 2) (NaN also outside
        the model's domain) and, flat (prod(...),), which have one."""
        with np.errstate(divide="ignore", invalid="ignore"):
            ideal = h[..., :2] / h[..., 2:3]
        ideal[h[..., 2] <= 0] = np.nan
        flat = ideal.reshape(-1, 2)
        ok = np.isfinite(flat).all(axis=1)
        ok[ok] = self.model.ideal_domain(flat[ok])
        pixels = np.full_like(flat, np.nan)
        if ok.any():
            pixels[ok] = self.model.ideal_to_pixels(flat[ok])
        return ideal, pixels.reshape(ideal.shape), ok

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

        In closed form: the model's :meth:`~epiray.geometry.model.ProjectionModel.ideal_jacobian`
        times the derivative of the ideal-plane projection, ``(M_i - u_i M_3) / h_3`` for the
        rows ``M`` of a view's matrix, its ideal point ``u`` and depth ``h_3``.

        Parameters
        ----------
        point : ndarray, (3,), mm
        views : ndarray of int, (V,)

        Returns
        -------
        pixels : ndarray, (V, 2), px
        jacobian : ndarray, (2 V, 3), px per mm
            Rows ``x`` then ``y`` of each view in turn; NaN where the point has no image.

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> model = HyperbolicModel.c0001()
        >>> views = ViewSet(model, [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.5)])
        >>> p, step = np.array([-40.0, 10.0, -15.0]), 1e-4
        >>> _, jac = views.project_with_jacobian(p, np.array([0]))
        >>> numeric = (views.project(p + step * np.eye(3))
        ...            - views.project(p - step * np.eye(3)))[0].T / (2 * step)
        >>> bool(np.allclose(jac, numeric, rtol=1e-7, atol=1e-9))
        True
        """
        pixels, jac = self._project_each(np.reshape(point, (1, 3)),
                                         np.asarray(views, int)[None])
        return pixels[0], jac[0].reshape(-1, 3)

    def _project_each(self, points: np.ndarray, views: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (T, V, 2) of each of T points (T, 3) mm in its own views (T, V), and their
        derivatives by the point (T, V, 2, 3) px/mm; NaN where a point has no image."""
        mats = self.matrices[views]  # (T, V, 3, 4)
        h = np.einsum("tvij,tj->tvi", mats[..., :3], points) + mats[..., 3]
        ideal, pixels, ok = self._image_of(h)
        jac = np.full((ok.size, 2, 2), np.nan)
        if ok.any():
            jac[ok] = self.model.ideal_jacobian(ideal.reshape(-1, 2)[ok])
        # d ideal_i / d X = (M_i - ideal_i M_3) / h_3 over the first three columns of M
        d_ideal = (mats[..., :2, :3] - ideal[..., None] * mats[..., 2:3, :3]) \
            / h[..., 2, None, None]
        d_pixel = jac.reshape(ideal.shape + (2,)) @ d_ideal
        d_pixel[~np.isfinite(pixels).all(axis=-1)] = np.nan
        return pixels, d_pixel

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

        Gauss-Newton from ``start`` with the closed-form Jacobian of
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
        fixed = np.ones(len(views)) if weights is None else np.asarray(weights, float)
        points, residuals = self._gauss_newton(
            np.asarray(views, int)[None], np.asarray(pixels, dtype=np.float64)[None],
            np.reshape(start, (1, 3)), iterations, lambda r, moving: fixed[None])
        return points[0], residuals[0]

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
                      scale_px: float = 1.0, max_steps: int = 60,
                      view_scales: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The point of least Cauchy loss ``ln(1 + (r / scale_px)^2)`` over its views.

        :meth:`refine` first, unweighted; then iteratively reweighted least squares, one
        Gauss-Newton step per reweighting with the weights ``1 / (1 + (r / scale_px)^2)`` of
        the residuals ``r`` at the point as it then is, until a step moves it by less than a
        nanometre.

        Depth is weakly determined when the rotation axis is nearly parallel to the beam, so
        a few views whose centre is pulled off by a neighbouring edge would shift the point
        by millimetres under plain least squares; the robust weights let the consistent
        majority of the views decide.

        With ``view_scales`` each view's residual is measured in its own unit first: a view
        whose centre is known less well (its scale 2: twice the typical error) weighs a
        quarter in the first fit, and its Cauchy weight halves at twice ``scale_px``.

        Parameters
        ----------
        views : ndarray of int, (V,)
        pixels : ndarray, (V, 2)
            The point's centre in each view, px.
        start : ndarray, (3,)
            Initial point, mm.
        scale_px : float
            Residual at which a view's weight halves, px.
        max_steps : int
            Reweighted steps at most.
        view_scales : ndarray, (V,), optional
            Each view's centre error relative to the others' (default 1 each): the
            residuals are divided by it.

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
        points, residuals = self.robust_refine_many(
            [views], [pixels], np.reshape(start, (1, 3)), scale_px, max_steps,
            None if view_scales is None else [view_scales])
        return points[0], residuals[0]

    def robust_refine_many(self, views: Sequence[np.ndarray], pixels: Sequence[np.ndarray],
                           starts: np.ndarray, scale_px: float = 1.0, max_steps: int = 60,
                           view_scales: Sequence[np.ndarray] | None = None
                           ) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`robust_refine` of T points at once, each in its own views.

        The same iteration as T calls of :meth:`robust_refine`, a step of every point still
        moving in one projection: tracking refines tens of points, each costing more in
        Python overhead than in arithmetic on its own.

        Parameters
        ----------
        views : sequence of ndarray of int, (V_t,) each, length T
        pixels : sequence of ndarray, (V_t, 2) each
            Each point's centre in each of its views, px.
        starts : ndarray, (T, 3)
            Initial points, mm.
        scale_px, max_steps
            As :meth:`robust_refine`.
        view_scales : sequence of ndarray, (V_t,) each, optional
            As :meth:`robust_refine`, each point's.

        Returns
        -------
        points : ndarray, (T, 3), mm
        residuals : list of ndarray, (V_t,) each, px

        Examples
        --------
        >>> from epiray import HyperbolicModel
        >>> model = HyperbolicModel.c0001()
        >>> poses = [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.09 * k) for k in range(8)]
        >>> views = ViewSet(model, poses)
        >>> truth = np.array([[-40.0, 10.0, -15.0], [20.0, -30.0, 5.0]])
        >>> x = views.project(truth)
        >>> seen = [np.arange(8), np.arange(2, 7)]
        >>> points, _ = views.robust_refine_many(seen, [x[seen[0], 0], x[seen[1], 1]],
        ...                                      truth + 1.0)
        >>> bool(np.allclose(points, truth, atol=1e-6))
        True
        """
        if len(views) == 0:
            return np.zeros((0, 3)), []
        sizes = [len(v) for v in views]
        padded = np.zeros((len(views), max(sizes)), int)
        target = np.full(padded.shape + (2,), np.nan)  # NaN: no residual, as a missed view
        scales = np.ones(padded.shape)
        for t, (v, x) in enumerate(zip(views, pixels, strict=True)):
            padded[t, :sizes[t]] = v
            target[t, :sizes[t]] = x
            if view_scales is not None:
                scales[t, :sizes[t]] = view_scales[t]
        points, _ = self._gauss_newton(padded, target, np.asarray(starts, dtype=np.float64),
                                       6, lambda r, moving: 1.0 / scales[moving] ** 2)

        def cauchy(r, moving):
            return 1.0 / (scales[moving] ** 2 + (np.nan_to_num(r, nan=1e3) / scale_px) ** 2)

        points, residuals = self._gauss_newton(padded, target, points, max_steps, cauchy)
        return points, [r[:n] for r, n in zip(residuals, sizes, strict=True)]

    def _gauss_newton(self, views: np.ndarray, target: np.ndarray, starts: np.ndarray,
                      steps: int, weights) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton of T points (T, 3) mm on their pixel residuals, each in its own views
        (T, V) against its ``target`` pixels (T, V, 2; NaN where a view has none).

        ``weights(residuals, moving)`` gives the views' weights (A, V) from the current
        residuals (A, V) px of the A points still moving, ``moving`` (A,) their indices
        (reweighted at every step). A point stops when a step moves it by less than a
        nanometre, or when fewer than three finite residuals or a singular system leave it
        undetermined; after ``steps`` steps at most. Returns the points and their residuals
        (T, V), px.
        """
        points = starts.copy()
        x, jac = self._project_each(points, views)
        active = np.ones(len(points), bool)
        for _ in range(steps):
            a = np.nonzero(active)[0]
            if a.size == 0:
                break
            r = x[a] - target[a]  # (A, V, 2)
            residuals = np.linalg.norm(r, axis=2)
            w = np.repeat(weights(residuals, a), 2, axis=1).reshape(r.shape)
            ok = np.isfinite(r) & np.isfinite(jac[a]).all(axis=3)
            w, r = np.where(ok, w, 0.0), np.where(ok, r, 0.0)
            j = np.where(ok[..., None], jac[a], 0.0)
            normal = np.einsum("avik,avi,avil->akl", j, w, j)
            rhs = -np.einsum("avik,avi,avi->ak", j, w, r)
            delta, solved = _solve_each(normal, rhs, ok.reshape(len(a), -1).sum(axis=1) >= 3)
            active[a[~solved]] = False
            a, delta = a[solved], delta[solved]
            points[a] += delta
            x[a], jac[a] = self._project_each(points[a], views[a])
            active[a[np.abs(delta).max(axis=1) < _CONVERGED_MM]] = False
        return points, np.linalg.norm(x - target, axis=2)


_CONVERGED_MM = 1e-6  # a Gauss-Newton step this small ends the iteration


def _solve_each(normal: np.ndarray, rhs: np.ndarray, determined: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Solutions (A, 3) of the normal equations ``normal`` (A, 3, 3) ``x = rhs`` (A, 3),
    and which of them are (A,): those ``determined`` whose system is not singular.

    Normal equations, not a QR solve: three unknowns, and a point's depth, though weak,
    is far from the conditioning at which they would lose digits.
    """
    out = np.zeros(rhs.shape)
    solved = determined.copy()
    try:
        out[solved] = np.linalg.solve(normal[solved], rhs[solved, :, None])[..., 0]
    except np.linalg.LinAlgError:  # rare: one by one, to find the singular ones
        for i in np.nonzero(solved)[0]:
            try:
                out[i] = np.linalg.solve(normal[i], rhs[i])
            except np.linalg.LinAlgError:
                solved[i] = False
    return out, solved
