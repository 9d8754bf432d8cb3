"""The inspection on simulated wheel sequences and on C0001 with superimposed synthetic flaws.

Each sequence is rendered (or superimposed) once per module. The figures asserted are the
measured ones (see the report of issue 5), with a small margin.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from epiray import load_gdxray
from epiray.geometry import HyperbolicModel
from epiray.inspection import evaluate_boxes, inspect_series
from epiray.inspection.evaluation import box_matches, evaluate_flaws
from epiray.inspection.ground_truth import link_ground_truth
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.potential import casting_mask
from epiray.inspection.radiometry import CameraResponse
from epiray.inspection.series import VOLUME_FILE, part_symmetry, series_volume
from epiray.inspection.views import ViewSet
from epiray.io.flaws import read_flaws
from epiray.simulation import (
    Detector,
    Wheel,
    default_spectrum,
    render,
    rotation_poses,
    shrinkage_cluster,
    simulate_wheel_sequence,
    superimpose_flaws,
)
from epiray.simulation.flaws import FlawedPhantom
from epiray.simulation.placement import Flaw, flaw_contrast, random_flaws
from epiray.simulation.sequence import wheel_volume_json
from epiray.simulation.superimpose import AnnulusRegion, void_length_patch

# -- ground truth of simulated flaws ----------------------------------------------------------

def test_cluster_position_is_where_its_image_centroid_projects_from():
    # The chord-length image of a shrinkage cluster (what the images show) has its centroid
    # at the projection of the volume-weighted centre, not at the first void's centre.
    rng = np.random.default_rng(3)
    model = HyperbolicModel.c0001()
    pose = rotation_poses(1)[0]
    flaw = Flaw(1, tuple(shrinkage_cluster([-60.0, -40.0, -20.0], 5.0, rng, 1)), "shrinkage")
    box = flaw.box(model, pose, (768, 572))
    rows, cols, length = void_length_patch(flaw, model, pose, box, (768, 572), pad=3)
    yy, xx = np.mgrid[rows, cols]
    centroid = np.array([(xx * length).sum(), (yy * length).sum()]) / length.sum()
    at_centre = model.project(flaw.position_mm[None], pose)[0]
    at_first = model.project(flaw.voids[0].centre[None], pose)[0]
    assert np.linalg.norm(at_centre - centroid) < 0.3  # px (perspective: not exactly 0)
    assert np.linalg.norm(at_first - centroid) > 1.0


def test_shrinkage_clusters_are_at_least_the_smallest_size_asked_for():
    rng = np.random.default_rng(0)
    flaws = random_flaws(AnnulusRegion(), 12, rng, size_mm=(2.0, 3.0), shrinkage_fraction=1.0)
    assert all(f.size_mm.max() >= 2.0 for f in flaws)


def test_flaw_contrast_matches_the_rendered_difference():
    # Predicted grey-level contrast at a flaw's centre vs. the noise-free renders of the
    # wheel with and without it (blur spreads a small flaw: the render shows a bit less).
    wheel, model, detector = Wheel(), HyperbolicModel.c0001(), Detector()
    pose = rotation_poses(1)[0]
    flaw = Flaw(1, tuple(random_flaws(wheel, 1, np.random.default_rng(5), model=model,
                                      poses=[pose], detector=detector, size_mm=(5.0, 6.0),
                                      shrinkage_fraction=0.0)[0].voids))
    contrast, noise = flaw_contrast(flaw, wheel, model, [pose], detector, default_spectrum())
    plain = render(model, wheel, pose, detector=detector, noise=False).astype(float)
    flawed = render(model, FlawedPhantom(wheel, flaw.voids), pose, detector=detector,
                    noise=False).astype(float)
    x, y = np.rint(model.project(flaw.position_mm[None], pose)[0]).astype(int)
    seen = (flawed - plain)[y - 1:y + 2, x - 1:x + 2].max()
    assert contrast[0] > 0 and noise[0] > 0
    assert 0.6 * contrast[0] - 1.0 <= seen <= 1.1 * contrast[0] + 1.0


# -- a simulated wheel sequence ---------------------------------------------------------------

def _inspected_wheel(tmp_path_factory, n_frames: int, step_deg: float):
    """A simulated wheel sequence (six 2-8 mm flaws, seed 0), loaded and inspected."""
    out = tmp_path_factory.mktemp(f"sim{n_frames}") / "S0001"
    sim = simulate_wheel_sequence(out, n_frames=n_frames, step_deg=step_deg, n_flaws=6,
                                  seed=0, size_mm=(2.0, 8.0))
    series = load_gdxray(out)
    result, _, source = inspect_series(series)
    return sim, series, result, source


@pytest.fixture(scope="module")
def wheel_series(tmp_path_factory):
    return _inspected_wheel(tmp_path_factory, 18, 10.0)


def test_simulated_series_carries_its_casting_volume_and_symmetry(wheel_series):
    sim, series, result, source = wheel_series
    data = json.loads((sim.path / VOLUME_FILE).read_text())
    assert data == json.loads(wheel_volume_json(Wheel()))
    assert source.endswith(VOLUME_FILE) and part_symmetry(series) == 5
    volume, _ = series_volume(series)
    assert volume.radius == Wheel().flange_radius
    assert result.volume == volume  # what the tracks were checked against, for the report
    assert result.parameters.symmetry_order == 5
    # and its camera's response, which places the flaws on their missing metal
    assert result.camera_response == CameraResponse.from_dict(Detector().camera_response())


def test_simulated_flaws_are_visible_where_they_are_placed(wheel_series):
    sim, series, _, _ = wheel_series
    records = read_flaws(sim.path / "flaws.json")
    assert len(records) == 6
    assert all(len(r["frames"]) >= 5 and max(r["size_mm"]) >= 2.0 for r in records)


def test_simulated_sequence_reports_no_structure_as_a_flaw(wheel_series):
    # The spoke pockets' corners track as well as flaws; the part's symmetry rejects them.
    sim, series, result, _ = wheel_series
    truth = np.array([r["position_mm"] for r in read_flaws(sim.path / "flaws.json")])
    found = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    scores = evaluate_flaws(found, truth)
    # Measured (10-degree steps: copies 2 deg off the 72-degree step): 4 of 6 flaws found,
    # 0.02-0.33 mm off, nothing else reported (2 of 6 under the whole pixel of dilation,
    # background_tolerance_factor 0).
    assert scores.found >= 3 and scores.flaws == scores.correct
    assert all(e < 1.5 for e in scores.errors_mm)
    # Without the part's symmetry the pockets' corners are reported (10 of them).
    plain, _, _ = inspect_series(series, InspectionParameters(symmetry_order=1))
    wrong = evaluate_flaws(np.array([f.position_mm for f in plain.flaws]), truth)
    assert wrong.flaws - wrong.correct >= 5


@pytest.fixture(scope="module")
def wheel_36(tmp_path_factory):
    """The benchmark's sequence: 36 frames in 5-degree steps."""
    return _inspected_wheel(tmp_path_factory, 36, 5.0)[:3]


