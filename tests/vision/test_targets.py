"""The targets (vision/targets/): the registry, each target's points, rendered sessions that solve to the
truth, pages that detect, a real circle grid that solves."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.errors import BoardFileError
from handeye_cli.core.flips import board_symmetry, relabel_detection, resolve_observation_flips
from handeye_cli.core.geometry import invert_transform, mean_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session
from handeye_cli.pipeline.solve import solve_observations, solve_session
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam, project_points, read_gray
from handeye_cli.vision.intrinsics import calibrate_detections
from handeye_cli.vision.targets import TARGETS, AprilGrid, CharucoBoard, Chessboard, CircleGrid, DictionarySpec

from ..conftest import one_line_error, shared_session

BOARDS = {
    "symmetric": CircleGrid(7, 5, 0.03),
    "asymmetric": CircleGrid(4, 9, 0.02, "asymmetric"),
    "aprilgrid": AprilGrid(6, 5, 0.04, 0.3),
    "square": CircleGrid(6, 6, 0.03),
}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict[str, Path]:
    out = {}
    for name, board in BOARDS.items():
        folder = tmp_path_factory.mktemp(name) / "session"
        simulate_session(folder, SimulateOptions(setup="eye-in-hand", n_poses=12, seed=1, image_size=(960, 720)),
                                                 board=board, jobs=2)
        out[name] = folder
    return out


def truth_of(session: Path) -> np.ndarray:
    return np.array(yaml.safe_load((session / "ground_truth.yaml").read_text())["transform"]["matrix"])


def observations(session: Path, board):  # type: ignore[no-untyped-def]
    return gather_observations(
        session / "images", read_robot_csv(session / "robot.csv"), board, load_camera(session / "camera.yaml"),
        "eye-in-hand", DetectionPass(jobs=2),
    )


#: One board of every registered type: a new target adds its example here (the first test checks it).
EXAMPLES = {
    "charuco": CharucoBoard(8, 6, 0.03, 0.022, DictionarySpec(generate_markers=30, generate_bits=5, generate_seed=4)),
    "chessboard": Chessboard(9, 6, 0.025),
    "circles": CircleGrid(4, 11, 0.015, "asymmetric", diameter=0.007, white_on_black=True),
    "aprilgrid": AprilGrid(6, 5, 0.04, 0.3, border_bits=1),
}


def as_set(points: np.ndarray) -> set[tuple[float, float]]:
    return {(round(float(x), 9), round(float(y), 9)) for x, y in points[:, :2]}


def test_every_registered_type_has_an_example_of_its_class():
    assert list(TARGETS) == ["charuco", "chessboard", "circles", "aprilgrid"]  # the order messages list them in
    assert list(EXAMPLES) == list(TARGETS)
    for kind, target in TARGETS.items():
        assert target.type == kind and type(EXAMPLES[kind]) is target


@pytest.mark.parametrize("kind", list(EXAMPLES))
def test_every_registered_type_round_trips_board_file_to_class_to_board_file(tmp_path, kind):
    first, second = tmp_path / "first.yaml", tmp_path / "second.yaml"
    write_board(first, EXAMPLES[kind])
    assert yaml.safe_load(first.read_text())["type"] == kind
    board = load_board(first)
    assert board == EXAMPLES[kind] and type(board) is TARGETS[kind]
    write_board(second, board)
    assert second.read_bytes() == first.read_bytes()


@pytest.mark.parametrize("kind", list(EXAMPLES))
def test_every_registered_type_states_consistent_facts(kind):
    board = EXAMPLES[kind]
    pts = board.corner_points()
    assert pts.shape == (board.corner_count, 3) and len(as_set(pts)) == board.corner_count and not pts[:, 2].any()
    # inside the printed area (to rounding: an AprilGrid's outer corners are on its edge)
    assert np.all(pts[:, :2] >= 0) and np.all(pts[:, :2] <= np.array(board.size_m) + 1e-12)
    texture = board.texture(20)  # px_per_unit pixels per unit_m
    np.testing.assert_allclose(np.array(texture.shape[::-1]) / 20 * board.unit_m, board.size_m, rtol=1e-9)
    grid = board.point_grid()
    if grid is not None:  # the grid's formula gives the same points, in the same order
        ids = np.arange(board.corner_count)
        col, row = ids % grid.columns, ids // grid.columns
        across = 2 * col + row % 2 + 1 if grid.staggered else col + 1
        np.testing.assert_allclose(pts[:, :2], np.stack([across, row + 1], axis=1) * grid.spacing, atol=1e-15)
        assert grid.extent_m == pytest.approx(board.size_m)
    assert board.feature_pitch_m > 0 and board.describe() and board.caption()


def test_an_unknown_type_names_the_known_ones_in_one_line(tmp_path):
    path = tmp_path / "board.yaml"
    path.write_text("type: hexagons\nsides: 6\n")
    with pytest.raises(BoardFileError) as err:
        load_board(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: ") and "got 'hexagons'" in message
    assert f"one of {', '.join(TARGETS)}" in message
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "out"), "--board", str(path)])
    assert res.exit_code == 1
    assert one_line_error(res) == f"error: {message}"


def test_symmetric_circle_grid_points_start_one_spacing_in_from_the_origin():
    board = CircleGrid(7, 5, 0.03)
    pts = board.corner_points()
    assert pts.shape == (35, 3) and board.corner_count == 35
    np.testing.assert_allclose(pts[0], [0.03, 0.03, 0.0])
    np.testing.assert_allclose(pts[1] - pts[0], [0.03, 0.0, 0.0])  # along a row: x
    np.testing.assert_allclose(pts[7] - pts[0], [0.0, 0.03, 0.0])  # next row: y
    np.testing.assert_allclose(board.size_m, (0.24, 0.18))  # a margin of one spacing all round
    np.testing.assert_allclose(pts[-1, :2] + 0.03, board.size_m)


def test_asymmetric_circle_grid_follows_opencvs_sample_layout():
    # OpenCV's calibration sample: ((2 j + i % 2) s, i s) for row i, column j; shifted by (s, s) here
    board = CircleGrid(4, 11, 0.02, "asymmetric")
    i, j = np.divmod(np.arange(44), 4)
    expected = np.stack([(2 * j + i % 2 + 1) * 0.02, (i + 1) * 0.02, np.zeros(44)], axis=1)
    np.testing.assert_allclose(board.corner_points(), expected)
    np.testing.assert_allclose(board.size_m, (9 * 0.02, 12 * 0.02))


def test_aprilgrid_tag_zero_is_at_the_bottom_left_with_kalibr_corner_order():
    board = AprilGrid(6, 5, 0.04, 0.25)
    pts = board.corner_points()
    pitch = 0.04 * 1.25
    assert pts.shape == (120, 3) and board.pitch == pytest.approx(pitch)
    h = board.size_m[1]
    assert h == pytest.approx(5 * pitch - 0.01)
    # tag 0: bottom-left of the grid as printed (y down in the target frame)
    np.testing.assert_allclose(pts[0:4, :2], [[0, h], [0.04, h], [0.04, h - 0.04], [0, h - 0.04]], atol=1e-12)
    # ids run along the bottom row first, then upwards
    np.testing.assert_allclose(pts[4 * 1 + 0, :2], [pitch, h], atol=1e-12)
    np.testing.assert_allclose(pts[4 * 6 + 0, :2], [0, h - pitch], atol=1e-12)
    # the last tag is at the top right; its top-right corner is the grid's outer corner
    np.testing.assert_allclose(pts[4 * 29 + 2, :2], [board.size_m[0], 0.0], atol=1e-12)
    # every corner is distinct
    assert len(as_set(pts)) == 120


@pytest.mark.slow
@pytest.mark.parametrize("name", ["symmetric", "asymmetric", "aprilgrid"])
def test_rendered_session_solves_to_the_truth(sessions, name):
    session = sessions[name]
    board = load_board(session / "board.yaml")
    assert board == BOARDS[name]  # the session's board file reads back as the board rendered
    result = solve_session(session / "images", session / "robot.csv", board, load_camera(session / "camera.yaml"),
                           jobs=2)
    assert len(result.images_used) == 12 and not result.images_skipped
    # texture, corner_points and detection agree: the board poses fit their points to a few
    # hundredths of a pixel (render noise), far below a half-pixel mistake in the layout
    assert max(r.pnp_rms_px for r in result.residuals) < 0.06
    # The error is the robot noise's (0.1 mm / 0.01 deg a pose, 12 poses): a chessboard
    # session of the same poses lands 0.01-0.22 mm / 0.008-0.02 deg off over seeds 1, 2,
    # 3, 5, 7, and these targets 0.07-0.33 mm / 0.003-0.022 deg (seed 1: 0.15-0.26 mm).
    dt, dr = transform_difference(result.transform, truth_of(session))
    assert dt * 1000 < 0.3 and np.rad2deg(dr) < 0.03, (dt * 1000, np.rad2deg(dr))


def _ellipse_centres_px(board: CircleGrid, target2cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Centres of the circles' images through a pinhole camera ``k``: each circle's conic
    carried to the image by the board plane's homography (an independent check of the outline centroid)."""
    h = k @ np.c_[target2cam[:3, :2], target2cam[:3, 3]]
    h_inv = np.linalg.inv(h)
    r = board.diameter_m / 2
    out = []
    for cx, cy, _ in board.corner_points():
        c = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - r * r]])
        image_conic = h_inv.T @ c @ h_inv
        out.append(np.linalg.solve(image_conic[:2, :2], -image_conic[:2, 2]))
    return np.array(out)


