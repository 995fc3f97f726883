"""``handeye solve`` through click's CliRunner and through the installed entry point."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import transform_difference

from ..conftest import load_truth, one_line_error

#: solves rendered sessions through the command line and the installed entry point:
#: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def run(*args: str) -> CliRunner.invoke:
    return CliRunner().invoke(main, [str(a) for a in args])




def result_error(session: Path, result_file: Path) -> tuple[float, float, float, float]:
    truth = load_truth(session)
    res = yaml.safe_load(result_file.read_text())
    dt, dr = transform_difference(np.array(res["transform"]["matrix"]), np.array(truth["transform"]["matrix"]))
    tt, tr = transform_difference(np.array(res["target"]["matrix"]), np.array(truth["target"]["matrix"]))
    return dt * 1000, np.rad2deg(dr), tt * 1000, np.rad2deg(tr)


@pytest.mark.parametrize("fixture", ["eye_in_hand_session", "eye_to_hand_session"])
def test_solve_session_folder_recovers_truth(request, tmp_path, fixture):
    session = request.getfixturevalue(fixture)
    out = tmp_path / "result.yaml"
    res = run("solve", session, "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    setup = load_truth(session)["setup"]
    data = yaml.safe_load(out.read_text())
    assert data["setup"] == setup  # taken from session.yaml
    assert data["transform"]["name"] == ("cam2gripper" if setup == "eye-in-hand" else "cam2base")
    dt_mm, dr_deg, tt_mm, tr_deg = result_error(session, out)
    # 10 rendered images, robot noise 0.1 mm / 0.01 deg: the closed form lands well
    # inside the product's target of 0.5 mm / 0.05 deg for the sample session.
    assert dt_mm < 0.5 and dr_deg < 0.05, (dt_mm, dr_deg)
    assert tt_mm < 1.0 and tr_deg < 0.1
    assert "translation [mm]" in res.output and "quaternion (w, x, y, z)" in res.output
    assert data["residuals"]["reprojection_rms_px"] < 1.0


def test_images_dir_and_pose_file_form(tmp_path, eye_in_hand_session):
    s = eye_in_hand_session
    out = tmp_path / "r.yaml"
    res = run("solve", s / "images", s / "robot.csv", "--board", s / "board.yaml", "--camera",
              s / "camera.yaml", "--setup", "eye-in-hand", "-o", out, "--jobs", "1")
    assert res.exit_code == 0, res.stderr
    assert result_error(s, out)[0] < 0.5


def test_default_output_is_in_the_session_and_replaced_atomically(session_copy):
    res = run("solve", session_copy)
    assert res.exit_code == 0, res.stderr
    out = session_copy / "handeye.yaml"
    first = yaml.safe_load(out.read_text())
    assert first["format"] == "handeye-result"
    assert not [p for p in session_copy.iterdir() if p.name.endswith(".tmp")]
    # A failing solve leaves the previous result exactly as it was.
    before = out.read_bytes()
    (session_copy / "robot.csv").write_text("x,y,z,rx,ry\n1,2,3,4,5\n")
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert out.read_bytes() == before


def test_no_camera_file_calibrates_intrinsics(tmp_path, eye_in_hand_session):
    s = tmp_path / "s"
    shutil.copytree(eye_in_hand_session, s)
    (s / "camera.yaml").unlink()
    res = run("solve", s, "-o", tmp_path / "r.yaml")
    assert res.exit_code == 0, res.stderr
    assert "calibrated from these images" in res.output
    data = yaml.safe_load((tmp_path / "r.yaml").read_text())
    assert data["camera"]["source"] == "calibrated"
    truth = load_truth(s)["camera"]["camera_matrix"]
    assert abs(data["camera"]["camera_matrix"][0][0] - truth[0][0]) / truth[0][0] < 0.01
    # the translation suffers from a self-calibrated camera, but stays within a few mm
    assert result_error(s, tmp_path / "r.yaml")[0] < 3.0


def test_csv_without_image_column_matches_sorted_images(tmp_path, eye_in_hand_session):
    s = tmp_path / "s"
    shutil.copytree(eye_in_hand_session, s)
    lines = (s / "robot.csv").read_text().splitlines()
    (s / "robot.csv").write_text("\n".join(",".join(ln.split(",")[1:]) for ln in lines) + "\n")
    res = run("solve", s, "-o", tmp_path / "r.yaml")
    assert res.exit_code == 0, res.stderr
    assert result_error(s, tmp_path / "r.yaml")[0] < 0.5


# ------------------------------------------------------------------ bad input


def test_missing_session_folder(tmp_path):
    res = run("solve", tmp_path / "nope")
    assert res.exit_code == 2
    assert "does not exist" in one_line_error(res)


def test_session_without_robot_csv(tmp_path):
    (tmp_path / "images").mkdir()
    res = run("solve", tmp_path)
    assert res.exit_code == 1
    assert "no robot.csv" in one_line_error(res)


def test_missing_pose_file_is_usage_error(tmp_path, eye_in_hand_session):
    res = run("solve", eye_in_hand_session / "images", tmp_path / "poses.csv")
    assert res.exit_code == 2
    assert "robot pose file" in one_line_error(res)


@pytest.mark.parametrize(
    "csv_text, message",
    [
        ("image,x,y,z,rx\n000.png,1,2,3,4\n", "robot.csv:1: missing column(s) ry, rz"),
        ("image,x,y,z,rx,ry,rz\n000.png,0.1,0.2,nan,0,0,0\n", "robot.csv:2: column 'z' is nan"),
        ("image,x,y,z,rx,ry,rz\n000.png,0.1,0.2,zero,0,0,0\n", "robot.csv:2: column 'z': 'zero' is not a number"),
        ("image,x,y,z,rx,ry,rz\n../board.yaml,0.1,0.2,0.3,0,0,0\n", "points outside the images folder"),
        ("image,x,y,z,rx,ry,rz\nmissing.png,0.1,0.2,0.3,0,0,0\n", "image 'missing.png' not found"),
        ("x,y,z,rx,ry,rz\n0.1,0.2,0.3,0,0,0\n", "10 images in"),
        ("image;x;y;z;rx;ry;rz\n000.png;0,1;0,2;0,3;0;0;0\n",
         "robot.csv:2: column 'x': '0,1' is not a number (field 2): a decimal comma; write the file's decimals "
         "with a point (0.1)"),
        ("000.png,0.1,0.2,0.3,0,0,0\n001.png,0.1,0.2,0.3,0,0,0\n",
         "robot.csv:1: the first line holds numbers, not column names: the file has no header"),
    ],
)
def test_bad_robot_csv(session_copy, csv_text, message):
    (session_copy / "robot.csv").write_text(csv_text)
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert message in one_line_error(res)


def test_unknown_dictionary(session_copy):
    board = session_copy / "board.yaml"
    board.write_text(board.read_text().replace("DICT_5X5_100", "DICT_5X5_123"))
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert "unknown ArUco dictionary 'DICT_5X5_123'" in one_line_error(res)


def test_wrong_board_found_in_no_image(session_copy):
    board = session_copy / "board.yaml"
    board.write_text(board.read_text().replace("DICT_5X5_100", "DICT_6X6_250"))
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert "found in none of the 10 images" in one_line_error(res)


def test_unreadable_images_are_skipped_with_reason(session_copy):
    for name in ("000.png", "001.png"):
        (session_copy / "images" / name).write_bytes(b"not a png")
    res = run("solve", session_copy)
    assert res.exit_code == 0, res.stderr
    assert "skipped 000.png: unreadable image file" in res.output
    data = yaml.safe_load((session_copy / "handeye.yaml").read_text())
    assert data["images"]["skipped"] == {"000.png": "unreadable image file", "001.png": "unreadable image file"}


def test_fewer_than_three_usable_poses(session_copy):
    lines = (session_copy / "robot.csv").read_text().splitlines()
    (session_copy / "robot.csv").write_text("\n".join(lines[:3]) + "\n")
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert "only 2 usable images" in one_line_error(res)


def test_all_images_unreadable(session_copy):
    for p in (session_copy / "images").iterdir():
        p.write_bytes(b"")
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert "found in none" in one_line_error(res) and "unreadable image file" in one_line_error(res)


def test_bad_setup_is_usage_error(eye_in_hand_session):
    res = run("solve", eye_in_hand_session, "--setup", "eye-on-hand")
    assert res.exit_code == 2
    assert "Traceback" not in res.output


def test_output_folder_missing(tmp_path, eye_in_hand_session):
    res = run("solve", eye_in_hand_session, "-o", tmp_path / "no" / "r.yaml")
    assert res.exit_code == 2
    assert "does not exist" in one_line_error(res)


def test_camera_of_other_resolution(session_copy):
    cam = session_copy / "camera.yaml"
    cam.write_text(cam.read_text().replace("image_width: 960", "image_width: 1280"))
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert "camera file is for 1280x720" in one_line_error(res)


# ------------------------------------------- intrinsics wrong but in bounds (issue 24)


def _sample_with_distortion(tmp_path: Path, coefficients: list[float]) -> Path:
    """calib_data with its camera file's distortion replaced: each coefficient within the bounds."""
    from ..conftest import ROOT

    session = tmp_path / "session"
    shutil.copytree(ROOT / "calib_data", session, ignore=shutil.ignore_patterns("handeye.yaml"))
    cam = session / "camera.yaml"
    text = cam.read_text()
    old = "cols: 5\n   dt: d\n   data: [ -0.11, 0.09, 0.0004, -0.0003, -0.02 ]"
    assert old in text
    cam.write_text(text.replace(old, f"cols: {len(coefficients)}\n   dt: d\n   data: {coefficients}"))
    return session


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("coefficients, message", [
    # main: "internal error: ValueError: 001.png: no board pose found" (a model choice fold); then
    # "the data do not fit one rigid hand-eye chain", which pointed at the robot poses
    ([1000.0] * 5, "px RMS in the median of the 20 images (a board seen as its file says fits within a pixel or "
                   "two)"),
    # main: "internal error: LinAlgError: SVD did not converge" (board poses 1e77 m away)
    ([1000.0] * 8, "only 0 usable images (board found and pose estimated), at least 3 are needed: capture more "
                   "poses with the whole board in view (20 of the 20 left out: the board pose fitted through the "
                   "intrinsics is not finite or beyond 20 m: the intrinsics do not fit this camera)"),
    # main: "internal error: ValueError: 004.png: no board pose found"
    ([-1e5, 0.0, 0.0, 0.0, 0.0], "only 2 usable images (board found and pose estimated)"),
])
def test_intrinsics_that_do_not_fit_the_images_are_one_error(tmp_path, coefficients, message):
    session = _sample_with_distortion(tmp_path, coefficients)
    res = run("solve", session)
    assert res.exit_code == 1, res.output
    assert message in one_line_error(res)
    assert not (session / "handeye.yaml").exists()


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_solve_far_off_prints_its_figures_readably(tmp_path):
    session = _sample_with_distortion(tmp_path, [1000.0] * 5)
    res = run("solve", session, "--skip-checks")
    assert res.exit_code == 0, res.output
    # main: "internal error: ValueError: 001.png: no board pose found"; its figures were
    # printed fixed-point ("reprojection RMS 167908207827695.969 px")
    assert not re.search(r"\d{8,}\.\d+ (px|mm|deg)", res.stdout), res.stdout
    assert not re.search(r"\b(inf|nan) (px|mm|deg)", res.stdout), res.stdout
    assert re.search(r"residuals: reprojection RMS \d(\.\d+)?e\+\d\d px", res.stdout), res.stdout
    data = yaml.safe_load((session / "handeye.yaml").read_text())
    assert np.linalg.norm(data["transform"]["translation"]) < 20.0  # a result its readers take
    assert run("verify", session / "handeye.yaml", session).exit_code == 0


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_solve_far_off_names_the_unusable_models(tmp_path):
    # k6 = 800: folds whose solve lands beyond the cell (the corners of calib_data's
    # 1280x960 images from the quick marker search; 3000 before it, with the board's finder
    # refining them; 1000 * 5 did it before that: which k6 reaches the guard depends on the
    # corners to a hundredth of a pixel)
    session = _sample_with_distortion(tmp_path, [-0.11, 0.09, 0.0004, -0.0003, -0.02, 0.0, 0.0, 800.0])
    res = run("solve", session, "--skip-checks")
    assert res.exit_code == 0, res.output
    note = next(ln for ln in res.stdout.splitlines() if ln.startswith("note: model chosen by held-out prediction"))
    assert "; not usable: " in note and " inf px" not in note  # a candidate whose folds failed is named, not ranked
    assert run("verify", session / "handeye.yaml", session).exit_code == 0


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("k6, why", [
    # main: "internal error: ValueError: camera_matrix needs positive finite focal lengths, got
    # [[-34.36..., 0.0, 636.5], [0.0, 8.87..., 482.25], ...]" (a focal check's fx, fy), and
    # [[1802.5..., 0.0, 636.5], [0.0, -126.7..., 482.25], ...] for the second
    # (the k6 values that reach each guard on the corners of the quick marker search: -3e4 and
    # 800 on those of the board's finder before it, -1e5 and 1000 before that; the second was
    # 4000 until the closed form's root choice (7af5a78) changed the garbage answer it starts from)
    (-5e4, r"refined they ran away to -?[\d.]+, -?[\d.]+ px"),
    (6000.0, r"with fx, fy refined an image has no board pose within the cell \(\d+\.png: the board pose fitted "),
])
def test_a_focal_check_that_fails_keeps_the_camera_file_with_a_warning(tmp_path, k6, why):
    session = _sample_with_distortion(tmp_path, [-0.11, 0.09, 0.0004, -0.0003, -0.02, 0.0, 0.0, k6])
    res = run("solve", session, "--skip-checks")
    assert res.exit_code == 0, res.output
    warning = r"warning: the robot motions say the camera file's focal length is off by [\d.]+%, but " + why
    assert re.search(warning, res.stdout), res.stdout
    assert "the camera file is kept as it is; recalibrate the camera (handeye intrinsics)" in res.stdout
    data = yaml.safe_load((session / "handeye.yaml").read_text())
    assert data["camera"]["source"] == "file" and data["camera"]["camera_matrix"][0][0] == 1408.0


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_robot_poses_in_reverse_order_are_one_error_or_a_readable_result(tmp_path):
    from ..conftest import ROOT

    session = tmp_path / "session"
    shutil.copytree(ROOT / "calib_data", session, ignore=shutil.ignore_patterns("handeye.yaml"))
    header, *rows = (session / "robot.csv").read_text().splitlines()
    poses = [row.split(",", 1)[1] for row in rows][::-1]  # each image gets another image's pose
    (session / "robot.csv").write_text("\n".join([header] + [f"{row.split(',', 1)[0]},{pose}"
                                                              for row, pose in zip(rows, poses)]) + "\n")
    # main: "internal error: LinAlgError: Singular matrix" (the refinement's per-image blocks)
    res = run("solve", session)
    assert res.exit_code == 1 and "do not fit one rigid hand-eye chain" in one_line_error(res)
    res = run("solve", session, "--skip-checks")
    assert res.exit_code == 0, res.output
    assert run("verify", session / "handeye.yaml", session).exit_code == 0