def test_every_view_of_a_half_turn_is_judged_against_its_symmetric_copies(wheel_36):
    _, series, result = wheel_36
    assert "references" in result.timings
    # Every view of 175 degrees in 5-degree steps has a copy within 2.5 deg of a 72 or
    # 144 degree step, which covers almost all of the view's casting.
    coverage = [result.evidence[f].mask.sum() / casting_mask(series.image(f)).sum()
                for f in result.frames]
    assert len(coverage) == 36 and min(coverage) > 0.85


def test_simulated_half_turn_meets_the_targets(wheel_36):
    sim, series, result = wheel_36
    truth = np.array([r["position_mm"] for r in read_flaws(sim.path / "flaws.json")])
    found = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    scores = evaluate_flaws(found, truth)
    boxes = evaluate_boxes(result.detections, {f: series.ground_truth(f) for f in series.frames})
    # Measured (seed 0): 6 of 6 flaws, none false; boxes R 0.975, P 0.987; 3-D error mean
    # 0.47 mm, 5 of 6 within 1 mm, max 1.12 mm. With the centres of the difference images
    # alone (reference_centres off) the mean was 1.0 mm and the max 2.7 mm: a flaw over a
    # seam along an edge lost its part there. The max is the 7.9 mm pore on the rim, seen
    # over 65 degrees: triangulated per-view centres put it 1.03 mm off, the joint point (a
    # Gaussian of 6 px on its peaked profile) 1.61 mm, its appearance (the last step) 2.36
    # mm with a template of the 10 px its boxes give, 1.20 mm with one of the 16 px its
    # image reaches, 1.12 mm (mostly along X) with the grid projected through the full model
    # (docs/inspection.md, sections 3 and 10). The appearance also brings a pore from 0.32
    # to 0.12 mm and takes the shrinkage cluster from 0.38 to 0.67 mm.
    assert scores.found == 6 and scores.flaws == scores.correct
    assert boxes.recall >= 0.95 and boxes.precision >= 0.95
    assert sum(e <= 1.0 for e in scores.errors_mm) >= 5 and max(scores.errors_mm) < 1.5
    # Each flaw reports its uncertainty: depth (Z) is the weak direction, by a few tenths of
    # a millimetre to a millimetre, and it describes the depth error except for a bias.
    # Measured (seed 0): sigma_z 0.15-1.11 mm, every |error_z| under 1.2 sigma_z (the rim
    # pore's 1.7 sigma_z with the grid through the Jacobian, 4.3 with the smaller template:
    # its registered centres agree with each other, and a bias they share is what the
    # residuals cannot show).
    sigma_z = np.array([f.position_sigma_mm[2] for f in result.flaws])
    assert np.all(sigma_z > 0) and np.all(sigma_z < 3.0)
    nearest = np.linalg.norm(found[:, None] - truth[None], axis=2).argmin(axis=0)
    error_z = np.abs(found[nearest, 2] - truth[:, 2])
    assert np.sum(error_z <= 2.0 * sigma_z[nearest]) >= 5


