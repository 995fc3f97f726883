"""The touch test's prediction: board points in the base frame from rendered fresh views, against the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.errors import DataError, DetectionError, UsageError
from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec, transform_from_rotation_translation
from handeye_cli.core.model import CalibrationResult
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, default_board, default_camera, default_rig
from handeye_cli.pipeline.touch import board_points, fresh_view, predict_points
from handeye_cli.vision.detect import BoardDetector
from handeye_cli.vision.render import RenderStyle, render_view
from handeye_cli.vision.targets import board_texture

IMAGE_SIZE = (960, 720)


def result_for(setup: str, cam2hand: np.ndarray, target: np.ndarray, sigma_mm: float = 0.02,
               sigma_deg: float = 0.002, uncertainty: bool = True) -> CalibrationResult:
    """A result stating ``sigma_mm`` / ``sigma_deg`` per axis (answer and board pose)."""
    sigma = np.r_[[sigma_mm * 1e-3] * 3, np.radians([sigma_deg] * 3)] if uncertainty else None
    return CalibrationResult(setup, cam2hand, target, default_camera(IMAGE_SIZE), [], {}, [],
                             transform_sigma=sigma, target_sigma=sigma,
                             refinement={"robot_sigma_mm": 0.0, "robot_sigma_deg": 0.0}, path=Path("handeye.yaml"))


def render(target2cam: np.ndarray, seed: int) -> np.ndarray:
    board, camera = default_board(), default_camera(IMAGE_SIZE)
    return render_view(board_texture(board, 120), board.size_m, target2cam, camera, np.random.default_rng(seed),
                       RenderStyle(margin_m=PRINT_MARGIN_M))


def facing(distance_m: float, tilt_rad: float = 0.2) -> np.ndarray:
    """target2cam: the board's centre ``distance_m`` ahead on the optical axis, tilted about its x axis."""
    w, h = default_board().size_m
    tilt = transform_from_pose_rotvec([0.0, 0.0, 0.0, tilt_rad, 0.0, 0.0])
    return transform_from_rotation_translation(np.eye(3), [0.0, 0.0, distance_m]) @ tilt @ \
        transform_from_rotation_translation(np.eye(3), [-w / 2, -h / 2, 0.0])


def test_the_default_points_are_the_grids_outer_corners_and_centre():
    board = default_board()  # 10 x 7 squares of 30 mm: inner corners from 30 mm to 270 mm and 180 mm
    names, points = board_points(board)
    assert names == ["corner 1", "corner 2", "corner 3", "corner 4", "centre"]
    np.testing.assert_allclose(points, [[0.03, 0.03, 0], [0.27, 0.03, 0], [0.27, 0.18, 0], [0.03, 0.18, 0],
                                        [0.15, 0.105, 0]], atol=1e-12)
    names, points = board_points(board, [[10.0e-3, 20.0e-3, 0.0]])
    assert names == ["point 1"] and points.shape == (1, 3)
    with pytest.raises(UsageError, match="X,Y,Z triples of finite numbers"):
        board_points(board, [[np.nan, 0.0, 0.0]])
    with pytest.raises(UsageError, match="touch point 2 lies 3000 mm from the board's origin"):
        board_points(board, [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])


