"""calib.json and HyperbolicModel.txt round trips; the ``epiray calibrate`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import epiray.cli.calibrate  # noqa: F401  (registers the command)
import epiray.cli.commands  # noqa: F401  (the other commands: a group, not one command)
from epiray import HyperbolicModel, Pose
from epiray.calibration import PlateSpec, calibrate_plate
from epiray.calibration.synthetic import synthetic_plate_image
from epiray.cli._app import app
from epiray.io.calibration_file import (
    export_hyperbolic_model,
    import_hyperbolic_model,
    load_calibration,
    save_calibration,
)
from epiray.io.images import write_image

TRUTH = HyperbolicModel.c0001()
SPEC = PlateSpec(12.0, 21, 29)
POSE = Pose.from_manipulator(1.0, 2.0, 800.0, 0.02, 0.01, -0.03)


@pytest.fixture(scope="module")
def plate_png(tmp_path_factory):
    sim = synthetic_plate_image(TRUTH, POSE, SPEC, missing=0.05, dust=2, seed=11)
    path = tmp_path_factory.mktemp("plate") / "plate.png"
    write_image(path, sim.image)
    return path


@pytest.fixture(scope="module")
def calibration(plate_png):
    from epiray.io.images import read_image

    return calibrate_plate(read_image(plate_png), SPEC, plate_distance=800.0,
                           source=str(plate_png))


def test_calib_json_round_trip(tmp_path, calibration):
    path = tmp_path / "calib.json"
    save_calibration(path, calibration)
    loaded = load_calibration(path)
    assert np.allclose(loaded.model.parameters, calibration.model.parameters, rtol=0, atol=0)
    assert np.allclose(loaded.plate_pose.as_matrix(), calibration.plate_pose.as_matrix())
    assert np.array_equal(loaded.holes.grid, calibration.holes.grid)
    assert np.array_equal(loaded.holes.pixel, calibration.holes.pixel)
    assert np.allclose(loaded.holes.residual, calibration.holes.residual)
    data = json.loads(path.read_text())
    assert data["model_type"] == "hyperbolic"
    assert data["parameters"]["kx"]["unit"] == "px/mm"
    assert data["parameters"]["f"]["fixed"] and data["parameters"]["plate_tz"]["fixed"]
    assert len(data["covariance"]["names"]) == len(data["covariance"]["matrix"]) == 12
    assert len(data["images"][0]["sha256"]) == 64
    hole = data["holes"][0]
    assert set(hole) == {"pixel", "grid", "plate_mm", "residual", "outlier"}
    # The residuals stored are observed minus modelled, recomputable from the file alone.
    again = loaded.holes.pixel - loaded.model.project(loaded.holes.plate_mm, loaded.plate_pose)
    assert np.allclose(again, loaded.holes.residual, atol=1e-9)


@pytest.mark.parametrize("kind", ["cubic", "linear"])
def test_other_models_round_trip(tmp_path, plate_png, kind):
    from epiray.io.images import read_image

    cal = calibrate_plate(read_image(plate_png), SPEC, model=kind, plate_distance=800.0)
    save_calibration(tmp_path / "c.json", cal)
    loaded = load_calibration(tmp_path / "c.json")
    assert type(loaded.model) is type(cal.model)
    pts = loaded.holes.plate_mm
    assert np.allclose(loaded.model.project(pts, loaded.plate_pose),
                       cal.model.project(pts, cal.plate_pose), atol=1e-9)


def test_hyperbolic_model_txt_round_trip(tmp_path, c0001_path, calibration):
    path = tmp_path / "HyperbolicModel.txt"
    export_hyperbolic_model(path, calibration)
    back = import_hyperbolic_model(path)
    assert np.allclose(back.parameters, calibration.model.parameters, rtol=1e-7)
    shipped = import_hyperbolic_model(c0001_path / "HyperbolicModel.txt")
    assert np.allclose(shipped.parameters, TRUTH.parameters, rtol=1e-7)
    assert load_calibration(c0001_path / "HyperbolicModel.txt").plate_pose is None


def test_bad_calibration_files(tmp_path):
    (tmp_path / "x.json").write_text("{\"format\": \"something\"}")
    with pytest.raises(ValueError, match="not an epiray calibration"):
        load_calibration(tmp_path / "x.json")
    (tmp_path / "y.json").write_text("not json")
    with pytest.raises(ValueError, match="not a JSON"):
        load_calibration(tmp_path / "y.json")
    with pytest.raises(OSError, match="no such"):
        load_calibration(tmp_path / "missing.json")


def test_cli_writes_calibration_and_report(tmp_path, plate_png):
    out, report, txt = tmp_path / "calib.json", tmp_path / "calib.html", tmp_path / "HM.txt"
    result = CliRunner().invoke(app, [
        "calibrate", str(plate_png), "--pitch", "12", "--rows", "21", "--cols", "29",
        "--plate-distance", "800", "-o", str(out), "--report", str(report),
        "--export-gdxray", str(txt)])
    assert result.exit_code == 0, result.output
    cal = load_calibration(out)
    assert abs(cal.model.kx - TRUTH.kx) < 1e-3
    html = report.read_text()
    assert "data:image/png;base64," in html and "linear" in html and "cubic" in html
    assert np.allclose(import_hyperbolic_model(txt).parameters, cal.model.parameters,
                       rtol=1e-7)


@pytest.mark.parametrize("make, message", [
    (lambda: np.full((572, 768), 255, np.uint8), "saturated"),
    (lambda: np.random.default_rng(0).integers(90, 110, (572, 768)).astype(np.uint8),
     "hole"),
])
def test_cli_refuses_bad_images_and_writes_nothing(tmp_path, make, message):
    image = tmp_path / "bad.png"
    write_image(image, make())
    out = tmp_path / "calib.json"
    result = CliRunner().invoke(app, ["calibrate", str(image), "--pitch", "12", "-o",
                                      str(out), "--report", str(tmp_path / "r.html")])
    assert result.exit_code != 0
    assert isinstance(result.exception, ValueError)
    assert message in str(result.exception) and str(image) in str(result.exception)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.png"]


def test_cli_checks_every_output_before_the_work(tmp_path, plate_png):
    (tmp_path / "reports").mkdir()
    out = tmp_path / "calib.json"
    result = CliRunner().invoke(app, ["calibrate", str(plate_png), "--pitch", "12", "-o",
                                      str(out), "--report", str(tmp_path / "reports")])
    assert isinstance(result.exception, OSError)
    assert "reports: is a folder" in str(result.exception)
    assert not out.exists()  # before: calib.json written, then the report failed


def test_cli_refuses_a_plate_with_too_few_holes(tmp_path):
    small = PlateSpec(12.0, 5, 5)
    sim = synthetic_plate_image(TRUTH, POSE, small, missing=0.0, dust=0, seed=2)
    write_image(tmp_path / "small.png", sim.image)
    result = CliRunner().invoke(app, ["calibrate", str(tmp_path / "small.png"), "--pitch",
                                      "12", "-o", str(tmp_path / "c.json")])
    assert "too few holes" in str(result.exception)
    assert not (tmp_path / "c.json").exists()
