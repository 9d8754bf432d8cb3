"""The hyperbolic model of an image intensifier (Mery & Filbert 1999; GDXray's calibration)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import ProjectionModel
from .pose import Pose

# GDXray's (u, v) are the 1-based (row, column); epiray's (x, y) = (v - 1, u - 1).
GDXRAY_TO_EPIRAY = np.array([[0.0, 1.0, -1.0], [1.0, 0.0, -1.0], [0.0, 0.0, 1.0]])

# C0001's HyperbolicModel.txt, the built-in example system.
C0001_PARAMETERS = dict(alpha=4.7258440, u0=279.78048, v0=379.06273, f=883.82366,
                        a=332.11138, b=362.97281, kx=2.0476887, ky=2.1286120)


def ccd_matrix(alpha: float, u0: float, v0: float, kx: float, ky: float) -> np.ndarray:
    """The CCD matrix in epiray's pixel convention, shape (3, 3).

    It maps screen coordinates ``(x', y', 1)`` in mm to homogeneous pixels ``(x, y, 1)``:
    GDXray's ``A = [[kx cos a, ky sin a, u0], [-kx sin a, ky cos a, v0], [0, 0, 1]]`` giving
    1-based (row, column), followed by the swap and shift to 0-based (column, row).

    Parameters
    ----------
    alpha : float
        CCD rotation, rad.
    u0, v0 : float
        Principal point, GDXray's 1-based (row, column), pixels.
    kx, ky : float
        Pixel scales, pixels/mm.

    Returns
    -------
    ndarray, shape (3, 3)
        Screen mm -> epiray pixels.
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    a = np.array([[kx * ca, ky * sa, u0], [-kx * sa, ky * ca, v0], [0.0, 0.0, 1.0]])
    return GDXRAY_TO_EPIRAY @ a


