"""``handeye intrinsics``: camera calibration from a session's board images."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.intrinsics import intrinsics
from handeye_cli.core.model import Detection
from handeye_cli.io.camera_file import load_camera
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses, write_session
from handeye_cli.vision.intrinsics import coverage_grid, coverage_warnings

from ..conftest import one_line_error, shared_session


def run(*args) -> CliRunner.invoke:
    return CliRunner().invoke(intrinsics, [str(a) for a in args])




@pytest.fixture(scope="module")
def near_session(tmp_path_factory) -> Path:
    """12 rendered ChArUco views from 0.33-0.5 m, tilted 15-45 deg: the board fills much of the image."""
    rig = replace(
        default_rig("eye-in-hand", camera=default_camera((960, 720))), distance_m=(0.33, 0.5), tilt_deg=(15.0, 45.0)
    )
    out = tmp_path_factory.mktemp("intrinsics-session")
    write_session(out, simulate_poses(rig, 12, np.random.default_rng(1)), seed=1, jobs=2)
    return out


def test_rendered_session_within_0p2_percent_and_1px(near_session, tmp_path):
    out = tmp_path / "camera.yaml"
    res = run(near_session, "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    truth = yaml.safe_load((near_session / "ground_truth.yaml").read_text())["camera"]
    k_true = np.array(truth["camera_matrix"])
    cam = load_camera(out)  # OpenCV FileStorage, read back as handeye solve reads it
    k = cam.camera_matrix
    assert cam.image_size == (960, 720) and cam.dist_coeffs.size == 5
    # measured: fx -0.05%, fy -0.05%, cx -0.03 px, cy -0.28 px (OpenCV's 1-sigma: 0.2-0.3 px)
    assert abs(k[0, 0] / k_true[0, 0] - 1) < 0.002 and abs(k[1, 1] / k_true[1, 1] - 1) < 0.002
    assert abs(k[0, 2] - k_true[0, 2]) < 1.0 and abs(k[1, 2] - k_true[1, 2]) < 1.0
    assert "reprojection RMS" in res.output and res.output.count(" px, ") == 12  # one line per image
    rms = float(res.output.split("reprojection RMS ")[1].split()[0])
    assert rms < 0.2  # rendered corners: measured 0.065 px
    # the board stays fully in view with a margin, so it never reaches the image corners
    assert "corner(s) of the image" in res.output


def test_existing_camera_file_is_kept_unless_forced(near_session, tmp_path):
    session = tmp_path / "s"
    shutil.copytree(near_session, session)
    before = (session / "camera.yaml").read_text()
    res = run(session)
    assert res.exit_code == 2 and "--force" in one_line_error(res)
    assert (session / "camera.yaml").read_text() == before
    res = run(session, "--force", "--model", 8)
    assert res.exit_code == 0, res.output + res.stderr
    assert load_camera(session / "camera.yaml").dist_coeffs.size == 8


def fake_detection(points: np.ndarray) -> Detection:
    n = len(points)
    return Detection("x.png", (800, 600), np.arange(n), points.astype(float), np.zeros((n, 3)))


def test_coverage_grid_and_warnings():
    xs, ys = np.meshgrid(np.linspace(5, 795, 20), np.linspace(5, 595, 15))
    full = fake_detection(np.c_[xs.ravel(), ys.ravel()])
    covered = coverage_grid([full], (800, 600))
    assert covered.shape == (6, 8) and covered.all()
    assert coverage_warnings(covered) == []
    centre = fake_detection(np.c_[xs.ravel(), ys.ravel()] * 0.4 + [240, 180])
    covered = coverage_grid([centre], (800, 600))
    assert 0 < covered.mean() < 0.6
    warnings = coverage_warnings(covered)
    assert "top-left, top-right, bottom-left, bottom-right corner(s)" in warnings[0]
    assert "cover only" in warnings[1]


def test_real_session_without_tilted_views_is_flagged(tmp_path):
    """pumpkin_small_rotations: all 16 views nearly fronto-parallel (tilt <= 10 deg)."""
    session = shared_session("pumpkin_small_rotations")
    res = run(session, "-o", tmp_path / "camera.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    assert "views tilt the board by 20 deg or more" in res.output
    assert "the focal length is uncertain by" in res.output
    # and rightly so: OpenCV's own 1-sigma for fx is 2-3% here (measured 17 px of 665 px), and
    # the fx found moves by several percent with the (random) corner order the detector returns
    fx, std_fx = (float(v) for v in res.output.split("fx ")[1].split()[0:3:2])
    assert std_fx / fx > 0.01
    shipped = load_camera(session / "camera.yaml").camera_matrix[0, 0]
    assert abs(load_camera(tmp_path / "camera.yaml").camera_matrix[0, 0] - fx) < 0.01
    assert abs(fx - shipped) < 6 * std_fx  # the uncertainty it states covers the shipped calibration


@pytest.mark.slow
def test_rosi_intrinsics_then_solve_reaches_the_stated_chain_scatter(tmp_path):
    """The shipped intrinsics have no lens model; calibrating it from the same images fixes the chain."""
    from handeye_cli.app.cli import main

    session = shared_session("rosi_charuco")
    res = run(session, "-o", tmp_path / "camera.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    rms = float(res.output.split("reprojection RMS ")[1].split()[0])
    assert rms < 0.6  # measured 0.504 px (the shared README: 0.52 px with OpenCV's calibrateCamera)

    def scatter(camera: Path, name: str, *options: str) -> tuple[float, float]:
        out = tmp_path / name
        r = CliRunner().invoke(
            main, ["solve", str(session), "--camera", str(camera), "--setup", "eye-to-hand", "-o", str(out), *options]
        )
        assert r.exit_code == 0, r.output + r.stderr
        residuals = yaml.safe_load(out.read_text())["residuals"]
        return residuals["target_scatter_translation_mm"], residuals["target_scatter_rotation_deg"]

    mm, deg = scatter(tmp_path / "camera.yaml", "calibrated.yaml")
    # measured 1.15 mm / 0.196 deg (the shared README: about 1.4 mm / 0.19 deg)
    assert mm < 1.6 and deg < 0.25, (mm, deg)
    # the shipped file kept as it is: the chain does not close
    mm_shipped, deg_shipped = scatter(session / "camera.yaml", "shipped.yaml", "--fixed-intrinsics")
    assert mm_shipped > 2 * mm and deg_shipped > 2 * deg, (mm_shipped, deg_shipped)
    # the default notices the missing lens model by held-out prediction and refines it:
    # as good as a calibration (measured 0.92 mm / 0.13 deg against 1.15 / 0.20)
    mm_default, deg_default = scatter(session / "camera.yaml", "default.yaml")
    assert mm_default < 1.2 * mm and deg_default < 1.2 * deg, (mm_default, deg_default)


def test_bad_input(tmp_path):
    res = run(tmp_path / "missing")
    assert res.exit_code == 2 and "does not exist" in one_line_error(res)
    session = tmp_path / "empty"
    (session / "images").mkdir(parents=True)
    (session / "board.yaml").write_text(
        "type: charuco\nsquares_x: 5\nsquares_y: 7\nsquare_length: 0.03\nmarker_length: 0.02\n"
        "dictionary: DICT_5X5_100\n"
    )
    res = run(session)
    assert res.exit_code == 1 and "no images" in one_line_error(res)
    for k in range(3):
        cv2.imwrite(str(session / "images" / f"{k}.png"), np.full((240, 320), 128, np.uint8))
    res = run(session)
    assert res.exit_code == 1 and "found in none of the 3 images" in one_line_error(res)
    res = run(session, "--model", 7)
    assert res.exit_code == 2 and "--model must be 5, 8 or 14" in one_line_error(res)
    (session / "board.yaml").unlink()
    res = run(session)
    assert res.exit_code == 1 and "no board.yaml" in one_line_error(res)
    (session / "board.yaml").write_text(
        "type: charuco\nsquares_x: 5\nsquares_y: 7\nsquare_length: 0.03\nmarker_length: 0.02\ndictionary: DICT_NOPE\n"
    )
    res = run(session)
    assert res.exit_code == 1 and "unknown ArUco dictionary" in one_line_error(res)
    assert not (session / "camera.yaml").exists()


def test_images_of_different_sizes_are_named(session_copy):
    """handeye intrinsics says which images have the odd size (as solve does), not just the sizes."""
    from handeye_cli.core.errors import SessionError
    from handeye_cli.io.board_file import load_board
    from handeye_cli.pipeline.intrinsics import calibrate_session_images

    img = cv2.imread(str(session_copy / "images" / "004.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(session_copy / "images" / "004.png"), cv2.resize(img, (1280, 960)))
    with pytest.raises(SessionError) as err:
        calibrate_session_images(session_copy / "images", load_board(session_copy / "board.yaml"), jobs=1)
    assert "have different sizes: 9 are 960x720 (e.g. 000.png), 1 is 1280x960 (004.png)" in str(err.value)
    assert "move the others (such as 004.png) out of the folder" in str(err.value)


@pytest.mark.slow
def test_solve_without_a_camera_file_calibrates_as_handeye_intrinsics_does(tmp_path):
    """One intrinsic calibration: a solve without camera.yaml and ``handeye intrinsics`` on the
    same images give the same camera. Four nearly fronto-parallel views of
    pumpkin_small_rotations leave the focal length so loosely tied that where the fit stops
    decides it (main: fx 590.5 px in solve, OpenCV's default criteria; 634.3 px in
    ``handeye intrinsics``, 200 iterations)."""
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.session import SessionPaths
    from handeye_cli.pipeline.intrinsics import calibrate_session_images
    from handeye_cli.pipeline.observe import observe_session

    source = shared_session("pumpkin_small_rotations")
    names = ["1_Color.png", "7_Color.png", "8_Color.png", "9_Color.png"]
    (tmp_path / "images").mkdir()
    for name in names:
        shutil.copy(source / "images" / name, tmp_path / "images" / name)
    rows = (source / "robot.csv").read_text().splitlines()
    (tmp_path / "robot.csv").write_text("\n".join([rows[0], *(r for r in rows if r.split(",")[0] in names)]) + "\n")
    board = load_board(source / "board.yaml")
    report = calibrate_session_images(tmp_path / "images", board, jobs=2)
    obs = observe_session(SessionPaths(tmp_path / "images", tmp_path / "robot.csv"), board, None, "eye-in-hand", jobs=2)
    assert obs.images == report.images == names  # the same images in the same order, so the same fit
    np.testing.assert_array_equal(obs.camera.camera_matrix, report.camera.camera_matrix)
    np.testing.assert_array_equal(obs.camera.dist_coeffs, report.camera.dist_coeffs)
    assert obs.camera.calibration_rms_px == report.camera.calibration_rms_px


def test_a_sessions_images_folder_gets_its_camera_file_beside_it_where_solve_reads_it(near_session, tmp_path):
    """Given SESSION/images, the camera file was written among the images, where neither solve nor
    intrinsics (which lists the folder's images) would look; it goes to SESSION/camera.yaml now."""
    session = tmp_path / "s"
    shutil.copytree(near_session, session)
    (session / "camera.yaml").unlink()
    res = run(session / "images")
    assert res.exit_code == 0, res.output + res.stderr
    assert res.output.strip().endswith(f"wrote {session / 'camera.yaml'}")
    assert load_camera(session / "camera.yaml").image_size == (960, 720)
    assert not (session / "images" / "camera.yaml").exists()
    res = run(session / "images")  # the file it wrote is the one it now refuses to replace
    assert res.exit_code == 2 and "--force" in one_line_error(res)
