"""The seed figure: points in one view, their epipolar curves and lines in another."""

from __future__ import annotations

import numpy as np

from ..geometry import (
    ProjectionModel,
    epipolar_curve,
    epipolar_lines,
    fundamental_matrix,
)


def clip_lines_to_image(lines: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """End points of lines ``a x + b y + c = 0`` inside a ``(width, height)`` image.

    Parameters
    ----------
    lines : ndarray, shape (N, 3)
    size : (int, int)

    Returns
    -------
    ndarray, shape (N, 2, 2)
        Two end points per line; NaN for lines that miss the image.

    Examples
    --------
    >>> clip_lines_to_image(np.array([[0.0, 1.0, -5.0]]), (10, 10)).tolist()
    [[[0.0, 5.0], [9.0, 5.0]]]
    """
    w, h = size[0] - 1.0, size[1] - 1.0
    out = np.full((len(lines), 2, 2), np.nan)
    for i, (a, b, c) in enumerate(np.asarray(lines, float)):
        hits = []
        if abs(b) > 1e-12:
            hits += [(x, -(a * x + c) / b) for x in (0.0, w)]
        if abs(a) > 1e-12:
            hits += [(-(b * y + c) / a, y) for y in (0.0, h)]
        inside = [p for p in hits if -1e-9 <= p[0] <= w + 1e-9 and -1e-9 <= p[1] <= h + 1e-9]
        if len(inside) >= 2:
            inside = sorted(set((round(x, 9), round(y, 9)) for x, y in inside))
            out[i] = [inside[0], inside[-1]]
    return out


def epipolar_figure(model: ProjectionModel, pose_a, pose_b, points_a, image_a=None,
                    image_b=None, *, size=(768, 572), labels=("view a", "view b"),
                    linear_model=None, points_b=None):
    """Draw points in view a and their epipolar curves (and linear-model lines) in view b.

    Parameters
    ----------
    model : ProjectionModel
        The (distorted) model whose epipolar curves are drawn.
    pose_a, pose_b : Pose
    points_a : ndarray, shape (N, 2)
        Pixels in view a.
    image_a, image_b : ndarray, optional
        Grey images to draw on (a blank field otherwise).
    size : (int, int)
        ``(width, height)`` of a blank field.
    labels : (str, str)
        Panel titles.
    linear_model : LinearModel, optional
        Whose epipolar lines are drawn too (default: ``model.linearized`` over the image).
    points_b : ndarray, shape (M, 2), optional
        Known matches in view b, drawn as crosses.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    if image_a is not None:
        size = (image_a.shape[1], image_a.shape[0])
    blank = np.full((size[1], size[0]), 235, np.uint8)
    linear = linear_model or model.linearized(image_size=size)
    curves = epipolar_curve(model, pose_a, pose_b, points_a, n=400)
    f_lin = fundamental_matrix(linear.projection_matrix(pose_a), linear.projection_matrix(pose_b))
    segments = clip_lines_to_image(epipolar_lines(f_lin, points_a), size)

    fig = Figure(figsize=(13, 5.2), layout="constrained")
    axes = fig.subplots(1, 2)
    colours = [matplotlib.colormaps["tab10"](i % 10) for i in range(len(points_a))]
    for ax, image, title in zip(axes, (image_a, image_b), labels, strict=True):
        ax.imshow(blank if image is None else image, cmap="gray", vmin=0,
                  vmax=255 if image is None or image.dtype == np.uint8 else None)
        ax.set_title(title)
        ax.set_xlim(-0.5, size[0] - 0.5)
        ax.set_ylim(size[1] - 0.5, -0.5)
        ax.set_xlabel("x (column, px)")
        ax.set_ylabel("y (row, px)")
    for i, (p, colour) in enumerate(zip(points_a, colours, strict=True)):
        axes[0].plot(*p, "+", color=colour, ms=14, mew=2)
        axes[0].annotate(str(i + 1), p, xytext=(6, 6), textcoords="offset points",
                         color=colour, fontsize=11, weight="bold")
        axes[1].plot(curves[i, :, 0], curves[i, :, 1], "-", color=colour, lw=1.6,
                     label="epipolar curve (hyperbolic)" if i == 0 else None)
        axes[1].plot(segments[i, :, 0], segments[i, :, 1], "--", color=colour, lw=1.0,
                     label="epipolar line (linear model)" if i == 0 else None)
    if points_b is not None and len(points_b):
        axes[1].plot(points_b[:, 0], points_b[:, 1], "x", color="red", ms=9, mew=2,
                     label="true match (ground truth)")
    if len(points_a):
        axes[1].legend(loc="lower right", fontsize=8)
    return fig