def test_circle_centre_bias_is_none_face_on_and_the_ellipse_centres_tilted():
    board = CircleGrid(7, 5, 0.03)
    ids = np.arange(board.corner_count)
    k = np.array([[900.0, 0.0, 640.0], [0.0, 900.0, 480.0], [0.0, 0.0, 1.0]])
    face_on = np.eye(4)
    face_on[:3, 3] = [-0.12, -0.09, 0.5]
    # a circle parallel to the image plane images as a circle around its centre's image
    assert np.abs(board.point_bias_px(ids, face_on, k, np.zeros(5))).max() < 1e-9
    c, s = np.cos(np.radians(40.0)), np.sin(np.radians(40.0))
    tilted = face_on.copy()
    tilted[:3, :3] = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    bias = board.point_bias_px(ids, tilted, k, np.zeros(5))
    centre_px = (k @ (board.corner_points() @ tilted[:3, :3].T + tilted[:3, 3]).T).T
    expected = _ellipse_centres_px(board, tilted, k) - centre_px[:, :2] / centre_px[:, 2:]
    assert 0.1 < np.abs(expected).max() < 1.0  # tenths of a pixel: not negligible against 0.03 px of noise
    np.testing.assert_allclose(bias, expected, atol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["symmetric", "asymmetric"])
