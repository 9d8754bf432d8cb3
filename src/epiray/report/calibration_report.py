"""Figures and the HTML report of a plate calibration (residual vectors, model comparison)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from ..io.atomic import write_text_atomic


def residual_figure(calibration, *, image_size=None, kinds=None):
    """Residual vectors over the image, one panel per fitted model.

    Parameters
    ----------
    calibration : PlateCalibration
    image_size : tuple of int, optional
        ``(width, height)`` for the axes; by default the extent of the holes.
    kinds : sequence of str, optional
        Models to show; by default every fitted one.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> # fig = residual_figure(calibrate_plate(image, spec)); fig.savefig("res.png")
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    kinds = list(kinds or calibration.fits)
    fig = Figure(figsize=(5.2 * len(kinds), 4.4), layout="constrained")
    pixels = calibration.holes.pixel
    if image_size is None:
        image_size = (float(pixels[:, 0].max() + 20), float(pixels[:, 1].max() + 20))
    for k, kind in enumerate(kinds):
        fit = calibration.fits[kind]
        ax = fig.add_subplot(1, len(kinds), k + 1)
        r = fit.residuals
        length = np.linalg.norm(r, axis=1)
        scale = 40.0 / max(float(np.percentile(length, 95)), 1e-9)  # 95th pct -> 40 px
        quiver = ax.quiver(pixels[:, 0], pixels[:, 1], r[:, 0] * scale, -r[:, 1] * scale,
                           length, angles="xy", scale_units="xy", scale=1, cmap="viridis",
                           width=0.004)
        fig.colorbar(quiver, ax=ax, shrink=0.8, label="residual (px)")
        ax.set_xlim(0, image_size[0])
        ax.set_ylim(image_size[1], 0)
        ax.set_aspect("equal")
        ax.set_title(f"{kind}: RMS {fit.rms:.3f} px, max {fit.max:.3f} px\n"
                     f"(arrows x{scale:.0f})", fontsize=10)
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
    return fig


def _figure_png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _table(rows, header) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>"
                   for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _unsharpness(calibration) -> str:
    """The system's blur measured on the holes, as a sentence (or why there is none)."""
    u = calibration.unsharpness
    if u is None or not u.measured:
        return "The system's blur could not be measured on the holes."
    return (f"System blur measured on the {u.holes} most central holes: sigma "
            f"{u.sigma_px:.2f} &plusmn; {u.spread_px:.2f} px (<code>epiray inspect --blur</code>).")


def calibration_report_html(calibration, *, image_size=None) -> str:
    """The HTML text of a calibration report (self-contained, figure embedded as PNG).

    Parameters
    ----------
    calibration : PlateCalibration
    image_size : tuple of int, optional
        ``(width, height)`` of the residual figure's axes, px (:func:`residual_figure`).

    Returns
    -------
    str
    """
    fig = residual_figure(calibration, image_size=image_size)
    compare = [(k, f"{f.rms:.4f}", f"{f.max:.4f}", f"{f.statistics()['rms_inliers_px']:.4f}",
                int(f.outliers.sum()), len(f.residuals)) for k, f in calibration.fits.items()]
    params = []
    for name, p in calibration.fit.parameters.items():
        if "value" not in p or not isinstance(p["value"], float):
            continue
        std = "fixed" if p.get("fixed") else f"{p['std']:.3g}"
        params.append((name, f"{p['value']:.7g}", std, p["unit"]))
        if len(params) >= 12 and calibration.kind != "hyperbolic":
            break
    pose = calibration.plate_pose.to_manipulator()
    pose_rows = [(n, f"{v:.5g}") for n, v in zip(
        ("tx mm", "ty mm", "tz mm", "wx rad", "wy rad", "wz rad"), pose, strict=True)]
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in calibration.notes)
    images = "".join(f"<li>{html.escape(str(i['path']))}: sha256 {i['sha256'][:16]}…</li>"
                     for i in calibration.images)
    return f"""<!doctype html><html><head><meta charset="utf-8">
<title>epiray calibration</title><style>
body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}} img{{max-width:100%}}
</style></head><body>
<h1>Plate calibration ({html.escape(calibration.kind)} model)</h1>
<p>{len(calibration.holes)} holes used of {calibration.detected} detected
({calibration.unindexed} off the grid); predicted centroid noise
{calibration.centroid_std:.4f} px per coordinate. {_unsharpness(calibration)}</p>
<h2>Models compared</h2>{_table(compare, ("model", "RMS px", "max px", "RMS without outliers px",
                                      "outliers", "holes"))}
<img src="data:image/png;base64,{_figure_png(fig)}" alt="residual vectors">
<h2>Parameters</h2>{_table(params, ("name", "value", "std", "unit"))}
<h2>Plate pose</h2>{_table(pose_rows, ("", "value"))}
<h2>Notes</h2><ul>{notes}</ul><h2>Images</h2><ul>{images}</ul>
</body></html>
"""


def write_calibration_report(path, calibration, *, image_size=None) -> None:
    """Write the HTML report atomically.

    Parameters
    ----------
    path : str or Path
    calibration : PlateCalibration
    image_size : tuple of int, optional
    """
    path = Path(path)
    text = calibration_report_html(calibration, image_size=image_size)
    write_text_atomic(path, text)
