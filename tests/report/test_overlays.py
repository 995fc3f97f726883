"""``handeye verify --overlays``: one PNG per image with the detected corners and the error vectors on it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeye_cli.core.errors import UsageError
from handeye_cli.report.overlays import check_overlay_dir, overlay_file_name, overlay_title
from handeye_cli.vision.overlays import DETECTED_BGR

#: verifies a rendered session to draw its overlays: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def test_overlays_show_detected_corners_and_vectors(report_run, eye_in_hand_session):
    out, res = report_run
    files = sorted((out / "overlays").glob("*_overlay.png"))
    assert [f.name for f in files] == [f"{k:03d}_overlay.png" for k in range(10)]
    assert "wrote 10 overlays" in res.output
    src = cv2.imread(str(eye_in_hand_session / "images" / "000.png"), cv2.IMREAD_COLOR)
    ov = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
    assert ov.shape == src.shape
    # The source is grey; the overlay has the detected-corner green on it.
    green = np.all(np.abs(ov.astype(int) - np.array(DETECTED_BGR)) < 40, axis=2)
    assert green.sum() > 200
    assert np.mean(np.any(ov != src, axis=2)) > 0.02


def test_overlay_names_and_titles(verified):
    assert overlay_file_name("cam/003.jpeg") == "003_overlay.png"
    c = verified.verification.images[0]
    assert overlay_title(c) == f"{c.name}  RMS {c.rms_px:.2f} px, max {c.max_px:.2f} px, {c.rms_mm:.2f} mm on the board"


def test_overlays_never_go_into_the_images_folder(tmp_path, eye_in_hand_session):
    images = eye_in_hand_session / "images"
    with pytest.raises(UsageError, match="is the images folder"):
        check_overlay_dir(images, images)
    (tmp_path / "f").write_text("")
    with pytest.raises(UsageError, match="is a file"):
        check_overlay_dir(tmp_path / "f", images)
    with pytest.raises(UsageError, match="does not exist"):
        check_overlay_dir(tmp_path / "no" / "overlays", images)
    check_overlay_dir(tmp_path / "overlays", images)  # a new folder beside existing ones is fine
