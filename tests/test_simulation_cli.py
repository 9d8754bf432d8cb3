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


def test_plate_command_with_marker_missing_holes_and_dust(tmp_path):
    out = tmp_path / "plate.png"
    result = runner.invoke(app, ["simulate", "plate", "-o", str(out), "--rows", "9", "--cols",
                                 "11", "--missing", "0.2", "--dust", "5", "--dust-size", "1",
                                 "2", "--supersample", "2", "--marker", "--seed", "3"])
    assert result.exit_code == 0, result.output
    truth = json.loads(out.with_suffix(".json").read_text())
    present = np.array(truth["hole_present"]).reshape(9, 11)
    diameters = np.array(truth["hole_diameters_mm"]).reshape(9, 11)
    assert 0.6 * 99 < present.sum() < 0.95 * 99
    # the L marker: (i, j) = (0, 0), (1, 0), (2, 0), (0, 1) at the centre hole (row 4, col 5)
    assert np.argwhere(diameters > 4.0).tolist() == [[4, 5], [4, 6], [4, 7], [5, 5]]
    assert present[4, 5:8].all() and present[5, 5]
    assert len(truth["dust"]["centres_mm"]) == 5 and truth["supersample"] == 2
    assert read_image(out).shape == (572, 768)
    dust_px = np.array(truth["dust"]["pixels"])
    seen = np.isfinite(dust_px).all(axis=1)
    assert seen.any()
    # plain run of the same plate: the dust darkens the image where it lies
    plain = tmp_path / "plain.png"
    runner.invoke(app, ["simulate", "plate", "-o", str(plain), "--rows", "9", "--cols", "11",
                        "--missing", "0.2", "--supersample", "2", "--marker", "--seed", "3",
                        "--noise-free"])
    dusty = tmp_path / "dusty.png"
    runner.invoke(app, ["simulate", "plate", "-o", str(dusty), "--rows", "9", "--cols", "11",
                        "--missing", "0.2", "--dust", "5", "--dust-size", "1", "2",
                        "--supersample", "2", "--marker", "--seed", "3", "--noise-free"])
    a, b = read_image(plain).astype(int), read_image(dusty).astype(int)
    cols, rows = np.rint(dust_px[seen]).astype(int).T
    assert (a[rows, cols] - b[rows, cols] > 10).all()
    assert (a != b).mean() < 0.01
    result = runner.invoke(app, ["simulate", "plate", "-o", str(out), "--rows", "8",
                                 "--marker"])
    assert result.exit_code != 0 and "odd" in str(result.exception)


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
    # By default the flaws are blurred by the simulated system's unsharpness (1.5 px), as
    # real ones are; --blur 0 adds them sharp.
    records = json.loads((out / "flaws.json").read_text())
    name = f"C0001_{records[0]['frames'][len(records[0]['frames']) // 2]:04d}.png"
    images = {}
    for blur in ("1.5", "0"):
        result = runner.invoke(app, ["simulate", "superimpose", str(c0001_path), "--out",
                                     str(tmp_path / blur), "--flaws", "2", "--seed", "3",
                                     "--blur", blur])
        assert result.exit_code == 0, result.output
        images[blur] = read_image(tmp_path / blur / name)
    np.testing.assert_array_equal(read_image(out / name), images["1.5"])
    assert (images["0"] != images["1.5"]).any()


@pytest.mark.parametrize("frame", [1])
def test_compare_command(c0001_path, tmp_path, frame):
    out = tmp_path / "cmp.png"
    result = runner.invoke(app, ["simulate", "compare", str(c0001_path), "--frame", str(frame),
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert read_image(out).shape == (572, 768 * 2 + 8)
