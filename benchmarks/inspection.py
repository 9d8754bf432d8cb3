"""Speed of the multiple-view inspection: frames per second, and the ratio to only reading
and decoding the frames.

Runs on the real C0001 frames when $EPIRAY_GDXRAY points at them (36 frames, 768 x 572),
otherwise on a synthetic 36-frame sequence of the same size written to a temporary folder.
Prints the best of a few repetitions (the machine is shared).

    EPIRAY_GDXRAY=/path/to/gdxray .venv/bin/python benchmarks/inspection.py
    EPIRAY_GDXRAY=/path/to/gdxray .venv/bin/python benchmarks/inspection.py --accuracy

``--accuracy`` prints the figures of issue 5 instead: C0001 subsets (all, odd, even, 1-18,
19-36; and all, odd, even with the wheel's five-fold symmetry declared), C0001 with
superimposed flaws (six 2-6 mm flaws each, blurred by the system's unsharpness as real flaws
are; without and with the symmetry) and simulated wheel sequences (36 frames, six 2-8 mm
flaws; they declare their symmetry): box and flaw level recall and precision, and the 3-D
error of the found flaws (a true flaw is found within 3 mm), per series and summed over the
seeds (also by kind of flaw, pores and shrinkage clusters, and by kind and largest extent:
recall against size, the probability of detection of NDT, with the hit/miss POD curve's a90
and a90/95; by kind and equivalent diameter, the sphere of the metal a flaw lacks; and box
and flaw level over the flaws of 2 mm and more by that measure alone, as ``epiray evaluate
--min-size 2`` counts them), with the missed flaws counted by what came closest to them
(``epiray evaluate``'s lines: nothing tracked, an accepted flaw beyond 3 mm, or a refused
track by its reason), and how well the 3-D uncertainty each flaw reports
(``position_sigma_mm``) describes its error. The true flaws are also counted by how
detectable they are: the SNR a matched filter knowing each flaw's exact image would reach
against the clutter the detector faces there (the frame's difference to its flaw-free
reference from the symmetric copies, without the flaw), over all the frames the flaw is in.
A superimposed flaw's image is the superimposed frame minus the original, a simulated one's
a noise-free render with the flaws minus one without (about 30 s a series). And by the
inspection's own evidence: each true flaw's combined evidence (Fisher's method over the
views its point projects into the casting in), found and missed, against the same measure at
the tracks the inspection refused more than 10 mm from every flaw, the clutter a flaw has to
stand out of.

    ... --accuracy [--sup-seeds 0-3] [--sim-seeds 0-2] [--sup-blur PX] [--series-dir DIR]
        [--pod-figure PNG] [--flaws-out FILE.jsonl]

``--flaws-out`` writes a record per true flaw and per false flaw of every synthetic series;
``benchmarks/compare_flaws.py`` then lists, flaw by flaw, what changed between two runs on
the same kept series (a version of the code before a change and after it).

``docs/inspection.md`` gives the figures of every seed group, the first of them
``--sup-seeds 0-13,20-23,30-33 --sim-seeds 0-13,20-23,30-33`` (about 40 minutes, most of it
generating the series; ``--series-dir`` keeps them for the next run; a series kept from
before flaws.json recorded equivalent diameters and boxes gives no figures by them, so
delete it to have it written again).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from epiray.inspection import evaluate_boxes, inspect_series
from epiray.inspection.concurrency import available_cores, thread_map
from epiray.inspection.evaluation import FLAW_DISTANCE_MM, evaluate_series, size_errors
from epiray.inspection.parameters import InspectionParameters
from epiray.io import load_gdxray
from epiray.io.atomic import write_text_atomic
from epiray.io.flaws import KIND_PLURALS
from epiray.io.results import results_to_dict
from epiray.simulation.detector import Detector
from timing import best_time, run_timed

REPEATS = 5
FEW_VIEWS = 10  # a flaw in fewer frames entered or left the field at an end of the sequence
SNR_BANDS = (50.0, 100.0)  # the true flaws' recall is also counted in these SNR bands
SIZE_BANDS_MM = (3.0, 4.0, 5.0)  # ... and in these bands of their largest extent
EQUIVALENT_BANDS_MM = (1.5, 2.0, 3.0, 4.0)  # ... and of their equivalent diameter
# "Flaws of 2 mm and more" counted also by the metal a flaw lacks, the diameter of the sphere
# of its volume (a shrinkage cluster's voids are far smaller than its extent); the smaller
# flaws are then left out, as don't-care.
MIN_SIZE_MM = 2.0
# the found flaws' 3-D errors are counted by the depth sigma the inspection reports, mm
SIGMA_Z_BANDS_MM = ((0.0, 0.5), (0.5, 1.0), (1.0, np.inf))
CLUTTER_MM = 10.0  # a refused track this far from every true flaw is the part's clutter
PX_PER_MM = 4.2  # median magnification of C0001's flaws (and the simulated wheels'), px/mm
SYMMETRIC = InspectionParameters(symmetry_order=5)
FLAWS_PER_SERIES = 6
SUPERIMPOSED_SIZE_MM = (2.0, 6.0)
# Superimposed flaws are blurred by the simulator's intensifier unsharpness, as the real
# flaws of C0001 are (and as the simulated wheels' flaws are rendered): sharp ones stand
# out more than any real flaw of their size (--sup-blur 0 gives them, as earlier stops did).
SUPERIMPOSED_BLUR_PX = Detector().intensifier_sigma_px
SIMULATED_SIZE_MM = (2.0, 8.0)


def _synthetic_series(folder: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from epiray.io.gdxray import write_hyperbolic_model, write_manipulator_positions
    from epiray.io.images import write_image
    from inspection_synth import synthetic_sequence

    images, poses, model, _ = synthetic_sequence(n_frames=36)
    folder.mkdir(parents=True)
    for frame, image in images.items():
        write_image(folder / f"S0001_{frame:04d}.png", image)
    write_hyperbolic_model(folder / "HyperbolicModel.txt", model)
    write_manipulator_positions(folder / "ManipulatorPosition.txt",
                                [poses[f] for f in sorted(poses)])
    return folder


def _flaw_figures(series, result, truth_positions):
    """Flaw-level scores, whether each accepted flaw is correct (bool (N,)), whether each
    true flaw is found (bool (F,)) and the accepted flaws' distances to the true ones (mm,
    (N, F))."""
    from epiray.inspection.evaluation import box_matches, evaluate_flaws

    positions = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    truth = np.asarray(truth_positions, dtype=np.float64).reshape(-1, 3)
    scores = evaluate_flaws(positions, truth)
    distance = np.linalg.norm(positions[:, None] - truth[None], axis=2)  # (flaws, truth)
    near = distance <= FLAW_DISTANCE_MM  # as evaluate_flaws
    # Correct: near a true flaw, or following ground-truth boxes (real flaws of C0001).
    correct = np.zeros(len(result.flaws), bool)
    for i, (flaw, close) in enumerate(zip(result.flaws, near, strict=True)):
        hits = [box_matches(b[None], series.ground_truth(f)).any()
                for f, b in zip(flaw.frames, flaw.boxes, strict=True)]
        correct[i] = bool(close.any() or np.mean(hits) >= 0.5)
    return scores, correct, near.any(axis=0), distance


def _row(name, series, result, truth_positions=None, frames=None, total=None,
         truth_views=None, truth_snr=None, kinds=None, sizes=None, true_extents=None,
         diameters=None):
    """Print one series' figures; add them to ``total`` (a dict of lists) when given.

    ``truth_views``: for each true flaw, the number of frames its ground truth lists; the
    totals then count flaws seen in fewer than ``FEW_VIEWS`` frames apart. ``truth_snr``:
    for each true flaw its matched-filter SNR (:func:`_detectability`); the totals then
    count flaws by SNR band. ``kinds``: each true flaw's kind ("pore", "shrinkage"), for
    the calibration of the reported uncertainty (:func:`_uncertainty`); with ``sizes`` (each
    true flaw's largest extent, mm) the totals count them by kind and size band; with
    ``true_extents`` (each true flaw's extents, (F, 3) mm) they collect the errors of the
    found flaws' measured sizes. ``diameters``: each true flaw's equivalent diameter (mm,
    NaN where flaws.json has none); the totals then count the flaws of ``MIN_SIZE_MM`` and
    more apart (``epiray evaluate --min-size``), and by bands of it.
    """
    frames = result.frames if frames is None else frames
    truth = {f: series.ground_truth(f) for f in frames}
    b = evaluate_boxes(result.detections, truth, frames)
    text = f"{name:22s} boxes R {b.recall:.3f} P {b.precision:.3f}"
    if truth_positions is not None:
        s, is_correct, found, distance = _flaw_figures(series, result, truth_positions)
        correct = int(is_correct.sum())
        e = np.array(s.errors_mm)
        text += (f" | flaws found {s.found}/{s.truth}, correct {correct}/{len(result.flaws)}"
                 f" | 3-D error mean {e.mean() if e.size else np.nan:.2f} max "
                 f"{e.max() if e.size else np.nan:.2f} mm, <= 1 mm: {(e <= 1).sum()}/{e.size}")
        if total is not None:
            document = results_to_dict(result)  # as results.json, for evaluate_series
            for key, value in (("recall", b.recall), ("precision", b.precision),
                               ("found", s.found), ("truth", s.truth),
                               ("false", len(result.flaws) - correct),
                               ("within_1mm", int((e <= 1).sum()))):
                total.setdefault(key, []).append(value)
            if truth_views is not None and len(truth_positions):
                few = np.asarray(truth_views) < FEW_VIEWS
                for key, value in (("few_truth", few.sum()), ("few_found", found[few].sum()),
                                   ("many_truth", (~few).sum()),
                                   ("many_found", found[~few].sum())):
                    total.setdefault(key, []).append(int(value))
                if truth_snr is not None:
                    total.setdefault("snr", []).extend(zip(truth_snr, found, strict=True))
            if kinds is not None:
                nearest = (distance.min(axis=0) if len(distance)
                           else np.full(distance.shape[1], np.inf))
                extents = sizes if sizes is not None else [np.nan] * len(kinds)
                equivalent = diameters if diameters is not None else [np.nan] * len(kinds)
                total.setdefault("by_kind", []).extend(
                    zip(kinds, extents, equivalent, found, nearest, strict=True))
            if diameters is not None and np.isfinite(diameters).all():
                _count_by_size(series, document, total)
            if true_extents is not None and kinds is not None:
                measured = size_errors([f.position_mm for f in result.flaws],
                                       [f.size_mm for f in result.flaws], truth_positions,
                                       true_extents)
                total.setdefault("size", []).extend(
                    (kind, error, bool(hit)) for kind, error, hit
                    in zip(kinds, measured, found, strict=True) if hit)
            total.setdefault("missed", []).extend(_missed_kinds(series, document))
            if kinds is not None:
                truth_evidence, clutter = _combined_evidence(series, result, truth_positions)
                total.setdefault("combined", []).extend(
                    zip(kinds, found, truth_evidence, strict=True))
                total.setdefault("clutter", []).extend(clutter)
            total.setdefault("uncertainty", []).extend(
                _uncertainty(result, truth_positions, distance, kinds))
            total.setdefault("flaw_rows", []).extend(
                _flaw_rows(name, result, truth_positions, distance, is_correct, kinds, sizes,
                           diameters, truth_views))
    print(text, flush=True)


def _flaw_rows(name, result, truth_positions, distance, is_correct, kinds=None, sizes=None,
               diameters=None, truth_views=None) -> list[dict]:
    """One record per true flaw of a series (``name``), and one per accepted flaw that is
    not correct, for ``--flaws-out``: what ``benchmarks/compare_flaws.py`` compares from
    one version of the code to the next.

    A true flaw's record: ``truth`` (its index in flaws.json), ``kind``, ``largest_mm``,
    ``diameter_mm``, ``views`` (frames its truth lists), ``found`` (an accepted flaw within
    ``FLAW_DISTANCE_MM``), ``error_mm`` (the nearest accepted flaw's distance, null when
    there is none), that flaw's ``frames`` (how many; null when none is within) and its
    measured ``size_mm`` (null when none is within or it has no size). A false
    flaw's: ``false``, ``position_mm``, ``frames`` and ``score``."""
    truth = np.asarray(truth_positions, dtype=np.float64).reshape(-1, 3)
    count = len(truth)
    kinds = kinds if kinds is not None else ["flaw"] * count
    sizes = sizes if sizes is not None else [np.nan] * count
    diameters = diameters if diameters is not None else [np.nan] * count
    truth_views = truth_views if truth_views is not None else [0] * count

    def number(value):
        return None if value is None or not np.isfinite(value) else round(float(value), 4)

    rows = []
    for t in range(count):
        nearest = int(distance[:, t].argmin()) if len(distance) else None
        error = None if nearest is None else float(distance[nearest, t])
        found = error is not None and error <= FLAW_DISTANCE_MM
        rows.append({"series": name, "truth": t, "kind": kinds[t],
                     "largest_mm": number(sizes[t]), "diameter_mm": number(diameters[t]),
                     "views": int(truth_views[t]),
                     "found": found,
                     "error_mm": number(error),
                     "frames": len(result.flaws[nearest].frames) if found else None,
                     "size_mm": number(result.flaws[nearest].size_mm) if found else None})
    for flaw, correct in zip(result.flaws, is_correct, strict=True):
        if not correct:
            rows.append({"series": name, "false": True,
                         "position_mm": [round(float(v), 2) for v in flaw.position_mm],
                         "frames": len(flaw.frames), "score": round(float(flaw.score), 2)})
    return rows


def _count_by_size(series, document, total) -> None:
    """Add the figures of ``epiray evaluate --min-size MIN_SIZE_MM`` (of a results.json
    ``document``) to ``total``: tracked box recall and precision, and the flaws found,
    counted and false."""
    rows = evaluate_series(document, series, min_size_mm=MIN_SIZE_MM)
    boxes = next(r for r in rows if r["result"] == "tracked" and r["level"] == "boxes")
    flaws = next(r for r in rows if r["level"] == "flaws (3-D)")
    for key, value in (("recall", boxes["recall"]), ("precision", boxes["precision"]),
                       ("found", flaws["found"]), ("truth", flaws["truth"]),
                       ("false", flaws["output"] - flaws["correct"])):
        total.setdefault("by_size", {}).setdefault(key, []).append(value)


def _missed_kinds(series, document) -> list[str]:
    """What came closest to each missed flaw of flaws.json, as a kind without numbers:
    "nothing tracked", "an accepted flaw 3-10 mm off", or the refused track's reason."""
    kinds = []
    for row in evaluate_series(document, series):
        for miss in row.get("missed", []):
            near = miss["nearest"]
            if near is None:
                kinds.append("nothing tracked")
            elif near["what"].startswith("accepted"):
                kinds.append("an accepted flaw 3-10 mm off")
            else:  # "score 9.1 (< 14.0) and not one blob: ..." -> "score # (< #) and ..."
                kinds.append(re.sub(r"\d+(\.\d+)?%?", "#", near["reason"].split(":")[0]))
    return kinds


def _combined_evidence(series, result, truth_positions) -> tuple[np.ndarray, list[float]]:
    """The combined evidence (:func:`~epiray.inspection.evaluation.combined_evidence`) at
    each true flaw's point, (F,), and at the refused tracks that scored at least
    ``weak_score`` more than ``CLUTTER_MM`` from every true flaw and off the ground-truth
    boxes (real flaws of C0001) in most of their views: what a flaw has to stand out of."""
    from epiray.inspection.evaluation import box_matches, combined_evidence
    from epiray.inspection.views import ViewSet

    views = ViewSet(series.model, [series.pose(f) for f in result.frames])
    frames = [result.evidence[f] for f in result.frames]
    truth = np.asarray(truth_positions, dtype=np.float64).reshape(-1, 3)
    refused = []
    for track in result.tracks:
        if (track.accepted or track.score < result.parameters.weak_score
                or not np.isfinite(track.position).all()
                or (len(truth) and np.linalg.norm(truth - track.position, axis=1).min()
                    <= CLUTTER_MM)):
            continue
        # A point is a box of no size: box_matches finds it inside a ground-truth box.
        in_box = [box_matches(np.tile(x, 2)[None], series.ground_truth(result.frames[k])).any()
                  for k, x in zip(track.views, track.pixels, strict=True)]
        if not np.mean(in_box) >= 0.5:
            refused.append(track.position)
    points = np.vstack([truth, np.reshape(refused, (-1, 3))])
    evidence, _ = combined_evidence(views, frames, points)
    return evidence[:len(truth)], evidence[len(truth):].tolist()


def _evidence_text(entries, clutter) -> str:
    """Median combined evidence of the true flaws by kind, found and missed, against the
    refused tracks' distribution, and how many missed flaws stand above its 90 %."""
    clutter = np.asarray(clutter, dtype=np.float64)
    clutter = clutter[np.isfinite(clutter)]
    kinds = np.array([k for k, _, _ in entries])
    found = np.array([bool(f) for _, f, _ in entries])
    evidence = np.array([e for _, _, e in entries], dtype=np.float64)
    parts = []
    for kind in sorted(set(kinds)):
        texts = []
        for label, which in (("found", found), ("missed", ~found)):
            of = (kinds == kind) & which & np.isfinite(evidence)
            if of.any():
                texts.append(f"{label} {np.median(evidence[of]):.1f} ({of.sum()})")
        parts.append(f"{KIND_PLURALS.get(kind, kind)} " + ", ".join(texts))
    text = ("combined evidence (Fisher over the views in the casting, median): "
            + "; ".join(parts))
    if clutter.size:
        q50, q90, q99 = np.percentile(clutter, [50, 90, 99])
        missed = evidence[~found & np.isfinite(evidence)]
        text += (f"; refused tracks >= {SYMMETRIC.weak_score:g} more than {CLUTTER_MM:g} mm "
                 f"from every flaw ({clutter.size}): median {q50:.1f}, 90 % {q90:.1f}, 99 % "
                 f"{q99:.1f}; missed flaws above their 90 %: {(missed > q90).sum()} of "
                 f"{missed.size}")
    return text


def _uncertainty(result, truth_positions, dist, kinds=None) -> list[tuple]:
    """For each found true flaw: ``(error (3,), position_sigma_mm (3,), kind)``, the error
    of the nearest accepted flaw (within ``FLAW_DISTANCE_MM``) along X, Y, Z, mm, and the
    standard deviations the inspection reports for it. ``dist``: the accepted flaws'
    distances to the true ones, (flaws, truth) mm (:func:`_flaw_figures`)."""
    truth = np.asarray(truth_positions, dtype=np.float64).reshape(-1, 3)
    if not result.flaws or not len(truth):
        return []
    positions = np.array([f.position_mm for f in result.flaws])
    sigmas = np.array([f.position_sigma_mm for f in result.flaws])
    nearest = dist.argmin(axis=0)
    kinds = kinds if kinds is not None else ["flaw"] * len(truth)
    return [(positions[i] - t, sigmas[i], kind)
            for t, i, d, kind in zip(truth, nearest, dist.min(axis=0), kinds, strict=True)
            if d <= FLAW_DISTANCE_MM and np.isfinite(sigmas[i]).all()]


def _calibration(entries) -> list[str]:
    """How well the reported ``position_sigma_mm`` describes the errors of
    :func:`_uncertainty`'s entries: per kind of flaw and axis, the fraction of errors within
    one and two sigmas (a Gaussian: 0.68 and 0.95); and the flaws within 1 mm of the truth
    counted by their reported depth sigma."""
    errors = np.array([e for e, _, _ in entries])
    sigmas = np.array([s for _, s, _ in entries])
    kinds = np.array([k for _, _, k in entries])
    z = np.abs(errors) / sigmas
    lines = []
    for kind in sorted(set(kinds)):
        of = kinds == kind
        within = ", ".join(f"{axis} {(z[of, i] <= 1).mean():.2f} / {(z[of, i] <= 2).mean():.2f}"
                           for i, axis in enumerate("XYZ"))
        lines.append(f"position_sigma_mm, {kind} ({of.sum()} found): errors within 1 / 2 "
                     f"sigma {within}")
    close = np.linalg.norm(errors, axis=1) <= 1.0
    bands = []
    for low, high in SIGMA_Z_BANDS_MM:
        band = (sigmas[:, 2] >= low) & (sigmas[:, 2] < high)
        name = f">= {low:g}" if high == np.inf else f"{low:g}-{high:g}"
        bands.append(f"{name} mm {close[band].sum()}/{band.sum()}")
    lines.append("found flaws within 1 mm, by their reported depth sigma: " + ", ".join(bands))
    return lines


def _summary(name, total):
    if not total:
        return
    r, p = np.array(total["recall"]), np.array(total["precision"])
    print(f"== {name}: {len(r)} series, flaws found {sum(total['found'])}/"
          f"{sum(total['truth'])}, {sum(total['within_1mm'])} within 1 mm, "
          f"{sum(total['false'])} false; boxes R {r.min():.2f}-{r.max():.2f} (mean "
          f"{r.mean():.3f}), P {p.min():.2f}-{p.max():.2f} (mean {p.mean():.3f})", flush=True)
    if "few_truth" in total:
        print(f"   seen in {FEW_VIEWS} frames or more: {sum(total['many_found'])}/"
              f"{sum(total['many_truth'])} found; in fewer (an end of the sequence): "
              f"{sum(total['few_found'])}/{sum(total['few_truth'])}", flush=True)
    if "snr" in total:
        print(f"   by matched-filter SNR against the clutter: {_snr_bands(total['snr'])}",
              flush=True)
    if total.get("by_kind"):
        kinds, sizes, diameters, found, nearest = (np.array(v) for v in zip(
            *total["by_kind"], strict=True))
        sizes, found = sizes.astype(np.float64), found.astype(bool)
        diameters = diameters.astype(np.float64)
        close = (nearest <= 1.0) & found
        if "by_size" in total:
            counted = diameters >= MIN_SIZE_MM
            r, p = (np.array(total["by_size"][k]) for k in ("recall", "precision"))
            print(f"   flaws of {MIN_SIZE_MM:g} mm and more by equivalent diameter (the "
                  f"sphere of their volume; {(~counted).sum()} smaller left out, with their "
                  f"boxes): found {sum(total['by_size']['found'])}/"
                  f"{sum(total['by_size']['truth'])}, {close[counted].sum()} within 1 mm, "
                  f"{sum(total['by_size']['false'])} false; boxes R {r.min():.2f}-"
                  f"{r.max():.2f} (mean {r.mean():.3f}), P {p.min():.2f}-{p.max():.2f} "
                  f"(mean {p.mean():.3f})", flush=True)
        print("   by kind: " + "; ".join(
            f"{kind} {found[kinds == kind].sum()}/{(kinds == kind).sum()} found "
            f"({found[kinds == kind].mean():.3f}), {close[kinds == kind].sum()} within 1 mm"
            for kind in sorted(set(kinds))), flush=True)
        if np.isfinite(sizes).any():
            for kind in sorted(set(kinds)):
                plural = KIND_PLURALS.get(kind, kind)
                of = kinds == kind
                print(f"   {plural} by largest extent: "
                      + _size_bands(sizes[of], found[of], close[of]), flush=True)
                if np.isfinite(diameters[of]).all():
                    print(f"   {plural} by equivalent diameter: "
                          + _size_bands(diameters[of], found[of], close[of],
                                        EQUIVALENT_BANDS_MM) + "; POD (logit in log "
                          f"equivalent diameter): found {_pod_text(diameters[of], found[of])}",
                          flush=True)
                print(f"   POD of {plural} (hit/miss, logit in log largest extent): found "
                      f"{_pod_text(sizes[of], found[of])}; within 1 mm "
                      f"{_pod_text(sizes[of], close[of])}", flush=True)
    if total.get("size"):
        print("   " + _size_accuracy(total["size"]), flush=True)
    if total.get("uncertainty"):
        for line in _calibration(total["uncertainty"]):
            print("   " + line, flush=True)
    if total.get("combined"):
        print("   " + _evidence_text(total["combined"], total.get("clutter", [])), flush=True)
    if total.get("missed"):
        kinds = Counter(total["missed"]).most_common()
        print("   missed, what came closest: " + "; ".join(f"{n} {k}" for k, n in kinds),
              flush=True)


def _size_accuracy(entries) -> str:
    """The measured sizes of the found flaws (``(kind, relative error, found)`` entries, NaN
    where not measured) against their mean true extent, per kind."""
    parts = []
    for kind in sorted({k for k, _, _ in entries}):
        e = np.array([err for k, err, _ in entries if k == kind], dtype=np.float64)
        ok = e[np.isfinite(e)]
        if not ok.size:
            parts.append(f"{KIND_PLURALS.get(kind, kind)} none of {e.size} measured")
            continue
        parts.append(f"{KIND_PLURALS.get(kind, kind)} {ok.size} of {e.size} found measured, median "
                     f"{np.median(ok):+.1%}, |error| median {np.median(np.abs(ok)):.1%}, 90 % "
                     f"{np.percentile(np.abs(ok), 90):.1%}")
    return ("size (equivalent diameter against the mean extent): " + "; ".join(parts))


def _size_bands(sizes, found, close, bands=SIZE_BANDS_MM) -> str:
    """Found / truth (and how many within 1 mm) per band of ``bands`` (mm): recall
    against flaw size, the probability of detection of NDT."""
    edges = (0.0, *bands, np.inf)
    texts = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        band = (sizes >= low) & (sizes < high)
        if band.any():
            name = f">= {low:g}" if high == np.inf else (f"< {high:g}" if low == 0 else
                                                         f"{low:g}-{high:g}")
            texts.append(f"{name} mm {found[band].sum()}/{band.sum()} "
                         f"({found[band].mean():.2f}, {close[band].sum()} within 1 mm)")
    return ", ".join(texts)


def _pod_text(sizes, hits) -> str:
    """a90 and a90/95 of the hit/miss POD curve (:func:`epiray.inspection.pod.fit_pod`),
    or why it cannot be fitted."""
    from epiray.inspection.pod import fit_pod

    try:
        fit = fit_pod(sizes, hits)
    except ValueError as error:
        return f"no curve ({error})"
    bound = (f"a90/95 {fit.a90_95:.2f} mm" if np.isfinite(fit.a90_95) else
             "a90/95 not reached (the 95 % bound stays under 0.9)")
    smallest = float(np.min(sizes))
    if fit.a90 < smallest:  # a nearly flat curve above 0.9: its crossing is extrapolated
        return f"a90 under the smallest flaw ({smallest:.2f} mm), {bound}"
    return f"a90 {fit.a90:.2f} mm, {bound}"


def _snr_bands(pairs) -> str:
    """``(snr, found)`` pairs -> found / truth per band of ``SNR_BANDS``."""
    snr, found = (np.array(v, dtype=np.float64) for v in zip(*pairs, strict=True))
    edges = (0.0, *SNR_BANDS, np.inf)
    texts = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        band = (snr >= low) & (snr < high)
        name = (f"< {high:.0f}" if low == 0 else f">= {low:.0f}" if high == np.inf
                else f"{low:.0f}-{high:.0f}")
        texts.append(f"{name}: {int(found[band].sum())}/{int(band.sum())}")
    return ", ".join(texts)


def _reference_differences(series) -> dict:
    """Per frame of a series: its log image, the casting mask and the difference to the
    flaw-free reference from its symmetric copies (None where a frame has none), as the
    inspection with the symmetry declared computes them."""
    from epiray.inspection.pipeline import prepare_frames

    images = [series.image(f) for f in series.frames]
    logs, masks, references = prepare_frames(images, series.poses(), series.model, SYMMETRIC)
    return {f: (log, mask, None if ref is None else ref.difference)
            for f, log, mask, ref in zip(series.frames, logs, masks, references, strict=True)}


def _detectability(series, records, signal_of, clutter) -> np.ndarray:
    """Matched-filter SNR of each true flaw over the frames its truth lists, (F,).

    ``signal_of(frame)`` gives the flaws' own image in that frame (log units, zero
    elsewhere) and ``clutter[frame]`` is ``(log, mask, difference)`` as
    :func:`_reference_differences` gives them, the difference without the flaws. Each SNR
    in a frame is taken in a window of three projected radii
    (:func:`epiray.inspection.evaluation.matched_filter_snr`); the frames combine as
    ``sqrt(sum SNR**2)``, the SNR of one filter over all views.
    """
    from epiray.inspection.evaluation import matched_filter_snr
    from epiray.inspection.views import ViewSet

    views = ViewSet(series.model, series.poses())
    index = {f: k for k, f in enumerate(series.frames)}
    power = np.zeros(len(records))
    for frame in series.frames:
        _, mask, difference = clutter[frame]
        inside = [i for i, r in enumerate(records) if frame in r.get("frames", ())]
        if difference is None or not inside:
            continue
        centres = views.project(np.array([records[i]["position_mm"] for i in inside]),
                                np.array([index[frame]]))[0]
        radii = [max(10.0, 1.5 * max(records[i]["size_mm"]) * PX_PER_MM) for i in inside]
        snr = matched_filter_snr(signal_of(frame), difference, centres, radii, mask)
        power[inside] += np.nan_to_num(snr) ** 2
    return np.sqrt(power)


def _superimposed_detectability(sup, records, original) -> np.ndarray:
    """:func:`_detectability` of flaws superimposed on a real series: their image is the
    superimposed log image minus the original's, the clutter the original's difference to
    its reference (``original``: :func:`_reference_differences` of the original)."""
    from epiray.inspection.potential import log_grey

    return _detectability(sup, records, lambda f: log_grey(sup.image(f)) - original[f][0],
                          original)


def _simulated_detectability(sim, records, seed: int) -> np.ndarray:
    """:func:`_detectability` of a simulated wheel's flaws (those of
    ``simulate_wheel_sequence(..., seed=seed, size_mm=SIMULATED_SIZE_MM)``): their image is the
    noise-free 16-bit render with the flaws minus the one without (in the 8-bit log units
    of the inspection), the clutter the series' own difference to its references less that
    image."""
    from epiray.inspection.potential import LOG_UNITS
    from epiray.simulation import Detector, FlawedPhantom, Wheel, render, wheel_flaws

    poses = sim.poses()
    wheel, detector = Wheel(), Detector().with_(bits=16)
    flaws = wheel_flaws(wheel, poses, n_flaws=len(records), seed=seed,
                        size_mm=SIMULATED_SIZE_MM)
    if not np.allclose([f.position_mm for f in flaws], [r["position_mm"] for r in records]):
        raise ValueError(f"{sim.path}: not the flaws of seed {seed}")
    flawed = FlawedPhantom(wheel, [v for f in flaws for v in f.voids])
    to_8_bit = 255.0 / detector.full_scale

    def signal_of(frame: int) -> np.ndarray:
        with_flaws, without = (
            render(sim.model, part, sim.pose(frame), sim.image_size, detector=detector,
                   noise=False).astype(np.float64) * to_8_bit for part in (flawed, wheel))
        return LOG_UNITS * (np.log1p(with_flaws) - np.log1p(without))

    own = _reference_differences(sim)
    signals = {f: signal_of(f) for f in sim.frames
               if any(f in r.get("frames", ()) for r in records)}
    clutter = {f: (log, mask, None if d is None or f not in signals else d - signals[f])
               for f, (log, mask, d) in own.items()}
    return _detectability(sim, records, signals.__getitem__, clutter)


def _seeds(text: str) -> list[int]:
    """``"0-3,10"`` -> [0, 1, 2, 3, 10]."""
    out: list[int] = []
    for part in filter(None, text.split(",")):
        low, _, high = part.partition("-")
        out.extend(range(int(low), int(high or low) + 1))
    return out


def _truth(records) -> tuple[np.ndarray, dict]:
    """The true flaws of a series' flaws.json records: centres (F, 3) mm, and what
    :func:`_row` counts them by: how many frames each is in, its kind, its largest extent,
    its extents along X, Y, Z and its equivalent diameter (mm; NaN where flaws.json, written
    by an older epiray, has no equivalent diameter or boxes)."""
    return (np.array([r["position_mm"] for r in records]).reshape(-1, 3),
            {"truth_views": [len(r.get("frames", ())) for r in records],
             "kinds": [r["kind"] for r in records],
             "sizes": [max(r["size_mm"]) for r in records],
             "diameters": [r["equivalent_diameter_mm"] if r.get("equivalent_diameter_mm")
                           and r.get("boxes") else np.nan for r in records],
             "true_extents": np.array([r["size_mm"] for r in records]).reshape(-1, 3)})


def _save_pod_figure(path: Path, totals) -> None:
    """The POD figure (:func:`epiray.report.pod_figure.pod_figure`) of every kind of flaw,
    found or missed, over the given totals (superimposed with the symmetry, simulated)."""
    from epiray.report.pod_figure import pod_figure

    entries = [e for total in totals for e in total.get("by_kind", ())]
    groups = {}
    for kind in sorted({e[0] for e in entries}):
        of = [(size, found) for k, size, _, found, _ in entries
              if k == kind and np.isfinite(size)]
        if of:
            groups[KIND_PLURALS.get(kind, kind)] = tuple(zip(*of, strict=True))
    if not groups:
        print(f"no flaw sizes: {path} not written", flush=True)
        return
    pod_figure(groups, unit="mm, largest extent").savefig(path, dpi=90)
    print(f"POD figure: {path}", flush=True)


def accuracy(path: Path | None, sup_seeds, sim_seeds, series_dir: Path | None,
             pod_path: Path | None = None, sup_blur_px: float = SUPERIMPOSED_BLUR_PX,
             flaws_path: Path | None = None) -> None:
    from epiray.io.flaws import read_flaws
    from epiray.simulation import simulate_wheel_sequence, superimpose_flaws

    with tempfile.TemporaryDirectory() as scratch:
        tmp = series_dir or Path(scratch)
        if path is not None and path.is_dir():
            series = load_gdxray(path)
            f = series.frames
            for name, frames in (("C0001 all", f), ("C0001 odd", f[0::2]),
                                 ("C0001 even", f[1::2]), ("C0001 1-18", f[:18]),
                                 ("C0001 19-36", f[18:])):
                result, _, _ = inspect_series(series, frames=frames)
                _row(name, series, result)
            # The wheel's five spokes declared: each view against its symmetric copies.
            for name, frames in (("C0001 all, symmetry 5", f), ("C0001 odd, symmetry 5", f[0::2]),
                                 ("C0001 even, symmetry 5", f[1::2])):
                result, _, _ = inspect_series(series, SYMMETRIC, frames=frames)
                _row(name, series, result)
            totals: dict[str, dict] = {"": {}, ", symmetry 5": {}}
            original = _reference_differences(series) if sup_seeds else {}
            for seed in sup_seeds:
                # A kept series is reused only with the blur it was made with.
                blurred = f"-blur{sup_blur_px:g}" if sup_blur_px > 0 else ""
                out = Path(tmp) / f"sup{seed}{blurred}" / "C0001"
                if not (out / "flaws.json").is_file():
                    superimpose_flaws(series, out, n_flaws=FLAWS_PER_SERIES, seed=seed,
                                      size_mm=SUPERIMPOSED_SIZE_MM, blur_px=sup_blur_px)
                sup = load_gdxray(out)
                records = read_flaws(out / "flaws.json")
                truth, counted_by = _truth(records)
                snr = _superimposed_detectability(sup, records, original)
                for name, params in (("", None), (", symmetry 5", SYMMETRIC)):
                    result, _, _ = inspect_series(sup, params)
                    _row(f"superimposed seed {seed}{name}", sup, result, truth,
                         total=totals[name], truth_snr=snr, **counted_by)
            for name, total in totals.items():
                _summary(f"superimposed{name}", total)
        else:
            totals = {}
        total: dict = {}
        for seed in sim_seeds:
            out = Path(tmp) / f"sim{seed}" / "S0001"
            if not (out / "flaws.json").is_file():
                simulate_wheel_sequence(out, n_frames=36, n_flaws=FLAWS_PER_SERIES, seed=seed,
                                        size_mm=SIMULATED_SIZE_MM)
            sim = load_gdxray(out)
            result, _, _ = inspect_series(sim)
            records = read_flaws(out / "flaws.json")
            truth, counted_by = _truth(records)
            snr = _simulated_detectability(sim, records, seed)
            _row(f"simulated seed {seed}", sim, result, truth, total=total, truth_snr=snr,
                 **counted_by)
        _summary("simulated", total)
        if pod_path is not None:
            _save_pod_figure(pod_path, [totals.get(", symmetry 5", {}), total])
        if flaws_path is not None:
            rows = [row for t in (*totals.values(), total) for row in t.get("flaw_rows", ())]
            write_text_atomic(flaws_path, "".join(json.dumps(row) + "\n" for row in rows))
            print(f"per-flaw records: {flaws_path} ({len(rows)})", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--accuracy", action="store_true")
    parser.add_argument("--sup-seeds", type=_seeds, default=_seeds("0-3"))
    parser.add_argument("--sim-seeds", type=_seeds, default=_seeds("0-2"))
    parser.add_argument("--series-dir", type=Path, default=None,
                        help="keep the generated series here (and reuse them)")
    parser.add_argument("--sup-blur", type=float, default=SUPERIMPOSED_BLUR_PX,
                        help="Gaussian sigma the superimposed flaws are blurred by, px "
                             f"(default {SUPERIMPOSED_BLUR_PX:g}, the system's unsharpness; "
                             "0: sharp)")
    parser.add_argument("--flaws-out", type=Path, default=None,
                        help="with --accuracy: write a JSON line per true flaw and per "
                             "false flaw of every synthetic series to this file, for "
                             "benchmarks/compare_flaws.py")
    parser.add_argument("--pod-figure", type=Path, default=None,
                        help="with --accuracy: write the POD curves of the superimposed "
                             "(symmetry declared) and simulated flaws to this PNG")
    args = parser.parse_args()
    root = os.environ.get("EPIRAY_GDXRAY")
    path = Path(root) / "C0001" if root else None
    if args.accuracy:
        if not args.sup_blur >= 0:
            parser.error(f"--sup-blur must be at least 0, got {args.sup_blur}")
        accuracy(path, args.sup_seeds, args.sim_seeds, args.series_dir, args.pod_figure,
                 args.sup_blur, args.flaws_out)
        return
    with tempfile.TemporaryDirectory() as tmp:
        if path is None or not path.is_dir():
            path = _synthetic_series(Path(tmp) / "S0001")
        series = load_gdxray(path)
        n = len(series.frames)
        cores = available_cores()
        read = best_time(lambda: [series.image(f) for f in series.frames], REPEATS)
        read_threads = best_time(lambda: thread_map(series.image, series.frames), REPEATS)
        times, (result, _, _) = run_timed(lambda: inspect_series(series), REPEATS)
        total = float(times.min())
        one = best_time(lambda: inspect_series(series, threads=1), REPEATS)
        w, h = series.image_size
        print(f"series {series.name}: {n} frames of {w} x {h}, {cores} cores")
        print(f"read + decode only : {read:6.3f} s  ({n / read:6.1f} frames/s) in a loop, "
              f"{read_threads:.3f} s on {cores} threads")
        print(f"inspection (total) : {total:6.3f} s  ({n / total:6.1f} frames/s), "
              f"{total / read:.1f} x the reading loop")
        print(f"on one thread      : {one:6.3f} s  ({one / total:.2f} x the time on {cores})")
        print("stages (last run)  : " + ", ".join(f"{k} {v:.3f} s"
                                                 for k, v in result.timings.items()))
        print(f"target             : < 1.5 s for 36 frames, >= 25 frames/s -> "
              f"{'met' if total < 1.5 * n / 36 else 'NOT met'}")
        sym_times, (sym, _, _) = run_timed(lambda: inspect_series(series, SYMMETRIC), 3)
        sym_total = float(sym_times.min())
        sym_one = best_time(lambda: inspect_series(series, SYMMETRIC, threads=1), 3)
        print(f"with symmetry 5    : {sym_total:6.3f} s  ({n / sym_total:6.1f} frames/s), "
              f"{sym_total / read:.1f} x the reading loop, {sym_one:.3f} s on one thread; "
              "stages " + ", ".join(f"{k} {v:.3f} s" for k, v in sym.timings.items()))
        if series.has_ground_truth:
            truth = {f: series.ground_truth(f) for f in series.frames}
            s = evaluate_boxes(result.detections, truth)
            print(f"(tracked recall {s.recall:.3f}, precision {s.precision:.3f})")


if __name__ == "__main__":
    main()
