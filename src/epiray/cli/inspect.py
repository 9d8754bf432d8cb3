"""``epiray inspect`` and ``epiray evaluate``: automated multiple-view inspection."""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from ._app import app, console
from .output import check_output_paths


def parse_frames(text: str | None, available: list[int]) -> list[int] | None:
    """``"odd"``, ``"even"``, ``"1-18"``, ``"1,3,5"`` (or combinations by commas) -> frames.

    Parameters
    ----------
    text : str, optional
        The ``--frames`` value; ranges are inclusive.
    available : list of int
        The series' frames.

    Returns
    -------
    list of int or None
        Sorted; None when ``text`` is empty (all frames).

    Raises
    ------
    typer.BadParameter
        When an item is none of these, names a frame not in ``available``, or nothing is
        selected.
    """
    if not text:
        return None
    chosen: set[int] = set()
    for item in text.split(","):
        item = item.strip()
        if item in ("odd", "even"):
            chosen |= {f for f in available if f % 2 == (item == "odd")}
        elif "-" in item:
            try:
                lo, hi = (int(v) for v in item.split("-"))
            except ValueError:
                raise typer.BadParameter(f"a frame range is 'a-b', got {item!r}") from None
            if lo > hi:
                raise typer.BadParameter(f"a frame range 'a-b' needs a <= b, got {item!r}")
            chosen |= {f for f in available if lo <= f <= hi}
        elif item:
            try:
                chosen.add(int(item))
            except ValueError:
                raise typer.BadParameter(f"frames: 'odd', 'even', 'a-b' or numbers, got "
                                         f"{item!r}") from None
    missing = sorted(chosen - set(available))
    if missing:
        raise typer.BadParameter(f"no such frame(s) in the series: {missing[:5]}")
    if not chosen:
        raise typer.BadParameter(f"{text!r} selects none of the series' frames "
                                 f"({min(available)}-{max(available)})")
    return sorted(chosen)


def parse_volume(text: str | None):
    """``box:x1,y1,z1,x2,y2,z2`` | ``cylinder:r,zmin,zmax[,cx,cy]`` | a JSON file -> volume.

    Parameters
    ----------
    text : str, optional
        The ``--volume`` value: the two corners of a box, or a cylinder's radius, Z extent
        and axis centre (default 0, 0), casting coordinates, mm; or the path of a JSON file
        (:func:`~epiray.inspection.parameters.volume_from_dict`).

    Returns
    -------
    Box, Cylinder or None
        None when ``text`` is empty.

    Raises
    ------
    typer.BadParameter
        When the values are wrong in number or kind, the volume is empty, or ``text`` is
        neither form nor an existing file.
    """
    if not text:
        return None
    from ..geometry.volume import Box, Cylinder
    from ..inspection.parameters import volume_from_dict
    from ..io.json_file import read_json

    kind, _, values = text.partition(":")
    try:
        if kind == "box":
            v = [float(x) for x in values.split(",")]
            if len(v) != 6:
                raise ValueError("a box needs 6 values")
            return Box(v[:3], v[3:])
        if kind == "cylinder":
            v = [float(x) for x in values.split(",")]
            if len(v) not in (3, 5):
                raise ValueError("a cylinder needs r,zmin,zmax[,cx,cy]")
            return Cylinder(v[0], v[1], v[2], tuple(v[3:5]) if len(v) == 5 else (0.0, 0.0))
        path = Path(text)
        if path.is_file():
            return volume_from_dict(read_json(path, "casting volume"))
    except (ValueError, TypeError, KeyError, OSError) as error:
        raise typer.BadParameter(f"--volume {text!r}: {error}") from None
    raise typer.BadParameter(f"--volume {text!r}: expected box:..., cylinder:... or a JSON file")


@app.command("inspect")
def inspect_command(
    series: Path = typer.Argument(..., help="GDXray series folder (images, calibration, poses)."),
    output: Path = typer.Option(..., "-o", "--output", help="results.json to write."),
    report: Path | None = typer.Option(None, "--report", help="Also write an HTML report."),
    single_view: bool = typer.Option(
        False, "--single-view", help="Write the potential flaws before tracking instead."),
    volume: str | None = typer.Option(
        None, "--volume", help="Casting volume: box:x1,y1,z1,x2,y2,z2 | cylinder:r,zmin,zmax "
        "| JSON file; default: the series' casting_volume.json, C0001's, or a generic one."),
    frames: str | None = typer.Option(
        None, "--frames", help="Inspect only these frames: odd, even, a-b, or a list."),
    symmetry: int = typer.Option(
        0, "--symmetry", min=0, help="The part repeats every 360/N degrees about its axis "
        "(5-spoke wheel: 5): each view is compared with the views turned by a whole step, "
        "and repeating tracks are structures; default: the series' casting_volume.json, "
        "else none."),
    threads: int | None = typer.Option(
        None, "--threads", min=1, help="Threads for reading and the per-frame stages; "
        "default: one per available core (the result does not depend on it)."),
    blur: float | None = typer.Option(
        None, "--blur", min=0.0, help="The imaging system's unsharpness (Gaussian sigma, "
        "px), taken out of the flaws' measured sizes; `epiray calibrate` measures it on a "
        "plate; default 1.5 (a C0001-like system)."),
):
    """Find the flaws of a casting in an X-ray sequence (multiple-view tracking)."""
    from ..inspection.series import inspect_series
    from ..io import load_gdxray
    from ..io.results import results_to_dict, write_results

    check_output_paths(output, report)
    loaded = load_gdxray(series)
    chosen = parse_frames(frames, loaded.frames)
    start = time.perf_counter()
    from ..inspection.parameters import InspectionParameters

    given = parse_volume(volume)
    params = InspectionParameters(symmetry_order=symmetry)
    if blur is not None:
        params = replace(params, system_blur_px=blur)
    result, skipped, source = inspect_series(loaded, params, volume=given, frames=chosen,
                                             threads=threads)
    elapsed = time.perf_counter() - start
    for message in result.messages:  # views without a copy, pairing angle, skipped frames
        console.print(f"[yellow]warning:[/yellow] {message}", highlight=False)
    params = result.parameters.to_dict()
    params["casting_volume"] = source
    params["camera_response"] = (None if result.camera_response is None
                                 else result.camera_response.to_dict())
    document = results_to_dict(result, mode="single-view" if single_view else "tracked",
                               series=str(series), skipped=skipped, parameters=params)
    if not single_view:  # kept so that `evaluate` can show what tracking removes
        document["single_view_detections"] = results_to_dict(
            result, mode="single-view")["detections"]
    write_results(output, document)
    n_single = sum(len(b) for b in result.single_view.values())
    n_tracked = sum(len(b) for b in result.detections.values())
    Console().print(f"{len(result.frames)} frames in {elapsed:.2f} s "
                    f"({len(result.frames) / elapsed:.1f} frames/s): {n_single} potential "
                    f"flaws, {len(result.flaws)} flaws tracked with {n_tracked} detections "
                    f"-> {output}", highlight=False)
    if result.references:
        Console().print(_references_line(result), highlight=False)
    if result.camera_response is not None:
        Console().print(_response_line(result.camera_response), highlight=False)
    if result.flaws and not single_view:
        Console(width=120).print(_flaw_table(result.flaws))
    if report is not None:
        from ..report.inspection_report import write_inspection_report

        write_inspection_report(report, loaded, result, volume=given)
        Console().print(f"report -> {report}", highlight=False)


