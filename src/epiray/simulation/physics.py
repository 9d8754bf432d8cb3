"""X-ray physics: materials (attenuation from xraydb), tube spectra, Beer-Lambert transmission.

Attenuation coefficients are xraydb's total (photo-electric + coherent + incoherent)
cross-sections times the density, converted to 1/mm. A spectrum is a list of energy bins with
relative *photon* fluences; the detector is energy-integrating (an image intensifier's phosphor
deposits the photon's energy), so each bin's contribution to the signal is weighted by E.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=256)
def _mu_per_mm(formula: str, density: float, energies_kev: tuple[float, ...]) -> np.ndarray:
    import xraydb

    energies_ev = 1000.0 * np.asarray(energies_kev, dtype=np.float64)
    mu_per_cm = xraydb.material_mu(formula, energies_ev, density=density, kind="total")
    return np.atleast_1d(np.asarray(mu_per_cm, dtype=np.float64)) / 10.0


@dataclass(frozen=True)
class Material:
    """A homogeneous material.

    Parameters
    ----------
    name : str
        A label, e.g. ``"aluminium"``.
    formula : str
        Chemical formula understood by xraydb (``"Al"``, ``"Fe"``, ``"SiO2"``).
    density : float
        Density, g/cm³.

    Examples
    --------
    >>> round(float(ALUMINIUM.mu(50.0)[0]), 4)  # 1/mm at 50 keV
    0.0994
    """

    name: str
    formula: str
    density: float

    def __post_init__(self):
        if not (np.isfinite(self.density) and self.density > 0):
            raise ValueError(f"material {self.name!r}: density must be > 0 g/cm3, "
                             f"got {self.density}")

    def mu(self, energies_kev) -> np.ndarray:
        """Linear attenuation coefficient at photon energies (keV), shape (E,), 1/mm.

        Parameters
        ----------
        energies_kev : float or array_like, shape (E,)
            Photon energies, keV (> 0).

        Returns
        -------
        ndarray, shape (E,)
            ``mu``, 1/mm.

        Raises
        ------
        ValueError
            When an energy is not finite or not > 0.
        """
        energies = np.atleast_1d(np.asarray(energies_kev, dtype=np.float64))
        if not (np.isfinite(energies).all() and (energies > 0).all()):
            raise ValueError(f"photon energies must be > 0 keV, got {energies}")
        return _mu_per_mm(self.formula, float(self.density), tuple(energies.tolist())).copy()


ALUMINIUM = Material("aluminium", "Al", 2.699)
STEEL = Material("steel", "Fe", 7.874)
BERYLLIUM = Material("beryllium", "Be", 1.848)
COPPER = Material("copper", "Cu", 8.96)
TUNGSTEN = Material("tungsten", "W", 19.3)


@dataclass(frozen=True)
class Spectrum:
    """A discrete X-ray spectrum: energy bins and relative photon fluences.

    Parameters
    ----------
    energies_kev : ndarray, shape (E,)
        Bin centres, keV.
    photons : ndarray, shape (E,)
        Relative number of photons per bin (normalised to sum 1 on construction).

    Examples
    --------
    >>> Spectrum.monochromatic(50.0).mean_energy
    50.0
    >>> s = Spectrum.kramers(90.0, filtration=[(ALUMINIUM, 2.0)])
    >>> 35.0 < s.mean_energy < 50.0
    True
    """

    energies_kev: np.ndarray
    photons: np.ndarray

    def __post_init__(self):
        e = np.atleast_1d(np.asarray(self.energies_kev, dtype=np.float64))
        w = np.atleast_1d(np.asarray(self.photons, dtype=np.float64))
        if e.shape != w.shape or e.ndim != 1 or e.size == 0:
            raise ValueError(f"spectrum needs matching 1-D energies and photons, got "
                             f"{e.shape} and {w.shape}")
        if not ((e > 0).all() and (w >= 0).all() and w.sum() > 0):
            raise ValueError("spectrum energies must be > 0 keV and photon weights >= 0")
        object.__setattr__(self, "energies_kev", e)
        object.__setattr__(self, "photons", w / w.sum())

    @classmethod
    def monochromatic(cls, energy_kev: float) -> Spectrum:
        """A single energy (keV).

        Parameters
        ----------
        energy_kev : float
            Photon energy, keV (> 0).

        Returns
        -------
        Spectrum
            One bin of weight 1.

        Raises
        ------
        ValueError
            When ``energy_kev`` is not > 0.
        """
        return cls(np.array([float(energy_kev)]), np.array([1.0]))

    @classmethod
    def kramers(cls, kvp: float = 90.0, *, filtration: Sequence[tuple[Material, float]] = (
            (BERYLLIUM, 1.0), (ALUMINIUM, 1.0)), bin_kev: float = 1.0,
            min_kev: float = 10.0) -> Spectrum:
        """Bremsstrahlung of a tube by Kramers' law, hardened by filters.

        Photon fluence per unit energy ``N(E) ∝ (E0 - E) / E`` for ``E < E0 = kVp``, multiplied
        by the transmission ``exp(-mu_i(E) t_i)`` of each filter (the tube's inherent window
        plus any added filtration). Characteristic lines are ignored.

        Parameters
        ----------
        kvp : float
            Tube voltage, kV (the highest photon energy, keV).
        filtration : sequence of (Material, float)
            Filters and their thicknesses in mm; default 1 mm Be (inherent) + 1 mm Al (added).
        bin_kev : float
            Bin width, keV.
        min_kev : float
            Lowest bin edge, keV (below it the filtered fluence is negligible).
        """
        if not (kvp > min_kev and bin_kev > 0):
            raise ValueError(f"need kvp > min_kev and bin_kev > 0, got kvp={kvp}, "
                             f"min_kev={min_kev}, bin_kev={bin_kev}")
        edges = np.arange(min_kev, kvp + 1e-9, bin_kev)
        if edges[-1] < kvp:
            edges = np.append(edges, kvp)
        centres = 0.5 * (edges[:-1] + edges[1:])
        photons = (kvp - centres) / centres * np.diff(edges)
        for material, thickness in filtration:
            if thickness < 0:
                raise ValueError(f"filter thickness must be >= 0 mm, got {thickness}")
            photons = photons * np.exp(-material.mu(centres) * thickness)
        return cls(centres, photons)

    @property
    def mean_energy(self) -> float:
        """Photon-fluence weighted mean energy, keV."""
        return float(self.photons @ self.energies_kev)

    @property
    def signal_weights(self) -> np.ndarray:
        """Per-bin weights of an energy-integrating detector (``photons * E``, sum 1), (E,)."""
        w = self.photons * self.energies_kev
        return w / w.sum()

    def effective_mu(self, material: Material, thickness_mm: float = 0.0) -> float:
        """The mono-energetic ``mu`` (1/mm) giving the same signal transmission at a thickness.

        At ``thickness_mm = 0`` it is the signal-weighted mean of ``mu``.

        Parameters
        ----------
        material : Material
        thickness_mm : float
            Thickness, mm (<= 0: the signal-weighted mean).

        Returns
        -------
        float
            ``mu``, 1/mm.
        """
        mu = material.mu(self.energies_kev)
        w = self.signal_weights
        if thickness_mm <= 0:
            return float(w @ mu)
        return float(-np.log(w @ np.exp(-mu * thickness_mm)) / thickness_mm)


def transmission(lengths_mm: np.ndarray, material: Material, spectrum: Spectrum) -> np.ndarray:
    """Beer-Lambert signal transmission through path lengths of one material.

    ``T(L) = sum_E w_E exp(-mu(E) L)`` with the detector's signal weights ``w_E``
    (``exp(-mu L)`` for a monochromatic spectrum). For more than a few bins and many rays the
    sum is evaluated on a fine table of ``log T`` over L (relative error below 1e-6).

    Parameters
    ----------
    lengths_mm : ndarray, any shape
        Path lengths through the material, mm (>= 0).
    material : Material
    spectrum : Spectrum

    Returns
    -------
    ndarray, same shape
        Transmitted fraction of the open-beam signal, in (0, 1].

    Examples
    --------
    >>> t = transmission(np.array([0.0, 10.0]), ALUMINIUM, Spectrum.monochromatic(50.0))
    >>> np.allclose(t, np.exp(-ALUMINIUM.mu(50.0)[0] * np.array([0.0, 10.0])))
    True
    """
    lengths = np.asarray(lengths_mm, dtype=np.float64)
    mu = material.mu(spectrum.energies_kev)
    w = spectrum.signal_weights
    if mu.size == 1:
        return np.exp(-mu[0] * lengths)
    if lengths.size <= 4 * mu.size:
        return np.exp(-lengths[..., None] * mu) @ w
    top = float(np.nanmax(lengths, initial=0.0))
    grid = np.linspace(0.0, max(top, 1e-6), 8193)
    log_t = np.log(np.exp(-grid[:, None] * mu) @ w)
    return np.exp(np.interp(lengths, grid, log_t))


def mixed_transmission(parts: Sequence[tuple[Material, np.ndarray]],
                       spectrum: Spectrum) -> np.ndarray:
    """Beer-Lambert signal transmission through path lengths in several materials.

    ``T = sum_E w_E exp(-sum_m mu_m(E) L_m)``. Rays crossing only the first material use
    :func:`transmission`'s table; rays that also cross another one (dust on a plate: a few
    pixels) are summed over the spectrum exactly.

    Parameters
    ----------
    parts : sequence of (Material, ndarray)
        Each material with its path lengths, mm; all arrays of one shape.
    spectrum : Spectrum

    Returns
    -------
    ndarray, the shape of the lengths
        Transmitted fraction of the open-beam signal, in (0, 1].

    Examples
    --------
    >>> mono = Spectrum.monochromatic(60.0)
    >>> t = mixed_transmission([(ALUMINIUM, np.array([2.0])), (STEEL, np.array([0.5]))], mono)
    >>> bool(np.isclose(t[0], np.exp(-2.0 * ALUMINIUM.mu(60.0)[0] - 0.5 * STEEL.mu(60.0)[0])))
    True
    """
    if not parts:
        raise ValueError("mixed_transmission needs at least one (material, lengths) pair")
    first_material, first = parts[0]
    first = np.asarray(first, dtype=np.float64)
    others = [np.asarray(lengths, dtype=np.float64) for _, lengths in parts[1:]]
    if any(o.shape != first.shape for o in others):
        raise ValueError("mixed_transmission: all path-length arrays need the same shape")
    crossed = np.zeros(first.shape, bool)
    for lengths in others:
        crossed |= lengths > 0
    out = np.array(transmission(first, first_material, spectrum), dtype=np.float64)
    if not crossed.any():
        return out
    mu = np.stack([m.mu(spectrum.energies_kev) for m, _ in parts])  # (M, E)
    stacked = np.stack([first[crossed]] + [o[crossed] for o in others], axis=1)  # (K, M)
    w = spectrum.signal_weights
    values = np.empty(len(stacked))
    for start in range(0, len(stacked), 65536):  # bounded memory: (chunk, E) at a time
        chunk = stacked[start:start + 65536]
        values[start:start + len(chunk)] = np.exp(-(chunk @ mu)) @ w
    out[crossed] = values
    return out
