"""Triangulation of points seen in several views, and transfer into another view."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .arrays import as_points
from .model import ProjectionModel
from .pose import Pose


def triangulate_linear(projections, points) -> np.ndarray:
    """Linear (DLT) triangulation from K views with 3x4 projection matrices.

    For two views this is the algorithm of ``cv2.triangulatePoints``: the right singular
    vector of the stacked ``x p3 - p1``, ``y p3 - p2`` rows. Views whose point is NaN are left
    out of that point's system.

    Parameters
    ----------
    projections : array_like, shape (K, 3, 4)
    points : array_like, shape (K, N, 2)
        Image points (any consistent unit: pixels, or ideal-plane mm with ideal matrices).

    Returns
    -------
    ndarray, shape (N, 3)
        NaN for points seen in fewer than two views.

    Examples
    --------
    >>> pa = np.hstack([np.eye(3), np.zeros((3, 1))])
    >>> pb = np.hstack([np.eye(3), [[-1.0], [0.0], [0.0]]])
    >>> triangulate_linear([pa, pb], [[[0.2, 0.1]], [[0.0, 0.1]]]).round(9).tolist()
    [[1.0, 0.5, 5.0]]
    """
    p = np.asarray(projections, dtype=np.float64)
    x = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (3, 4):
        raise ValueError(f"projections must have shape (K, 3, 4), got {p.shape}")
    if x.ndim != 3 or x.shape[0] != p.shape[0] or x.shape[2] != 2:
        raise ValueError(f"points must have shape ({p.shape[0]}, N, 2), got {x.shape}")
    seen = np.isfinite(x).all(axis=2)  # (K, N)
    xs = np.where(seen[..., None], x, 0.0)
    # rows (N, K, 2, 4): x p3 - p1 and y p3 - p2, zeroed where a view does not see the point
    rows = xs[..., None] * p[:, None, 2:3, :] - p[:, None, :2, :]
    rows = (rows * seen[..., None, None]).transpose(1, 0, 2, 3).reshape(x.shape[1], -1, 4)
    vector = np.linalg.svd(rows, full_matrices=False)[2][:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = vector[:, :3] / vector[:, 3:]
    out[seen.sum(axis=0) < 2] = np.nan
    return out


def _as_view_points(points, n_views: int) -> tuple[np.ndarray, bool]:
    x = np.asarray(points, dtype=np.float64)
    single = x.ndim == 2
    if single:
        x = x[:, None, :]
    if x.ndim != 3 or x.shape[0] != n_views or x.shape[2] != 2:
        raise ValueError(f"points must have shape ({n_views}, 2) or ({n_views}, N, 2) for "
                         f"{n_views} poses, got {np.shape(points)}")
    if np.isinf(x).any():
        raise ValueError("points contain infinite coordinates (use NaN for a missing view)")
    return x, single


def _reprojection(model: ProjectionModel, pose: Pose, points3d: np.ndarray):
    """Pixels (N, 2) and their Jacobian d(pixel)/d(point) (N, 2, 3)."""
    view = model.view_pose(pose)
    xray = view.apply(points3d)
    z = xray[:, 2]
    ideal = model.f * xray[:, :2] / z[:, None]
    pixels = model.ideal_to_pixels(ideal)
    # d ideal / d X = f / Z [[1, 0, -x/Z], [0, 1, -y/Z]], then the map's Jacobian and R.
    d_ideal = np.zeros((len(z), 2, 3))
    d_ideal[:, 0, 0] = d_ideal[:, 1, 1] = model.f / z
    d_ideal[:, :, 2] = -ideal / z[:, None]
    jac = model.ideal_jacobian(ideal) @ d_ideal @ view.rotation
    return pixels, jac


def triangulate(model: ProjectionModel, poses: Sequence[Pose], points, *, max_iter: int = 20,
                tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares triangulation through the full (non-linear) imaging model.

    Linear start: DLT in the ideal plane (where every model is a pinhole camera), on the
    closed-form undistorted points. Then the reprojection error in pixels is minimised by
    Levenberg-Marquardt with the analytic Jacobian, vectorised over the points.

    Parameters
    ----------
    model : ProjectionModel
    poses : sequence of Pose, length K >= 2
    points : array_like, shape (K, 2) or (K, N, 2)
        Pixels of the point(s) in each view; NaN where a view does not see a point.
    max_iter : int
        Levenberg-Marquardt iterations at most.
    tol : float
        Stop when no point moves more than this, mm.

    Returns
    -------
    points3d : ndarray, shape (3,) or (N, 3)
        Casting coordinates, mm (NaN when seen in fewer than two views).
    residuals : ndarray, shape (K,) or (N, K)
        Reprojection error per view, pixels (NaN where not seen).

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> model = HyperbolicModel.c0001()
    >>> poses = [Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, w) for w in (0, .1, .2)]
    >>> truth = np.array([-40.0, 10.0, -15.0])
    >>> x = np.concatenate([model.project(truth, p) for p in poses])
    >>> point, residuals = triangulate(model, poses, x)
    >>> bool(np.abs(point - truth).max() < 1e-6)
    True
    """
    poses = list(poses)
    if len(poses) < 2:
        raise ValueError(f"triangulation needs at least 2 views, got {len(poses)}")
    x, single = _as_view_points(points, len(poses))
    k, n = x.shape[:2]
    seen = np.isfinite(x).all(axis=2)
    ideal = np.stack([model.pixels_to_ideal(np.where(seen[i, :, None], x[i], 0.0))
                      for i in range(k)])
    ideal[~seen] = np.nan
    estimate = triangulate_linear([model.ideal_projection_matrix(p) for p in poses], ideal)

    weight = seen.T[:, :, None].astype(np.float64)  # (N, K, 1)
    target = np.where(seen[..., None], x, 0.0).transpose(1, 0, 2)  # (N, K, 2)
    ok = np.isfinite(estimate).all(axis=1)
    damping = np.full(n, 1e-3)

    def residual_and_jacobian(points3d):
        rs, js = [], []
        for view, pose in enumerate(poses):
            pixels, jac = _reprojection(model, pose, points3d)
            rs.append(pixels - target[:, view])
            js.append(jac)
        r = np.stack(rs, axis=1) * weight  # (N, K, 2)
        j = np.stack(js, axis=1) * weight[..., None]  # (N, K, 2, 3)
        return np.nan_to_num(r, nan=1e6), np.nan_to_num(j)

    current = np.where(ok[:, None], estimate, 0.0)
    r, j = residual_and_jacobian(current)
    cost = np.sum(r * r, axis=(1, 2))
    for _ in range(max_iter):
        jj = j.reshape(n, -1, 3)
        jtj = np.einsum("nki,nkj->nij", jj, jj)
        jtr = np.einsum("nki,nk->ni", jj, r.reshape(n, -1))
        diag = np.einsum("nii->ni", jtj)
        lhs = jtj + (damping[:, None] * np.maximum(diag, 1e-12))[:, :, None] * np.eye(3)
        step = -np.linalg.solve(lhs, jtr[:, :, None])[:, :, 0]
        step[~ok] = 0.0
        trial = current + step
        r_new, j_new = residual_and_jacobian(trial)
        cost_new = np.sum(r_new * r_new, axis=(1, 2))
        better = cost_new <= cost
        current[better], r[better], j[better] = trial[better], r_new[better], j_new[better]
        cost[better] = cost_new[better]
        damping = np.where(better, damping * 0.3, damping * 10.0)
        if np.all(np.abs(step[better]) < tol) and better.all():
            break

    current[~ok] = np.nan
    residuals = np.linalg.norm(r, axis=2)
    residuals[~seen.T] = np.nan
    residuals[~ok] = np.nan
    if single:
        return current[0], residuals[0]
    return current, residuals