# ------------------------------------------------------- installed entry point


def handeye_exe() -> str:
    exe = Path(sys.executable).with_name("handeye")
    if not exe.exists():
        pytest.fail(f"the handeye entry point is not installed beside {sys.executable}: pip install -e .")
    return str(exe)


def test_entry_point_solves(tmp_path, eye_in_hand_session):
    out = tmp_path / "r.yaml"
    proc = subprocess.run([handeye_exe(), "solve", str(eye_in_hand_session), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "cam2gripper" in proc.stdout and out.is_file()


def test_entry_point_bad_input_is_one_line(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "robot.csv").write_text("x,y\n1,2\n")
    (tmp_path / "board.yaml").write_text("type: charuco\n")
    env = {k: v for k, v in os.environ.items() if k != "HANDEYE_DEBUG"}
    proc = subprocess.run([handeye_exe(), "solve", str(tmp_path)], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith("error: ")


def test_entry_point_verify_and_export_after_solve(tmp_path, eye_in_hand_session):
    out = tmp_path / "r.yaml"
    exe = handeye_exe()
    subprocess.run([exe, "solve", str(eye_in_hand_session), "-o", str(out)], check=True, capture_output=True,
                   timeout=300)
    proc = subprocess.run(
        [exe, "verify", str(out), str(eye_in_hand_session), "--max-rms-px", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "PASS" in proc.stdout
    proc = subprocess.run(
        [exe, "export", str(out), "--format", "ros2-static-tf"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "static_transform_publisher" in proc.stdout and "--child-frame-id" in proc.stdout
    proc = subprocess.run([exe, "verify", str(tmp_path / "missing.yaml")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr


# ------------------------------------------------ the error budget (issue 26)


def _independent_budget(obs, x0, target0, robot_mm, robot_deg):
    """The budget of the refinement with the robot noise fixed, from core alone (not the pipeline)."""
    from handeye_cli.core.budget import error_budget, mean_board_point_cam
    from handeye_cli.core.refine import RefineProblem, RefineSettings, image_noise_from_pnp, refine_chain

    pixel_sigma, scale = image_noise_from_pnp(obs.pnp_rms_px, [len(d.corner_ids) for d in obs.detections])
    problem = RefineProblem(obs.setup, obs.gripper2base, [d.object_points for d in obs.detections],
                            [d.image_points for d in obs.detections], obs.camera.camera_matrix,
                            obs.camera.dist_coeffs, image_noise_scale=scale)
    res = refine_chain(problem, x0, target0,
                       RefineSettings(pixel_sigma, robot_mm * 1e-3, np.deg2rad(robot_deg), estimate_noise=False))
    point = mean_board_point_cam(obs.target2cam, [d.object_points for d in obs.detections])
    return error_budget(res.x, res.x_covariance_robot, res.x_covariance_corners, point)


@pytest.mark.parametrize(("pixel_sigma", "robot_mm", "robot_deg", "limiting", "words"), [
    (0.02, 0.5, 0.05, "robot", "The robot's pose error limits the result"),  # a sloppy robot, sharp corners
    (1.0, 0.005, 0.0005, "corners", "The image corners limit the result"),  # a near-perfect robot, noisy corners
])
def test_the_printed_budget_is_error_budget_of_the_refinement_and_names_the_limiting_part(
        pixel_sigma, robot_mm, robot_deg, limiting, words):
    from handeye_cli.app.solve import summary_lines
    from handeye_cli.pipeline.solve import SolveOptions, solve_observations

    from ..synthetic import synthetic

    syn = synthetic(np.random.default_rng(11), "eye-in-hand", n=12, pixel_sigma=pixel_sigma, robot_mm=robot_mm,
                    robot_deg=robot_deg)
    result = solve_observations(syn.obs, SolveOptions(robot_sigma_mm=robot_mm, robot_sigma_deg=robot_deg,
                                                      keep_all=True, check_focal_length=False, choose_model=False))
    expected = _independent_budget(syn.obs, *result.closed_form, robot_mm, robot_deg)
    budget = result.budget
    assert budget is not None and budget.limiting == expected.limiting == limiting
    assert budget.point_total_m == pytest.approx(expected.point_total_m, rel=1e-9)
    np.testing.assert_allclose(budget.point_sigma_m, expected.point_sigma_m, rtol=1e-9)
    # the parts are those of the stated 1-sigma: their squares add up to it
    np.testing.assert_allclose(budget.x_sigma_robot**2 + budget.x_sigma_corners**2, result.transform_sigma**2,
                               rtol=1e-9)
    lines = summary_lines(result, "board")
    [line] = [ln for ln in lines if ln.startswith("error budget at the board's mean position")]
    p = expected.point_cam_m * 1000
    assert f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f} mm in the camera frame)" in line
    assert f"1-sigma {expected.point_total_m * 1000:.3f} mm" in line
    assert f"from the robot {expected.point_total_robot_m * 1000:.3f} mm" in line
    assert f"from the corners {expected.point_total_corners_m * 1000:.3f} mm" in line
    advice = lines[lines.index(line) + 1]
    assert advice.strip() == expected.advice and advice.strip().startswith(words)


def test_solve_at_a_working_point_prints_and_writes_its_budget(tmp_path, eye_in_hand_session):
    default, at = tmp_path / "default.yaml", tmp_path / "at.yaml"
    res = run("solve", eye_in_hand_session, "-o", default)
    assert res.exit_code == 0, res.output + res.stderr
    res_at = run("solve", eye_in_hand_session, "-o", at, "--at", "10,-20,1500")
    assert res_at.exit_code == 0, res_at.output + res_at.stderr
    block, block_at = (yaml.safe_load(p.read_text())["error_budget"] for p in (default, at))
    np.testing.assert_allclose(block_at["point_cam_mm"], [10.0, -20.0, 1500.0], rtol=1e-12)
    assert block["point_cam_mm"][2] < 1000.0  # the board's mean position: the rendered rig's 0.3-0.7 m
    # the rotation's share grows with the distance
    assert block_at["point_total_mm"] > block["point_total_mm"]
    [line] = [ln for ln in res_at.output.splitlines() if ln.startswith("error budget at the point given")]
    assert "(10.0, -20.0, 1500.0 mm in the camera frame)" in line
    assert f"1-sigma {block_at['point_total_mm']:.3f} mm" in line
    assert block_at["advice"] in res_at.output
    # not refined: no 1-sigma, no budget, and the output says so
    closed = run("solve", eye_in_hand_session, "-o", tmp_path / "closed.yaml", "--no-refine", "--at", "0,0,500")
    assert closed.exit_code == 0, closed.output + closed.stderr
    assert "error budget: none, the answer states no 1-sigma (it was not refined)" in closed.output
    assert "error_budget" not in yaml.safe_load((tmp_path / "closed.yaml").read_text())


@pytest.mark.parametrize(("at", "message"), [
    ("0,0,nan", "--at 0,0,nan: the working point (0, 0, nan) mm is not three finite numbers"),
    ("10,0,-500", "--at 10,0,-500: the working point (10, 0, -500) mm is not in front of the camera"),
    ("0,0,0", "is not in front of the camera"),
    ("1,2", "--at '1,2' is not X,Y,Z: three numbers in mm"),
    ("a,b,c", "--at 'a,b,c' is not X,Y,Z"),
])
def test_a_working_point_that_is_none_is_one_usage_error(tmp_path, eye_in_hand_session, at, message):
    res = run("solve", eye_in_hand_session, "-o", tmp_path / "r.yaml", "--at", at)
    assert res.exit_code == 2
    assert message in one_line_error(res)
    assert not (tmp_path / "r.yaml").exists()


def test_a_board_file_with_a_key_given_twice_is_one_error_naming_the_lines(session_copy):
    board = session_copy / "board.yaml"
    text = board.read_text()
    board.write_text(text + "squares_x: 12\n")  # a hand edit that forgot the first squares_x
    line = len(text.splitlines()) + 1
    first = next(k for k, ln in enumerate(text.splitlines(), start=1) if ln.startswith("squares_x:"))
    res = run("solve", session_copy)
    assert res.exit_code == 1
    assert one_line_error(res) == (f"error: {board}:{line}: the key 'squares_x' is given twice "
                                   f"(lines {first} and {line}): keep one of them")
    assert not (session_copy / "handeye.yaml").exists()


def test_a_board_file_3_percent_larger_than_the_printed_board_is_warned_with_the_error_it_makes(tmp_path):
    from ..conftest import ROOT

    session = tmp_path / "session"
    shutil.copytree(ROOT / "calib_data", session, ignore=shutil.ignore_patterns("handeye.yaml"))
    res = run("solve", session)
    assert res.exit_code == 0 and "translations are" not in res.output  # the board file is the printed board
    board = yaml.safe_load((session / "board.yaml").read_text())
    board["square_length"], board["marker_length"] = board["square_length"] * 1.03, board["marker_length"] * 1.03
    (session / "board.yaml").write_text(yaml.safe_dump(board))
    res = run("solve", session)
    assert res.exit_code == 0, res.output
    warning = next(line for line in res.output.splitlines() if "board poses' translations" in line)
    match = re.search(r"translations are ([0-9.]+)% longer than the robot motions say \(([0-9]+) sigma\)", warning)
    assert match and abs(float(match[1]) - 3.0) <= 0.1 and int(match[2]) > 50, warning
    # the answer is off by about 3% of the board's ~0.62 m: the warning says so, the 1-sigma (~1 mm) does not
    off = re.search(r"\(([0-9]+) mm here\)", warning)
    assert off, warning
    error_mm = result_error(session, session / "handeye.yaml")[0]
    assert 15 < error_mm < 25 and abs(float(off[1]) - error_mm) < 0.25 * error_mm


def test_a_board_moved_during_the_session_is_warned_naming_the_two_images(tmp_path):
    from handeye_cli.core.geometry import rotvec_from_rotation, transform_from_pose_rotvec
    from handeye_cli.io.poses import read_robot_csv, write_robot_csv

    from ..conftest import ROOT

    session = tmp_path / "session"
    shutil.copytree(ROOT / "calib_data", session, ignore=shutil.ignore_patterns("handeye.yaml"))
    poses = read_robot_csv(session / "robot.csv")
    g = poses.gripper2base.copy()
    # the board bumped 4.5 mm and 0.5 deg after the 10th image: the same images, the robot poses
    # of the later ones moved as the board was (what the chain sees)
    g[10:] = transform_from_pose_rotvec(np.r_[0.004, -0.002, 0.0, 0.0, 0.0, np.deg2rad(0.5)]) @ g[10:]
    write_robot_csv(session / "robot.csv", poses.image_names,
                    np.c_[g[:, :3, 3], rotvec_from_rotation(g[:, :3, :3]).reshape(-1, 3)])
    res = run("solve", session)
    assert res.exit_code == 0, res.output
    warning = next(line for line in res.output.splitlines() if "seems to have moved" in line)
    assert warning.startswith("warning: the board (or the camera) seems to have moved between 009.png and 010.png: ")
    jump, ratio = re.search(r"jumps ([0-9.]+) mm there, ([0-9]+) times its scatter", warning).groups()
    assert 4.0 < float(jump) < 8.0 and int(ratio) >= 6
