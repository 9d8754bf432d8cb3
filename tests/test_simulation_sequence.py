"""Simulated sequences in GDXray's layout, and flaws superimposed on real C0001 frames."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import load_gdxray
from epiray.inspection.radiometry import CameraResponse
from epiray.inspection.series import camera_response
from epiray.io.flaws import read_flaws
from epiray.simulation import (
    AnnulusRegion,
    Flaw,
    Void,
    Wheel,
    simulate_wheel_sequence,
    superimpose_flaws,
    wheel_flaws,
)
from epiray.simulation.superimpose import void_length_patch


@pytest.fixture(scope="module")
def wheel_series(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "wheel"
    sim = simulate_wheel_sequence(out, n_frames=4, step_deg=7.0, n_flaws=5, seed=11,
                                  size_mm=(2.0, 8.0), shrinkage_fraction=0.4)
    return sim, load_gdxray(out)


def test_series_reads_back(wheel_series):
    sim, series = wheel_series
    assert series.frames == [1, 2, 3, 4]
    assert series.image_size == (768, 572)
    assert np.allclose(series.model.parameters, sim.flaws and series.model.parameters)
    for frame in series.frames:
        assert np.allclose(series.pose(frame).as_matrix(), sim.poses[frame].as_matrix(),
                           atol=1e-6)
    records = read_flaws(series.path / "flaws.json")
    assert [r["id"] for r in records] == [f.flaw_id for f in sim.flaws]
    assert {r["kind"] for r in records} <= {"pore", "shrinkage"}
    # one box per visible flaw per frame
    for frame in series.frames:
        visible = [r for r in records if frame in r["frames"]]
        assert len(series.ground_truth(frame)) == len(visible)
    assert sum(len(r["frames"]) for r in records) >= 5 * 3
    # the detector's grey scale and glare, which the inspection places flaws with
    assert camera_response(series) == CameraResponse(12.0, 0.5, 0.04, 60.0)


def test_flaws_json_records_each_flaws_volume_and_its_box_in_each_frame(wheel_series):
    """The equivalent diameter is that of the sphere of the flaw's volume (so its cube is the
    product of the pore's diameters), and each frame's box is one of that frame's
    ground-truth boxes, every one of which belongs to a flaw."""
    sim, series = wheel_series
    records = read_flaws(series.path / "flaws.json")
    for record, flaw in zip(records, sim.flaws, strict=True):
        cube = sum(float(np.prod(v.size_mm)) for v in flaw.voids)
        assert record["equivalent_diameter_mm"] == pytest.approx(np.cbrt(cube), rel=1e-12)
        assert len(record["boxes"]) == len(record["frames"])
    for frame in series.frames:
        truth = series.ground_truth(frame)
        own = [b for r in records for f, b in zip(r["frames"], r["boxes"], strict=True)
               if f == frame]
        assert sorted(map(tuple, own)) == sorted(map(tuple, truth.tolist()))


def test_volume_and_equivalent_diameter_of_voids_and_flaws():
    sphere = Void([0.0, 0.0, -20.0], [4.0, 4.0, 4.0])
    assert sphere.volume_mm3 == pytest.approx(4 / 3 * np.pi * 2.0 ** 3)
    assert Flaw(1, (sphere,)).equivalent_diameter_mm == pytest.approx(4.0)
    ellipsoid = Void([0.0, 0.0, -20.0], [2.0, 3.0, 4.5])
    assert Flaw(1, (ellipsoid,)).equivalent_diameter_mm == pytest.approx(3.0)
    far = Void([10.0, 0.0, -20.0], [3.0, 3.0, 3.0])
    pair = Flaw(1, (sphere, far), kind="shrinkage")
    assert pair.equivalent_diameter_mm == pytest.approx(np.cbrt(4.0 ** 3 + 3.0 ** 3))
    assert pair.equivalent_diameter_mm < pair.size_mm.max()  # 4.5 mm, not the 15 mm extent


def test_wheel_flaws_recreates_a_sequences_flaws_without_rendering(wheel_series):
    """The same arguments give the same flaws, voids included (flaws.json holds only their
    centres and sizes); another seed gives others."""
    sim, _ = wheel_series
    poses = [sim.poses[f] for f in sorted(sim.poses)]
    again = wheel_flaws(Wheel(), poses, n_flaws=5, seed=11, size_mm=(2.0, 8.0),
                        shrinkage_fraction=0.4)
    assert [f.kind for f in again] == [f.kind for f in sim.flaws]
    for mine, theirs in zip(again, sim.flaws, strict=True):
        assert len(mine.voids) == len(theirs.voids)
        for a, b in zip(mine.voids, theirs.voids, strict=True):
            np.testing.assert_allclose(a.centre, b.centre)
            np.testing.assert_allclose(a.size_mm, b.size_mm)
            np.testing.assert_allclose(a.rotation, b.rotation)
    other = wheel_flaws(Wheel(), poses, n_flaws=5, seed=12, size_mm=(2.0, 8.0))
    assert not np.allclose([f.position_mm for f in other], [f.position_mm for f in sim.flaws])


def test_flaw_centres_project_into_their_boxes(wheel_series):
    sim, series = wheel_series
    records = read_flaws(series.path / "flaws.json")
    for frame in series.frames:
        boxes = series.ground_truth(frame)
        visible = [r for r in records if frame in r["frames"]]
        for record, box in zip(visible, boxes, strict=True):
            x, y = series.model.project(record["position_mm"], series.pose(frame))[0]
            assert box[0] <= x <= box[2] and box[1] <= y <= box[3]


def test_boxes_bound_the_flaw_images(wheel_series):
    """Every pixel whose beam cuts a flaw lies inside that flaw's ground-truth box."""
    sim, series = wheel_series
    for frame in series.frames:
        boxes = series.ground_truth(frame)
        visible = [f for f in sim.flaws if frame in sim.boxes and any(
            np.allclose(b, f.box(series.model, series.pose(frame), (768, 572))) for b in boxes)]
        assert len(visible) == len(boxes)
        for flaw, box in zip(visible, boxes, strict=True):
            wide = box + [-6, -6, 6, 6]
            rows, cols, length = void_length_patch(flaw, series.model, series.pose(frame),
                                                   wide, (768, 572))
            ys, xs = np.nonzero(length > 0)
            assert len(xs) > 0
            xs, ys = xs + cols.start, ys + rows.start
            assert xs.min() >= box[0] and xs.max() <= box[2]
            assert ys.min() >= box[1] and ys.max() <= box[3]
            # tight: the box is at most a pixel larger than the flaw's pixels on each side
            assert xs.min() - box[0] <= 1.5 and box[2] - xs.max() <= 1.5


