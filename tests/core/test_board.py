"""Point grids (core/board.py) and their turns (core/flips.py): chessboards and circle grids alike."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from handeye_cli.core.flips import (
    board_symmetry,
    half_turn_transform,
    has_turn_symmetry,
    quarter_turn_transform,
    relabel_detection,
)
from handeye_cli.vision.targets import AprilGrid, CharucoBoard, Chessboard, CircleGrid, DictionarySpec


@dataclass(frozen=True)
class FakeDetection:
    corner_ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray


def as_set(points: np.ndarray) -> set[tuple[float, float]]:
    return {(round(float(x), 9), round(float(y), 9)) for x, y in points[:, :2]}


def apply(turn: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ turn[:3, :3].T + turn[:3, 3]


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
    np.testing.assert_allclose(board_symmetry(circles)[0], half_turn_transform(8, 5, 0.025))
    np.testing.assert_allclose(board_symmetry(CircleGrid(6, 6, 0.02))[0], quarter_turn_transform(6, 0.02))
    assert circles.point_grid() == chess.point_grid()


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


def test_relabel_refuses_a_board_without_a_point_grid():
    board = AprilGrid(3, 2, 0.03, 0.3)
    det = FakeDetection(np.arange(24), np.zeros((24, 2)), board.corner_points())
    with pytest.raises(ValueError, match="has no point grid to turn"):
        relabel_detection(det, board, np.eye(4))
