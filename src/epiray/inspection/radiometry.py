"""The camera's response: how much a void changes the log grey value, pixel by pixel.

:func:`~epiray.inspection.potential.log_grey` measures ``50 log(1 + g)``. A void of chord
``l`` multiplies the beam it lies on by ``exp(mu l)``, but the grey value is
``g = dark + k s ** gamma`` of a signal ``s = (1 - glare) D + glare G(D)``: the direct light
``D`` and the veiling glare, the part of the light the intensifier spreads over a wide area
(``G``, a Gaussian of ``glare_sigma_px``), which the void does not modulate. To first order
the void's contrast is its *gain* times ``50 mu l``, with

    gain = gamma (g - dark) / (1 + g) * (1 - glare G(D) / s)

(``k`` and the open beam's grey cancel). Where the signal is low beside bright regions, as
in the rim of a wheel next to the open beam between its spokes, glare is a large part of it
and the gain falls steeply across a flaw's image: the image's centroid leans towards the
bright side. Rendered without glare, the demo's 7.4 mm rim pore is placed 0.44 mm from its
centre instead of 1.12 mm.

The response is a property of the imaging chain, known where the detector is characterised
(dark image, gamma, the veiling glare's fraction and spread, as image-intensifier standards
measure them) and by the simulator, which writes it beside its images
(``camera_response.json``, :meth:`CameraResponse.from_dict`). Without it nothing here is
used.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from .potential import LOG_UNITS

_GLARE_SHRINK = 4  # the wide glare kernel is computed on a 4x smaller image: it is smooth


@dataclass(frozen=True)
class CameraResponse:
    """How grey values follow the signal (see the module notes).

    Parameters
    ----------
    dark_grey : float
        Grey value of no signal, in the images' own grey units (0-255 for 8-bit images,
        0-65535 for 16-bit ones).
    gamma : float
        The camera's gamma: grey ``= dark + k signal ** gamma`` (> 0; 1: linear).
    glare : float
        Fraction of the light spread as veiling glare, in [0, 1).
    glare_sigma_px : float
        Spread of the glare (the Gaussian's sigma), px (> 0).

    Examples
    --------
    >>> CameraResponse.from_dict({"dark_grey": 12, "gamma": 0.5, "glare": 0.04,
    ...                           "glare_sigma_px": 60}).gamma
    0.5
    """

    dark_grey: float = 0.0
    gamma: float = 1.0
    glare: float = 0.0
    glare_sigma_px: float = 60.0

    def __post_init__(self):
        for name in ("dark_grey", "gamma", "glare", "glare_sigma_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.dark_grey < 0:
            raise ValueError(f"dark_grey must be >= 0, got {self.dark_grey}")
        if not self.gamma > 0:
            raise ValueError(f"gamma must be > 0, got {self.gamma}")
        if not 0 <= self.glare < 1:
            raise ValueError(f"glare must be in [0, 1), got {self.glare}")
        if not self.glare_sigma_px > 0:
            raise ValueError(f"glare_sigma_px must be > 0, got {self.glare_sigma_px}")

    @classmethod
    def from_dict(cls, data) -> CameraResponse:
        """The response from its JSON description.

        Parameters
        ----------
        data : dict
            ``{"dark_grey", "gamma", "glare", "glare_sigma_px"}``, all required.

        Returns
        -------
        CameraResponse

        Raises
        ------
        ValueError
            Naming the entry that is missing, unknown or out of range.
        """
        names = ("dark_grey", "gamma", "glare", "glare_sigma_px")
        if not isinstance(data, dict):
            raise ValueError(f"a camera response is a JSON object with {', '.join(names)}, "
                             f"got {type(data).__name__}")
        missing = [n for n in names if n not in data]
        unknown = sorted(set(data) - set(names))
        if missing or unknown:
            raise ValueError("; ".join(([f"lacks {', '.join(missing)}"] if missing else [])
                                       + ([f"unknown entries {unknown} (known: "
                                           f"{', '.join(names)})"] if unknown else [])))
        return cls(**{n: data[n] for n in names})

    def to_dict(self) -> dict:
        """The inverse of :meth:`from_dict`.

        Returns
        -------
        dict
        """
        return asdict(self)


class _Shared:
    """A value computed once and shared by the objects that hold this."""

    value: np.ndarray | None = None


class ContrastGain:
    """A view's contrast gain (:func:`contrast_gain`), computed where it is asked for.

    It reads like an image: ``gain.shape`` is the view's ``(H, W)``, and ``gain[r0:r1,
    c0:c1]`` the gain over that rectangle, float32. The glare is spread from the whole
    frame, once, on first use; the rest is computed per rectangle: a flaw's windows cost
    little, where a whole frame's gain takes 20-30 ms.

    Parameters
    ----------
    image : ndarray, (H, W), uint8 or uint16
        The view as read: its glare is estimated from it.
    response : CameraResponse
    reference : ndarray, (H, W), optional
        The view's flaw-free reference in log units
        (:func:`~epiray.inspection.potential.log_grey`; NaN where unknown): the grey value
        the gain is taken at, where known (a flaw's own light raises the gain over it a
        little); elsewhere the image's.

    Examples
    --------
    >>> gain = ContrastGain(np.full((8, 8), 101, np.uint8), CameraResponse(0.0, 1.0))
    >>> gain.shape, gain[2:4, 3:6].shape
    ((8, 8), (2, 3))
    """

    def __init__(self, image: np.ndarray, response: CameraResponse,
                 reference: np.ndarray | None = None):
        self.image = np.asarray(image)
        self.response = response
        self.reference = reference
        # log_grey's grey scale: 16-bit images are scaled to 8-bit first
        self.scale = (1.0 if self.image.dtype == np.uint8
                      else 255.0 / max(float(self.image.max()), 1.0))
        self._glare = _Shared()  # the glare field, once computed

    def against(self, reference: np.ndarray | None) -> ContrastGain:
        """The same view's gain taken at another reference, sharing its glare field.

        Parameters
        ----------
        reference : ndarray, (H, W) or None
            As for the constructor.

        Returns
        -------
        ContrastGain
        """
        other = copy.copy(self)  # the same image, scale and glare holder: computed once
        other.reference = reference
        return other

    @property
    def shape(self) -> tuple[int, int]:
        """The view's ``(H, W)``, px."""
        return self.image.shape

    def __getitem__(self, index) -> np.ndarray:
        """The gain over ``index``, a pair of slices (rows, columns), float32."""
        grey, above = self._grey(index)
        gain = np.float32(self.response.gamma) * above / (1.0 + grey)
        if self.response.glare > 0:  # without glare the signal is not needed
            local, glare = self._light(above, index)
            with np.errstate(divide="ignore", invalid="ignore"):
                share = np.where(local > 0, 1.0 - glare / local, 0.0)
            gain = gain * np.clip(share, 0.0, 1.0)
        return gain.astype(np.float32)

    def log_direct(self, index) -> np.ndarray:
        """The log of the direct light ``D`` over a rectangle of the view: the signal less
        its glare, at the grey value the gain is taken at.

        Its gradient is how steeply the light a void modulates changes across the void's
        image: the system's blur, acting on that light before the camera, spreads the
        void's contrast from its brighter side onto its darker one
        (:mod:`epiray.inspection.appearance`).

        Parameters
        ----------
        index : tuple of slice
            Rows, columns.

        Returns
        -------
        ndarray, float32, the rectangle's shape
            ``ln D`` up to a constant (its gradient per px is what counts); NaN where no
            direct light is left above the dark level and the glare.
        """
        _, above = self._grey(index)
        direct, glare = self._light(above, index)
        if glare is not None:
            direct = direct - glare
        with np.errstate(divide="ignore"):
            return np.where(direct > 0, np.log(np.maximum(direct, 1e-30)),
                            np.nan).astype(np.float32)

    def _light(self, above: np.ndarray, index) -> tuple[np.ndarray, np.ndarray | None]:
        """The signal ``above ** (1 / gamma)`` (the light, glare and all, up to a factor)
        of a rectangle's excess over the dark level, and the glare there in the same
        units, or None when the response has none."""
        signal = above ** np.float32(1.0 / self.response.gamma)
        glare = self._glare_field()[index] if self.response.glare > 0 else None
        return signal, glare

    def _grey(self, index) -> tuple[np.ndarray, np.ndarray]:
        """The grey value the gain is taken at over ``index``, on ``log_grey``'s 8-bit
        scale, and its excess over the dark level (float32 each)."""
        grey = self.image[index].astype(np.float32) * np.float32(self.scale)
        if self.reference is not None:
            reference = self.reference[index]
            known = np.isfinite(reference)
            grey = np.where(known, np.expm1(np.where(known, reference, 0.0) / LOG_UNITS),
                            grey).astype(np.float32)
        dark = np.float32(self.response.dark_grey) * np.float32(self.scale)
        return grey, np.maximum(grey - dark, 0.0)

    def _glare_field(self) -> np.ndarray:
        """The glare ``glare G(D)`` at every pixel, in units of ``(g - dark) ** (1 /
        gamma)`` (the signal's, up to a factor), (H, W) float32."""
        if self._glare.value is None:
            response = self.response
            frame = self.image.astype(np.float32) * np.float32(self.scale)
            dark = np.float32(response.dark_grey * self.scale)
            signal = np.maximum(frame - dark, 0.0) ** np.float32(1.0 / response.gamma)
            height, width = signal.shape
            small = cv2.resize(signal, None, fx=1.0 / _GLARE_SHRINK, fy=1.0 / _GLARE_SHRINK,
                               interpolation=cv2.INTER_AREA)
            sigma = response.glare_sigma_px / _GLARE_SHRINK
            spread = cv2.GaussianBlur(small, (0, 0), sigmaX=sigma, sigmaY=sigma,
                                      borderType=cv2.BORDER_REFLECT)
            # The glare is spread from the direct light, not from the signal that holds
            # it already: one step of the inversion of s = (1 - glare) D + glare G(D) (the
            # signal's own spread, a wider Gaussian, puts 6 % too much glare deep in a
            # dark rim).
            direct = np.maximum(small - np.float32(response.glare) * spread, 0.0) / \
                np.float32(1.0 - response.glare)
            spread = cv2.GaussianBlur(direct, (0, 0), sigmaX=sigma, sigmaY=sigma,
                                      borderType=cv2.BORDER_REFLECT)
            self._glare.value = np.float32(response.glare) * cv2.resize(
                spread, (width, height), interpolation=cv2.INTER_LINEAR)
        return self._glare.value