def test_circle_centres_are_moved_to_where_the_circles_centres_project(sessions, name):
    # the centroid of a tilted circle's image is not the image of its centre; measured on these
    # renders: 0.097 -> 0.025 px RMS against the truth (symmetric), 0.048 -> 0.016 (asymmetric)
    session, board = sessions[name], BOARDS[name]
    obs = observations(session, board)
    assert [n for n in obs.notes if n.startswith("the points found moved to where the board's points project")]
    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    x = np.array(truth["transform"]["matrix"])
    g2b = np.array([transform_from_pose_rotvec(np.array(truth["gripper2base_true"][im])) for im in obs.images])
    target = mean_transform(g2b @ x @ obs.target2cam)  # the board pose in the frame of its points as numbered
    finder = BoardDetector(board)
    seen, moved = [], []
    for k, det in enumerate(obs.detections):
        true_px = project_points(det.object_points, invert_transform(g2b[k] @ x) @ target, obs.camera)
        raw = finder.detect(read_gray(session / "images" / det.image), det.image).detection.image_points
        nearest = np.argmin(np.linalg.norm(raw[None] - det.image_points[:, None], axis=2), axis=1)
        seen.append(raw[nearest] - true_px)
        moved.append(det.image_points - true_px)
    rms_seen, rms_moved = (float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1)))) for e in (seen, moved))
    assert rms_moved < 0.5 * rms_seen, (rms_seen, rms_moved)


