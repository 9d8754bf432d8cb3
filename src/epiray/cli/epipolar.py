"""``epiray epipolar`` and ``epiray epipolar-table``: the seed experiment of the paper."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ._app import app, console
from .output import atomic_output, check_output_paths


def parse_points(values: list[str] | None) -> np.ndarray | None:
    """``["x,y", "x,y;x,y"]`` -> (N, 2) array, or None when no points are given.

    Parameters
    ----------
    values : list of str, optional
        ``--points`` values: points ``x,y`` in px, separated by ``;`` or spaces.

    Returns
    -------
    ndarray, (N, 2) or None
        ``(x, y)``, px.

    Raises
    ------
    typer.BadParameter
        When an item is not two numbers ``x,y``.
    """
    if not values:
        return None
    points = []
    for value in values:
        # "3, 4; 5,6" and "3,4 5,6" too: spaces beside a comma belong to the point.
        for item in re.split(r"[;\s]+", re.sub(r"\s*,\s*", ",", value.strip())):
            if not item:
                continue
            try:
                x, y = (float(v) for v in item.split(","))
            except ValueError:
                raise typer.BadParameter(f"a point is 'x,y' in pixels, got {item!r}") from None
            points.append((x, y))
    return np.array(points)


@app.command("epipolar")
def epipolar_command(
    series: Path | None = typer.Argument(
        None, help="GDXray series folder; omitted: the built-in example system on a blank field"),
    frames: tuple[int, int] = typer.Option((3, 5), help="The two frames: points, then curves."),
    points: list[str] | None = typer.Option(
        None, "--points", help="Points 'x,y' in the first frame (repeat, or separate with ';'); "
        "default: the first frame's ground-truth flaws."),
    output: Path = typer.Option(Path("epipolar.png"), "-o", "--output", help="Figure (PNG/PDF)."),
):
    """Draw points of one view and their epipolar curves and lines in another."""
    from ..geometry.example_system import example_model, example_points, example_pose
    from ..inspection.ground_truth import box_centres
    from ..io import load_gdxray
    from ..report.epipolar_figure import epipolar_figure

    check_output_paths(output)
    fa, fb = frames
    chosen = parse_points(points)
    truth_b = None
    if series is None:
        model = example_model()
        pose_a, pose_b = example_pose(fa), example_pose(fb)
        images = (None, None)
        if chosen is None:
            chosen = model.project(example_points(), pose_a)
            truth_b = model.project(example_points(), pose_b)
        name = "example system"
    else:
        data = load_gdxray(series)
        for f in frames:
            if f not in data.files:
                raise ValueError(f"{series}: no frame {f} (frames {data.frames[0]}.."
                                 f"{data.frames[-1]})")
        model, pose_a, pose_b = data.model, data.pose(fa), data.pose(fb)
        images = (data.image(fa), data.image(fb))
        if chosen is None:
            if not data.has_ground_truth:
                raise ValueError(f"{series}: no ground_truth.txt; give --points")
            chosen = box_centres(data.ground_truth(fa))
            truth_b = box_centres(data.ground_truth(fb))
            if not len(chosen):
                raise ValueError(f"{series}: frame {fa} has no ground-truth flaw; give --points")
        name = data.name
    figure = epipolar_figure(model, pose_a, pose_b, chosen, *images,
                             labels=(f"{name}, frame {fa}: points",
                                     f"{name}, frame {fb}: epipolar curves and lines"),
                             points_b=truth_b)
    with atomic_output(output) as tmp:
        figure.savefig(tmp, dpi=110)
    console.print(f"wrote {output} ({len(chosen)} point(s), frames {fa} -> {fb})")


@app.command("epipolar-table")
def epipolar_table_command(
    series: Path = typer.Argument(..., help="GDXray series folder with ground_truth.txt"),
    gap: list[int] = typer.Option([2], "--gap", help="Frame step(s) between the two views."),
):
    """Epipolar errors of the ground truth: distance to the curve (hyperbolic) and the line."""
    from ..inspection.ground_truth import epipolar_errors, link_ground_truth
    from ..io import load_gdxray

    if any(g < 1 for g in gap):
        raise typer.BadParameter(f"--gap must be >= 1, got {min(gap)}")
    data = load_gdxray(series)
    if not data.has_ground_truth:
        raise ValueError(f"{series}: no ground_truth.txt")
    flaws = link_ground_truth(data)
    boxes = sum(len(data.ground_truth(f)) for f in data.frames)
    linked = sum(len(f.frames) for f in flaws)
    console.print(f"{data.name}: {len(data.frames)} frames, {boxes} ground-truth boxes, "
                  f"{len(flaws)} physical flaws ({linked} boxes linked)")
    linear = data.model.linearized(image_size=data.image_size)
    table = Table(title=f"{data.name}: distance of the match to the epipolar curve / line (px)")
    for column in ("gap", "rotation", "pairs", "curve mean", "curve median", "curve max",
                   "line mean", "line median", "line max"):
        table.add_column(column, justify="right")
    for g in gap:
        errors = epipolar_errors(data, flaws, g, linear)
        summary = errors.summary()
        degrees = _mean_rotation(data, errors.pairs)
        table.add_row(str(g), f"{degrees:.1f} deg", str(summary["pairs"]),
                      *(f"{summary[k][s]:.2f}" for k in ("curve", "line")
                        for s in ("mean", "median", "max")))
    Console(width=max(console.width, 110)).print(table)


def _mean_rotation(series, pairs) -> float:
    from ..inspection.ground_truth import _rotation_angle

    if not pairs:
        return float("nan")
    return float(np.mean([_rotation_angle(series.pose(a), series.pose(b)) for a, b in pairs]))