def test_flaws_are_brighter_in_the_image(wheel_series):
    sim, series = wheel_series
    frame = series.frames[0]
    image = series.image(frame).astype(float)
    for flaw, box in zip([f for f in sim.flaws if frame in _frames(series, f)],
                         series.ground_truth(frame), strict=True):
        if flaw.kind != "pore" or flaw.size_mm.min() < 3:
            continue
        x, y = np.rint(series.model.project(flaw.position_mm, series.pose(frame))[0]).astype(int)
        ring = image[int(box[1]) - 4:int(box[3]) + 5, int(box[0]) - 4:int(box[2]) + 5]
        border = np.concatenate([ring[0], ring[-1], ring[:, 0], ring[:, -1]])
        assert image[y, x] > np.median(border)


def _frames(series, flaw):
    return next(r["frames"] for r in read_flaws(series.path / "flaws.json")
                if r["id"] == flaw.flaw_id)


def test_existing_output_is_not_overwritten(wheel_series, tmp_path):
    sim, series = wheel_series
    with pytest.raises(OSError, match="not empty"):
        simulate_wheel_sequence(series.path, n_frames=1, n_flaws=0)
    (tmp_path / "x.txt").write_text("keep")
    with pytest.raises(OSError, match="not a series folder"):
        simulate_wheel_sequence(tmp_path, n_frames=1, n_flaws=0, overwrite=True)
    assert (tmp_path / "x.txt").read_text() == "keep"


