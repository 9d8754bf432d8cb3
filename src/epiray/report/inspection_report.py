"""The HTML report of an inspection: detections, epipolar curves, trajectories, 3-D positions.

One self-contained HTML file (figures embedded as PNG): for a few views, the image with the
potential flaws (single view), the tracked detections and the ground truth; epipolar curves
of the flaws of one view drawn in a later view, through their matches; each flaw's trajectory
through the sequence (the projections of its 3-D point in every frame: an ellipse for a
rotating part); the flaws' 3-D positions inside the casting volume; the strongest tracks the
verification refused, with the reason; the evaluation when the series has ground truth, with
what came closest to each missed flaw.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from ..geometry.epipolar import epipolar_curve
from ..geometry.volume import Box
from ..inspection.misses import describe_miss
from ..io.atomic import write_text_atomic

REFUSED_SHOWN = 15  # the strongest refused tracks the report lists


def _figure_png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=80)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _new_figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _boxes(ax, boxes, colour, style="-", width=1.0, labels=None):
    from matplotlib.patches import Rectangle

    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes).reshape(-1, 4)):
        ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, ec=colour, ls=style,
                               lw=width))
        if labels is not None:
            ax.text(x2 + 2, y1, str(labels[i]), color=colour, fontsize=8, va="top")


def detections_figure(series, result, frames, truth=None):
    """Views with single-view potential flaws (yellow), tracked detections (red, flaw id;
    dotted where predicted in a gap of the track) and ground truth (green, dashed). Returns
    a matplotlib Figure.

    Parameters
    ----------
    series : GDXraySeries
    result : InspectionResult
    frames : list of int
        The views shown, two to a row; each one of ``result.frames``.
    truth : dict frame -> ndarray (K, 4), optional
        Ground-truth boxes ``[x1, y1, x2, y2]``, px.

    Returns
    -------
    matplotlib.figure.Figure
    """
    cols = min(len(frames), 2)
    rows = int(np.ceil(len(frames) / cols))
    fig = _new_figure(6.4 * cols, 4.9 * rows)
    for i, frame in enumerate(frames):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.imshow(series.image(frame), cmap="gray")
        _boxes(ax, result.single_view[frame], "yellow", width=0.6)
        if truth is not None:
            _boxes(ax, truth.get(frame, np.zeros((0, 4))), "lime", "--", 1.2)
        guessed = result.is_predicted(frame)
        for style, which in (("-", ~guessed), (":", guessed)):
            _boxes(ax, result.detections[frame][which], "red", style, width=1.4,
                   labels=result.detection_flaw[frame][which])
        ax.set_title(f"frame {frame}: {len(result.single_view[frame])} potential, "
                     f"{len(result.detections[frame])} tracked", fontsize=9)
        ax.set_axis_off()
    return fig


def epipolar_figure(series, result, volume, frame_a, frame_b):
    """Epipolar curves in ``frame_b`` of the flaws detected in ``frame_a``, with the flaws'
    detections in ``frame_b`` (as in the paper's figures). Returns a Figure.

    Parameters
    ----------
    series : GDXraySeries
    result : InspectionResult
    volume : Box or Cylinder
        The casting: the curves are thick over the depths inside it, thin 400 mm beyond
        on either side.
    frame_a, frame_b : int
        The frame whose flaws' rays are drawn, and the frame they are drawn in.

    Returns
    -------
    matplotlib.figure.Figure
    """
    model, pose_a, pose_b = series.model, series.pose(frame_a), series.pose(frame_b)
    fig = _new_figure(6.6, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(series.image(frame_b), cmap="gray")
    h, w = series.image(frame_b).shape
    import matplotlib

    for flaw in result.flaws:
        if frame_a not in flaw.frames:
            continue
        colour = matplotlib.colormaps["tab10"]((flaw.id - 1) % 10)
        x_a = flaw.pixels[flaw.frames.index(frame_a)]
        origin, direction = model.backproject(x_a[None], pose_a)
        depth = volume.ray_interval(np.broadcast_to(origin, direction.shape), direction)[0]
        if not np.isfinite(depth).all():
            continue
        # Thin: the beam over a long depth range; thick: the part inside the casting.
        wide = epipolar_curve(model, pose_a, pose_b, x_a,
                              (max(depth[0] - 400.0, 1.0), depth[1] + 400.0), n=400)
        ax.plot(wide[:, 0], wide[:, 1], "-", color=colour, lw=0.7)
        curve = epipolar_curve(model, pose_a, pose_b, x_a, (max(depth[0], 1.0), depth[1]),
                               n=200)
        ax.plot(curve[:, 0], curve[:, 1], "-", color=colour, lw=2.2)
        if frame_b in flaw.frames:
            x_b = flaw.pixels[flaw.frames.index(frame_b)]
            ax.plot(*x_b, "o", mfc="none", mec=colour, ms=10, mew=1.5)
            ax.text(x_b[0] + 8, x_b[1], str(flaw.id), color=colour, fontsize=9)
    ax.set_xlim(0, w - 1)
    ax.set_ylim(h - 1, 0)
    ax.set_title(f"epipolar curves of frame {frame_a}'s flaws in frame {frame_b} (thick: "
                 f"inside the casting; circles: tracked matches)", fontsize=9)
    ax.set_axis_off()
    return fig


def trajectory_figure(series, result, frame):
    """Each flaw's trajectory: the projection of its 3-D point in every frame (line) and its
    detections (dots), over one frame's image. Returns a Figure.

    Parameters
    ----------
    series : GDXraySeries
    result : InspectionResult
    frame : int
        The frame whose image is underneath.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    fig = _new_figure(6.6, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    image = series.image(frame)
    ax.imshow(image, cmap="gray", alpha=0.6)
    h, w = image.shape
    for flaw in result.flaws:
        colour = matplotlib.colormaps["tab10"]((flaw.id - 1) % 10)
        path = np.array([series.model.project(flaw.position_mm[None], series.pose(f),
                                              on_invalid="nan")[0] for f in series.frames])
        ax.plot(path[:, 0], path[:, 1], "-", color=colour, lw=1.0)
        ax.plot(flaw.pixels[:, 0], flaw.pixels[:, 1], ".", color=colour, ms=5)
        ax.text(*flaw.pixels[0] + [6, -6], str(flaw.id), color=colour, fontsize=9)
    ax.set_xlim(0, w - 1)
    ax.set_ylim(h - 1, 0)
    ax.set_title("flaw trajectories through the sequence (line: projection of the 3-D "
                 "point in every frame; dots: detections)", fontsize=9)
    ax.set_axis_off()
    return fig


def positions_figure(result, volume, truth_positions=None):
    """The flaws' 3-D positions in the casting volume: top view (X, Y) and side view (r, Z).

    Parameters
    ----------
    result : InspectionResult
    volume : Box or Cylinder
        Drawn as its outline, mm.
    truth_positions : array_like, (T, 3), optional
        True flaw centres, casting coordinates, mm (circles).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _new_figure(9.0, 4.0)
    top, side = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    p = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    if isinstance(volume, Box):
        lo, hi = np.array(volume.lower), np.array(volume.upper)
        top.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], "k-")
        cx, cy = 0.0, 0.0  # the manipulator's axis
        side.plot([0, np.hypot(*np.maximum(abs(lo[:2]), abs(hi[:2])))], [lo[2], lo[2]], "k-")
        side.plot([0, np.hypot(*np.maximum(abs(lo[:2]), abs(hi[:2])))], [hi[2], hi[2]], "k-")
    else:
        t = np.linspace(0, 2 * np.pi, 200)
        cx, cy = volume.centre
        top.plot(cx + volume.radius * np.cos(t), cy + volume.radius * np.sin(t), "k-")
        if volume.inner_radius > 0:
            top.plot(cx + volume.inner_radius * np.cos(t), cy + volume.inner_radius * np.sin(t),
                     "k:")
        side.plot([volume.inner_radius, volume.radius, volume.radius, volume.inner_radius,
                   volume.inner_radius], [volume.z_min, volume.z_min, volume.z_max,
                                          volume.z_max, volume.z_min], "k-")
    radius = np.hypot(p[:, 0] - cx, p[:, 1] - cy)
    top.plot(p[:, 0], p[:, 1], "r+", ms=10, label="flaws")
    side.plot(radius, p[:, 2], "r+", ms=10)
    for flaw, r in zip(result.flaws, radius, strict=True):
        top.text(flaw.position_mm[0] + 4, flaw.position_mm[1] + 4, str(flaw.id), fontsize=8)
        side.text(r + 3, flaw.position_mm[2] + 2, str(flaw.id), fontsize=8)
    if truth_positions is not None and len(truth_positions):
        t3 = np.asarray(truth_positions).reshape(-1, 3)
        top.plot(t3[:, 0], t3[:, 1], "go", mfc="none", label="truth")
        side.plot(np.hypot(t3[:, 0] - cx, t3[:, 1] - cy), t3[:, 2], "go", mfc="none")
    top.set_aspect("equal")
    top.set_xlabel("X (mm)")
    top.set_ylabel("Y (mm)")
    top.legend(fontsize=8)
    top.set_title("top view (casting coordinates)", fontsize=9)
    side.set_xlabel("distance from the axis (mm)")
    side.set_ylabel("Z (mm)")
    side.set_title("side view", fontsize=9)
    return fig


def _size(flaw) -> str:
    """A flaw's equivalent diameter and its spread over the views, or why there is none."""
    if not np.isfinite(flaw.size_mm):
        return "not measured"
    return f"{flaw.size_mm:.1f} ± {flaw.size_spread_mm:.1f}"


def _table(rows: list[list], header: list[str]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
                   for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def inspection_report_html(series, result, *, volume, evaluation=None,
                           truth_positions=None, views: int = 4) -> str:
    """The report as an HTML string (see :func:`write_inspection_report`).

    Parameters
    ----------
    series : GDXraySeries
    result : InspectionResult
    volume : Box or Cylinder
        The casting volume inspected.
    evaluation : list of dict, optional
        :func:`~epiray.inspection.evaluation.evaluate_series` rows, shown with the misses.
    truth_positions : array_like, (T, 3), optional
        True flaw centres, casting coordinates, mm.
    views : int
        Views in the detections figure, spread over the frames with detections (over all
        frames when fewer have them).

    Returns
    -------
    str
    """
    frames = result.frames
    with_flaws = [f for f in frames if len(result.detections[f])]
    pick = with_flaws if len(with_flaws) >= views else frames
    shown = [pick[int(i)] for i in np.linspace(0, len(pick) - 1, min(views, len(pick)))]
    truth = ({f: series.ground_truth(f) for f in frames} if series.has_ground_truth
             else None)
    parts = [f"<h1>Inspection of {html.escape(series.name)}</h1>",
             f"<p>{len(frames)} frames; {sum(len(v) for v in result.single_view.values())} "
             f"potential flaws in single views; {len(result.flaws)} flaws tracked; "
             f"time {sum(result.timings.values()):.2f} s.</p>"]
    if result.messages:
        parts.append("<ul>" + "".join(f"<li>{html.escape(m)}</li>" for m in result.messages)
                     + "</ul>")
    if evaluation:
        parts.append("<h2>Evaluation</h2>" + _table(
            [[r["result"], r["level"], r["truth"], r["found"], f"{r['recall']:.3f}",
              r["output"], r["correct"], f"{r['precision']:.3f}"] for r in evaluation],
            ["result", "level", "truth", "found", "recall", "output", "correct",
             "precision"]))
        missed = [describe_miss(m) for r in evaluation for m in r.get("missed", [])]
        if missed:
            parts.append("<p>Missed, and what came closest:</p><ul>"
                         + "".join(f"<li>{html.escape(m)}</li>" for m in missed) + "</ul>")
    parts.append("<h2>Flaws</h2>" + _table(
        [[f.id, ", ".join(f"{v:.1f}" for v in f.position_mm),
          ", ".join(f"{v:.1f}" for v in f.position_sigma_mm), _size(f),
          f"{f.frames[0]}-{f.frames[-1]}", len(f.frames), len(f.predicted_frames),
          f"{f.reprojection_rms_px:.2f}", f"{f.score:.1f}"]
         for f in result.flaws],
        ["id", "position (mm)", "std. dev. X, Y, Z (mm)", "size (mm)", "frames", "views",
         "predicted in gaps", "RMS residual (px)", "score"]))
    refused = result.refused()
    if refused:
        shown_refused = refused[:REFUSED_SHOWN]
        parts.append(f"<h2>Refused tracks ({len(shown_refused)} strongest of {len(refused)})"
                     "</h2>" + _table(
                         [[", ".join(f"{v:.1f}" for v in t.position),
                           f"{frames[t.views.min()]}-{frames[t.views.max()]}", len(t.views),
                           f"{t.score:.1f}", t.reason] for t in shown_refused],
                         ["position (mm)", "frames", "views", "score", "why refused"]))
    figures = [("Detections (yellow: single view, red: tracked, dotted where predicted in a "
                "gap, green dashed: truth)",
                detections_figure(series, result, shown, truth))]
    # The view pair (4 views apart) in which most flaws are matched.
    pairs = [(sum(f in fl.frames and g in fl.frames for fl in result.flaws), f, g)
             for f, g in zip(frames, frames[4:], strict=False)]
    best = max(pairs, default=(0, None, None))
    pair = best[1:] if best[0] else None
    if pair:
        figures.append(("Epipolar curves through matched flaws",
                        epipolar_figure(series, result, volume, *pair)))
    if result.flaws:
        figures.append(("Trajectories", trajectory_figure(series, result, shown[0])))
        figures.append(("3-D positions inside the casting",
                        positions_figure(result, volume, truth_positions)))
    for title, fig in figures:
        parts.append(f"<h2>{html.escape(title)}</h2>"
                     f'<img src="data:image/png;base64,{_figure_png(fig)}" alt="{title}">')
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 8px}"
             "img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>epiray inspection "
            f"{html.escape(series.name)}</title><style>{style}</style></head><body>"
            + "\n".join(parts) + "</body></html>\n")


def write_inspection_report(path, series, result, *, volume=None) -> None:
    """Write the HTML report of an inspection atomically.

    Parameters
    ----------
    path : path
        The .html file.
    series : GDXraySeries
    result : InspectionResult
    volume : Box or Cylinder, optional
        Default: the one the result was checked against (``result.volume``), else the
        series' (:func:`epiray.inspection.series.series_volume`).

    Where the series has ground truth (``ground_truth.txt``), the report shows the
    evaluation against it; where it has ``flaws.json``, the true 3-D positions too.
    """
    from ..inspection.evaluation import evaluate_series
    from ..inspection.series import series_volume
    from ..io.flaws import FLAWS_FILE, read_flaws
    from ..io.results import results_to_dict

    if volume is None:
        volume = result.volume
    if volume is None:
        volume, _ = series_volume(series)
    evaluation = truth_positions = None
    if series.has_ground_truth:
        document = results_to_dict(result)
        document["single_view_detections"] = results_to_dict(result, mode="single-view")[
            "detections"]
        evaluation = evaluate_series(document, series)
    flaws_file = Path(series.path) / FLAWS_FILE
    if flaws_file.is_file():
        truth_positions = np.array([r["position_mm"] for r in read_flaws(flaws_file)])
    text = inspection_report_html(series, result, volume=volume, evaluation=evaluation,
                                  truth_positions=truth_positions)
    write_text_atomic(path, text)
