"""Hole plates with missing and larger holes, dust on them, supersampled rendering."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epiray import LinearModel, Pose
from epiray.simulation import (
    ALUMINIUM,
    STEEL,
    Assembly,
    Dust,
    HolePlate,
    Spectrum,
    default_spectrum,
    mixed_transmission,
    path_length_image,
    random_dust,
    render,
    transmission,
    transmission_image,
)
from simulation_helpers import PINHOLE, unit


def marked_plate(thickness=3.0):
    """3 x 4 holes of 4 mm at 10 mm pitch; hole (1, 1) missing, hole (0, 2) of 7 mm."""
    present = np.ones((3, 4), bool)
    present[1, 1] = False
    diameters = np.full((3, 4), 4.0)
    diameters[0, 2] = 7.0
    return HolePlate(10.0, 4.0, thickness, 3, 4, present=present, hole_diameters_mm=diameters)


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(0.0, np.deg2rad(60)), phi=st.floats(0, 2 * np.pi))
def test_missing_hole_is_full_thickness(theta, phi):
    plate = marked_plate()
    centre = plate.hole_centres()[1 * 4 + 1]
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    length = plate.path_lengths(centre - 200.0 * d, d[None])[0]
    assert length == pytest.approx(3.0 / np.cos(theta), rel=1e-12)
    # its neighbour (1, 2) is drilled: the same beam through its axis sees metal only beyond
    # |z| = r / tan(theta)
    other = plate.hole_centres()[1 * 4 + 2]
    length = plate.path_lengths(other - 200.0 * d, d[None])[0]
    inside = 1.5 if 2.0 > 1.5 * np.tan(theta) else 2.0 / np.tan(theta)
    assert length == pytest.approx(2 * (1.5 - inside) / np.cos(theta), abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(np.deg2rad(1), np.deg2rad(70)), offset=st.floats(2.2, 3.3))
def test_larger_hole(theta, offset):
    plate = marked_plate()
    centre = plate.hole_centres()[2]  # the 7 mm hole
    d = np.array([np.sin(theta), 0.0, np.cos(theta)])
    length = plate.path_lengths(centre - 200.0 * d, d[None])[0]
    inside = min(3.5 / np.tan(theta), 1.5)
    assert length == pytest.approx(2 * (1.5 - inside) / np.cos(theta), abs=1e-9)
    # an axial beam 2.2 to 3.3 mm from the axis: air in the 7 mm hole, metal in a 4 mm one
    o = centre + [0.0, offset, -100.0]
    assert plate.path_lengths(o, [[0.0, 0.0, 1.0]])[0] == 0.0
    o = plate.hole_centres()[0] + [0.0, offset, -100.0]
    assert plate.path_lengths(o, [[0.0, 0.0, 1.0]])[0] == pytest.approx(3.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_plate_path_lengths_match_marching_through_the_solid(seed):
    """Random plates and beams (steep ones take the one-cell fast path, slanted ones the
    general path) against the length of the ray's samples that ``contains`` puts in metal."""
    rng = np.random.default_rng(seed)
    present = rng.random((4, 5)) > 0.3
    diameters = rng.uniform(1.0, 9.5, (4, 5))
    plate = HolePlate(10.0, 4.0, 6.0, 4, 5, present=present, hole_diameters_mm=diameters)
    target = np.column_stack([rng.uniform(-25, 25, 40), rng.uniform(-20, 20, 40),
                              np.zeros(40)])
    theta = rng.uniform(0, np.deg2rad(60), 40)
    phi = rng.uniform(0, 2 * np.pi, 40)
    d = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                         np.cos(theta)])
    source = np.array([1.0, -2.0, -150.0])
    d = unit(target - source)
    lengths = plate.path_lengths(source, d)
    t = np.arange(140.0, 170.0, 0.0025)  # 2.5 um steps over the plate
    for k in range(len(d)):
        inside = plate.contains(source + t[:, None] * d[k])
        assert lengths[k] == pytest.approx(inside.sum() * 0.0025, abs=0.02)


def test_bad_per_hole_parameters_are_refused():
    with pytest.raises(ValueError, match="shape"):
        HolePlate(10.0, 4.0, 2.0, 3, 3, present=np.ones((3, 4), bool))
    diameters = np.full((3, 3), 4.0)
    diameters[2, 1] = 10.5
    with pytest.raises(ValueError, match=r"hole \(2, 1\) has diameter 10.5"):
        HolePlate(10.0, 4.0, 2.0, 3, 3, hole_diameters_mm=diameters)
    assert marked_plate() == marked_plate() and marked_plate() != HolePlate(10.0, 4.0, 3.0, 3, 4)
    assert len(marked_plate().hole_centres(only_present=True)) == 11