def test_bad_sequence_parameters(tmp_path):
    with pytest.raises(ValueError, match="n_frames"):
        simulate_wheel_sequence(tmp_path / "a", n_frames=0)
    with pytest.raises(ValueError, match="flaw sizes"):
        simulate_wheel_sequence(tmp_path / "b", n_frames=1, size_mm=(-1.0, 2.0))
    from epiray.simulation import rotation_poses

    behind = rotation_poses(1, translation=(0.0, 0.0, -100.0))
    with pytest.raises(ValueError, match="behind the source"):
        simulate_wheel_sequence(tmp_path / "c", poses=behind, n_flaws=0)
    assert not (tmp_path / "c").exists()


def test_superimpose_on_c0001(c0001, tmp_path):
    out = tmp_path / "c0001_flaws"
    sim = superimpose_flaws(c0001, out, n_flaws=3, seed=4, size_mm=(3.0, 5.0),
                            shrinkage_fraction=0.0)
    series = load_gdxray(out)
    assert series.frames == c0001.frames
    assert camera_response(series) is None  # a real series' camera is not known
    records = read_flaws(out / "flaws.json")
    assert len(records) == 3
    for frame in (1, 10, 20, 30):
        added = [r for r in records if frame in r["frames"]]
        truth = series.ground_truth(frame)
        original = c0001.ground_truth(frame)
        assert len(truth) == len(original) + len(added)
        assert np.allclose(truth[:len(original)], original)
        before = c0001.image(frame).astype(float)
        after = series.image(frame).astype(float)
        changed = np.argwhere(after != before)
        boxes = truth[len(original):]
        for row, col in changed:  # only pixels inside the new boxes change, and brighten
            assert any(b[0] <= col <= b[2] and b[1] <= row <= b[3] for b in boxes)
            assert after[row, col] > before[row, col]
        for flaw in sim.flaws:
            if frame not in next(r["frames"] for r in records if r["id"] == flaw.flaw_id):
                continue
            # the correction at the flaw's centre: g' - dark = (g - dark) exp(gamma mu l)
            x, y = np.rint(series.model.project(flaw.position_mm, series.pose(frame))[0])
            box = np.array([x, y, x, y])
            rows, cols, length = void_length_patch(flaw, series.model, series.pose(frame),
                                                   box, series.image_size, pad=0)
            dark = float(np.percentile(c0001.image(1), 0.5))
            from epiray.simulation import ALUMINIUM, default_spectrum

            mu = default_spectrum().effective_mu(ALUMINIUM, 20.0)
            g = before[int(y), int(x)]
            expected = dark + (g - dark) * np.exp(0.5 * mu * length[0, 0])
            assert after[int(y), int(x)] == pytest.approx(min(expected, 255), abs=0.51)


def test_superimposed_flaw_must_fall_on_metal(c0001, tmp_path):
    # a point whose image in frame 1 is in the open window between two spokes
    origin, d = c0001.model.backproject([[420.0, 350.0]], c0001.pose(1))
    window = origin + d[0] * (-20.0 - origin[2]) / d[0, 2]
    open_window = Flaw(1, (Void(window, [3.0, 3.0, 3.0]),))
    with pytest.raises(ValueError, match="does not fall on metal in frame 1"):
        superimpose_flaws(c0001, tmp_path / "x", flaws=[open_window])
    far = Flaw(2, (Void([0.0, -100.0, 900.0], [3.0, 3.0, 3.0]),))
    with pytest.raises(ValueError, match="outside the part's region"):
        superimpose_flaws(c0001, tmp_path / "x", flaws=[far])
    assert not (tmp_path / "x").exists()
    assert AnnulusRegion().contains([[50.0, 0.0, -20.0]]).all()
