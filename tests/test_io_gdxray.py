"""GDXray series: loading the real C0001 folder, and clear errors for broken folders."""

import shutil

import numpy as np
import pytest

from epiray import load_gdxray
from epiray.geometry.example_system import example_model, example_pose
from epiray.io import (
    SeriesFormatError,
    read_ground_truth,
    write_ground_truth,
    write_hyperbolic_model,
    write_manipulator_positions,
)
from epiray.io.images import ImageReadError, read_image, write_image


def make_series(folder, frames=(1, 2, 3), rows=5, truth=True):
    folder.mkdir(parents=True, exist_ok=True)
    for f in frames:
        write_image(folder / f"S0001_{f:04d}.png", np.full((20, 30), 100 + f, np.uint8))
    write_hyperbolic_model(folder / "HyperbolicModel.txt", example_model())
    write_manipulator_positions(folder / "ManipulatorPosition.txt",
                                [example_pose(k) for k in range(1, rows + 1)])
    if truth:
        write_ground_truth(folder / "ground_truth.txt",
                           {2: np.array([[3.0, 4.0, 10.0, 12.0]])})
    return folder


def test_real_c0001_series(c0001):
    assert c0001.frames == list(range(1, 37))
    assert c0001.name == "C0001"
    assert c0001.image_size == (768, 572)
    assert c0001.image(1).shape == (572, 768) and c0001.image(1).dtype == np.uint8
    assert sum(len(c0001.ground_truth(f)) for f in c0001.frames) == 99
    # first row of ground_truth.txt: frame 1, x 171..198, y 471..493 (1-based)
    np.testing.assert_allclose(c0001.ground_truth(1), [[170, 470, 197, 492]])
    np.testing.assert_allclose(c0001.pose(7).to_manipulator()[5], 0.52656584)
    assert c0001.pose(72)  # the file has all 72 rows


def test_round_trip_of_a_written_series(tmp_path):
    series = load_gdxray(make_series(tmp_path / "S0001"))
    assert series.frames == [1, 2, 3]
    np.testing.assert_allclose(series.model.parameters, example_model().parameters, rtol=1e-7)
    np.testing.assert_allclose(series.pose(3).rotation, example_pose(3).rotation, atol=1e-7)
    np.testing.assert_allclose(series.ground_truth(2), [[3, 4, 10, 12]])
    assert series.ground_truth(1).shape == (0, 4)
    assert series.image(2)[0, 0] == 102


def test_short_manipulator_file_names_file_and_frames(tmp_path):
    folder = make_series(tmp_path / "S0001", frames=(1, 2, 7), rows=5)
    with pytest.raises(SeriesFormatError, match=r"ManipulatorPosition.txt: 5 rows.*frames up to 7"):
        load_gdxray(folder)


def test_malformed_hyperbolic_model(tmp_path):
    folder = make_series(tmp_path / "S0001")
    (folder / "HyperbolicModel.txt").write_text("4.7\n279.8\nabc\n")
    with pytest.raises(SeriesFormatError, match=r"HyperbolicModel.txt, line 3: not a number"):
        load_gdxray(folder)
    (folder / "HyperbolicModel.txt").write_text("4.7\n279.8\n379\n")
    with pytest.raises(SeriesFormatError, match=r"HyperbolicModel.txt: expected 8 parameters"):
        load_gdxray(folder)
    (folder / "HyperbolicModel.txt").write_text("4.7 279 379 -884 332 363 2 2\n")
    with pytest.raises(SeriesFormatError, match=r"HyperbolicModel.txt: .*f must be > 0"):
        load_gdxray(folder)


def test_malformed_manipulator_row_and_truth(tmp_path):
    folder = make_series(tmp_path / "S0001")
    text = (folder / "ManipulatorPosition.txt").read_text().splitlines()
    text[2] = "1 2 3"
    (folder / "ManipulatorPosition.txt").write_text("\n".join(text))
    with pytest.raises(SeriesFormatError, match=r"line 3: expected 6 values, found 3"):
        load_gdxray(folder)
    (tmp_path / "gt.txt").write_text("1 10 5 3 4\n")
    with pytest.raises(SeriesFormatError, match=r"gt.txt, line 1: bad box"):
        read_ground_truth(tmp_path / "gt.txt")
    # The line of the file, as for every other table, not the count of data rows.
    (tmp_path / "gt.txt").write_text("% frame x1 x2 y1 y2\n\n1 3 5 3 4\n2 10 5 3 4\n")
    with pytest.raises(SeriesFormatError, match=r"gt.txt, line 4: bad box \(frame 2.0"):
        read_ground_truth(tmp_path / "gt.txt")


def test_a_frame_numbered_0_is_refused_with_its_file(tmp_path):
    folder = make_series(tmp_path / "S0001")
    (folder / "S0001_0001.png").rename(folder / "S0001_0000.png")
    with pytest.raises(SeriesFormatError, match=r"S0001_0000.png: frame numbers start at 1"):
        load_gdxray(folder)


def test_missing_pieces(tmp_path):
    with pytest.raises(SeriesFormatError, match="not a folder"):
        load_gdxray(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SeriesFormatError, match="no images"):
        load_gdxray(tmp_path / "empty")
    folder = make_series(tmp_path / "S0001")
    (folder / "HyperbolicModel.txt").unlink()
    with pytest.raises(SeriesFormatError, match="HyperbolicModel.txt: file not found"):
        load_gdxray(folder)
    folder = make_series(tmp_path / "S0002", truth=False)
    series = load_gdxray(folder)
    assert not series.has_ground_truth
    with pytest.raises(SeriesFormatError, match="no ground truth"):
        series.ground_truth(1)
    with pytest.raises(SeriesFormatError, match="no row 9"):
        series.pose(9)


