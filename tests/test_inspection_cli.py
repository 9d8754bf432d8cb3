"""``epiray inspect`` / ``epiray evaluate`` and results.json on a small synthetic series."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import typer

import epiray.cli.inspect  # noqa: F401  (registers the commands until commands.py does)
from cli_helpers import run_cli
from epiray.inspection.series import VOLUME_FILE as VOLUME
from epiray.io.gdxray import RESPONSE_FILE as RESPONSE
from epiray.io.gdxray import (
    write_ground_truth,
    write_hyperbolic_model,
    write_manipulator_positions,
)
from epiray.io.images import write_image
from epiray.io.results import detections_by_frame, read_results, write_results
from inspection_synth import TRUE_POINTS, synthetic_sequence


def _write_series(folder, n_frames=8, step_deg=5.0):
    images, poses, model, truth = synthetic_sequence(n_frames=n_frames, seed=11,
                                                     step_deg=step_deg)
    folder.mkdir()
    for frame, image in images.items():
        write_image(folder / f"T0001_{frame:04d}.png", image)
    write_hyperbolic_model(folder / "HyperbolicModel.txt", model)
    write_manipulator_positions(folder / "ManipulatorPosition.txt",
                                [poses[f] for f in sorted(poses)])
    write_ground_truth(folder / "ground_truth.txt", truth)
    (folder / "casting_volume.json").write_text(
        json.dumps({"cylinder": {"radius": 230.0, "z_min": -90.0, "z_max": 50.0}}))
    return folder


@pytest.fixture(scope="module")
def series_dir(tmp_path_factory):
    return _write_series(tmp_path_factory.mktemp("inspect") / "T0001")


def test_inspect_then_evaluate(series_dir, tmp_path, capsys):
    out = tmp_path / "results.json"
    report = tmp_path / "report.html"
    code, stdout, stderr = run_cli(["inspect", series_dir, "-o", out, "--report", report],
                                   capsys)
    assert code == 0, stderr
    assert "frames/s" in stdout
    assert "size (mm)" in stdout and "depth sigma (mm)" in stdout  # the table of flaws
    doc = read_results(out)
    assert doc["mode"] == "tracked" and len(doc["flaws"]) == 3
    flaw = doc["flaws"][0]
    assert set(flaw) >= {"id", "position_mm", "frames", "reprojection_rms_px", "score",
                         "position_sigma_mm", "predicted_frames"}
    assert all(0 < s < 20 for s in flaw["position_sigma_mm"])
    # No flaw-free references (no symmetry declared): no size is measured.
    assert flaw["size_mm"] is None and flaw["size_spread_mm"] is None
    assert doc["references"] == [] and "references from" not in stdout
    assert all(set(d) == {"frame", "box", "flaw", "predicted"} for d in doc["detections"])
    # A predicted box is one of its flaw's predicted frames, never one it is detected in.
    frames = {f["id"]: (set(f["frames"]), set(f["predicted_frames"])) for f in doc["flaws"]}
    assert all(d["frame"] in frames[d["flaw"]][1] if d["predicted"]
               else d["frame"] in frames[d["flaw"]][0] for d in doc["detections"])
    assert {d["flaw"] for d in doc["detections"]} == {1, 2, 3}
    assert "<img" in report.read_text()
    code, stdout, stderr = run_cli(["evaluate", out, series_dir], capsys)
    assert code == 0, stderr
    lines = [line for line in stdout.splitlines() if "│ boxes" in line]
    assert len(lines) == 2  # single view and tracked
    assert lines[1].count("1.000") == 2  # tracked recall and precision on this easy series
    assert "physical flaws" in stdout


def test_the_console_line_on_the_references():
    from types import SimpleNamespace

    from epiray.cli.inspect import _references_line

    notes = {1: {"copies": [15], "misalignment_px": 0.2, "tolerance_px": 0.89},
             2: {"copies": [16, 30], "misalignment_px": 0.3, "tolerance_px": 1.0},
             3: {"copies": [17], "misalignment_px": float("nan"), "tolerance_px": 1.0}}
    line = _references_line(SimpleNamespace(references=notes, frames=[1, 2, 3, 4]))
    assert line == ("references from symmetric copies in 3 of 4 views: copies off by "
                    "0.25 px (median), 1.00 px tolerated (median)")


def test_inspect_records_the_system_blur_it_was_given(series_dir, tmp_path, capsys):
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--blur", "0.8"], capsys)
    assert code == 0, stderr
    assert read_results(out)["parameters"]["system_blur_px"] == 0.8
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--blur", "-1"], capsys)
    assert code != 0 and "--blur" in stderr


def _missed_lines(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if line.startswith("missed ")]


def test_evaluate_names_what_came_closest_to_a_missed_flaw(series_dir, tmp_path, capsys):
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out], capsys)
    assert code == 0, stderr
    doc = read_results(out)
    assert all(t["reason"] and len(t["frames"]) >= 2 for t in doc["refused"])
    code, stdout, _ = run_cli(["evaluate", out, series_dir], capsys)
    assert code == 0 and _missed_lines(stdout) == []  # all three found
    # Take flaw 1 out of the results and list it as refused: evaluate names it, with the
    # median distance of its projections to the flaw's box centres.
    gone = doc["flaws"][0]
    doc["flaws"] = doc["flaws"][1:]
    doc["detections"] = [d for d in doc["detections"] if d["flaw"] != gone["id"]]
    doc["refused"] = [{"position_mm": gone["position_mm"], "frames": gone["frames"],
                       "score": 5.0, "reason": "a reason under test"}]
    write_results(out, doc)
    code, stdout, stderr = run_cli(["evaluate", out, series_dir], capsys)
    assert code == 0, stderr
    (line,) = _missed_lines(stdout)
    assert line.startswith("missed physical flaw ")
    assert f"{len(gone['frames'])} views, score 5.0: a reason under test" in line
    assert float(re.search(r"refused track, ([\d.]+) px away", line).group(1)) < 2.0
    # Against 3-D truth (flaws.json) the distance is in mm; with nothing left, nothing near.
    from epiray.io.flaws import write_flaws

    copy = tmp_path / "T0001"
    shutil.copytree(series_dir, copy)
    write_flaws(copy / "flaws.json", [{"id": i, "position_mm": p, "size_mm": [3, 3, 3]}
                                      for i, p in enumerate(TRUE_POINTS, start=1)])
    code, stdout, stderr = run_cli(["evaluate", out, copy], capsys)
    assert code == 0, stderr
    (line,) = _missed_lines(stdout)
    distance = float(re.search(r"refused track, ([\d.]+) mm away", line).group(1))
    expected = np.linalg.norm(np.subtract(gone["position_mm"], TRUE_POINTS), axis=1).min()
    assert distance == pytest.approx(expected, abs=0.01) and distance < 1.0
    doc["refused"] = []
    write_results(out, doc)
    code, stdout, _ = run_cli(["evaluate", out, copy], capsys)
    (line,) = _missed_lines(stdout)
    assert line.endswith("nothing tracked near it")


def test_evaluate_by_size_leaves_the_smaller_flaws_out(series_dir, tmp_path, capsys):
    """With flaws.json's equivalent diameters and boxes, ``--min-size`` leaves out the
    flaws under it and their boxes; without them it says what is missing."""
    from epiray import load_gdxray
    from epiray.io.flaws import write_flaws

    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out], capsys)
    assert code == 0, stderr
    copy = tmp_path / "T0001"
    shutil.copytree(series_dir, copy)
    series = load_gdxray(copy)
    records = []
    for i, point in enumerate(TRUE_POINTS, start=1):  # each flaw's box: the one around it
        frames, boxes = [], []
        for frame in series.frames:
            x, y = series.model.project(point, series.pose(frame))[0]
            inside = [b for b in series.ground_truth(frame)
                      if b[0] <= x <= b[2] and b[1] <= y <= b[3]]
            if inside:
                frames.append(frame)
                boxes.append(inside[0])
        records.append({"id": i, "position_mm": point, "size_mm": [3, 3, 3],
                        "equivalent_diameter_mm": 1.5 if i == 1 else 3.0, "frames": frames,
                        "boxes": boxes})
    write_flaws(copy / "flaws.json", records)
    total = sum(len(series.ground_truth(f)) for f in series.frames)
    code, stdout, stderr = run_cli(["evaluate", out, copy, "--min-size", "2"], capsys)
    assert code == 0, stderr
    tracked = next(line for line in stdout.splitlines() if "tracked" in line and "boxes" in line)
    cells = [c.strip() for c in tracked.split("│") if c.strip()]
    assert int(cells[2]) == total - len(records[0]["frames"])  # the truth boxes left
    assert cells[4] == "1.000" and cells[7] == "1.000"  # recall and precision
    flaw_row = next(line for line in stdout.splitlines() if "flaws (3-D)" in line)
    assert [c.strip() for c in flaw_row.split("│") if c.strip()][2:6] == ["2", "2", "1.000",
                                                                         "2"]
    assert ("only the flaws of 2 mm equivalent diameter and more count: 1 smaller flaw of "
            f"flaws.json left out, with {len(records[0]['frames'])} boxes") in stdout
    for record in records:
        del record["equivalent_diameter_mm"]
    write_flaws(copy / "flaws.json", records)
    code, stdout, stderr = run_cli(["evaluate", out, copy, "--min-size", "2"], capsys)
    assert code != 0 and "flaws.json: flaw 1 has no equivalent diameter" in stderr
    assert "Traceback" not in stderr


def test_single_view_mode(series_dir, tmp_path, capsys):
    out = tmp_path / "single.json"
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--single-view"], capsys)
    assert code == 0, stderr
    doc = read_results(out)
    assert doc["mode"] == "single-view" and doc["flaws"] == []
    assert doc["detections"] and all(d["flaw"] is None for d in doc["detections"])


def test_unreadable_and_odd_sized_frames_are_skipped(tmp_path, capsys):
    folder = _write_series(tmp_path / "T0001")
    (folder / "T0001_0003.png").write_bytes(b"not a png at all")
    write_image(folder / "T0001_0005.png", np.zeros((100, 120), np.uint8))
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", folder, "-o", out], capsys)
    assert code == 0, stderr
    assert "frame 3 skipped" in stderr and "T0001_0003.png" in stderr
    assert "frame 5 skipped" in stderr and "120 x 100" in stderr
    doc = read_results(out)
    assert 3 not in doc["frames"] and 5 not in doc["frames"]
    assert {s["frame"] for s in doc["skipped_frames"]} == {3, 5}
    assert len(doc["flaws"]) == 3  # the rest of the sequence still finds them


def test_missing_poses_give_a_clear_error(tmp_path, capsys):
    folder = _write_series(tmp_path / "T0001")
    rows = (folder / "ManipulatorPosition.txt").read_text().splitlines()
    (folder / "ManipulatorPosition.txt").write_text("\n".join(rows[:5]) + "\n")
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", folder, "-o", out], capsys)
    assert code == 2
    assert "ManipulatorPosition.txt" in stderr and "frame" in stderr
    assert not out.exists()  # nothing partial


def test_outputs_are_checked_before_the_inspection(series_dir, tmp_path, capsys):
    (tmp_path / "out").mkdir()
    out = tmp_path / "results.json"
    for args, problem in ((["-o", tmp_path / "out"], "out: is a folder"),
                          (["-o", out, "--report", tmp_path / "no" / "r.html"],
                           "folder " + str(tmp_path / "no") + " does not exist")):
        code, stdout, stderr = run_cli(["inspect", series_dir, *args], capsys)
        assert code == 2 and problem in " ".join(stderr.split()), stderr
        assert "frames/s" not in stdout  # refused before the work, not after it
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


@pytest.mark.parametrize("frames, problem", [
    ("5-3", "a frame range 'a-b' needs a <= b, got '5-3'"),
    ("9-12", "'9-12' selects none of the series' frames (1-8)"),  # ranges are clipped
    ("2,9", "no such frame(s) in the series: [9]"),  # numbers are not
])
def test_frames_that_select_nothing_or_run_backwards_are_refused(series_dir, tmp_path,
                                                                 capsys, frames, problem):
    code, _, stderr = run_cli(["inspect", series_dir, "-o", tmp_path / "r.json",
                               "--frames", frames], capsys)
    assert code == 2 and problem in " ".join(stderr.split()), stderr


def test_frames_that_select_none_of_the_series_are_named(tmp_path):
    from epiray.cli.inspect import parse_frames

    with pytest.raises(typer.BadParameter, match=r"'even' selects none of the series' "
                                                 r"frames \(1-7\)"):
        parse_frames("even", [1, 3, 5, 7])


def test_too_few_frames_is_an_error(tmp_path, capsys):
    folder = _write_series(tmp_path / "T0001", n_frames=2)
    (folder / "T0001_0002.png").write_bytes(b"broken")
    code, _, stderr = run_cli(["inspect", folder, "-o", tmp_path / "r.json"], capsys)
    assert code == 2 and "fewer than two readable frames" in stderr


def test_views_further_apart_than_the_parameters_are_paired_with_a_warning(tmp_path, capsys):
    folder = _write_series(tmp_path / "T0001", step_deg=15.0)
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", folder, "-o", out], capsys)
    assert code == 0, stderr
    assert "warning" in stderr and "paired up to 16.5 deg" in stderr
    doc = read_results(out)
    assert doc["parameters"]["pair_angle_deg"] == pytest.approx(16.5)
    assert len(doc["flaws"]) == 2  # the two flaws seen in at least five of the eight views
    code, _, stderr = run_cli(["inspect", _write_series(tmp_path / "T0002"), "-o", out],
                              capsys)
    assert code == 0 and "paired up to" not in stderr  # 5 degree steps: as configured
    assert read_results(out)["parameters"]["pair_angle_deg"] == 11.0


def test_frames_option_and_bad_volume(series_dir, tmp_path, capsys):
    out = tmp_path / "odd.json"
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--frames", "odd"], capsys)
    assert code == 0, stderr
    assert read_results(out)["frames"] == [1, 3, 5, 7]
    code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--volume", "box:1,2"],
                              capsys)
    assert code != 0 and "box" in stderr
    bad = tmp_path / "volume.json"
    bad.write_text("{not json")
    code, _, stderr = run_cli(["inspect", series_dir, "-o", tmp_path / "v.json", "--volume",
                               str(bad)], capsys)
    message = " ".join(stderr.split())
    assert code == 2 and "Traceback" not in stderr
    assert f"{bad}: not a JSON casting volume (not valid JSON" in message
    assert not (tmp_path / "v.json").exists()


@pytest.mark.parametrize("name, text, problem", [(VOLUME, text, problem) for text, problem in [
    ('{"cylinder": {"radius": "x", "z_min": 0, "z_max": 1}}',
     "cylinder 'radius' must be a finite number (mm), got \"x\""),
    ('{"cylinder": {"radius": 5}}', "cylinder lacks z_min, z_max"),
    ('{"cylinder": {"radius": 5, "z_min": 0, "z_max": 1, "colour": 2}}',
     "cylinder has unknown entries ['colour']"),
    ('{"box": {"lower": [0, 0, true], "upper": [1, 1, 1]}}',
     "box 'lower' must be a list of 3 finite numbers (mm), got [0, 0, true]"),
    ('{"cylinder": {"radius": NaN, "z_min": 0, "z_max": 1}}', "got NaN"),
    ('{"symetry_order": 5, "cylinder": {"radius": 5, "z_min": 0, "z_max": 1}}',
     "unknown entries ['symetry_order']"),
    ('{"symmetry_order": 2.5, "cylinder": {"radius": 5, "z_min": 0, "z_max": 1}}',
     "symmetry_order must be a whole number >= 0"),
    ('{"symmetry_order": -5, "cylinder": {"radius": 5, "z_min": 0, "z_max": 1}}',
     "symmetry_order must be a whole number >= 0"),
    ("[]", "a casting volume is a JSON object, got list"),
    ("{not json", "not valid JSON"),
]] + [(RESPONSE, text, problem) for text, problem in [
    ('{"dark_grey": 12, "gamma": 0.5, "glare": 0.04}', "lacks glare_sigma_px"),
    ('{"dark_grey": 12, "gamma": -1, "glare": 0.04, "glare_sigma_px": 60}',
     "gamma must be > 0"),
    ("{not json", "not valid JSON"),
]])
def test_a_bad_series_json_file_is_named_with_its_problem(series_dir, tmp_path, capsys,
                                                           name, text, problem):
    """casting_volume.json and camera_response.json: each entry checked, the file named."""
    folder = tmp_path / "T0001"
    shutil.copytree(series_dir, folder)
    (folder / name).write_text(text)
    out = tmp_path / "results.json"
    code, _, stderr = run_cli(["inspect", folder, "-o", out], capsys)
    assert code == 2 and "Traceback" not in stderr
    message = " ".join(stderr.split())  # the console folds long lines
    assert str(folder / name) in message and problem in message
    assert not out.exists()


def test_the_series_files_are_checked_before_any_frame_is_read(series_dir, tmp_path, capsys,
                                                               monkeypatch):
    folder = tmp_path / "T0001"
    shutil.copytree(series_dir, folder)
    (folder / VOLUME).write_text(
        '{"symmetry_order": 2.5, "cylinder": {"radius": 5, "z_min": 0, "z_max": 1}}')

    def no_frames(*args, **kwargs):
        raise AssertionError("a frame was read before the series' files were checked")

    monkeypatch.setattr("epiray.inspection.series.read_frames", no_frames)
    code, _, stderr = run_cli(["inspect", folder, "-o", tmp_path / "r.json"], capsys)
    assert code == 2 and "symmetry_order must be a whole number" in " ".join(stderr.split())


def test_threads_option(series_dir, tmp_path, capsys):
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    for out, n in ((one, "1"), (two, "2")):
        code, _, stderr = run_cli(["inspect", series_dir, "-o", out, "--threads", n], capsys)
        assert code == 0, stderr
    assert read_results(one)["flaws"] == read_results(two)["flaws"]
    code, _, stderr = run_cli(["inspect", series_dir, "-o", tmp_path / "x.json",
                               "--threads", "0"], capsys)
    assert code == 2 and "--threads" in stderr and "Traceback" not in stderr
    assert not (tmp_path / "x.json").exists()


def test_results_round_trip_and_errors(tmp_path):
    doc = {"flaws": [{"id": 1, "position_mm": [1, 2, 3], "frames": [1, 2]}],
           "detections": [{"frame": 1, "box": [0, 0, 5, 5], "flaw": 1},
                          {"frame": 2, "box": [1, 1, 6, 6], "flaw": 1}]}
    path = tmp_path / "r.json"
    write_results(path, doc)
    back = read_results(path)
    assert back["flaws"][0]["position_mm"] == [1.0, 2.0, 3.0]
    assert detections_by_frame(back)[2].tolist() == [[1.0, 1.0, 6.0, 6.0]]
    assert back["refused"] == []  # older documents have none
    path.write_text('{"flaws": [], "detections": [{"frame": 1, "box": [0, 0, 5]}]}')
    with pytest.raises(ValueError, match="detection 0"):
        read_results(path)
    path.write_text('{"detections": [], "refused": [{"position_mm": [1, 2], "frames": [1]}]}')
    with pytest.raises(ValueError, match=r"r\.json: refused track 0 is malformed"):
        read_results(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_results(path)


def test_positions_figure_measures_truth_and_flaws_from_the_same_axis():
    from types import SimpleNamespace

    from epiray.geometry.volume import Cylinder
    from epiray.report.inspection_report import positions_figure

    point = [80.0, 30.0, -10.0]
    result = SimpleNamespace(flaws=[SimpleNamespace(id=1, position_mm=point)])
    figure = positions_figure(result, Cylinder(100.0, -50.0, 50.0, centre=(50.0, 0.0)),
                              truth_positions=[point])
    side = figure.axes[1]
    flaw, = [line for line in side.lines if line.get_marker() == "+"]
    truth, = [line for line in side.lines if line.get_marker() == "o"]
    assert flaw.get_xdata()[0] == truth.get_xdata()[0] == np.hypot(30.0, 30.0)



def test_a_camera_response_without_references_is_not_used_and_recorded_as_none(
        series_dir, tmp_path, capsys):
    """The response places flaws on their missing metal against flaw-free references; with
    no symmetry declared there are none, and results.json says it was not used."""
    folder = tmp_path / "T0001"
    shutil.copytree(series_dir, folder)
    (folder / RESPONSE).write_text(
        json.dumps({"dark_grey": 12, "gamma": 0.5, "glare": 0.04, "glare_sigma_px": 60}))
    out = tmp_path / "results.json"
    code, stdout, stderr = run_cli(["inspect", folder, "-o", out], capsys)
    assert code == 0, stderr
    assert "camera's response" not in stdout
    assert read_results(out)["parameters"]["camera_response"] is None