def predict_in_view(model: ProjectionModel, view_a: tuple[Pose, np.ndarray],
                    view_b: tuple[Pose, np.ndarray], pose_c: Pose) -> np.ndarray:
    """Transfer matched points of views a and b into a third view c.

    The prediction is the reprojection into c of the point triangulated from a and b, which is
    where the two epipolar curves of the points cross in view c.

    Parameters
    ----------
    model : ProjectionModel
    view_a, view_b : (Pose, array_like (N, 2))
        Pose and matched pixels of the two views.
    pose_c : Pose
        Pose of the view to predict in.

    Returns
    -------
    ndarray, shape (N, 2)
        Predicted pixels in view c (NaN where there is no image).

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> model = HyperbolicModel.c0001()
    >>> a, b, c = [Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, w)
    ...            for w in (0.0, 0.1, 0.2)]
    >>> m = [[-40.0, 10.0, -15.0]]
    >>> x = predict_in_view(model, (a, model.project(m, a)), (b, model.project(m, b)), c)
    >>> bool(np.abs(x - model.project(m, c)).max() < 1e-6)
    True
    """
    (pose_a, x_a), (pose_b, x_b) = view_a, view_b
    x_a, x_b = as_points(x_a, 2, "view_a points"), as_points(x_b, 2, "view_b points")
    if len(x_a) != len(x_b):
        raise ValueError(f"views a and b need as many points, got {len(x_a)} and {len(x_b)}")
    points3d, _ = triangulate(model, [pose_a, pose_b], np.stack([x_a, x_b]))
    return model.project(points3d, pose_c, on_invalid="nan")