def _references_line(result) -> str:
    """One line on the symmetric references: how many views have one, how far their copies
    are off (median of the measured) and how much the references tolerate."""
    notes = list(result.references.values())
    off = [n["misalignment_px"] for n in notes if math.isfinite(n["misalignment_px"])]
    measured = f"copies off by {statistics.median(off):.2f} px (median), " if off else ""
    tolerated = statistics.median(n["tolerance_px"] for n in notes)
    return (f"references from symmetric copies in {len(notes)} of {len(result.frames)} "
            f"views: {measured}{tolerated:.2f} px tolerated (median)")


def _response_line(response) -> str:
    """One line on the camera's response the flaws were placed with."""
    from ..io.gdxray import RESPONSE_FILE

    return (f"flaws placed on their missing metal through the camera's response "
            f"({RESPONSE_FILE}): dark {response.dark_grey:g}, gamma {response.gamma:g}, "
            f"glare {100 * response.glare:g} % over {response.glare_sigma_px:g} px")


def _flaw_table(flaws) -> Table:
    """The flaws found, one row each: where, how sure, how large, where seen."""
    table = Table(title="flaws")
    for column in ("id", "X, Y, Z (mm)", "depth sigma (mm)", "size (mm)", "frames", "views",
                   "score"):
        table.add_column(column, justify="left" if column == "X, Y, Z (mm)" else "right")
    for flaw in flaws:
        size = ("-" if math.isnan(flaw.size_mm)  # no flaw-free references: no size
                else f"{flaw.size_mm:.1f} ± {flaw.size_spread_mm:.1f}")
        table.add_row(str(flaw.id), ", ".join(f"{v:.1f}" for v in flaw.position_mm),
                      f"{flaw.position_sigma_mm[2]:.1f}", size,
                      f"{flaw.frames[0]}-{flaw.frames[-1]}", str(len(flaw.frames)),
                      f"{flaw.score:.1f}")
    return table


@app.command("evaluate")
def evaluate_command(
    results: Path = typer.Argument(..., help="results.json written by `epiray inspect`."),
    series: Path = typer.Argument(..., help="The series folder, with ground_truth.txt."),
    min_size: float | None = typer.Option(
        None, "--min-size", min=0.0, metavar="MM",
        help="Count only the flaws of the series' flaws.json of at least this equivalent "
             "diameter (the sphere of their volume), mm; the smaller ones, their boxes and "
             "what finds them are left out."),
):
    """Box-level (and flaw-level) precision and recall against the series' ground truth."""
    from ..inspection.evaluation import evaluate_series
    from ..inspection.misses import describe_miss
    from ..io import load_gdxray
    from ..io.results import read_results

    document = read_results(results)
    loaded = load_gdxray(series)
    if not loaded.has_ground_truth:
        raise ValueError(f"{series}: no ground_truth.txt to evaluate against")
    rows = evaluate_series(document, loaded, min_size_mm=min_size)
    table = Table(title=f"{results.name} against {series.name}")
    for column in ("result", "level", "truth", "found", "recall", "output", "correct",
                   "precision"):
        table.add_column(column, justify="right" if column not in ("result", "level")
                         else "left")
    for row in rows:
        table.add_row(row["result"], row["level"], str(row["truth"]), str(row["found"]),
                      f"{row['recall']:.3f}", str(row["output"]), str(row["correct"]),
                      f"{row['precision']:.3f}")
    Console(width=120).print(table)
    if rows and rows[0].get("scope"):
        Console(soft_wrap=True).print(rows[0]["scope"], highlight=False)
    for row in rows:
        if row.get("note"):
            Console().print(f"{row['result']} {row['level']}: {row['note']}", highlight=False)
    for row in rows:  # one line each (no wrapping), to read or to grep
        for miss in row.get("missed", []):
            Console(soft_wrap=True).print(f"missed {describe_miss(miss)}", highlight=False)