def test_unreadable_image_names_the_file(tmp_path):
    folder = make_series(tmp_path / "S0001")
    (folder / "S0001_0002.png").write_bytes(b"not a png")
    series = load_gdxray(folder)
    with pytest.raises(ImageReadError, match="S0001_0002.png: cannot decode"):
        series.image(2)


def test_16_bit_png_and_tiff_round_trip(tmp_path):
    image = (np.arange(600, dtype=np.uint16).reshape(20, 30) * 100)
    for name in ("a.png", "a.tif"):
        write_image(tmp_path / name, image)
        np.testing.assert_array_equal(read_image(tmp_path / name), image)
    with pytest.raises(ValueError, match="uint8/uint16"):
        write_image(tmp_path / "b.png", image.astype(np.float32))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "a.tif"]


def test_colour_images_are_read_as_luminance_in_either_channel_order(tmp_path):
    import cv2
    import tifffile

    red = np.zeros((10, 12, 3), np.uint8)
    red[..., 0] = 255  # RGB
    tifffile.imwrite(tmp_path / "red.tif", red, photometric="rgb")
    cv2.imwrite(str(tmp_path / "red.png"), red[..., ::-1])  # OpenCV writes BGR
    luminance = round(0.299 * 255)  # ITU-R BT.601, as cv2.cvtColor
    for name in ("red.tif", "red.png"):
        assert read_image(tmp_path / name)[0, 0] == luminance, name


def test_a_multi_page_tiff_is_refused_not_cut(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "stack.tif", np.zeros((3, 40, 50), np.uint16),
                     photometric="minisblack")  # three pages
    with pytest.raises(ImageReadError, match=r"stack.tif: 3 images or planes of 50 x 40"):
        read_image(tmp_path / "stack.tif")


def test_writing_refuses_suffixes_without_a_format_or_without_16_bits(tmp_path):
    image = np.full((4, 5), 1000, np.uint16)
    with pytest.raises(ValueError, match=r"a.xyz: no image format for the suffix '.xyz'"):
        write_image(tmp_path / "a.xyz", image)
    with pytest.raises(ValueError, match=r"a.jpg: a .jpg file holds 8 bits"):
        write_image(tmp_path / "a.jpg", image)
    write_image(tmp_path / "a.jpg", (image // 8).astype(np.uint8))  # 8 bits: fine
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.jpg"]


def test_a_copy_of_c0001_without_truth_still_loads(c0001_path, tmp_path):
    # Only text files are copied, into a temporary folder: never the images.
    folder = tmp_path / "C0001"
    folder.mkdir()
    for name in ("HyperbolicModel.txt", "ManipulatorPosition.txt"):
        shutil.copy(c0001_path / name, folder / name)
    write_image(folder / "C0001_0005.png", np.zeros((572, 768), np.uint8))
    series = load_gdxray(folder)
    assert series.frames == [5] and not series.has_ground_truth


def test_a_series_without_flaws_has_an_empty_ground_truth(tmp_path):
    folder = make_series(tmp_path / "S0001")
    (folder / "ground_truth.txt").write_text("# frame x1 x2 y1 y2\n")
    series = load_gdxray(folder)
    assert series.has_ground_truth and series.ground_truth(2).shape == (0, 4)


def test_model_values_may_be_spread_over_lines(tmp_path):
    folder = make_series(tmp_path / "S0001")
    values = (folder / "HyperbolicModel.txt").read_text().split()
    (folder / "HyperbolicModel.txt").write_text(" ".join(values[:3]) + "\n"
                                                + " ".join(values[3:]) + "\n")
    np.testing.assert_allclose(load_gdxray(folder).model.parameters,
                               example_model().parameters, rtol=1e-7)


def test_write_flaws_refuses_what_read_flaws_would(tmp_path):
    from epiray.io.flaws import read_flaws, write_flaws

    good = {"id": 1, "position_mm": [0, 0, -20], "size_mm": [3, 3, 3], "frames": [1, 2],
            "boxes": [[1, 2, 5, 6], [2, 2, 6, 6]], "equivalent_diameter_mm": 2.5}
    write_flaws(tmp_path / "flaws.json", [good])
    assert read_flaws(tmp_path / "flaws.json")[0]["boxes"][1] == [2.0, 2.0, 6.0, 6.0]
    for bad, problem in (({"boxes": [[1, 2, 5, 6]]}, "boxes needs one"),
                         ({"equivalent_diameter_mm": 0.0}, "must be a positive number")):
        with pytest.raises(ValueError, match=rf"bad.json: flaw record 0: .*{problem}"):
            write_flaws(tmp_path / "bad.json", [good | bad])
    assert not (tmp_path / "bad.json").exists()


def test_atomic_outputs_take_the_umask_and_keep_a_replaced_files_mode(tmp_path):
    import os
    import stat

    from epiray.io.atomic import temporary_folder_beside, write_text_atomic

    def mode(path):
        return stat.S_IMODE(path.stat().st_mode)

    old = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "new.txt", "a")
        folder = temporary_folder_beside(tmp_path / "series")
    finally:
        os.umask(old)
    assert mode(tmp_path / "new.txt") == 0o640 and mode(folder) == 0o750
    assert folder.name.startswith(".series.") and not any(folder.iterdir())
    os.chmod(tmp_path / "new.txt", 0o604)
    write_text_atomic(tmp_path / "new.txt", "b")
    assert mode(tmp_path / "new.txt") == 0o604 and (tmp_path / "new.txt").read_text() == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == [folder.name, "new.txt"]
