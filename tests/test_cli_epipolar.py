"""The seed experiment on the command line: figures and the epipolar error table."""

import re

import numpy as np

from cli_helpers import run_cli
from epiray.inspection.ground_truth import epipolar_errors, link_ground_truth


def test_figure_on_the_builtin_example_system(tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, _, err = run_cli(["epipolar", "-o", out], capsys)
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "6 point(s)" in err


def test_figure_with_points_on_real_frames(c0001_path, tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, _, err = run_cli(["epipolar", c0001_path, "--frames", "3", "5",
                            "--points", "283,506;100,200", "-o", out], capsys)
    assert code == 0, err
    assert out.stat().st_size > 10_000 and "2 point(s)" in err


def test_table_matches_the_geometry(c0001, c0001_path, capsys):
    code, out, err = run_cli(["epipolar-table", c0001_path, "--gap", "1", "--gap", "2"], capsys)
    assert code == 0, err
    assert "99 ground-truth boxes, 6 physical flaws (99 boxes linked)" in err
    flaws = link_ground_truth(c0001)
    linear = c0001.model.linearized(image_size=c0001.image_size)
    for gap in (1, 2):
        summary = epipolar_errors(c0001, flaws, gap, linear).summary()
        row = re.search(rf"│\s+{gap} │[^\n]*", out).group(0)
        numbers = [float(v) for v in re.findall(r"\d+\.\d+", row)]
        assert int(re.findall(r"│\s+(\d+) │", row)[1]) == summary["pairs"]
        expected = [summary[k][s] for k in ("curve", "line") for s in ("mean", "median", "max")]
        np.testing.assert_allclose(numbers[1:], expected, atol=0.006)
    # The measured shape of the seed paper's result: about a pixel on the curve, worse on the
    # line. Gap 2 (10 degrees) measured: curve 1.25 / 1.01 / 4.74, line 2.58 / 2.17 / 10.59.
    summary = epipolar_errors(c0001, flaws, 2, linear).summary()
    assert summary["pairs"] == 87
    assert 1.0 < summary["curve"]["mean"] < 1.5 and summary["curve"]["max"] < 5.0
    assert summary["line"]["mean"] > 1.8 * summary["curve"]["mean"]


def test_bad_input_gives_one_line_and_no_file(tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, _, err = run_cli(["epipolar", tmp_path / "missing", "-o", out], capsys)
    assert code == 2 and "missing: not a folder" in err and "Traceback" not in err
    code, _, err = run_cli(["epipolar", "--points", "1;2", "-o", out], capsys)
    assert code == 2 and "x,y" in err
    code, _, err = run_cli(["epipolar", "-o", tmp_path / "no" / "dir" / "fig.png"], capsys)
    assert code == 2 and "does not exist" in err
    (tmp_path / "figs").mkdir()
    code, _, err = run_cli(["epipolar", "-o", tmp_path / "figs"], capsys)  # a folder
    assert code == 2 and "figs: is a folder; give the name of the file" in err
    assert [p.name for p in tmp_path.iterdir()] == ["figs"] and not any(
        (tmp_path / "figs").iterdir())


def test_points_may_have_spaces_beside_their_commas(tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, _, err = run_cli(["epipolar", "--points", "300, 400; 350 ,420",
                            "--points", "360,430 370,440", "-o", out], capsys)
    assert code == 0, err
    assert "4 point(s)" in err and out.is_file()


def test_a_gap_under_1_is_refused_before_anything_is_read(tmp_path, capsys):
    code, _, err = run_cli(["epipolar-table", tmp_path / "nothing", "--gap", "2",
                            "--gap", "0"], capsys)
    assert code == 2 and "--gap must be >= 1, got 0" in err  # not "nothing: not a folder"
