"""The description of a calibration plate: a square grid of holes with an orientation marker."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# An L of four large holes (three in a row along +i, one step along +j at the origin): it has
# no rotational or mirror symmetry, so it fixes the plate's origin, orientation and face.
DEFAULT_MARKER = ((0, 0), (1, 0), (2, 0), (0, 1))


@dataclass(frozen=True)
class PlateSpec:
    """A plate with holes on a regular square grid.

    Plate coordinates (mm): origin at the centre of hole ``(i, j) = (0, 0)``, ``x = i * pitch``
    along the columns, ``y = j * pitch`` along the rows, ``z = 0`` on the plate's mid-plane.
    Indices run from ``-(cols - 1) // 2`` to ``cols // 2`` (and likewise for rows), so the
    origin is the central hole of the plate.

    Parameters
    ----------
    pitch : float
        Hole spacing, mm.
    rows, cols : int, optional
        Grid size; when given, indices outside it are rejected.
    hole_diameter : float, optional
        Nominal hole diameter, mm (informative).
    marker : tuple of (i, j), or None
        Indices of the larger marker holes. ``None``: a plain grid, whose origin is then the
        most central detected hole and whose orientation is taken from the initial model.
    marker_diameter : float, optional
        Diameter of the marker holes, mm (informative).

    Examples
    --------
    >>> spec = PlateSpec(pitch=12.0, rows=21, cols=29)
    >>> spec.plate_points([[1, 0], [0, -2]]).tolist()
    [[12.0, 0.0, 0.0], [0.0, -24.0, 0.0]]
    """

    pitch: float
    rows: int | None = None
    cols: int | None = None
    hole_diameter: float | None = None
    marker: tuple[tuple[int, int], ...] | None = DEFAULT_MARKER
    marker_diameter: float | None = None

    def __post_init__(self):
        if not (np.isfinite(self.pitch) and self.pitch > 0):
            raise ValueError(f"plate pitch must be a positive number of mm, got {self.pitch}")
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if value is not None and value < 2:
                raise ValueError(f"plate {name} must be >= 2, got {value}")
        if self.marker is not None:
            marker = tuple((int(i), int(j)) for i, j in self.marker)
            if len(set(marker)) != len(marker) or len(marker) < 3:
                raise ValueError("a plate marker needs at least 3 distinct holes")
            object.__setattr__(self, "marker", marker)

    def index_range(self) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """``((i_min, i_max), (j_min, j_max))`` of the plate's holes, or None if unknown."""
        if self.rows is None or self.cols is None:
            return None
        return ((-((self.cols - 1) // 2), self.cols // 2),
                (-((self.rows - 1) // 2), self.rows // 2))

    def plate_points(self, indices) -> np.ndarray:
        """Plate coordinates (N, 3) mm of grid indices (N, 2) ``(i, j)``.

        Parameters
        ----------
        indices : array_like, shape (N, 2) or (2,)
            Grid indices ``(i, j)``.

        Returns
        -------
        ndarray, shape (N, 3)
            ``(i * pitch, j * pitch, 0)``, mm.
        """
        ij = np.asarray(indices, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([ij * self.pitch, np.zeros(len(ij))])

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {"pitch_mm": float(self.pitch), "rows": self.rows, "cols": self.cols,
                "hole_diameter_mm": self.hole_diameter,
                "marker": None if self.marker is None else [list(m) for m in self.marker],
                "marker_diameter_mm": self.marker_diameter}

    @classmethod
    def from_dict(cls, data: dict) -> PlateSpec:
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        data : dict
            ``pitch_mm`` and, optionally, ``rows``, ``cols``, ``hole_diameter_mm``,
            ``marker`` (None or missing: a plain grid, not :data:`DEFAULT_MARKER`) and
            ``marker_diameter_mm``.

        Returns
        -------
        PlateSpec

        Raises
        ------
        KeyError
            Without ``pitch_mm``.
        ValueError
            When a value is invalid (see :class:`PlateSpec`).
        """
        marker = data.get("marker")
        return cls(pitch=float(data["pitch_mm"]), rows=data.get("rows"), cols=data.get("cols"),
                   hole_diameter=data.get("hole_diameter_mm"),
                   marker=None if marker is None else tuple(tuple(m) for m in marker),
                   marker_diameter=data.get("marker_diameter_mm"))