@settings(max_examples=40, deadline=None)
@given(radius=st.floats(0.1, 0.5), p=st.floats(0.0, 0.999), tilt=st.floats(0.0, 1.0))
def test_dust_sphere_chord(radius, p, tilt):
    centre = np.array([3.0, -1.0, -2.0])
    dust = Dust([centre, centre + [5.0, 0.0, 0.0]], [2 * radius, 0.5])
    d = unit([np.sin(tilt), 0.2 * np.sin(tilt), np.cos(tilt)])
    normal = unit(np.cross(d, [0.0, 1.0, 0.0]))
    origin = centre + p * radius * normal - 300.0 * d
    chord = dust.path_lengths(origin, d[None])[0]
    assert chord == pytest.approx(2 * radius * np.sqrt(1 - p * p), rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(0.0, np.deg2rad(75)), phi=st.floats(0, 2 * np.pi))
def test_dust_disc_is_thickness_over_cos(theta, phi):
    """A flat flake seen at an angle: thickness / cos(theta) through its middle."""
    dust = Dust([[0.0, 0.0, -1.05], [4.0, 4.0, -1.05]], 1.0, shape="disc", thickness_mm=0.1)
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    origin = np.array([0.0, 0.0, -1.05]) - 300.0 * d
    assert dust.path_lengths(origin, d[None])[0] == pytest.approx(0.1 / np.cos(theta),
                                                                  rel=1e-9)


def test_dust_on_the_plate_in_an_image():
    """Path lengths per material through the model; Beer-Lambert of both materials."""
    plate = HolePlate(10.0, 4.0, 2.0, 3, 3)
    dust = Dust([[3.0, 3.0, -1.0 - 0.4]], 0.8)  # a sphere lying on the source-side face
    both = Assembly([plate, dust])
    pose = Pose.from_manipulator(0.0, 0.0, 500.0, 0.0, 0.0, 0.0)
    px = PINHOLE.project([[3.0, 3.0, -1.4]], pose)[0]
    origin, d = PINHOLE.backproject([px], pose)
    (m1, al), (m2, fe) = both.material_lengths(origin, d)
    assert (m1, m2) == (ALUMINIUM, STEEL)
    assert al[0] == pytest.approx(2.0 / d[0, 2], rel=1e-12)
    assert fe[0] == pytest.approx(0.8, rel=1e-9)  # through the sphere's centre
    mono = Spectrum.monochromatic(60.0)
    t = transmission_image(PINHOLE, both, pose, (128, 96), spectrum=mono)
    col, row = np.rint(px).astype(int)
    origin, d = PINHOLE.backproject([[col, row]], pose)
    (_, al), (_, fe) = both.material_lengths(origin, d)
    expected = np.exp(-ALUMINIUM.mu(60.0)[0] * al[0] - STEEL.mu(60.0)[0] * fe[0])
    assert t[row, col] == pytest.approx(expected, rel=1e-12)
    assert path_length_image(PINHOLE, both, pose, (128, 96))[row, col] == pytest.approx(
        al[0] + fe[0])
    with pytest.raises(ValueError, match="overlaps part 0"):
        Assembly([plate, Dust([[3.0, 3.0, -1.2]], 0.8)])


def test_mixed_transmission_sums_the_spectrum():
    spectrum = default_spectrum()
    al = np.array([0.0, 2.0, 5.0, 2.0])
    fe = np.array([0.0, 0.0, 0.3, 1.0])
    t = mixed_transmission([(ALUMINIUM, al), (STEEL, fe)], spectrum)
    mu = np.stack([ALUMINIUM.mu(spectrum.energies_kev), STEEL.mu(spectrum.energies_kev)])
    expected = np.exp(-np.column_stack([al, fe]) @ mu) @ spectrum.signal_weights
    assert np.allclose(t, expected, rtol=1e-6)
    assert np.array_equal(mixed_transmission([(ALUMINIUM, al)], spectrum),
                          transmission(al, ALUMINIUM, spectrum))


