"""Board descriptions: target-frame points of circle grids and AprilGrids, and the grid turns of core/flips."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from handeye_cli.core.board import AprilGrid, CharucoBoard, Chessboard, CircleGrid, DictionarySpec, point_grid
from handeye_cli.core.flips import (
    board_symmetry,
    chessboard_half_turn,
    has_turn_symmetry,
    quarter_turn_transform,
    relabel_detection,
)


@dataclass(frozen=True)
class FakeDetection:
    corner_ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray


def as_set(points: np.ndarray) -> set[tuple[float, float]]:
    return {(round(float(x), 9), round(float(y), 9)) for x, y in points[:, :2]}


def apply(turn: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ turn[:3, :3].T + turn[:3, 3]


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


@pytest.mark.parametrize(
    "board, order",
    [
        (Chessboard(9, 6, 0.03), 2),
        (Chessboard(7, 7, 0.02), 4),
        (CircleGrid(7, 5, 0.03), 2),
        (CircleGrid(10, 10, 0.0254), 4),
        (CircleGrid(4, 10, 0.02, "asymmetric"), 2),
    ],
)
def test_the_board_turn_maps_its_point_grid_onto_itself(board, order):
    turn, found = board_symmetry(board)
    assert found == order and has_turn_symmetry(board)
    pts = board.corner_points()
    assert as_set(apply(turn, pts)) == as_set(pts)
    np.testing.assert_allclose(np.linalg.matrix_power(turn, order), np.eye(4), atol=1e-12)
    # relabelling by the turn and back gives the detection it started from
    rng = np.random.default_rng(5)
    ids = np.sort(rng.choice(board.corner_count, size=min(20, board.corner_count), replace=False))
    det = FakeDetection(ids, rng.normal(size=(len(ids), 2)), pts[ids])
    turned = relabel_detection(det, board, turn)
    assert not np.array_equal(turned.corner_ids, det.corner_ids)
    # the point seen at a pixel moves to the id whose position is inv(turn) of its old one
    back = relabel_detection(turned, board, np.linalg.inv(turn))
    np.testing.assert_array_equal(back.corner_ids, det.corner_ids)
    np.testing.assert_array_equal(back.image_points, det.image_points)
    np.testing.assert_allclose(back.object_points, pts[ids])


def test_circle_grid_turns_are_the_chessboard_turns_of_the_same_grid():
    # a symmetric circle grid of nx x ny centres is the inner-corner grid of a chessboard
    circles, chess = CircleGrid(8, 5, 0.025), Chessboard(8, 5, 0.025)
    np.testing.assert_allclose(circles.corner_points(), chess.corner_points())
    np.testing.assert_allclose(board_symmetry(circles)[0], chessboard_half_turn(chess))
    np.testing.assert_allclose(board_symmetry(CircleGrid(6, 6, 0.02))[0], quarter_turn_transform(6, 0.02))
    assert point_grid(circles) == point_grid(chess)


@pytest.mark.parametrize(
    "board",
    [
        CircleGrid(4, 11, 0.02, "asymmetric"),  # odd rows: a half turn swaps shifted and unshifted rows
        AprilGrid(6, 6, 0.088, 0.3),
        CharucoBoard(8, 6, 0.03, 0.022, DictionarySpec(name="DICT_5X5_100")),
    ],
)
def test_boards_that_a_detector_tells_apart_have_no_turn(board):
    assert not has_turn_symmetry(board)
    with pytest.raises(ValueError, match="does not look the same after any turn"):
        board_symmetry(board)


def test_odd_asymmetric_grid_really_has_no_half_turn():
    board = CircleGrid(4, 11, 0.02, "asymmetric")
    w, h = board.size_m
    half = np.diag([-1.0, -1.0, 1.0, 1.0])
    half[0, 3], half[1, 3] = w, h
    assert as_set(apply(half, board.corner_points())) != as_set(board.corner_points())


def test_relabel_refuses_a_turn_that_is_not_a_symmetry():
    board = CircleGrid(7, 5, 0.03)
    det = FakeDetection(np.arange(35), np.zeros((35, 2)), board.corner_points())
    with pytest.raises(ValueError, match="does not map the board's point grid onto itself"):
        relabel_detection(det, board, quarter_turn_transform(7, 0.03))