def test_simulated_half_turn_measures_the_pores_sizes(wheel_36):
    # Each flaw's equivalent diameter (epiray.inspection.sizing) against the mean of its
    # true extents. Measured (seed 0): the five pores +9.5, +2.2, -12.9 (the 7.4 mm one),
    # +5.8 and -0.5 %; the shrinkage cluster 2.0 mm for a 3.4 x 2.7 x 4.9 mm extent (one
    # blob follows its brightest voids). On 52 such series: 269 of 270 found pores
    # measured, median error -1.0 %, 90 % within 9.6 %.
    sim, _, result = wheel_36
    records = read_flaws(sim.path / "flaws.json")
    found = np.array([f.position_mm for f in result.flaws])
    for record in records:
        flaw = result.flaws[int(np.linalg.norm(found - record["position_mm"], axis=1).argmin())]
        extent = float(np.mean(record["size_mm"]))
        if record["kind"] == "pore":
            assert flaw.size_mm == pytest.approx(extent, rel=0.15)
            assert flaw.size_spread_mm < 0.1 * flaw.size_mm
        else:
            assert flaw.size_mm < 0.7 * extent


# -- C0001 with superimposed flaws ------------------------------------------------------------

@pytest.fixture(scope="module")
def superimposed(c0001, tmp_path_factory):
    out = tmp_path_factory.mktemp("sup") / "C0001"
    # Blurred by the simulated system's unsharpness, as real flaws are (and the benchmark's).
    sim = superimpose_flaws(c0001, out, n_flaws=6, seed=0, size_mm=(2.0, 6.0), blur_px=1.5)
    series = load_gdxray(out)
    result, _, _ = inspect_series(series)
    return sim, series, result