@dataclass(frozen=True)
class HyperbolicModel(ProjectionModel):
    """Central projection, hyperboloidal input screen, CCD (design notes, section 2).

    Parameters
    ----------
    alpha : float
        CCD rotation, rad.
    u0, v0 : float
        Principal point, GDXray's 1-based (row, column), pixels.
    f : float
        Source to intensifier distance, mm.
    a, b : float
        Hyperboloid parameters, mm.
    kx, ky : float
        Pixel scales, pixels/mm.
    mount : Pose
        Fixed transform applied after each view's pose (identity for GDXray).

    Examples
    --------
    >>> model = HyperbolicModel.c0001()
    >>> pose = Pose.from_manipulator(1.2677528, 88.005380, 510.00017,
    ...                              0.031939525, 0.0, 0.52656584)
    >>> model.project([-48.1, -0.9, -20.0], pose).round(4).tolist()
    [[221.9183, 11.3122]]
    """

    alpha: float
    u0: float
    v0: float
    f: float
    a: float
    b: float
    kx: float
    ky: float
    mount: Pose = field(default_factory=Pose.identity)

    def __post_init__(self):
        values = [self.alpha, self.u0, self.v0, self.f, self.a, self.b, self.kx, self.ky]
        if not np.isfinite(values).all():
            raise ValueError("hyperbolic model parameters must be finite numbers")
        for name in ("f", "a", "b", "kx", "ky"):
            if getattr(self, name) <= 0:
                raise ValueError(f"hyperbolic model parameter {name} must be > 0, "
                                 f"got {getattr(self, name)}")
        ccd = ccd_matrix(self.alpha, self.u0, self.v0, self.kx, self.ky)
        object.__setattr__(self, "_ccd", ccd)
        object.__setattr__(self, "_ccd_inv", np.linalg.inv(ccd))

    @classmethod
    def c0001(cls) -> HyperbolicModel:
        """The calibrated model of GDXray series C0001 (the built-in example system)."""
        return cls(**C0001_PARAMETERS)

    @classmethod
    def from_parameters(cls, values, mount: Pose | None = None) -> HyperbolicModel:
        """From the 8 values of GDXray's HyperbolicModel.txt.

        Parameters
        ----------
        values : array_like, 8 values
            In the file's order: alpha, u0, v0, f, a, b, kx, ky (see the class's parameters).
        mount : Pose, optional
            Fixed transform applied after each view's pose; identity by default.

        Returns
        -------
        HyperbolicModel

        Raises
        ------
        ValueError
            When there are not 8 values, one is not finite, or f, a, b, kx or ky is not > 0.
        """
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.shape != (8,):
            raise ValueError(f"the hyperbolic model has 8 parameters, got {values.size}")
        return cls(*values.tolist(), mount=mount or Pose.identity())

    @property
    def parameters(self) -> np.ndarray:
        """The 8 parameters in HyperbolicModel.txt order, shape (8,)."""
        return np.array([self.alpha, self.u0, self.v0, self.f, self.a, self.b, self.kx, self.ky])

    @property
    def ccd(self) -> np.ndarray:
        """The CCD matrix, screen mm -> epiray pixels, shape (3, 3)."""
        return self._ccd

    def to_dict(self) -> dict:
        """A JSON-serialisable description: ``"type": "hyperbolic"``, parameters and ``mount``."""
        return {"type": "hyperbolic",
                **{k: float(v) for k, v in zip(
                    ("alpha", "u0", "v0", "f", "a", "b", "kx", "ky"), self.parameters,
                    strict=True)},
                "mount": self.mount.as_matrix().tolist()}

    # -- the 2-D map ---------------------------------------------------------------------------
    def ideal_domain(self, ideal: np.ndarray) -> np.ndarray:
        """Boolean mask of ideal-plane points strictly inside the ellipse ``x²/a² + y²/b² = 1``.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
            False for NaN points.
        """
        x, y = ideal[:, 0], ideal[:, 1]
        with np.errstate(invalid="ignore"):
            return (x * x) / (self.a * self.a) + (y * y) / (self.b * self.b) < 1.0

    def ideal_line_interval(self, p0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parameter range ``(t_lo, t_hi)`` of lines ``p0 + t u`` inside the domain's ellipse.

        Parameters
        ----------
        p0 : ndarray, shape (N, 2)
            A point of each line, mm.
        u : ndarray, shape (N, 2)
            Directions of the lines; for unit vectors ``t`` is in mm.

        Returns
        -------
        t_lo, t_hi : ndarray, shape (N,)
            NaN where a line misses the ellipse.
        """
        # Where the line p0 + t u crosses the ellipse x²/a² + y²/b² = 1.
        ia2, ib2 = 1.0 / (self.a * self.a), 1.0 / (self.b * self.b)
        qa = u[:, 0] ** 2 * ia2 + u[:, 1] ** 2 * ib2
        qb = 2.0 * (p0[:, 0] * u[:, 0] * ia2 + p0[:, 1] * u[:, 1] * ib2)
        qc = p0[:, 0] ** 2 * ia2 + p0[:, 1] ** 2 * ib2 - 1.0
        with np.errstate(invalid="ignore"):
            root = np.sqrt(qb * qb - 4.0 * qa * qc)
        return (-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)

    def ideal_to_pixels(self, ideal: np.ndarray) -> np.ndarray:
        """Map ideal-plane points onto the hyperboloidal screen, then by the CCD to pixels.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based; NaN on and outside the ellipse of :meth:`ideal_domain`.
        """
        x, y = ideal[:, 0], ideal[:, 1]
        r = (x * x) * (1.0 / (self.a * self.a)) + (y * y) * (1.0 / (self.b * self.b))
        with np.errstate(invalid="ignore", divide="ignore"):
            r = 1.0 - r
            np.sqrt(r, out=r)  # NaN (invalid) outside the ellipse; inf on it
            c = np.divide(1.0, r, out=r)
        c[~np.isfinite(c) | (c <= 0)] = np.nan
        xs, ys = c * x, c * y
        m = self._ccd
        return np.column_stack([m[0, 0] * xs + m[0, 1] * ys + m[0, 2],
                                m[1, 0] * xs + m[1, 1] * ys + m[1, 2]])

    def pixels_to_ideal(self, pixels: np.ndarray) -> np.ndarray:
        """Map pixels to ideal-plane points in closed form (the inverse of the CCD and screen).

        Parameters
        ----------
        pixels : ndarray, shape (N, 2)
            Pixels ``(x, y)``, 0-based.

        Returns
        -------
        ndarray, shape (N, 2)
            Ideal-plane points, mm; every finite pixel maps inside the domain's ellipse.
        """
        m = self._ccd_inv
        px, py = pixels[:, 0], pixels[:, 1]
        xs = m[0, 0] * px + m[0, 1] * py + m[0, 2]
        ys = m[1, 0] * px + m[1, 1] * py + m[1, 2]
        c = np.sqrt(1.0 + xs * xs / (self.a * self.a) + ys * ys / (self.b * self.b))
        return np.column_stack([xs / c, ys / c])

    def ideal_jacobian(self, ideal: np.ndarray) -> np.ndarray:
        """Jacobian d(pixel)/d(ideal) of :meth:`ideal_to_pixels`, in closed form.

        Parameters
        ----------
        ideal : ndarray, shape (N, 2)
            Ideal-plane points, mm.

        Returns
        -------
        ndarray, shape (N, 2, 2)
            ``[k, i, j]`` = d pixel_i / d ideal_j at point k, px/mm; NaN outside the ellipse.
        """
        x, y = ideal[:, 0], ideal[:, 1]
        a2, b2 = self.a * self.a, self.b * self.b
        with np.errstate(invalid="ignore", divide="ignore"):
            c = 1.0 / np.sqrt(1.0 - x * x / a2 - y * y / b2)
        c3 = c ** 3
        screen = np.empty((len(ideal), 2, 2))
        screen[:, 0, 0] = c + c3 * x * x / a2
        screen[:, 0, 1] = c3 * x * y / b2
        screen[:, 1, 0] = c3 * x * y / a2
        screen[:, 1, 1] = c + c3 * y * y / b2
        return self._ccd[:2, :2] @ screen
