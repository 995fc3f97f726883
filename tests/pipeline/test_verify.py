"""``handeye verify``: the checks (library) and the command (CliRunner on the command object)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.verify import verify
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec
from handeye_cli.io.camera_file import load_camera
from handeye_cli.pipeline.predict import board_plane_errors_m, motion_residuals
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses, write_session
from handeye_cli.pipeline.verify import check_folds, verify_session
from handeye_cli.vision.detect import project_points

from ..conftest import load_truth, random_transform, solve_to_file

#: solves and cross-validates rendered sessions: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def run(*args: object):
    return CliRunner().invoke(verify, [str(a) for a in args])


def one_error_line(res) -> str:
    """stderr of a CliRunner result, checked to be one ``error:`` line and no traceback."""
    assert "Traceback" not in res.stderr and "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


@pytest.fixture
def solved(solved_eye_in_hand) -> Path:
    return solved_eye_in_hand


@pytest.fixture(scope="module")
def fresh_session(tmp_path_factory, eye_in_hand_session) -> Path:
    """A second session of the same rig (same cam2gripper, same board on the table), other poses and seed."""
    rig = default_rig("eye-in-hand", camera=default_camera((960, 720)))
    truth = load_truth(eye_in_hand_session)
    # The rig of the shared session: if the simulator's default rig changes, this test must change too.
    assert np.allclose(rig.cam2hand, truth["transform"]["matrix"], atol=1e-12)
    assert np.allclose(rig.target2world, truth["target"]["matrix"], atol=1e-12)
    sim = simulate_poses(rig, 8, np.random.default_rng(1017))
    return write_session(tmp_path_factory.mktemp("fresh"), sim, seed=1017, jobs=2)


def edited_result(src: Path, dst: Path, edit) -> Path:
    data = yaml.safe_load(src.read_text())
    edit(data)
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


def shift_translation(block: dict, delta_m: np.ndarray) -> None:
    m = np.array(block["matrix"], dtype=float)
    m[:3, 3] += delta_m
    block["matrix"] = m.tolist()
    block["translation"] = m[:3, 3].tolist()


# ------------------------------------------------------------------ the math


def test_board_plane_error_of_a_known_pixel_shift():
    # Fronto-parallel board at 0.5 m, no distortion: a shift of du pixels is du * z / f metres on the board.
    cam = CameraIntrinsics(np.array([[1000.0, 0, 480], [0, 1000.0, 360], [0, 0, 1]]), np.zeros(5), (960, 720))
    target2cam = transform_from_pose_rotvec([-0.1, -0.08, 0.5, 0, 0, 0])
    obj = np.array([[0.03, 0.03, 0], [0.09, 0.06, 0], [0.15, 0.12, 0]], dtype=float)
    px = project_points(obj, target2cam, cam)
    shift = np.array([[2.0, 0.0], [0.0, -1.0], [3.0, 4.0]])
    err = board_plane_errors_m(obj, px + shift, target2cam, cam)
    np.testing.assert_allclose(err, np.linalg.norm(shift, axis=1) * 0.5 / 1000.0, rtol=1e-9)


def test_board_plane_error_is_zero_for_exact_corners_under_distortion(rng):
    cam = default_camera((960, 720))
    target2cam = transform_from_pose_rotvec([-0.12, -0.09, 0.55, 0.3, -0.2, 0.1])
    obj = np.c_[rng.uniform(0, 0.3, (20, 2)), np.zeros(20)]
    err = board_plane_errors_m(obj, project_points(obj, target2cam, cam), target2cam, cam)
    assert np.nanmax(err) < 1e-9  # undistortion iterated to convergence


def test_motion_residuals_vanish_for_the_true_transform_only(rng):
    x = random_transform(rng, 0.5, 0.1)
    target2world = random_transform(rng, 1.0, 0.5)
    hand2world = np.array([random_transform(rng, 1.0, 0.4) for _ in range(6)])
    target2cam = np.array([invert_transform(h @ x) @ target2world for h in hand2world])
    pairs, dt, dr = motion_residuals(hand2world, x, target2cam)
    assert len(pairs) == 15 and np.all(pairs[:, 0] < pairs[:, 1])  # every pair of 6 images
    assert dt.max() < 1e-12 and dr.max() < 1e-9
    wrong = x @ transform_from_pose_rotvec([0.005, 0, 0, 0, 0, 0])
    _, dt_wrong, _ = motion_residuals(hand2world, wrong, target2cam)
    assert dt_wrong.max() > 1e-3  # a 5 mm error in X shows up at the millimetre level


def test_fold_counts_that_cannot_solve_are_refused():
    from handeye_cli.core.errors import UsageError

    check_folds(10, 10)
    check_folds(10, 2)
    for n, k, msg in ((10, 1, "at least 2"), (10, 11, "only 10 usable"), (5, 2, "leaves 2 images")):
        with pytest.raises(UsageError, match=msg):
            check_folds(n, k)


# ------------------------------------------------------------------ verification


def test_correct_result_verifies_under_half_a_pixel(tmp_path, solved, eye_in_hand_session):
    out = tmp_path / "report.yaml"
    res = run(solved, eye_in_hand_session, "--max-rms-px", "1", "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    assert "PASS: reprojection RMS" in res.output
    rep = yaml.safe_load(out.read_text())
    assert rep["format"] == "handeye-verify" and rep["verdict"] == "pass"
    assert rep["reprojection"]["rms_px"] < 0.5
    assert set(rep["reprojection"]["per_image"]) == {f"{k:03d}.png" for k in range(10)}
    # 0.1 mm / 0.01 deg robot noise: the board pose implied per image scatters by a fraction of a mm.
    assert rep["consistency"]["translation_mm"] < 1.0 and rep["consistency"]["rotation_deg"] < 0.1
    assert rep["reprojection"]["rms_mm"] < 0.5
    assert rep["images"]["same_as_solve"] is True
    assert any("images the result was solved from" in n for n in rep["notes"])
    # Same chain, same images, same intrinsics: verify's figures are the solve's own residuals.
    stored = yaml.safe_load(solved.read_text())["residuals"]["per_image"]
    for name, block in rep["reprojection"]["per_image"].items():
        assert block["rms_px"] == pytest.approx(stored[name]["reprojection_rms_px"], abs=2e-6)
        assert rep["consistency"]["per_image"][name]["translation_mm"] == pytest.approx(
            stored[name]["target_translation_mm"], abs=2e-6
        )


def test_eye_to_hand_result_verifies(tmp_path, eye_to_hand_session):
    result = solve_to_file(eye_to_hand_session, tmp_path / "r.yaml", "eye-to-hand")
    res = run(result, eye_to_hand_session, "--max-rms-px", "0.5", "-o", tmp_path / "rep.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    rep = yaml.safe_load((tmp_path / "rep.yaml").read_text())
    assert rep["setup"] == "eye-to-hand" and rep["transform"]["name"] == "cam2base"
    assert rep["reprojection"]["rms_px"] < 0.5


def test_translation_moved_by_5_mm_fails(tmp_path, solved, eye_in_hand_session):
    bad = edited_result(
        solved, tmp_path / "bad.yaml", lambda d: shift_translation(d["transform"], np.array([0.003, -0.004, 0.0]))
    )
    out = tmp_path / "report.yaml"
    res = run(bad, eye_in_hand_session, "--max-rms-px", "1", "-o", out)
    assert res.exit_code == 1, res.output + res.stderr
    assert res.stderr == ""  # a failed check is a result, not an error
    assert "FAIL: reprojection RMS" in res.output
    rep = yaml.safe_load(out.read_text())  # the report is written before the exit status is set
    assert rep["verdict"] == "fail" and rep["threshold"] == {"max_rms_px": 1.0, "given": True}
    assert rep["reprojection"]["rms_px"] > 1.0
    # The 5 mm shows up in millimetres too: the chain puts the board millimetres off.
    assert rep["reprojection"]["rms_mm"] > 2.0
    assert rep["images"]["same_as_solve"] is True
    # Re-fitting the board pose does not rescue it: the note blames the transform, not the board.
    assert any("the transform itself is off" in n for n in rep["notes"])
    # Without --max-rms-px the verdict still says FAIL, and the exit status stays 0.
    res = run(bad, eye_in_hand_session)
    assert res.exit_code == 0 and "FAIL" in res.output and "default threshold" in res.output


def test_cross_validation_error_is_at_least_the_in_sample_error(tmp_path, solved, eye_in_hand_session):
    out = tmp_path / "report.yaml"
    res = run(solved, eye_in_hand_session, "--cv", "5", "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    cv = yaml.safe_load(out.read_text())["cross_validation"]
    assert cv["folds"] == 5 and cv["leave_one_out"] is False
    assert cv["rms_px"] >= cv["in_sample_rms_px"] > 0
    assert sorted({b["fold"] for b in cv["per_image"].values()}) == [1, 2, 3, 4, 5]
    assert len(cv["per_image"]) == 10
    assert "cross-validation (5-fold" in res.output


def test_leave_one_out_in_the_library(solved, eye_in_hand_session):
    sv = verify_session(solved, eye_in_hand_session, cv_folds="loo", jobs=2)
    cv = sv.verification.cross_validation
    assert cv is not None and cv.leave_one_out and cv.folds == 10
    assert cv.rms_px >= cv.in_sample_rms_px
    # Each image is predicted by a solve that never saw it: on average worse than its in-sample fit.
    in_sample = {c.name: c.rms_px for c in sv.verification.images}
    assert np.mean([p.rms_px for p in cv.predicted]) > np.mean(list(in_sample.values())) * 0.99
    # Leaving one image out of ten moves the answer by a fraction of a millimetre on this clean session.
    assert cv.spread_translation_mm < 0.5


def test_fresh_session_of_the_same_rig_passes(tmp_path, solved, fresh_session):
    out = tmp_path / "report.yaml"
    res = run(solved, fresh_session, "--max-rms-px", "1", "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    rep = yaml.safe_load(out.read_text())
    assert rep["images"]["checked"] == 8 and rep["images"]["same_as_solve"] is False
    assert not any("solved from" in n for n in rep["notes"])
    # New robot noise on new poses, plus the solve's own error: still well under a pixel.
    assert rep["reprojection"]["rms_px"] < 0.6
    assert rep["consistency"]["target_offset_translation_mm"] < 1.0


def test_board_moved_since_the_solve_is_pointed_out(tmp_path, solved, fresh_session):
    # The result's board pose 10 mm off is what verify sees when the board was moved after the solve.
    moved = edited_result(
        solved, tmp_path / "moved.yaml", lambda d: shift_translation(d["target"], np.array([0.006, 0.008, 0.0]))
    )
    sv = verify_session(moved, fresh_session, max_rms_px=1.0, jobs=2)
    v = sv.verification
    assert not v.passed and v.rms_px > 5.0
    assert v.target_offset_translation_mm == pytest.approx(10.0, abs=1.0)
    assert v.refit_target_rms_px < 0.6  # the transform itself still holds
    assert any("board pose this session implies" in n for n in v.notes)


def test_session_defaults_to_the_result_folder(tmp_path, eye_in_hand_session):
    s = tmp_path / "s"
    shutil.copytree(eye_in_hand_session, s)
    solve_to_file(s, s / "handeye.yaml", "eye-in-hand")
    res = run(s / "handeye.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    assert "10 images checked" in res.output


def test_camera_option_replaces_the_result_intrinsics(tmp_path, solved, eye_in_hand_session):
    # Wrong intrinsics (focal length 3% off) given with --camera make the check fail.
    cam = load_camera(eye_in_hand_session / "camera.yaml")
    k = cam.camera_matrix.copy()
    k[0, 0] *= 1.03
    k[1, 1] *= 1.03
    from handeye_cli.io.camera_file import write_camera

    write_camera(tmp_path / "cam.yaml", CameraIntrinsics(k, cam.dist_coeffs, cam.image_size))
    out = tmp_path / "rep.yaml"
    res = run(solved, eye_in_hand_session, "--camera", tmp_path / "cam.yaml", "-o", out, "--max-rms-px", "1")
    rep = yaml.safe_load(out.read_text())
    assert rep["camera"]["source"] == str(tmp_path / "cam.yaml")
    assert res.exit_code == 1 and rep["reprojection"]["rms_px"] > 1.0


# ------------------------------------------------------------------ bad input


def test_not_a_handeye_result(eye_in_hand_session):
    res = run(eye_in_hand_session / "board.yaml", eye_in_hand_session)
    assert res.exit_code == 1
    assert "not a handeye result file" in one_error_line(res)


def test_a_camera_file_given_as_the_result_is_named_as_one(eye_in_hand_session):
    res = run(eye_in_hand_session / "camera.yaml", eye_in_hand_session)
    assert res.exit_code == 1
    assert "camera.yaml: an OpenCV FileStorage file (it starts with %YAML:), such as a camera file, not a result " \
           "file" in one_error_line(res)


def test_missing_result_file(tmp_path, eye_in_hand_session):
    res = run(tmp_path / "nope.yaml", eye_in_hand_session)
    assert res.exit_code == 2
    assert "does not exist" in one_error_line(res)


def test_result_of_the_other_setup(tmp_path, solved, eye_in_hand_session):
    def to_eye_to_hand(d):
        d["setup"] = "eye-to-hand"
        d["transform"]["name"] = "cam2base"
        d["target"]["name"] = "target2gripper"

    other = edited_result(solved, tmp_path / "e2h.yaml", to_eye_to_hand)
    res = run(other, eye_in_hand_session)
    assert res.exit_code == 1
    line = one_error_line(res)
    assert "is an eye-to-hand result (cam2base)" in line and "says eye-in-hand" in line


def test_images_without_the_board(tmp_path, solved, eye_in_hand_session):
    s = tmp_path / "s"
    shutil.copytree(eye_in_hand_session, s)
    blank = cv2.imencode(".png", np.full((720, 960), 128, np.uint8))[1].tobytes()
    for p in (s / "images").iterdir():
        p.write_bytes(blank)
    res = run(solved, s)
    assert res.exit_code == 1
    line = one_error_line(res)
    assert "found in none of the 10 images" in line and "no board markers found" in line


def test_result_intrinsics_of_another_resolution(tmp_path, solved, eye_in_hand_session):
    def resize(d):
        d["camera"]["image_width"] = 1280
        d["camera"]["image_height"] = 960

    other = edited_result(solved, tmp_path / "r.yaml", resize)
    res = run(other, eye_in_hand_session)
    assert res.exit_code == 1
    assert "the result's intrinsics are for 1280x960 images but 000.png is 960x720" in one_error_line(res)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--cv", "1"], "2 folds or more"),
        (["--cv", "five"], "not a number of folds"),
        (["--cv", "11"], "only 10 usable images"),
        (["--max-rms-px", "0"], "positive number of pixels"),
    ],
)
def test_bad_options(solved, eye_in_hand_session, args, message):
    res = run(solved, eye_in_hand_session, *args)
    assert res.exit_code == 2
    assert message in one_error_line(res)


def test_output_paths_are_checked_before_work(tmp_path, solved, eye_in_hand_session):
    res = run(solved, eye_in_hand_session, "-o", tmp_path / "no" / "r.yaml")
    assert res.exit_code == 2 and "does not exist" in one_error_line(res)
    res = run(solved, eye_in_hand_session, "--overlays", eye_in_hand_session / "images")
    assert res.exit_code == 2 and "is the images folder" in one_error_line(res)
    assert not list((eye_in_hand_session / "images").glob("*_overlay.png"))


def test_an_image_without_the_board_is_skipped_and_reported(tmp_path, solved, eye_in_hand_session):
    s = tmp_path / "s"
    shutil.copytree(eye_in_hand_session, s)
    (s / "images" / "004.png").write_bytes(cv2.imencode(".png", np.full((720, 960), 90, np.uint8))[1].tobytes())
    res = run(solved, s, "-o", tmp_path / "rep.yaml", "--report", tmp_path / "r.html")
    assert res.exit_code == 0, res.output + res.stderr
    assert "skipped 004.png: no board markers found" in res.output
    rep = yaml.safe_load((tmp_path / "rep.yaml").read_text())
    assert rep["images"]["checked"] == 9 and rep["images"]["skipped"] == {"004.png": "no board markers found"}
    assert "004.png" not in rep["reprojection"]["per_image"]
    assert rep["images"]["same_as_solve"] is False  # 004.png was in the solve and is missing here
    assert 'id="skipped"' in (tmp_path / "r.html").read_text(encoding="utf-8")


# ------------------------------------------------------------------ hostile numbers


def run_main(*args: object):
    from handeye_cli.app.cli import main

    return CliRunner().invoke(main, ["verify", *[str(a) for a in args]])


def camera_file(src: Path, dst: Path, edit) -> Path:
    """The session's camera file with ``edit(camera_matrix (3, 3), distortion (k,))`` applied, as OpenCV YAML."""
    cam = load_camera(src)
    k, d = cam.camera_matrix.copy(), cam.dist_coeffs.copy()
    d = edit(k, d)
    rows = lambda a: ", ".join(repr(float(v)) for v in np.ravel(a))  # noqa: E731
    dst.write_text(
        f"%YAML:1.0\n---\nimage_width: {cam.image_size[0]}\nimage_height: {cam.image_size[1]}\n"
        f"camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {rows(k)} ]\n"
        f"distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {len(d)}\n   dt: d\n   data: [ {rows(d)} ]\n"
    )
    return dst


