"""Solve and verify read robot poses by one road: a ur_rtde recording matched by time.

The session (tests/support/recorded.py) was recorded by the real ur_rtde client from
the RTDE emulator; one image was "taken" while the arm moved. ``handeye verify`` must
accept the same recording and the same pose options as ``handeye solve``.
"""

from __future__ import annotations

import shutil

import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from tests.support.recorded import N_IMAGES, TRUE_OFFSET_S, needs_ur_rtde, write_session_times

from ..conftest import one_line_error


def _run(args: list[str]):
    return CliRunner().invoke(main, [str(a) for a in args])


@needs_ur_rtde
def test_solved_from_a_recording_verifies_with_the_same_recording(recorded, tmp_path):
    root = recorded.root
    write_session_times(tmp_path / "session.yaml", recorded.image_times)
    shutil.copyfile(recorded.recording, tmp_path / "rtde.csv")
    common = [root / "images", tmp_path / "rtde.csv", "--board", root / "board.yaml", "--camera", root / "camera.yaml"]
    solved = _run(["solve", *common, "-o", tmp_path / "handeye.yaml", "--jobs", "2"])
    assert solved.exit_code == 0, solved.output + solved.stderr
    assert f"images: {N_IMAGES} used, 1 skipped" in solved.output
    assert f"skipped {recorded.moving_image}: taken while the arm moved" in solved.output
    used = yaml.safe_load((tmp_path / "handeye.yaml").read_text())["images"]["used"]
    verified = _run(["verify", tmp_path / "handeye.yaml", *common, "-o", tmp_path / "report.yaml"])
    assert verified.exit_code == 0, verified.output + verified.stderr
    report = yaml.safe_load((tmp_path / "report.yaml").read_text())
    # the same images as the solve, the moving one left out with its reason
    assert list(report["reprojection"]["per_image"]) == used
    assert "taken while the arm moved" in report["images"]["skipped"][recorded.moving_image]
    assert report["images"]["same_as_solve"] is True
    # the images the result was solved from: the fit (rendered 640x480 images, ~0.1-0.3 px)
    assert report["reprojection"]["rms_px"] < 0.5
    assert "controller_time" in verified.output  # where the image times came from


@needs_ur_rtde
def test_verify_takes_the_time_options_of_solve(recorded, tmp_path):
    """Host times in the file names and a clock offset: solve and verify need the same options."""
    root = recorded.root
    images = tmp_path / "images"
    images.mkdir()
    for name, t in recorded.image_times.items():
        shutil.copyfile(root / "images" / name, images / f"frame_{t - TRUE_OFFSET_S:.3f}.png")
    timing = ["--image-time-regex", r"frame_(?P<t>[0-9.]+)\.png", "--time-offset", f"{TRUE_OFFSET_S:.3f}",
              "--pose-format", "ur-rtde"]
    common = [images, recorded.recording, "--board", root / "board.yaml", "--camera", root / "camera.yaml"]
    solved = _run(["solve", *common, *timing, "-o", tmp_path / "handeye.yaml"])
    assert solved.exit_code == 0, solved.output + solved.stderr
    assert f"images: {N_IMAGES} used, 1 skipped" in solved.output
    verified = _run(["verify", tmp_path / "handeye.yaml", *common, *timing])
    assert verified.exit_code == 0, verified.output + verified.stderr
    assert f"({N_IMAGES} images checked, 1 skipped)" in verified.output
    # without the offset the host times lie outside the recording: one clear line, exit 1
    wrong = _run(["verify", tmp_path / "handeye.yaml", *common, *timing[:2]])
    assert wrong.exit_code == 1
    assert "lie outside the robot recording" in one_line_error(wrong)
