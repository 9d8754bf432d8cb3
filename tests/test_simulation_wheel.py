"""The wheel phantom: analytic path lengths against its own solid, and known thicknesses."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import HyperbolicModel
from epiray.simulation import FlawedPhantom, Void, Wheel, path_length_image, rotation_poses

WHEEL = Wheel()


def axial(point_xy, wheel=WHEEL):
    """Path length of the ray along +z through (x, y)."""
    o = np.array([point_xy[0], point_xy[1], -500.0])
    return float(wheel.path_lengths(o, [[0.0, 0.0, 1.0]])[0])


def polar(r, angle):
    return r * np.cos(angle), r * np.sin(angle)


def test_axial_thicknesses():
    w = WHEEL
    a = w.spoke_angles[0]
    hub = w.hub_z[1] - w.hub_z[0]
    spoke = w.spoke_z[1] - w.spoke_z[0]
    assert axial(polar(0.5 * (w.bore_radius + w.hub_radius) - 3, a + 0.3)) == pytest.approx(hub)
    assert axial((0.0, 0.0)) == 0.0  # the centre bore
    assert axial(w.bolt_hole_centres()[1][:2]) == 0.0  # through the bolt hole
    seat = w.bolt_hole_centres()[1][:2] + [w.bolt_radius + 1.0, 0.0]
    assert axial(seat) == pytest.approx(hub - w.seat_depth)
    pocket = w.small_bore_centres()[2][:2] + [0.0, w.small_bore_radius + 1.0]
    assert axial(pocket) == pytest.approx(hub - w.pocket_depth)
    assert axial(polar(w.hub_radius + 8.0, a)) == pytest.approx(spoke)
    assert axial(polar(0.5 * (w.hub_radius + w.rim_inner), a)) == pytest.approx(
        spoke - w.spoke_pocket_depth)
    assert axial(polar(0.5 * (w.hub_radius + w.rim_inner), a + np.pi / 5)) == 0.0  # window
    assert axial(polar(0.5 * (w.rim_inner + w.rim_outer), 1.0)) == pytest.approx(
        w.rim_z[1] - w.rim_z[0])
    assert axial(polar(w.flange_radius - 1.0, 1.0)) == pytest.approx(2 * w.flange_thickness)
    assert axial(polar(w.flange_radius + 1.0, 1.0)) == 0.0


def test_oblique_path_lengths_match_the_solid():
    """Analytic lengths agree with a fine numerical integral of ``contains`` along each ray."""
    rng = np.random.default_rng(7)
    origin = np.array([3.0, -20.0, -480.0])
    targets = np.column_stack([rng.uniform(-165, 165, 60), rng.uniform(-165, 165, 60),
                               rng.uniform(-40, 10, 60)])
    d = targets - origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    analytic = WHEEL.path_lengths(origin, d)
    step = 0.02
    t = np.arange(380.0, 680.0, step) + step / 2
    inside = np.stack([WHEEL.contains(origin + np.outer(t, di)) for di in d])
    numeric = inside.sum(axis=1) * step
    assert np.abs(analytic - numeric).max() < 0.15  # a few samples at each of ~10 surfaces
    assert (analytic > 0).sum() > 20


def test_edge_on_path_lengths_match_the_solid():
    """Rays from the side (the wheel seen edge-on), including some parallel to its faces."""
    rng = np.random.default_rng(8)
    origin = np.array([-470.0, 10.0, -21.0])
    targets = np.column_stack([rng.uniform(-100, 100, 40), rng.uniform(-170, 170, 40),
                               rng.uniform(-100, 70, 40)])
    targets[:5, 2] = origin[2]  # exactly parallel to the hub's faces, through the hub
    d = targets - origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    analytic = WHEEL.path_lengths(origin, d)
    step = 0.02
    t = np.arange(250.0, 700.0, step) + step / 2
    numeric = np.array([WHEEL.contains(origin + np.outer(t, di)).sum() * step for di in d])
    assert np.abs(analytic - numeric).max() < 0.25
    assert (analytic[:5] > 30).sum() >= 3  # most parallel rays cross the rim, spokes or hub


def test_wheel_frame_has_hub_spokes_and_windows():
    model = HyperbolicModel.c0001()
    pose = rotation_poses(1)[0]
    lengths = path_length_image(model, WHEEL, pose)
    assert (lengths == 0).mean() > 0.1  # windows and bores
    assert lengths.max() > 60  # the rim seen nearly end-on


def test_flaw_in_the_wheel_and_outside():
    a = WHEEL.spoke_angles[0]
    centre = np.array([*polar(WHEEL.hub_radius + 8.0, a), -23.0])
    flawed = FlawedPhantom(WHEEL, [Void(centre, [4.0, 4.0, 4.0])])
    assert axial(centre[:2], flawed) == pytest.approx(axial(centre[:2]) - 4.0)
    window = np.array([*polar(110.0, a + np.pi / 5), -23.0])
    with pytest.raises(ValueError, match="not inside the metal"):
        FlawedPhantom(WHEEL, [Void(window, [4.0, 4.0, 4.0])])


@pytest.mark.parametrize("changes, message", [
    (dict(bore_radius=45.0), "centre bore"),
    (dict(rim_inner=60.0), "hub_radius < rim_inner"),
    (dict(spoke_width=-1.0), "spoke_width must be > 0"),
    (dict(hub_z=(0.0, -10.0)), "increasing"),
])
def test_bad_wheels_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        Wheel(**changes)