@pytest.mark.slow
def test_a_camera_calibrated_from_circle_centres_is_calibrated_again_from_their_projections(sessions):
    session, board = sessions["symmetric"], BOARDS["symmetric"]
    finder = BoardDetector(board)
    found = [finder.detect(read_gray(p), p.name).detection for p in sorted((session / "images").iterdir())]
    truth = load_camera(session / "camera.yaml").camera_matrix
    off = {}
    for given in (None, board):
        k = calibrate_detections(found, found[0].image_size, board=given).camera.camera_matrix
        off[given is not None] = np.abs(np.diag(k)[:2] - np.diag(truth)[:2]).max()
    # the centres as found make fx, fy low (measured: 0.215 px of 1056 here, 0.058 after; 0.21 and 0.006 of
    # ~1400 on a 20-view session at 1280x960)
    assert off[True] < 0.5 * off[False], off


@pytest.mark.slow
def test_square_circle_grid_quarter_turns_are_resolved(sessions):
    session = sessions["square"]
    board = BOARDS["square"]
    obs = observations(session, board)
    assert len(obs.images) == 12
    q, order = board_symmetry(board)
    assert order == 4
    rng = np.random.default_rng(4)
    planted = rng.integers(0, 4, size=len(obs.images))
    planted[:3] = [1, 2, 3]  # every turn at least once
    turns = [np.linalg.matrix_power(q, int(-k) % 4) for k in planted]
    dets = [relabel_detection(d, board, turn) for d, turn in zip(obs.detections, turns)]
    t2c = np.array([estimate_target2cam(d, obs.camera)[0] for d in dets])
    fixed, res = resolve_observation_flips(replace(obs, detections=dets, target2cam=t2c), board)
    assert res.order == 4 and res.ambiguous == [] and res.n_flipped
    assert len(set(((res.turns - planted) % 4).tolist())) == 1, (res.turns, planted)  # up to one common turn
    result = solve_observations(fixed)
    dt, dr = transform_difference(result.transform, truth_of(session))
    assert dt * 1000 < 0.3 and np.rad2deg(dr) < 0.03, (dt * 1000, np.rad2deg(dr))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["symmetric", "aprilgrid"])
def test_intrinsics_calibrate_from_both_targets(sessions, name):
    session = sessions[name]
    board = BOARDS[name]
    detector = BoardDetector(board)
    dets = [detector.detect(read_gray(p), p.name).detection for p in sorted((session / "images").glob("*.png"))]
    camera = calibrate_detections([d for d in dets if d is not None], (960, 720)).camera
    true_k = load_camera(session / "camera.yaml").camera_matrix
    # 12 views, render noise: the focal length within 0.5 %, the centre within 3 px
    assert abs(camera.camera_matrix[0, 0] / true_k[0, 0] - 1) < 0.005
    np.testing.assert_allclose(camera.camera_matrix[:2, 2], true_k[:2, 2], atol=3.0)