def test_eye_to_hand_one_view_predicts_the_board_in_the_cell_within_its_sigma():
    """The camera fixed (cam2base), the board laid in the cell in its view: the points come from the fresh
    view alone, and the stated 1-sigma covers the miss (one rendered view at 0.45-0.9 m: the issue measured
    0.3-0.8 mm at 0.45 m, which is why the board pose's own covariance must be in the 1-sigma)."""
    cam2base = default_rig("eye-to-hand").cam2hand
    detector, camera = BoardDetector(default_board()), default_camera(IMAGE_SIZE)
    names, points = board_points(default_board())
    ratios = []
    for seed, (distance, tilt) in enumerate([(0.45, 0.2), (0.6, -0.3), (0.9, 0.35)]):
        target2cam = facing(distance, tilt)
        view = fresh_view(render(target2cam, seed), detector, camera, np.eye(4))
        prediction = predict_points(result_for("eye-to-hand", cam2base, np.eye(4)), [view], names, points)
        truth = points @ (cam2base @ target2cam)[:3, :3].T + (cam2base @ target2cam)[:3, 3]
        assert prediction.used == "fresh views" and prediction.fresh_vs_solve_mm is None
        for point, true in zip(prediction.points, truth, strict=True):
            miss_mm = float(np.linalg.norm(point.point_base_m - true)) * 1000.0
            assert miss_mm <= 3 * point.sigma_mm, (distance, point.name, miss_mm, point.sigma_mm)
            ratios.append(miss_mm / point.sigma_mm)
        # the normal points to the camera's side (the printed face)
        assert float(prediction.normal_base @ (cam2base[:3, 3] - prediction.target2base[:3, 3])) > 0
        # five frames of one still viewpoint share their errors: the 1-sigma does not shrink with them
        again = predict_points(result_for("eye-to-hand", cam2base, np.eye(4)), [view] * 5, names, points)
        np.testing.assert_allclose([p.sigma_mm for p in again.points], [p.sigma_mm for p in prediction.points])
    assert max(ratios) > 0.2  # the sigma is not inflated past any use either


def test_eye_in_hand_combines_the_solve_and_a_fresh_view_and_says_when_the_board_moved():
    rig = default_rig("eye-in-hand", camera=default_camera(IMAGE_SIZE))
    target2cam = facing(0.45)
    gripper2base = rig.target2world @ invert_transform(rig.cam2hand @ target2cam)
    detector, camera = BoardDetector(default_board()), default_camera(IMAGE_SIZE)
    view = fresh_view(render(target2cam, 7), detector, camera, gripper2base)
    names, points = board_points(default_board())
    truth = points @ rig.target2world[:3, :3].T + rig.target2world[:3, 3]
    both = predict_points(result_for("eye-in-hand", rig.cam2hand, rig.target2world), [view], names, points)
    # the same view alone: as an eye-to-hand result with cam2base = gripper2base @ cam2gripper
    alone = predict_points(result_for("eye-to-hand", gripper2base @ rig.cam2hand, np.eye(4)), [view], names, points)
    assert both.used == "fresh views and the solve's board pose" and both.notes == []
    for combined, fresh, true in zip(both.points, alone.points, truth, strict=True):
        assert combined.sigma_mm < fresh.sigma_mm  # the solve's board pose adds what one view lacks
        assert np.linalg.norm(combined.point_base_m - true) * 1000.0 <= 3 * combined.sigma_mm
    moved = rig.target2world.copy()
    moved[:3, 3] += [0.004, -0.003, 0.0]  # the board pushed 5 mm since the calibration
    shifted = predict_points(result_for("eye-in-hand", rig.cam2hand, moved), [view], names, points)
    assert shifted.used == "fresh views" and shifted.fresh_vs_solve_mm is not None
    assert 4.5 < shifted.fresh_vs_solve_mm < 5.5
    assert shifted.notes[0].startswith("the board is 5.0 mm and ") and "it was moved since the calibration" in \
        shifted.notes[0]
    for point, true in zip(shifted.points, truth, strict=True):  # where the camera sees it now
        assert np.linalg.norm(point.point_base_m - true) * 1000.0 <= 3 * point.sigma_mm


def test_bad_input_no_board_no_sigma():
    detector, camera = BoardDetector(default_board()), default_camera(IMAGE_SIZE)
    blank = np.full((IMAGE_SIZE[1], IMAGE_SIZE[0]), 128, np.uint8)
    with pytest.raises(DetectionError, match="the board is not in view in the fresh frame"):
        fresh_view(blank, detector, camera, np.eye(4))
    view = fresh_view(render(facing(0.5), 1), detector, camera, np.eye(4))
    names, points = board_points(default_board())
    with pytest.raises(DataError, match="states no 1-sigma"):
        predict_points(result_for("eye-to-hand", np.eye(4), np.eye(4), uncertainty=False), [view], names, points)
    with pytest.raises(DetectionError, match="no fresh frame of the board"):
        predict_points(result_for("eye-to-hand", np.eye(4), np.eye(4)), [], names, points)
