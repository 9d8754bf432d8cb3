"""Simulation physics: exact path lengths, Beer-Lambert with xraydb's mu, detector chain."""

from __future__ import annotations

import numpy as np
import pytest
import xraydb
from hypothesis import given, settings
from hypothesis import strategies as st

from epiray import Pose
from epiray.simulation import (
    ALUMINIUM,
    STEEL,
    Block,
    Detector,
    FlawedPhantom,
    HolePlate,
    Material,
    Spectrum,
    Void,
    detect,
    path_length_image,
    render,
    transmission,
    transmission_image,
)
from simulation_helpers import PINHOLE, unit


def test_mu_is_xraydbs():
    energies = np.array([30.0, 60.0, 100.0])
    expected = xraydb.material_mu("Al", energies * 1000, density=2.699) / 10
    assert np.allclose(ALUMINIUM.mu(energies), expected, rtol=1e-12)
    assert STEEL.mu(60.0)[0] > 5 * ALUMINIUM.mu(60.0)[0]


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(0.0, np.deg2rad(60)), phi=st.floats(0, 2 * np.pi),
       cell=st.tuples(st.integers(0, 3), st.integers(0, 2)))
def test_plate_at_an_angle_is_d_over_cos(theta, phi, cell):
    """Between the holes a tilted beam crosses d / cos(theta) of metal."""
    plate = HolePlate(20.0, 4.0, 5.0, 4, 5)
    # the centre of a lattice cell: at least pitch/sqrt(2) - r from every hole
    target = np.array([-30.0 + 20.0 * cell[0], -20.0 + 20.0 * cell[1], 0.0])
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    origin = target - 300.0 * d
    length = plate.path_lengths(origin, d[None])[0]
    assert length == pytest.approx(5.0 / np.cos(theta), rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(np.deg2rad(1), np.deg2rad(70)))
def test_tilted_beam_through_a_hole(theta):
    """A beam crossing a hole's axis at mid-plane: metal only beyond |z| = r / tan(theta)."""
    t, r = 6.0, 2.5
    plate = HolePlate(30.0, 2 * r, t, 3, 3)
    d = np.array([np.sin(theta), 0.0, np.cos(theta)])
    length = plate.path_lengths(-200.0 * d, d[None])[0]
    inside = min(r / np.tan(theta), t / 2)
    assert length == pytest.approx(2 * (t / 2 - inside) / np.cos(theta), abs=1e-9)


def test_plate_image_through_the_model():
    """path_length_image of a plate tilted about x: t / |cos| of each beam, holes empty."""
    plate = HolePlate(6.0, 2.5, 4.0, 3, 3)
    tilt = np.deg2rad(35.0)
    pose = Pose.from_manipulator(0.0, 0.0, 500.0, tilt, 0.0, 0.0)
    lengths = path_length_image(PINHOLE, plate, pose, (128, 96))
    # beam through the plate point (3, 3, 0) (between four holes)
    pixel = PINHOLE.project([3.0, 3.0, 0.0], pose)[0]
    col, row = np.rint(pixel).astype(int)
    origin, d = PINHOLE.backproject([[col, row]], pose)
    assert lengths[row, col] == pytest.approx(4.0 / abs(d[0, 2]), rel=1e-9)
    # the beam through the centre hole's middle: metal only where |z| > r / tan(angle)
    col, row = np.rint(PINHOLE.project([0.0, 0.0, 0.0], pose)[0]).astype(int)
    origin, d = PINHOLE.backproject([[col, row]], pose)
    hit = origin + d[0] * (-origin[2] / d[0, 2])  # where the beam crosses z = 0
    assert np.hypot(*hit[:2]) < 0.05
    angle = np.arccos(abs(d[0, 2]))
    expected = 2 * (2.0 - 1.25 / np.tan(angle)) / np.cos(angle)
    assert lengths[row, col] == pytest.approx(expected, abs=0.02)
    assert lengths.max() < 4.0 / np.cos(tilt) * 1.05


