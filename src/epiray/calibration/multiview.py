"""Calibration from several views in known manipulator poses, including the mount.

Each view k shows object points M (a plate, or a 3-D object with known hole coordinates)
with the manipulator at a known pose P_k. The image is ``model(mount ∘ P_k (M))``: the
unknowns are the hyperbolic parameters and the manipulator-to-source transform ``mount``.
Because the points ``P_k(M)`` are known, this is the single-pose fit of
:func:`~epiray.calibration.fit_hyperbolic_points` on all views at once, with ``mount`` as
its pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.hyperbolic import HyperbolicModel
from ..geometry.pose import Pose
from .detection import PlateDetectionError
from .hyperbolic_fit import HyperbolicFit, fit_hyperbolic_points
from .orientation import nominal_plate_pose
from .pipeline import index_plate_holes, initial_intrinsics
from .plate import PlateSpec


@dataclass(frozen=True)
class ViewObservation:
    """Measured image points of known object points in one view.

    Attributes
    ----------
    pixels : ndarray, shape (N, 2)
    points : ndarray, shape (N, 3)
        Object (casting) coordinates, mm.
    pose : Pose
        The manipulator pose of the view (object -> manipulator frame).
    """

    pixels: np.ndarray
    points: np.ndarray
    pose: Pose


def _dlt(points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Projection matrix (3, 4) of non-coplanar points by the normalised DLT."""
    mean, spread = points.mean(axis=0), points.std() + 1e-12
    pm, ps = pixels.mean(axis=0), pixels.std() + 1e-12
    p = (points - mean) / spread
    q = (pixels - pm) / ps
    n = len(p)
    ph = np.column_stack([p, np.ones(n)])
    rows = np.zeros((2 * n, 12))
    rows[0::2, 0:4] = ph
    rows[0::2, 8:12] = -q[:, :1] * ph
    rows[1::2, 4:8] = ph
    rows[1::2, 8:12] = -q[:, 1:] * ph
    m = np.linalg.svd(rows)[2][-1].reshape(3, 4)
    t_img = np.array([[ps, 0, pm[0]], [0, ps, pm[1]], [0, 0, 1]])
    t_obj = np.vstack([np.hstack([np.eye(3) / spread, -mean[:, None] / spread]),
                       [0, 0, 0, 1]])
    return t_img @ m @ t_obj


def _single_view_start(view: ViewObservation, f: float, distance: float,
                       reference: HyperbolicModel | None) -> tuple[dict, Pose]:
    """Start values (intrinsics, object -> X-ray pose) from one view."""
    centre = view.points.mean(axis=0)
    _, s, vt = np.linalg.svd(view.points - centre)
    if s[2] < 1e-6 * s[0]:  # planar: work in the plane's own frame
        basis = vt.T if np.linalg.det(vt) > 0 else vt.T * [1, 1, -1]
        try:
            frame = Pose(basis, centre)  # plane coordinates -> object coordinates
            local = frame.inverse().apply(view.points)
            start = initial_intrinsics(view.pixels, local[:, :2], f, distance, reference)
        except PlateDetectionError:  # the plane's frame faced away from the source: turn it
            frame = Pose(basis * [1, -1, -1], centre)
            local = frame.inverse().apply(view.points)
            start = initial_intrinsics(view.pixels, local[:, :2], f, distance, reference)
        fit = fit_hyperbolic_points(view.pixels, local, f=f, initial=start,
                                    initial_pose=nominal_plate_pose(distance))
        return fit.intrinsics, fit.pose @ frame.inverse()
    start, pose = _start_from_projection(_dlt(view.points, view.pixels), view.points, f)
    fit = fit_hyperbolic_points(view.pixels, view.points, f=f, initial=start,
                                initial_pose=pose)
    return fit.intrinsics, fit.pose


