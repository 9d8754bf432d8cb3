"""Rigid poses of the casting relative to the X-ray source (manipulator positions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import as_points, rotate


def rotation_x(w: float) -> np.ndarray:
    """Right-handed rotation about X by ``w`` radians, shape (3, 3).

    Parameters
    ----------
    w : float
        Angle, radians.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    c, s = np.cos(w), np.sin(w)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(w: float) -> np.ndarray:
    """Right-handed rotation about Y by ``w`` radians, shape (3, 3).

    Parameters
    ----------
    w : float
        Angle, radians.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    c, s = np.cos(w), np.sin(w)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(w: float) -> np.ndarray:
    """Right-handed rotation about Z by ``w`` radians, shape (3, 3).

    Parameters
    ----------
    w : float
        Angle, radians.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    c, s = np.cos(w), np.sin(w)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def manipulator_rotation(wx: float, wy: float, wz: float) -> np.ndarray:
    """Rotation ``R = Rx(wx) @ Ry(wy) @ Rz(wz)`` of the manipulator, shape (3, 3).

    Parameters
    ----------
    wx, wy, wz : float
        Angles about X, Y and Z, radians.

    Returns
    -------
    ndarray, shape (3, 3)

    Examples
    --------
    >>> np.allclose(manipulator_rotation(0.0, 0.0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    True
    """
    return rotation_x(wx) @ rotation_y(wy) @ rotation_z(wz)


@dataclass(frozen=True)
class Pose:
    """A rigid transform from casting coordinates M to X-ray coordinates ``X = R M + t``.

    The X-ray source is at the origin of X-ray coordinates and Z runs along the central beam.

    Parameters
    ----------
    rotation : ndarray, shape (3, 3)
        Orthonormal rotation matrix with determinant +1.
    translation : ndarray, shape (3,)
        Translation in mm.

    Examples
    --------
    >>> pose = Pose.from_manipulator(0, 0, 500, 0, 0, 0)
    >>> pose.apply([[0.0, 0.0, 0.0]]).tolist()
    [[0.0, 0.0, 500.0]]
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        r = np.array(self.rotation, dtype=np.float64)
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if r.shape != (3, 3) or t.shape != (3,):
            raise ValueError(
                f"a pose needs a (3, 3) rotation and a (3,) translation, "
                f"got {r.shape} and {t.shape}"
            )
        if not (np.isfinite(r).all() and np.isfinite(t).all()):
            raise ValueError("a pose must not contain NaN or infinite values")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
            raise ValueError("pose rotation must be orthonormal with determinant +1")
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> Pose:
        """The pose that leaves every point where it is."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_manipulator(cls, tx, ty, tz, wx, wy, wz) -> Pose:
        """Pose from a manipulator row: translation in mm, angles in radians.

        ``R = Rx(wx) @ Ry(wy) @ Rz(wz)`` as in GDXray's ManipulatorPosition.txt.

        Parameters
        ----------
        tx, ty, tz : float
            Translation, mm.
        wx, wy, wz : float
            Angles about X, Y and Z, radians.

        Returns
        -------
        Pose

        Raises
        ------
        ValueError
            When a value is NaN or infinite.
        """
        return cls(manipulator_rotation(wx, wy, wz), np.array([tx, ty, tz], dtype=np.float64))

    def to_manipulator(self) -> np.ndarray:
        """Inverse of :meth:`from_manipulator`: ``(tx, ty, tz, wx, wy, wz)``, shape (6,).

        The angles are recovered for ``R = Rx Ry Rz``; ``wy`` lies in [-pi/2, pi/2].
        """
        r = self.rotation
        wy = np.arcsin(np.clip(r[0, 2], -1.0, 1.0))
        wx = np.arctan2(-r[1, 2], r[2, 2])
        wz = np.arctan2(-r[0, 1], r[0, 0])
        return np.concatenate([self.translation, [wx, wy, wz]])

    def apply(self, points) -> np.ndarray:
        """Transform casting points to X-ray coordinates.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Points in mm.

        Returns
        -------
        ndarray, shape (N, 3)
        """
        points = as_points(points, 3, allow_nan=True)
        out = rotate(points, self.rotation.T)
        out += self.translation
        return out

    def apply_direction(self, directions) -> np.ndarray:
        """Rotate direction vectors (no translation), shape (N, 3) -> (N, 3).

        Parameters
        ----------
        directions : array_like, shape (N, 3) or (3,)
            Vectors in casting coordinates, any unit; NaN allowed.

        Returns
        -------
        ndarray, shape (N, 3)
            ``R d`` for each vector ``d``, in X-ray coordinates.
        """
        return rotate(as_points(directions, 3, "directions", allow_nan=True), self.rotation.T)

    def inverse(self) -> Pose:
        """The transform from X-ray back to casting coordinates."""
        rt = self.rotation.T
        return Pose(rt, -rt @ self.translation)

    def compose(self, other: Pose) -> Pose:
        """``self ∘ other``: first ``other``, then ``self``.

        Parameters
        ----------
        other : Pose
            The transform applied first.

        Returns
        -------
        Pose
            ``X = R_self (R_other M + t_other) + t_self``; also ``self @ other``.
        """
        return Pose(self.rotation @ other.rotation,
                    self.rotation @ other.translation + self.translation)

    __matmul__ = compose

    def as_matrix(self) -> np.ndarray:
        """The (3, 4) matrix ``[R | t]``."""
        return np.hstack([self.rotation, self.translation[:, None]])

    @property
    def source_in_casting(self) -> np.ndarray:
        """Position of the X-ray source (the X-ray origin) in casting coordinates, mm, (3,)."""
        return -self.rotation.T @ self.translation