def test_superimposed_flaws_blurred_like_the_real_ones(c0001, tmp_path):
    # With blur_px the flaw's gain is blurred before it is applied: its image spreads and
    # its peak falls, while the grey value it adds over its neighbourhood stays (the blur
    # keeps the integral). Sharp flaws stand out more than real ones of their size.
    frames = {}
    for blur in (0.0, 1.5):
        out = tmp_path / f"blur{blur}" / "C0001"
        sim = superimpose_flaws(c0001, out, n_flaws=1, seed=4, blur_px=blur)
        record = read_flaws(out / "flaws.json")[0]
        frame = record["frames"][len(record["frames"]) // 2]
        box = sim.flaws[0].box(c0001.model, c0001.pose(frame), c0001.image_size).astype(int)
        rows, cols = slice(box[1] - 8, box[3] + 9), slice(box[0] - 8, box[2] + 9)
        added = (load_gdxray(out).image(frame).astype(float)
                 - c0001.image(frame).astype(float))[rows, cols]
        frames[blur] = added
    sharp, blurred = frames[0.0], frames[1.5]
    # Measured (seed 4, a 2 mm pore): peak 6 -> 4 grey levels, sum 179 -> 169 (each of
    # these 676 pixels rounded to a grey level: about +-7).
    assert blurred.max() < 0.9 * sharp.max()
    assert blurred.sum() == pytest.approx(sharp.sum(), rel=0.1)


def test_superimposed_flaws_are_placed_visibly(superimposed):
    sim, _, _ = superimposed
    assert len(sim.flaws) == 6
    records = read_flaws(sim.path / "flaws.json")
    assert all(len(r["frames"]) >= 5 for r in records)


def test_superimposed_c0001_box_level(superimposed):
    _, series, result = superimposed
    truth = {f: series.ground_truth(f) for f in series.frames}
    s = evaluate_boxes(result.detections, truth)
    # Measured (seed 0): recall 0.819, precision 0.980 (sharp flaws: 0.898, 0.981).
    assert s.recall >= 0.79 and s.precision >= 0.97


def test_superimposed_c0001_flaws_and_3d_error(c0001, superimposed):
    sim, series, result = superimposed
    truth = np.array([f.position_mm for f in sim.flaws])
    found = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    scores = evaluate_flaws(found, truth)
    # Measured (seed 0): 2 of 6 synthetic flaws, 3-D error mean 0.48, max 0.57 mm (sharp
    # flaws: 3 of 6, 0.52 and 0.88 mm); without the symmetry the faint ones escape.
    assert scores.found >= 2
    assert np.mean(scores.errors_mm) < 0.8 and max(scores.errors_mm) < 1.2
    # The six real flaws of C0001 are still found, and every reported flaw follows
    # ground-truth boxes (real or synthetic) in most of its views.
    views = ViewSet(series.model, [series.pose(f) for f in result.frames])
    for flaw in link_ground_truth(c0001):
        ks = [result.frames.index(f) for f in flaw.frames]
        gaps = [np.nanmedian(np.linalg.norm(views.project(p[None], ks)[:, 0] - flaw.centres,
                                            axis=1)) for p in found]
        assert min(gaps) < 8.0
    for flaw in result.flaws:
        hits = [box_matches(b[None], series.ground_truth(f)).any()
                for f, b in zip(flaw.frames, flaw.boxes, strict=True)]
        assert np.mean(hits) >= 0.5


def test_superimposed_c0001_with_the_wheel_symmetry_declared(c0001, superimposed):
    # The same series judged against its symmetric copies (--symmetry 5): more synthetic
    # flaws found and placed better. (With the plain local mean as the normaliser,
    # background_local_clip 0, a faint non-repeating blob of C0001 beside an opening, which
    # the ground truth does not list, is reported too on most seeds: here P 0.972.)
    sim, series, _ = superimposed
    result, _, _ = inspect_series(series, InspectionParameters(symmetry_order=5))
    truth = np.array([f.position_mm for f in sim.flaws])
    found = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    scores = evaluate_flaws(found, truth)
    boxes = evaluate_boxes(result.detections, {f: series.ground_truth(f) for f in series.frames})
    # Measured (seed 0): 6 of 6, 3-D error mean 0.49, max 0.78 mm; boxes R 0.977, P 0.989.
    assert scores.found >= 5 and sum(e <= 1.0 for e in scores.errors_mm) >= 5
    assert boxes.recall >= 0.95 and boxes.precision >= 0.98



def test_a_pore_under_the_ghost_of_a_c0001_flaw_is_found_against_references_without_it(
        c0001, tmp_path):
    # A 3 mm pore at the symmetric place of C0001's largest flaw (6.2 mm; its point with
    # the symmetry declared), two steps on and 10 mm shallower: the copy views that show
    # that flaw put it, bright, into the references of the views that show the pore, over
    # it. Found once the flaws found are taken out of the copies and the frames analysed
    # again; missed without.
    from epiray.inspection.structures import symmetric_copies
    from epiray.simulation.flaws import Void

    largest = np.array([-41.07, 48.21, -27.56])
    pore = symmetric_copies(largest, 5, steps=[2])[0] + [0.0, 0.0, 10.0]
    sim = superimpose_flaws(c0001, tmp_path / "hidden",
                            flaws=[Flaw(1, (Void(pore, [3.0] * 3),))], blur_px=1.5)
    series = load_gdxray(sim.path)
    results = {clean: inspect_series(series, InspectionParameters(
        symmetry_order=5, clean_references=clean))[0] for clean in (False, True)}
    nearest = {clean: min(np.linalg.norm(f.position_mm - pore) for f in r.flaws)
               for clean, r in results.items()}
    # Measured: 6 flaws, the nearest 82 mm away, without; 7 with, the pore 0.09 mm off in
    # 13 views, C0001's six where they were.
    assert nearest[False] > 10.0 and len(results[False].flaws) == 6
    assert nearest[True] < 0.5 and len(results[True].flaws) == 7
    assert "without_flaws" in results[True].timings
    for flaw in results[False].flaws:
        assert min(np.linalg.norm(f.position_mm - flaw.position_mm)
                   for f in results[True].flaws) < 0.1