@settings(max_examples=60, deadline=None)
@given(radius=st.floats(0.5, 4.0), p=st.floats(0.0, 0.999))
def test_sphere_chord(radius, p):
    void = Void([1.0, -2.0, 3.0], [2 * radius] * 3)
    d = unit([0.3, -0.2, 1.0])
    # a ray passing at distance p * radius from the centre
    normal = unit(np.cross(d, [1.0, 0.0, 0.0]))
    origin = np.array([1.0, -2.0, 3.0]) + p * radius * normal - 100.0 * d
    chord = void.chords(origin, d[None])[0]
    assert chord == pytest.approx(2 * radius * np.sqrt(1 - p * p), rel=1e-9, abs=1e-9)


def test_rotated_ellipsoid_axis_chords():
    rotation = Pose.from_manipulator(0, 0, 0, 0.4, -0.3, 1.1).rotation
    void = Void([0.0, 0.0, 0.0], [2.0, 5.0, 8.0], rotation)
    for k, size in enumerate([2.0, 5.0, 8.0]):
        d = rotation[:, k]
        assert void.chords(-50.0 * d, d[None])[0] == pytest.approx(size, rel=1e-12)


def test_void_in_plate_subtracts_its_chord():
    plate = HolePlate(20.0, 4.0, 8.0, 2, 2)
    flawed = FlawedPhantom(plate, [Void([0.0, 0.0, 0.5], [3.0, 3.0, 4.0])])
    d = unit([[0.0, 0.0, 1.0], [0.003, 0.0, 1.0]])
    lengths = flawed.path_lengths([0.0, 0.0, -200.0], d)
    assert lengths[0] == pytest.approx(8.0 - 4.0)
    assert np.all(lengths < plate.path_lengths([0.0, 0.0, -200.0], d))


def test_transmission_is_exp_minus_mu_d():
    """A 16-bit ideal detector reports 65535 exp(-mu d), mu from xraydb."""
    block = Block((6.0, 4.0, 12.0))
    pose = Pose.from_manipulator(0.0, 0.0, 500.0, 0.0, 0.0, 0.0)
    image = render(PINHOLE, block, pose, (128, 96), detector=Detector.ideal(), energy_kev=50.0,
                   noise=False)
    mu = xraydb.material_mu("Al", 50e3, density=2.699) / 10
    origin, d = PINHOLE.backproject([[64.0, 48.0], [70.0, 60.0]], pose)
    expected = 65535 * np.exp(-mu * 12.0 / d[:, 2])
    assert image[48, 64] == pytest.approx(expected[0], abs=0.5)
    assert image[60, 70] == pytest.approx(expected[1], abs=0.5)
    assert image[0, 0] == 65535  # open beam


def test_polychromatic_transmission():
    spectrum = Spectrum.kramers(100.0, filtration=[(ALUMINIUM, 2.0)])
    lengths = np.linspace(0.0, 60.0, 5000)
    mu = xraydb.material_mu("Al", spectrum.energies_kev * 1000, density=2.699) / 10
    weights = spectrum.photons * spectrum.energies_kev
    direct = np.exp(-np.outer(lengths, mu)) @ (weights / weights.sum())
    assert np.allclose(transmission(lengths, ALUMINIUM, spectrum), direct, rtol=1e-5)
    # beam hardening: the effective mu drops with thickness
    assert spectrum.effective_mu(ALUMINIUM, 40.0) < spectrum.effective_mu(ALUMINIUM, 1.0)


def test_kramers_law_and_filtration():
    bare = Spectrum.kramers(80.0, filtration=[], bin_kev=2.0)
    e = bare.energies_kev
    shape = (80.0 - e) / e
    assert np.allclose(bare.photons, shape / shape.sum())
    filtered = Spectrum.kramers(80.0, filtration=[(ALUMINIUM, 3.0)], bin_kev=2.0)
    assert filtered.mean_energy > bare.mean_energy + 5.0
    assert filtered.energies_kev.max() < 80.0


def test_quantum_noise_is_poisson():
    det = Detector.ideal(bits=16).with_(photons_per_pixel=400.0)
    t = np.full((200, 200), 0.25)
    image = detect(t, det, rng=np.random.default_rng(3)).astype(float) / 65535
    # mean 0.25, variance 0.25 / 400 of a Poisson count of 100 photons
    assert image.mean() == pytest.approx(0.25, rel=0.01)
    assert image.std() == pytest.approx(np.sqrt(0.25 / 400), rel=0.05)