def _start_from_projection(p: np.ndarray, points: np.ndarray, f: float) -> tuple[dict, Pose]:
    """Linear (a = b = inf) start values of the hyperbolic model from a 3x4 matrix.

    ``P ~ [[f C, c], [0, 0, 1]] [R | t]`` with C the 2x2 CCD block (including the swap of
    GDXray's (row, column) to epiray's (x, y)): the third row of P gives ``r3``; the
    principal point and ``f C R[:2]`` follow; an SVD splits ``swap C`` into
    ``R(-alpha) diag(kx, ky)`` and the in-plane part of R.
    """
    p = p / np.linalg.norm(p[2, :3])
    if np.median(points @ p[2, :3] + p[2, 3]) < 0:  # points must lie in front of the source
        p = -p
    r3 = p[2, :3]
    pp = p[:2, :3] @ r3
    n = p[:2, :3] - np.outer(pp, r3)
    e1 = np.cross(r3, [1.0, 0.0, 0.0] if abs(r3[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(r3, e1)
    basis = np.vstack([e1, e2])
    b = (n @ basis.T)[::-1] / f  # swap rows: GDXray (u, v)
    if np.linalg.det(b) < 0:
        basis = basis[::-1]
        b = (n @ basis.T)[::-1] / f
    u, sv, vt = np.linalg.svd(b)
    if np.linalg.det(u) < 0:
        u[:, 1] *= -1
        vt[1] *= -1
    rotation = np.vstack([vt @ basis, r3])
    k = np.eye(3)
    k[:2, :2] = n @ rotation[:2].T
    k[:2, 2] = pp
    t = np.linalg.solve(k, p[:, 3])
    start = dict(alpha=float(np.arctan2(u[0, 1], u[0, 0]) % (2 * np.pi)), u0=pp[1] + 1.0,
                 v0=pp[0] + 1.0, a=2.0 * f, b=2.0 * f, kx=float(sv[0]), ky=float(sv[1]))
    return start, Pose(rotation, t)


def observe_plate(image: np.ndarray, pose: Pose, spec: PlateSpec, *,
                  reference: HyperbolicModel | None = None,
                  polarity: str = "auto") -> ViewObservation:
    """Detect and index the holes of a plate image taken in a known manipulator pose.

    The orientation check compares the marker with the orientation the reference model
    predicts for the plate in ``pose`` (the mount taken as the identity at this stage).

    Parameters
    ----------
    image : ndarray, shape (rows, cols), uint8 or uint16
    pose : Pose
        Manipulator pose of the view (plate coordinates -> manipulator frame).
    spec : PlateSpec
    reference : HyperbolicModel, optional
        Approximate model (default C0001's).
    polarity : {"auto", "bright", "dark"}

    Returns
    -------
    ViewObservation
    """
    reference = reference or HyperbolicModel.c0001()
    holes, ok, ij = index_plate_holes(image, spec, reference, pose, polarity=polarity)
    return ViewObservation(holes.centroids[ok], spec.plate_points(ij[ok]), pose)


def calibrate_views(views, *, f: float, initial_model: HyperbolicModel | None = None,
                    initial_mount: Pose | None = None, fixed=(), distance: float | None = None
                    ) -> tuple[HyperbolicModel, HyperbolicFit]:
    """Fit the hyperbolic model and its mount to several views in known poses.

    Parameters
    ----------
    views : sequence of ViewObservation
    f : float
        Source-to-intensifier distance, mm (the gauge; held fixed).
    initial_model, initial_mount : optional
        Start values; by default from a single-view fit of the first view.
    fixed : iterable of str
        Parameters to hold (intrinsic names, or ``rx..tz`` of the mount).
    distance : float, optional
        Rough source-to-object distance for the single-view start, mm (default 0.6 f).

    Returns
    -------
    model : HyperbolicModel
        With ``mount`` the fitted manipulator-to-source transform.
    fit : HyperbolicFit
        Residuals (all views stacked), parameter standard deviations, notes.

    Examples
    --------
    >>> truth = HyperbolicModel.c0001()
    >>> g = np.stack(np.meshgrid(np.arange(-6, 7), np.arange(-5, 6)), -1).reshape(-1, 2)
    >>> plate = np.column_stack([15.0 * g, np.zeros(len(g))])
    >>> poses = [Pose.from_manipulator(0, 0, z, wx, 0.1, 0.0)
    ...          for z, wx in ((500, 0.0), (600, 0.3), (700, -0.3))]
    >>> views = [ViewObservation(truth.project(plate, p), plate, p) for p in poses]
    >>> model, fit = calibrate_views(views, f=truth.f)
    >>> bool(np.allclose(model.parameters, truth.parameters, rtol=1e-6))
    True
    """
    views = list(views)
    if not views:
        raise ValueError("no views to calibrate from")
    distance = distance or 0.6 * f
    if initial_model is None or initial_mount is None:
        start, object_to_xray = _single_view_start(views[0], f, distance, initial_model)
        mount = initial_mount or object_to_xray @ views[0].pose.inverse()
        if initial_model is not None:
            start = {k: getattr(initial_model, k) for k in start}
    else:
        start = {k: getattr(initial_model, k)
                 for k in ("alpha", "u0", "v0", "a", "b", "kx", "ky")}
        mount = initial_mount
    pixels = np.vstack([np.asarray(v.pixels, float) for v in views])
    points = np.vstack([v.pose.apply(v.points) for v in views])
    fit = fit_hyperbolic_points(pixels, points, f=f, initial=start, initial_pose=mount,
                                fixed=fixed)
    turns = int(np.rint(fit.pose.to_manipulator()[5] / (np.pi / 2)))
    if turns and not set(fixed) & {"alpha", "a", "b", "kx", "ky", "rz"}:
        # The same pixels, written with the mount's rotation about the beam within 45 deg.
        start, mount = _quarter_turn(fit.intrinsics, fit.pose, -turns)
        fit = fit_hyperbolic_points(pixels, points, f=f, initial=start, initial_pose=mount,
                                    fixed=fixed)
    return HyperbolicModel(**fit.intrinsics, mount=fit.pose), fit


def _quarter_turn(intrinsics: dict, mount: Pose, turns: int) -> tuple[dict, Pose]:
    """The exact symmetry of the hyperbolic model: turn the X-ray frame by 90 degrees.

    Rotating the ideal plane by a quarter turn maps ``x²/a² + y²/b²`` to the same form with
    a and b swapped, and the CCD matrix absorbs the turn with ``alpha + 90°`` and kx, ky
    swapped: every pixel stays where it is. Used to fix this discrete gauge.
    """
    out = dict(intrinsics)
    out.pop("f", None)
    out["alpha"] = float((out["alpha"] + turns * np.pi / 2) % (2 * np.pi))
    if turns % 2:
        out["a"], out["b"] = out["b"], out["a"]
        out["kx"], out["ky"] = out["ky"], out["kx"]
    return out, Pose.from_manipulator(0, 0, 0, 0, 0, turns * np.pi / 2) @ mount