def _set(index, value):
    def edit(k, d):
        k[index] = value
        return d
    return edit


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda k, d: np.full(5, 1e308), r"distortion_coefficients k1 is 1e\+308, beyond 1e\+06 by magnitude"),
        (_set((0, 0), 1e308), r"camera_matrix fx is 1e\+308 px, outside \[1, 1e\+06\] px"),
        (_set((0, 2), -1e5), r"camera_matrix cx is -100000 px, outside \[-960, 1920\] px"),
    ],
)
def test_verify_refuses_a_camera_file_beyond_physical_bounds(tmp_path, solved, eye_in_hand_session, edit, message):
    cam = camera_file(eye_in_hand_session / "camera.yaml", tmp_path / "cam.yaml", edit)
    out = tmp_path / "rep.yaml"
    res = run_main(solved, eye_in_hand_session, "--camera", cam, "-o", out)
    assert res.exit_code == 1, res.output
    line = one_error_line(res)
    assert line.startswith(f"error: {cam}: ") and re.search(message, line), line
    assert res.stdout == "" and not out.exists()


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_verify_with_intrinsics_the_images_cannot_fit_is_one_error(tmp_path, solved, eye_in_hand_session):
    # within every bound, but a rational model that folds the image over: every board pose
    # fit comes out NaN or 1e77 m away (main: "internal error: LinAlgError", after warnings)
    cam = camera_file(eye_in_hand_session / "camera.yaml", tmp_path / "cam.yaml", lambda k, d: np.full(8, 1000.0))
    res = run_main(solved, eye_in_hand_session, "--camera", cam)
    assert res.exit_code == 1, res.output
    assert one_error_line(res) == (
        "error: no image has a board pose to check: the board pose fitted through the intrinsics is not finite "
        "or beyond 20 m: the intrinsics do not fit this camera"
    )


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_an_image_whose_board_pose_is_no_pose_is_reported_and_the_rest_verified(solved, eye_in_hand_session):
    from dataclasses import replace

    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.result_file import load_result
    from handeye_cli.io.session import SessionPaths
    from handeye_cli.pipeline.observe import observe_session
    from handeye_cli.pipeline.verify import verify_observations

    result = load_result(solved)
    s = eye_in_hand_session
    obs = observe_session(SessionPaths(s / "images", s / "robot.csv", session_file=s / "session.yaml"),
                          load_board(s / "board.yaml"), result.camera, "eye-in-hand", jobs=2)
    target2cam = obs.target2cam.copy()
    target2cam[3, :3, 3] = [3.7e77, 3.3e77, 0.0]  # what a folding lens model made of 003.png
    target2cam[6, 0, 3] = np.nan
    pnp = list(obs.pnp_rms_px)
    pnp[8] = np.inf
    v = verify_observations(replace(obs, target2cam=target2cam, pnp_rms_px=pnp), result)
    assert sorted(v.skipped) == ["003.png", "006.png", "008.png"]
    assert all("board pose fitted through the intrinsics is not finite or beyond 20 m" in r for r in v.skipped.values())
    assert [c.name for c in v.images] == [n for n in obs.images if n not in v.skipped]
    figures = [v.rms_px, v.max_px, v.rms_mm, v.consistency_translation_mm, v.motion_translation_mm,
               v.target_offset_translation_mm, v.refit_target_rms_px]
    assert np.all(np.isfinite(figures)) and v.passed


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("value_m, shown", [(1e308, "1e+308"), (-1e6, "1e+06")])
def test_verify_refuses_a_result_beyond_the_cell(tmp_path, solved, eye_in_hand_session, value_m, shown):
    path = edited_result(solved, tmp_path / "absurd.yaml", lambda d: shift_translation(d["target"], [value_m, 0, 0]))
    out = tmp_path / "rep.yaml"
    res = run_main(path, eye_in_hand_session, "-o", out, "--report", tmp_path / "r.html")
    assert res.exit_code == 1, res.output
    assert one_error_line(res).startswith(f"error: {path}: 'target.matrix' translation is {shown} m long, beyond 20 m")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["absurd.yaml"]


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_result_far_off_but_within_the_cell_fails_with_its_report_and_overlays(tmp_path, solved,
                                                                                eye_in_hand_session):
    # the board 9.9 m aside: the predicted corners land ~1e20 px away, beyond OpenCV's
    # 32-bit drawing coordinates and numpy's int64 ticks (main: "internal error: error" from cv2.line)
    path = edited_result(solved, tmp_path / "far.yaml", lambda d: shift_translation(d["target"], [0, 9.9, 0]))
    out, html, overlays = tmp_path / "rep.yaml", tmp_path / "r.html", tmp_path / "ov"
    res = run_main(path, eye_in_hand_session, "-o", out, "--report", html, "--overlays", overlays)
    assert res.exit_code == 0 and res.exception is None, res.output  # no --max-rms-px: the verdict is printed
    assert "internal error" not in res.output and "FAIL: reprojection RMS" in res.stdout
    rep = yaml.safe_load(out.read_text())
    assert 1e6 < rep["reprojection"]["rms_px"] < np.inf
    assert len(list(overlays.glob("*_overlay.png"))) == 10 and 'id="plot-histogram"' in html.read_text()


#: A figure printed fixed-point with more than 7 digits before its point ("147678610373400494080.000 px").
_UNREADABLE = re.compile(r"\d{8,}\.\d+ (px|mm|deg)")


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_huge_figures_are_printed_with_a_power_of_ten(tmp_path, solved, eye_in_hand_session):
    path = edited_result(solved, tmp_path / "far.yaml", lambda d: shift_translation(d["target"], [0, 9.9, 0]))
    res = run_main(path, eye_in_hand_session, "--cv", "3")
    assert res.exit_code == 0, res.output
    # main: "RMS 147678610373400494080.000 px, max ..."
    assert not _UNREADABLE.search(res.stdout), res.stdout
    assert not re.search(r"\b(inf|nan) (px|mm|deg)", res.stdout), res.stdout
    rms = re.search(r"FAIL: reprojection RMS (\S+) px", res.stdout)
    assert rms and re.fullmatch(r"\d\.\d\de\+\d\d", rms.group(1)), res.stdout
    assert re.search(r"through robot pose, cam2gripper, target2base: RMS \d\.\d\de\+\d\d px, max \d\.\d\de\+\d\d px",
                     res.stdout), res.stdout