def test_field_of_view_and_grey_scale():
    det = Detector()
    t = np.ones((572, 768))
    image = detect(t, det, noise=False)
    assert image[275, 384] == pytest.approx(det.white, abs=1)
    assert image[5, 5] == pytest.approx(det.dark, abs=1)  # outside the circle
    assert image[275, 384 + 340] < image[275, 384]  # brightness fall-off
    half = detect(np.full((50, 50), 0.25), det.with_(fov_radius_px=None, falloff=0.0,
                                                      glare=0.0), noise=False)
    # gamma 0.5: grey = dark + (white - dark) * 0.25 ** 0.5
    assert half[25, 25] == pytest.approx(det.dark + (det.white - det.dark) * 0.5, abs=0.6)


def test_holes_image_brighter_than_plate():
    from epiray import HyperbolicModel

    plate = HolePlate(10.0, 4.0, 5.0, 15, 19)
    pose = Pose.from_manipulator(0.0, 0.0, 500.0, 0.1, -0.05, 0.2)
    model = HyperbolicModel.c0001()
    image = render(model, plate, pose, seed=1)
    centres = model.project(plate.hole_centres(), pose, on_invalid="nan")
    inside = np.isfinite(centres).all(axis=1)
    inside &= np.hypot(centres[:, 0] - 384, centres[:, 1] - 275) < 260
    cols, rows = np.rint(centres[inside]).astype(int).T
    metal = model.project(plate.hole_centres() + [5.0, 5.0, 0.0], pose, on_invalid="nan")
    mcols, mrows = np.rint(metal[inside]).astype(int).T
    assert (image[rows, cols].astype(int) - image[mrows, mcols] > 20).all()
    assert image.dtype == np.uint8


def test_noise_free_render_is_deterministic():
    plate = HolePlate(10.0, 4.0, 5.0, 5, 5)
    pose = Pose.from_manipulator(0.0, 0.0, 500.0, 0.0, 0.0, 0.0)
    a = render(PINHOLE, plate, pose, (128, 96), noise=False)
    b = render(PINHOLE, plate, pose, (128, 96), noise=False, seed=5)
    assert np.array_equal(a, b)
    t = transmission_image(PINHOLE, plate, pose, (128, 96), energy_kev=60.0)
    assert t.max() == 1.0 and t.min() == pytest.approx(np.exp(-ALUMINIUM.mu(60.0)[0] * 5.0),
                                                       rel=1e-3)


@pytest.mark.parametrize("make, message", [
    (lambda: HolePlate(10.0, 12.0, 5.0, 3, 3), "smaller than the pitch"),
    (lambda: HolePlate(10.0, 4.0, -5.0, 3, 3), "thickness_mm must be > 0"),
    (lambda: Void([0, 0, 0], [1.0, -2.0, 1.0]), "size must be three diameters > 0"),
    (lambda: Block((1.0, 0.0, 1.0)), "three lengths > 0"),
    (lambda: Material("x", "Al", -1.0), "density must be > 0"),
    (lambda: Spectrum.kramers(100.0, filtration=[(ALUMINIUM, -1.0)]), "thickness must be >= 0"),
    (lambda: Detector(bits=12), "bits must be 8 or 16"),
])
def test_bad_parameters_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_pose_behind_the_source_is_refused():
    plate = HolePlate(10.0, 4.0, 5.0, 3, 3)
    with pytest.raises(ValueError, match="behind the source"):
        render(PINHOLE, plate, Pose.from_manipulator(0, 0, -300, 0, 0, 0), (64, 48))
    with pytest.raises(ValueError, match="behind the detector"):
        render(PINHOLE, plate, Pose.from_manipulator(0, 0, 1200, 0, 0, 0), (64, 48))


def test_flaw_outside_the_metal_is_refused():
    plate = HolePlate(10.0, 4.0, 5.0, 3, 3)
    with pytest.raises(ValueError, match="not inside the metal"):
        FlawedPhantom(plate, [Void([0.0, 0.0, 0.0], [2.0, 2.0, 2.0])])  # in a hole
    with pytest.raises(ValueError, match="not inside the metal"):
        FlawedPhantom(plate, [Void([5.0, 5.0, 2.0], [2.0, 2.0, 2.0])])  # breaks the surface
    with pytest.raises(ValueError, match="overlap"):
        FlawedPhantom(plate, [Void([5.0, 5.0, 0.0], [2.0] * 3), Void([5.5, 5.0, 0.0], [2.0] * 3)])