class LogDirect:
    """A view's :meth:`ContrastGain.log_direct`, read like an image: ``light.shape`` is the
    view's ``(H, W)`` and ``light[r0:r1, c0:c1]`` its ``ln D`` there (float32; NaN where no
    direct light is left).

    Parameters
    ----------
    gain : ContrastGain
    reference_only : bool
        NaN also where the gain's reference is unknown (where ``log_direct`` falls back to
        the image's own grey value): the reference's direct light, and nothing else.

    Examples
    --------
    >>> light = LogDirect(ContrastGain(np.full((8, 8), 101, np.uint8), CameraResponse()))
    >>> light.shape, light[2:4, 3:6].shape
    ((8, 8), (2, 3))
    """

    def __init__(self, gain: ContrastGain, reference_only: bool = False):
        self.gain, self.reference_only, self.shape = gain, reference_only, gain.shape

    def __getitem__(self, index) -> np.ndarray:
        light = self.gain.log_direct(index)
        if self.reference_only and self.gain.reference is not None:
            light = np.where(np.isfinite(self.gain.reference[index]), light,
                             np.float32(np.nan))
        return light


def contrast_gain(image: np.ndarray, response: CameraResponse,
                  reference: np.ndarray | None = None) -> np.ndarray:
    """A void's log-grey contrast per unit of ``50 mu l``, at every pixel of a view.

    Parameters
    ----------
    image, response, reference
        As for :class:`ContrastGain`: the view as read, (H, W), the camera's response, and
        optionally the view's flaw-free reference in log units, (H, W).

    Returns
    -------
    ndarray, float32, (H, W)
        ``gamma (g - dark) / (1 + g) (1 - glare G(D) / s)``, 0 where there is no signal
        above the glare (dimensionless; 1 for a linear camera far above its dark level).
        :class:`ContrastGain` gives it over a part of the view.

    Examples
    --------
    >>> image = np.full((8, 8), 101, np.uint8)
    >>> round(float(contrast_gain(image, CameraResponse(dark_grey=0, gamma=1))[4, 4]), 4)
    0.9902
    """
    return ContrastGain(image, response, reference)[:, :]
