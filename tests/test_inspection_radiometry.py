"""The camera's response (epiray.inspection.radiometry): the contrast gain of a void against
the simulator's own detector chain, which makes the grey values the gain models, and the
response's description."""

from __future__ import annotations

import numpy as np
import pytest

from epiray.inspection.potential import log_grey
from epiray.inspection.radiometry import CameraResponse, ContrastGain, contrast_gain
from epiray.simulation.detector import Detector, detect

EPSILON = 0.02  # a void's mu l: small, where the gain is its first-order contrast


def _transmission() -> np.ndarray:
    """A dark rim beside a bright window: transmission 0.6 at the top, falling steeply to
    0.003 below row 60 (a wheel's rim seen tangentially beside the open beam), and the open
    beam in a corner (the brightest pixel, which scales a 16-bit image to 8 bits, stays)."""
    rows = np.arange(160, dtype=np.float64)[:, None]
    column = 0.003 + 0.6 / (1.0 + np.exp((rows - 60.0) / 6.0))
    transmission = np.broadcast_to(column, (160, 200)).copy()
    transmission[:4, :4] = 1.0
    return transmission


def _measured_gain(detector: Detector, transmission: np.ndarray, at) -> np.ndarray:
    """Each pixel's log-grey contrast (``log_grey`` units / 50) per ``mu l`` of a void on
    its beam alone, through the chain itself (16-bit, no noise, no blur)."""
    before = log_grey(detect(transmission, detector, noise=False))
    gains = []
    for r, c in at:
        voided = transmission.copy()
        voided[r, c] *= np.exp(EPSILON)
        after = log_grey(detect(voided, detector, noise=False))
        gains.append((after[r, c] - before[r, c]) / (50.0 * EPSILON))
    return np.array(gains)


@pytest.mark.parametrize("glare", [0.0, 0.04])
def test_the_gain_is_the_detector_chain_s_own_contrast_of_a_small_void(glare):
    detector = Detector(bits=16, intensifier_sigma_px=0.0, fov_radius_px=None, glare=glare)
    transmission = _transmission()
    at = [(20, 100), (55, 100), (70, 100), (90, 100), (150, 100)]
    measured = _measured_gain(detector, transmission, at)
    image = detect(transmission, detector, noise=False)
    gain = contrast_gain(image, CameraResponse.from_dict(detector.camera_response()))
    predicted = np.array([gain[r, c] for r, c in at])
    np.testing.assert_allclose(predicted, measured, rtol=0.03, atol=0.002)
    if glare:
        # deep in the rim glare is a large share of the light: the gain falls to a small
        # fraction of the bright side's, which a dark level alone does not explain
        assert measured[-1] < 0.5 * measured[0]
        without = contrast_gain(image, CameraResponse(detector.dark * 257.0, detector.gamma))
        assert without[150, 100] > 1.5 * measured[-1]


@pytest.mark.parametrize("glare", [0.0, 0.04])
def test_the_direct_light_s_log_has_the_slope_of_the_transmission_s(glare):
    """Glare and the dark level taken out, the grey values give back the light a void
    modulates: its log slope is the transmission's, steep (-0.14 per px) or flat, also deep
    in the rim where glare is most of the signal."""
    detector = Detector(bits=16, intensifier_sigma_px=0.0, fov_radius_px=None, glare=glare)
    transmission = _transmission()
    image = detect(transmission, detector, noise=False)
    gain = ContrastGain(image, CameraResponse.from_dict(detector.camera_response()))
    measured = np.gradient(gain.log_direct((slice(None), slice(90, 110)))[:, 10])
    true = np.gradient(np.log(transmission[:, 100]))
    rows = [20, 55, 60, 70, 90, 150]
    np.testing.assert_allclose(measured[rows], true[rows], rtol=0.02, atol=2e-4)
    dark = np.zeros((4, 4), np.uint8)  # no signal above the dark level: no direct light
    assert np.isnan(ContrastGain(dark, CameraResponse(12.0, 0.5)).log_direct(
        (slice(None), slice(None)))).all()


def test_the_gain_is_taken_at_the_reference_s_grey_where_it_is_known():
    response = CameraResponse(dark_grey=12.0, gamma=0.5)
    image = np.full((16, 16), 40, np.uint8)
    reference = np.full((16, 16), np.nan, np.float32)
    reference[:8] = log_grey(np.full((8, 16), 100, np.uint8))
    gain = contrast_gain(image, response, reference)
    assert gain[0, 0] == pytest.approx(0.5 * 88.0 / 101.0, rel=1e-5)
    assert gain[15, 0] == pytest.approx(0.5 * 28.0 / 41.0, rel=1e-5)


def test_no_signal_above_the_dark_level_has_no_gain():
    response = CameraResponse(dark_grey=12.0, gamma=0.5, glare=0.04)
    image = np.full((32, 32), 10, np.uint8)
    image[:, 16:] = 200
    gain = contrast_gain(image, response)
    assert (gain[:, :8] == 0).all()
    assert np.isfinite(gain).all() and (gain >= 0).all()


def test_a_16_bit_image_has_the_gain_of_the_same_image_in_8_bits():
    response8 = CameraResponse(dark_grey=12.0, gamma=0.5, glare=0.04, glare_sigma_px=10.0)
    response16 = CameraResponse(dark_grey=12.0 * 257.0, gamma=0.5, glare=0.04,
                                glare_sigma_px=10.0)
    rng = np.random.default_rng(0)
    image8 = rng.integers(20, 250, (64, 64)).astype(np.uint8)
    image8[0, 0] = 255  # the 16-bit image's maximum scales it back to 8 bits
    image16 = image8.astype(np.uint16) * 257
    np.testing.assert_allclose(contrast_gain(image16, response16),
                               contrast_gain(image8, response8), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("data, message", [
    ([12, 0.5], "JSON object"),
    ({"dark_grey": 12, "gamma": 0.5, "glare": 0.04}, "lacks glare_sigma_px"),
    ({"dark_grey": 12, "gamma": 0.5, "glare": 0.04, "glare_sigma_px": 60, "white": 255},
     "unknown entries ['white']"),
    ({"dark_grey": "12", "gamma": 0.5, "glare": 0.04, "glare_sigma_px": 60},
     "dark_grey must be a finite number"),
    ({"dark_grey": 12, "gamma": 0, "glare": 0.04, "glare_sigma_px": 60}, "gamma must be > 0"),
    ({"dark_grey": 12, "gamma": 0.5, "glare": 1.0, "glare_sigma_px": 60}, "glare must be in"),
    ({"dark_grey": 12, "gamma": 0.5, "glare": 0.04, "glare_sigma_px": float("nan")},
     "glare_sigma_px must be a finite number"),
    ({"dark_grey": True, "gamma": 0.5, "glare": 0.04, "glare_sigma_px": 60},
     "dark_grey must be a finite number"),
    ({"dark_grey": -1, "gamma": 0.5, "glare": 0.04, "glare_sigma_px": 60},
     "dark_grey must be >= 0"),
])
def test_a_bad_description_is_refused_naming_the_entry(data, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        CameraResponse.from_dict(data)


def test_the_description_round_trips():
    response = CameraResponse.from_dict(Detector().camera_response())
    assert CameraResponse.from_dict(response.to_dict()) == response
    assert response == CameraResponse(12.0, 0.5, 0.04, 60.0)
