"""``epiray calibrate``: an imaging model from one X-ray image of a hole plate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from ._app import app, console
from .output import check_output_paths


@app.command()
def calibrate(
    plate_image: Path = typer.Argument(..., help="X-ray image of the hole plate (PNG/TIFF)."),
    pitch: float = typer.Option(..., "--pitch", help="Hole spacing, mm."),
    output: Path = typer.Option(..., "-o", "--output", help="calib.json to write."),
    model: str = typer.Option("hyperbolic", "--model",
                              help="hyperbolic | cubic | linear"),
    source_distance: float = typer.Option(883.82366, "--source-distance",
                                          help="Source-to-intensifier distance f, mm."),
    plate_distance: float | None = typer.Option(None, "--plate-distance",
                                         help="Source-to-plate distance, mm (fixes the "
                                              "scale; fitted when omitted)."),
    plate_angle: float | None = typer.Option(None, "--plate-angle",
                                      help="Known rotation of the plate about the beam, "
                                           "degrees (fixes it; fitted when omitted)."),
    rows: int | None = typer.Option(None, "--rows", help="Hole rows of the plate."),
    cols: int | None = typer.Option(None, "--cols", help="Hole columns of the plate."),
    no_marker: bool = typer.Option(False, "--no-marker",
                                   help="The plate has no L marker of large holes."),
    polarity: str = typer.Option("auto", "--polarity", help="auto | bright | dark holes."),
    report: Path | None = typer.Option(None, "--report", help="HTML report to write."),
    gdxray: Path | None = typer.Option(None, "--export-gdxray",
                                help="Also write the model as HyperbolicModel.txt."),
) -> None:
    """Detect the holes, index the grid, fit the model, write calib.json (and a report)."""
    from ..calibration import PlateSpec, calibrate_plate
    from ..io.calibration_file import export_hyperbolic_model, save_calibration
    from ..io.images import read_image

    check_output_paths(output, report, gdxray)
    image = read_image(plate_image)
    spec = PlateSpec(pitch, rows=rows, cols=cols, marker=None if no_marker else
                     PlateSpec.__dataclass_fields__["marker"].default)
    try:
        cal = calibrate_plate(image, spec, model=model, source_distance=source_distance,
                              plate_distance=plate_distance, polarity=polarity,
                              plate_angle=None if plate_angle is None else
                              float(np.radians(plate_angle)),
                              source=str(plate_image))
    except ValueError as error:
        raise ValueError(f"{plate_image}: {error}") from None
    if gdxray is not None and cal.kind != "hyperbolic":
        raise ValueError("--export-gdxray needs --model hyperbolic")
    # Everything is computed before anything is written; each file is written atomically.
    save_calibration(output, cal)
    if gdxray is not None:
        export_hyperbolic_model(gdxray, cal.model)
    if report is not None:
        from ..report.calibration_report import write_calibration_report

        write_calibration_report(report, cal, image_size=image.shape[::-1])
    for kind, fit in cal.fits.items():
        stats = fit.statistics()
        console.print(f"{kind:>10}: RMS {fit.rms:.4f} px, max {fit.max:.4f} px; without "
                      f"{stats['outliers']} outlier(s) RMS {stats['rms_inliers_px']:.4f} px")
    console.print(f"{len(cal.holes)} holes used of {cal.detected} detected; wrote {output}")
    if cal.unsharpness is not None and cal.unsharpness.measured:
        console.print(f"system blur on the {cal.unsharpness.holes} most central holes: sigma "
                      f"{cal.unsharpness.sigma_px:.2f} px (epiray inspect --blur)",
                      highlight=False)
    for note in cal.notes:
        console.print(f"note: {note}", highlight=False)
