"""``epiray simulate ...``: thin commands that write readable outputs or refuse bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from epiray import load_gdxray
from epiray.cli import simulate  # noqa: F401  (registers the command group)
from epiray.cli._app import app
from epiray.io import read_image

runner = CliRunner()


def test_plate_command(tmp_path):
    out = tmp_path / "plate.png"
    result = runner.invoke(app, ["simulate", "plate", "-o", str(out), "--rows", "9", "--cols",
                                 "11", "--bits", "16", "--noise-free"])
    assert result.exit_code == 0, result.output
    image = read_image(out)
    assert image.shape == (572, 768) and image.dtype == np.uint16
    truth = json.loads(out.with_suffix(".json").read_text())
    assert len(truth["hole_centres_mm"]) == 99 and truth["model"]["type"] == "hyperbolic"


def test_wheel_command(tmp_path):
    out = tmp_path / "wheel"
    result = runner.invoke(app, ["simulate", "wheel", "--out", str(out), "--frames", "2",
                                 "--flaws", "1", "--seed", "2"])
    assert result.exit_code == 0, result.output
    series = load_gdxray(out)
    assert series.frames == [1, 2] and series.has_ground_truth
    assert (out / "flaws.json").exists()


def test_bad_input_is_refused(tmp_path):
    result = runner.invoke(app, ["simulate", "plate", "-o", str(tmp_path / "p.png"),
                                 "--hole", "12"])
    assert isinstance(result.exception, ValueError)
    assert "smaller than the pitch" in str(result.exception)
    assert not (tmp_path / "p.png").exists()
    result = runner.invoke(app, ["simulate", "wheel", "--out", str(tmp_path / "w"),
                                 "--size-min", "-1"])
    assert isinstance(result.exception, ValueError)
    assert not (tmp_path / "w").exists()


def test_superimpose_command(c0001_path, tmp_path):
    out = tmp_path / "sup"
    result = runner.invoke(app, ["simulate", "superimpose", str(c0001_path), "--out", str(out),
                                 "--flaws", "2", "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert len(json.loads((out / "flaws.json").read_text())) == 2


@pytest.mark.parametrize("frame", [1])
def test_compare_command(c0001_path, tmp_path, frame):
    out = tmp_path / "cmp.png"
    result = runner.invoke(app, ["simulate", "compare", str(c0001_path), "--frame", str(frame),
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert read_image(out).shape == (572, 768 * 2 + 8)