@pytest.mark.parametrize(
    "args, corners",
    [
        (["--type", "circles", "--grid", "7x5", "--spacing-mm", "25"], 35),
        (["--type", "circles", "--pattern", "asymmetric", "--grid", "4x11", "--spacing-mm", "15", "--white-on-black"],
         44),
        (["--type", "aprilgrid", "--grid", "6x6", "--tag-mm", "25"], 144),
    ],
)
def test_board_create_writes_a_page_that_detects(tmp_path, args, corners):
    runner = CliRunner()
    board_file, page = tmp_path / "board.yaml", tmp_path / "page.png"
    res = runner.invoke(main, ["board", "create", *args, "-o", str(board_file), "--image", str(page), "--dpi", "150"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["board", "check", str(page), "--board", str(board_file)])
    assert res.exit_code == 0, res.output
    assert f"corners: {corners} of {corners} found" in res.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--type", "circles", "--grid", "7x5"], "needs --spacing-mm"),
        (["--type", "circles", "--spacing-mm", "20"], "needs --grid"),
        (["--type", "circles", "--grid", "7by5", "--spacing-mm", "20"], "expected COLUMNSxROWS"),
        (["--type", "circles", "--grid", "7x5", "--spacing-mm", "20", "--diameter-mm", "25"], "smaller than 'spacing'"),
        (["--type", "aprilgrid", "--grid", "6x6"], "needs --tag-mm"),
        (["--type", "aprilgrid", "--grid", "30x30", "--tag-mm", "5"], "587"),
        (["--type", "aprilgrid", "--grid", "6x6", "--tag-mm", "88"], "largest tag that fits"),
        (["--type", "hexagons"], "--type must be one of"),
    ],
)
def test_board_create_refuses_bad_options_in_one_line(tmp_path, args, message):
    res = CliRunner().invoke(main, ["board", "create", *args, "-o", str(tmp_path / "b.yaml")])
    assert res.exit_code == 2, res.output
    assert message in res.output and len(res.output.strip().splitlines()) == 1, res.output


@pytest.mark.slow
def test_rosi_circles_session_solves_with_the_readme_chain_scatter():
    # Real 10x10 circle grid (industrial_calibration's test_set_10x10). Its README: the
    # symmetric finder finds the grid in all 15 images; with intrinsics calibrated from
    # the same images OpenCV's Park method leaves ~7.9 mm RMS (7.4 mm mean) of chain scatter.
    session = shared_session("rosi_circles_10x10")
    board = load_board(session / "board.yaml")
    assert board == CircleGrid(10, 10, 0.0254)
    result = solve_session(session / "images", session / "robot.csv", board, None, "eye-in-hand", jobs=2)
    assert len(result.images_used) == 15 and not result.images_skipped
    scatter = np.array([r.target_translation_mm for r in result.residuals])
    assert np.mean(scatter) < 10.0 and np.sqrt(np.mean(scatter**2)) < 10.0, scatter
    assert max(r.pnp_rms_px for r in result.residuals) < 0.5


@pytest.mark.slow
def test_a_board_file_that_lays_the_tags_out_otherwise_is_refused_for_its_board_fits(sessions, tmp_path):
    """An AprilGrid file with tagCols and tagRows swapped: every tag is detected (by id) but put in
    another place, so the board poses fit their own corners by tens of pixels; the chain then fits
    nothing, and the refusal used to point at the robot poses ("do not fit one rigid hand-eye chain")."""
    import shutil

    session = tmp_path / "session"
    shutil.copytree(sessions["aprilgrid"], session)
    board = yaml.safe_load((session / "board.yaml").read_text())
    assert (board["tagCols"], board["tagRows"]) == (6, 5)
    text = (session / "board.yaml").read_text()
    (session / "board.yaml").write_text(text.replace("tagCols: 6", "tagCols: 5").replace("tagRows: 5", "tagRows: 6"))
    res = CliRunner().invoke(main, ["solve", str(session), "--jobs", "2"])
    line = one_line_error(res)
    assert res.exit_code == 1
    assert "the board poses fit their own image points by " in line and "tagCols and tagRows" in line, line
    median_px = float(line.split(" by ")[1].split(" px")[0])
    assert median_px > 20.0
    # as printed, the same images fit within a pixel or two
    obs = observations(sessions["aprilgrid"], BOARDS["aprilgrid"])
    assert float(np.median(obs.pnp_rms_px)) < 2.0
