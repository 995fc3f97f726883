"""Sessions that would give a wrong or silent answer: copies, mixed sizes, odd names, bad options."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from handeye_cli.core.errors import SessionError, UsageError
from handeye_cli.pipeline.calibrate import solve_files
from handeye_cli.pipeline.poses import PoseSourceOptions
from handeye_cli.pipeline.session_input import SessionInput

#: solves rendered sessions with copied and hostile images: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def _rows(session: Path) -> dict[str, str]:
    lines = (session / "robot.csv").read_text().splitlines()
    return {line.split(",", 1)[0]: line.split(",", 1)[1] for line in lines[1:]}


def _write_rows(session: Path, rows: dict[str, str]) -> None:
    header = (session / "robot.csv").read_text().splitlines()[0]
    (session / "robot.csv").write_text(header + "\n" + "".join(f"{k},{v}\n" for k, v in rows.items()))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, eye_in_hand_session):
    """The shared session solved as it is."""
    out = tmp_path_factory.mktemp("ref") / "handeye.yaml"
    return solve_files(eye_in_hand_session, output=out, jobs=2).result


def test_copies_of_images_and_poses_are_left_out_and_said(session_copy, reference, tmp_path):
    rows = _rows(session_copy)
    for name, values in list(rows.items()):
        for c in range(3):  # 3 extra copies of every image and its pose: sigma would shrink 2x
            copy = f"{Path(name).stem}_copy{c}.png"
            shutil.copy(session_copy / "images" / name, session_copy / "images" / copy)
            rows[copy] = values
    _write_rows(session_copy, rows)
    result = solve_files(session_copy, output=tmp_path / "r.yaml", jobs=2).result
    assert result.images_used == reference.images_used
    assert result.images_skipped["000_copy2.png"] == (
        "a copy of 000.png (identical board corners and robot pose): left out"
    )
    assert any(n.startswith("30 image(s) are copies of others (identical board corners and robot pose: "
                            "000_copy0.png of 000.png") for n in result.notes)
    assert np.allclose(result.transform_sigma, reference.transform_sigma, rtol=1e-9, atol=0)
    assert np.allclose(result.transform, reference.transform, atol=1e-12)


def test_the_same_image_under_two_poses_is_noted(session_copy, tmp_path):
    rows = _rows(session_copy)
    shutil.copy(session_copy / "images" / "000.png", session_copy / "images" / "000_again.png")
    rows["000_again.png"] = rows["001.png"]
    _write_rows(session_copy, rows)
    result = solve_files(session_copy, output=tmp_path / "r.yaml", jobs=2).result
    assert any("have the same board corners as another image but a different robot pose (000_again.png and "
               "000.png)" in n for n in result.notes)


def test_different_image_sizes_name_the_images(session_copy, tmp_path):
    img = cv2.imread(str(session_copy / "images" / "004.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(session_copy / "images" / "004.png"), cv2.resize(img, (1280, 960)))
    (session_copy / "camera.yaml").unlink()
    with pytest.raises(SessionError) as err:
        solve_files(session_copy, output=tmp_path / "r.yaml", jobs=2)
    assert str(err.value) == (
        f"the images in {session_copy / 'images'} have different sizes: 9 are 960x720 (e.g. 000.png), "
        "1 is 1280x960 (004.png); one camera at one resolution is needed: move the others (such as 004.png) "
        "out of the folder"
    )


@pytest.mark.parametrize(
    "regex, message",
    [("frame_(?P<t>[0-9.]+", "is not a valid regular expression (missing ), unterminated subpattern"),
     ("frame_([0-9.]+)", "has no named group t")],
)
def test_an_invalid_time_regex_is_refused_even_when_not_needed(session_copy, tmp_path, regex, message):
    with pytest.raises(UsageError) as err:
        solve_files(SessionInput(session_copy, poses=PoseSourceOptions(image_time_regex=regex)), tmp_path / "r.yaml")
    assert message in str(err.value) and err.value.exit_code == 2


def test_an_image_name_that_is_not_utf8_is_skipped_and_the_result_written(session_copy, tmp_path):
    images = session_copy / "images"
    odd = os.fsdecode(b"009\xff.png")
    shutil.copy(images / "009.png", images / odd)
    result = solve_files(session_copy, output=tmp_path / "r.yaml", jobs=2).result
    assert result.images_skipped["009\\xff.png"] == "the file name is not valid UTF-8: left out (rename the file)"
    text = (tmp_path / "r.yaml").read_text(encoding="utf-8")
    assert "009\\xff.png" in text and len(result.images_used) == 10