def test_random_dust_lies_on_metal():
    plate = marked_plate(thickness=2.0)
    dust = random_dust(plate, 30, seed=4, diameter_mm=(0.2, 1.0))
    again = random_dust(plate, 30, seed=4, diameter_mm=(0.2, 1.0))
    assert np.array_equal(dust.centres, again.centres)
    r = dust.radii
    assert ((r >= 0.1) & (r <= 0.5)).all()
    assert np.allclose(dust.centres[:, 2], -1.0 - r)  # touching the face z = -1
    below = dust.centres - np.column_stack([np.zeros((len(r), 2)), -r - 0.01])
    # under every particle's footprint (centre and rim) there is metal
    for k in range(8):
        a = 2 * np.pi * k / 8
        rim = below + np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(len(r))])
        assert plate.contains(rim).all()
    assert plate.contains(below).all()
    Assembly([plate, dust])  # no overlap with the plate
    gaps = np.linalg.norm(dust.centres[:, None] - dust.centres[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert (gaps >= r[:, None] + r[None]).all()
    with pytest.raises(ValueError, match="room for only"):
        random_dust(HolePlate(10.0, 9.0, 2.0, 1, 1, margin_mm=5.0), 50, seed=0,
                    diameter_mm=2.0)


def test_supersample_averages_transmission_not_length():
    plate = HolePlate(10.0, 4.0, 3.0, 3, 3)
    pose = Pose.from_manipulator(0.3, -0.2, 500.0, 0.05, 0.02, 0.1)
    one = transmission_image(PINHOLE, plate, pose, (128, 96), energy_kev=50.0)
    assert np.array_equal(one, transmission_image(PINHOLE, plate, pose, (128, 96),
                                                  energy_kev=50.0, supersample=1))
    four = transmission_image(PINHOLE, plate, pose, (128, 96), energy_kev=50.0,
                              supersample=4)
    lengths = path_length_image(PINHOLE, plate, pose, (128, 96), supersample=4)
    mu = ALUMINIUM.mu(50.0)[0]
    edge = (lengths > 0.1) & (lengths < 2.5)  # pixels cut by a hole's rim
    assert edge.sum() > 50
    # Jensen: the mean of exp(-mu L) exceeds exp(-mu mean L) on mixed pixels
    assert (four[edge] > np.exp(-mu * lengths[edge]) + 1e-4).all()
    flat = lengths > 3.0  # all metal
    assert np.allclose(four[flat], np.exp(-mu * lengths[flat]), rtol=1e-3)
    with pytest.raises(ValueError, match="supersample must be an integer >= 1"):
        render(PINHOLE, plate, pose, (128, 96), supersample=0)


def test_supersampling_converges_to_the_hole_centres():
    """Noise-free hole centroids against the projected true centres, as s x s beams grow.

    The weight of a pixel is the excess transmission over the same plate without holes,
    so the centroid is that of the hole's image; C0001's scale (2.3 px per mm at the plate,
    4 mm holes about 9 px wide), a tilted plate, off-grid centres.
    """
    model = LinearModel(1000.0, np.array([[1.13, 0.02, 100.3], [-0.01, 1.13, 80.7],
                                          [0.0, 0.0, 1.0]]))
    plate = HolePlate(12.0, 4.0, 2.0, 5, 7)
    solid = HolePlate(12.0, 4.0, 2.0, 5, 7, present=np.zeros((5, 7), bool))
    pose = Pose.from_manipulator(0.7, -0.4, 500.0, 0.12, -0.08, 0.3)
    truth = model.project(plate.hole_centres(), pose)
    size = (200, 160)
    yy, xx = np.mgrid[0:size[1], 0:size[0]]
    near = np.hypot(xx[None] - truth[:, 0, None, None], yy[None] - truth[:, 1, None, None]) < 12
    rms, worst = {}, {}
    for s in (1, 2, 3, 4):
        w = (transmission_image(model, plate, pose, size, energy_kev=60.0, supersample=s)
             - transmission_image(model, solid, pose, size, energy_kev=60.0, supersample=s))
        w = near * w[None]
        centroid = np.column_stack([(w * xx).sum(axis=(1, 2)), (w * yy).sum(axis=(1, 2))])
        error = np.linalg.norm(centroid / w.sum(axis=(1, 2))[:, None] - truth, axis=1)
        rms[s], worst[s] = np.sqrt(np.mean(error ** 2)), error.max()
    # measured: rms 0.067, 0.017, 0.0073, 0.0045 px (max 0.157, 0.036, 0.018, 0.010); the
    # floor at large s, 0.0023 px, is the perspective and parallax of a 2 mm thick plate
    assert rms[1] > 0.05 and worst[1] > 0.1
    assert rms[1] > rms[2] > rms[3] > rms[4]
    assert rms[3] < 0.01 and worst[3] < 0.025
    assert rms[4] < 0.006
