"""Chessboard corner-order flips: the half turn, PnP on reversed ids, and their resolution."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from handeye_cli.core.flips import (
    board_symmetry,
    half_turn_transform,
    quarter_turn_transform,
    relabel_detection,
    resolve_observation_flips,
    resolve_turns,
)
from handeye_cli.core.geometry import invert_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate import SimulateOptions, default_rig, simulate_poses, simulate_session
from handeye_cli.pipeline.solve import solve_observations
from handeye_cli.vision.detect import estimate_target2cam
from handeye_cli.vision.targets import Chessboard

from ..conftest import shared_session

#: renders chessboard sessions and resolves their turns: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow

BOARD = Chessboard(9, 6, 0.03)


def chessboard_half_turn(board: Chessboard) -> np.ndarray:
    """The half turn of the board's inner-corner grid (what reversing the corner ids does)."""
    return half_turn_transform(board.inner_corners_x, board.inner_corners_y, board.square_length)


def plant(obs, board, flipped):
    """Reverse the corner order of the images where ``flipped`` is True, as a detector would."""
    detections = [
        relabel_detection(d, board, chessboard_half_turn(board)) if fl else d for d, fl in zip(obs.detections, flipped)
    ]
    # PnP on the reversed ids; equal to target2cam @ F (test_pnp_on_reversed_ids_is_half_turn)
    t2c = np.array(
        [estimate_target2cam(d, obs.camera)[0] if fl else t for d, t, fl in zip(detections, obs.target2cam, flipped)]
    )
    return replace(obs, detections=detections, target2cam=t2c)


def same_partition(found, planted):
    # Which class keeps its order is a convention (the larger one): compare up to a global flip.
    return np.array_equal(found, planted) or np.array_equal(found, ~planted)


@pytest.fixture(scope="module")
def chess_session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("chess-session")
    simulate_session(out, SimulateOptions(setup="eye-in-hand", n_poses=8, seed=11, image_size=(800, 600)), board=BOARD)
    return out


def true_target2cam(session: Path, images: list[str]) -> np.ndarray:
    """Board poses from the ground truth: inv(gripper2base_true @ cam2gripper) @ target2base."""
    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    cam2gripper = np.array(truth["transform"]["matrix"])
    target2base = np.array(truth["target"]["matrix"])
    g2b = transform_from_pose_rotvec(np.array([truth["gripper2base_true"][n] for n in images]))
    return invert_transform(g2b @ cam2gripper) @ target2base


@pytest.fixture(scope="module")
def detected_obs(chess_session):
    board = load_board(chess_session / "board.yaml")
    return gather_observations(
        chess_session / "images",
        read_robot_csv(chess_session / "robot.csv"),
        board,
        load_camera(chess_session / "camera.yaml"),
        "eye-in-hand",
        DetectionPass(jobs=2),
    )


def flipped_against_truth(session: Path, obs) -> np.ndarray:
    """(N,) True where the detected order is the reverse of the board's true order."""
    truth = true_target2cam(session, obs.images)
    angles = np.array([transform_difference(t, d)[1] for t, d in zip(truth, obs.target2cam)])
    assert np.all((angles < np.deg2rad(1.0)) | (angles > np.deg2rad(179.0)))  # PnP is right up to the order
    return angles > np.pi / 2


@pytest.fixture(scope="module")
def chess_obs(chess_session, detected_obs):
    """The rendered session's observations with every image in the board's true order."""
    return plant(detected_obs, BOARD, flipped_against_truth(chess_session, detected_obs))


def test_half_turn_maps_corner_k_to_the_reversed_id():
    board = Chessboard(7, 4, 0.025)
    f = chessboard_half_turn(board)
    pts = board.corner_points()
    turned = (f[:3, :3] @ pts.T).T + f[:3, 3]
    ids = np.arange(board.corner_count)
    np.testing.assert_allclose(turned, pts[board.corner_count - 1 - ids], atol=1e-15)  # k -> K - 1 - k
    np.testing.assert_allclose(f @ f, np.eye(4), atol=1e-15)  # its own inverse
    assert np.linalg.det(f[:3, :3]) == pytest.approx(1.0)  # a rotation: z stays into the board
    np.testing.assert_allclose(half_turn_transform(7, 4, 0.025), f)


def test_pnp_on_reversed_ids_is_half_turn(chess_obs):
    """On rendered detections, PnP with the ids reversed gives target2cam @ F."""
    board = BOARD
    f = chessboard_half_turn(board)
    for det, t2c in zip(chess_obs.detections[:3], chess_obs.target2cam[:3]):
        flipped = relabel_detection(det, board, f)
        # the same pixels, labelled by the reversed ids
        np.testing.assert_array_equal(flipped.image_points[::-1], det.image_points)
        pose, _ = estimate_target2cam(flipped, chess_obs.camera)
        dt, dr = transform_difference(pose, t2c @ f)
        # PnP is equivariant: only the LM refinement's convergence (~1e-8) differs
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)


def test_flips_of_the_detector_itself_are_resolved(chess_session, detected_obs):
    """Whatever order the detector chose per image, resolution matches the truth (up to a global flip)."""
    natural = flipped_against_truth(chess_session, detected_obs)
    _, res = resolve_observation_flips(detected_obs, BOARD)
    assert same_partition(res.flipped, natural)
    assert res.ambiguous == [] and res.pair_agreement == pytest.approx(1.0)


def test_consistent_session_reports_none(chess_obs):
    _, res = resolve_observation_flips(chess_obs, BOARD)
    assert res.n_flipped == 0 and res.ambiguous == []
    assert res.pair_agreement == pytest.approx(1.0)
    assert np.all(res.other_rotation_deg > 170.0)  # the wrong order is a half turn off
    assert "consistent in all 8 images" in res.describe(chess_obs.images)


def test_planted_flips_are_resolved_and_the_solve_recovers_the_truth(chess_session, chess_obs):
    rng = np.random.default_rng(7)
    n = len(chess_obs.images)
    for _ in range(6):
        planted = np.zeros(n, dtype=bool)
        planted[rng.choice(n, size=int(rng.integers(1, n // 2 + 1)), replace=False)] = True
        obs = plant(chess_obs, BOARD, planted)
        fixed, res = resolve_observation_flips(obs, BOARD)
        assert same_partition(res.flipped, planted), (res.flipped, planted)
        assert res.n_flipped == min(planted.sum(), n - planted.sum())
        assert res.ambiguous == [] and res.method == "chain"
        # chain residual with the chosen order: robot noise 0.1 mm / 0.01 deg and
        # PnP noise leave well under 2 mm / 0.2 deg; the other order is ~180 deg off
        assert res.chain_translation_mm.max() < 2.0 and res.chain_rotation_deg.max() < 0.2
        assert res.other_rotation_deg.min() > 170.0
    truth = yaml.safe_load((chess_session / "ground_truth.yaml").read_text())
    result = solve_observations(fixed)
    dt, dr = transform_difference(result.transform, np.array(truth["transform"]["matrix"]))
    assert dt * 1000 < 0.5 and np.rad2deg(dr) < 0.05, (dt * 1000, np.rad2deg(dr))
    assert not result.images_skipped  # no image lost to a bad-pose search after the fix
    assert "reversed in" in res.describe(obs.images)


def test_resolution_in_eye_to_hand_with_a_bad_robot_pose():
    """Pure geometry: eye-to-hand poses, PnP-like noise, one grossly wrong robot pose."""
    rng = np.random.default_rng(3)
    rig = default_rig("eye-to-hand", board=BOARD)
    sim = simulate_poses(rig, 14, rng, bad_poses=1)
    noise = [transform_from_pose_rotvec(np.r_[rng.normal(0, 3e-4, 3), rng.normal(0, 2e-3, 3)]) for _ in sim.target2cam]
    t2c = np.array([t @ d for t, d in zip(sim.target2cam, noise)])
    hand2world = invert_transform(sim.gripper2base_reported)  # base2gripper for eye-to-hand
    f = chessboard_half_turn(BOARD)
    planted = np.zeros(14, dtype=bool)
    planted[[0, 3, 4, 9, 13]] = True
    observed = np.where(planted[:, None, None], t2c @ f, t2c)
    res = resolve_turns(hand2world, observed, f, 2)
    assert same_partition(res.flipped, planted)
    assert res.n_flipped == 5
    dt, dr = transform_difference(res.x, rig.cam2hand)
    assert dt < 0.01 and np.rad2deg(dr) < 0.5  # a by-product; the bad pose is still in it


def test_pairwise_votes_decide_when_the_robot_barely_rotates():
    """Rotations under 2 deg leave X unsolvable; screw congruence alone still sorts the images."""
    rng = np.random.default_rng(8)
    cam2gripper = transform_from_pose_rotvec([0.05, -0.03, 0.04, 0.1, -0.2, 1.5])
    target2base = transform_from_pose_rotvec([0.5, 0.1, 0.0, np.pi, 0.0, 0.2])
    g2b = transform_from_pose_rotvec(
        np.c_[rng.normal([0.45, 0.05, 0.5], 0.05, (10, 3)), np.array([np.pi, 0, 0]) + rng.normal(0, 0.005, (10, 3))]
    )
    t2c = invert_transform(g2b @ cam2gripper) @ target2base
    f = chessboard_half_turn(BOARD)
    planted = np.zeros(10, dtype=bool)
    planted[[2, 5, 6]] = True
    observed = np.where(planted[:, None, None], t2c @ f, t2c)
    res = resolve_turns(g2b, observed, f, 2)
    assert res.method == "pairwise" and np.all(np.isnan(res.x))
    assert np.array_equal(res.flipped, planted) and res.pair_agreement == pytest.approx(1.0)


def test_resolve_turns_rejects_bad_input():
    eye = np.tile(np.eye(4), (4, 1, 1))
    f = half_turn_transform(9, 6, 0.02)
    with pytest.raises(ValueError, match="shape"):
        resolve_turns(eye[:, :3], eye, f, 2)
    with pytest.raises(ValueError, match="at least 3"):
        resolve_turns(eye[:2], eye[:2], f, 2)
    with pytest.raises(ValueError, match="not a turn of order 2"):
        resolve_turns(eye, eye, quarter_turn_transform(7, 0.02), 2)
    with pytest.raises(ValueError, match="order must be 2 or 4"):
        resolve_turns(eye, eye, f, 3)


@pytest.mark.parametrize("name", ["pumpkin_small_rotations", "visp_eye_in_hand"])
def test_real_chessboard_sessions(name):
    """Real detections: the resolved orders are consistent, and planted flips are found."""
    session = shared_session(name)
    board = load_board(session / "board.yaml")
    obs = gather_observations(
        session / "images",
        read_robot_csv(session / "robot.csv"),
        board,
        load_camera(session / "camera.yaml"),
        "eye-in-hand",
        DetectionPass(jobs=2),
    )
    # How many come flipped varies from run to run: findChessboardCornersSB's corner
    # order depends on the state of OpenCV's per-thread random generator (measured on
    # pumpkin: 0 or 1 of 16 images reversed between repeated threaded runs).
    fixed, res = resolve_observation_flips(obs, board)
    assert res.ambiguous == [] and res.pair_agreement > 0.99
    # chain residuals of these real sessions: a few mm and below 1 deg; the wrong order ~180 deg
    assert res.chain_rotation_deg.max() < 1.5 and res.other_rotation_deg.min() > 170.0
    if name == "pumpkin_small_rotations":
        # the robot barely rotates: after the fix the board's x axis points the same way in every image
        x_axes = fixed.target2cam[:, :3, 0]
        assert np.all(x_axes @ x_axes[0] > 0.9)
    rng = np.random.default_rng(5)
    n = len(fixed.images)
    for _ in range(5):
        planted = np.zeros(n, dtype=bool)
        planted[rng.choice(n, size=int(rng.integers(1, n // 2 + 1)), replace=False)] = True
        _, res = resolve_observation_flips(plant(fixed, board, planted), board)
        assert same_partition(res.flipped, planted)
        assert res.ambiguous == []


SQUARE = Chessboard(7, 7, 0.03)


def test_quarter_turn_of_a_square_board_maps_the_grid_onto_itself():
    q, order = board_symmetry(SQUARE)
    assert order == 4
    n = SQUARE.inner_corners_x
    pts = SQUARE.corner_points()
    turned = pts @ q[:3, :3].T + q[:3, 3]
    col, row = np.arange(SQUARE.corner_count) % n, np.arange(SQUARE.corner_count) // n
    # corner (col, row) goes to (n - 1 - row, col)
    np.testing.assert_allclose(turned, pts[col * n + (n - 1 - row)], atol=1e-15)
    np.testing.assert_allclose(q @ q, chessboard_half_turn(SQUARE), atol=1e-15)
    np.testing.assert_allclose(np.linalg.matrix_power(q, 4), np.eye(4), atol=1e-15)
    f, order = board_symmetry(BOARD)
    assert order == 2 and np.allclose(f, chessboard_half_turn(BOARD))


@pytest.fixture(scope="module")
def square_session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("square-session")
    simulate_session(out, SimulateOptions(setup="eye-in-hand", n_poses=10, seed=4, image_size=(800, 600)), board=SQUARE)
    return out


def turns_against_truth(session: Path, obs) -> np.ndarray:
    """(N,) quarter turns k with detected pose = true pose @ Q^-k, i.e. true = detected @ Q^k."""
    q, _ = board_symmetry(SQUARE)
    truth = true_target2cam(session, obs.images)
    out = []
    for t, d in zip(truth, obs.target2cam):
        errs = [transform_difference(t, d @ np.linalg.matrix_power(q, k))[1] for k in range(4)]
        assert min(errs) < np.deg2rad(1.0)  # PnP is right up to the order
        out.append(int(np.argmin(errs)))
    return np.array(out)


def test_square_board_quarter_turns_are_resolved_and_the_solve_recovers_the_truth(square_session):
    board = load_board(square_session / "board.yaml")
    obs = gather_observations(
        square_session / "images",
        read_robot_csv(square_session / "robot.csv"),
        board,
        load_camera(square_session / "camera.yaml"),
        "eye-in-hand",
        DetectionPass(jobs=2),
    )
    # gather_observations resolved the orders: every image now agrees with the truth up to one common turn
    fixed = turns_against_truth(square_session, obs)
    assert np.all(fixed == fixed[0]), fixed
    # the detector's own orders, undone and planted anew: quarter, half and three-quarter turns
    q, _ = board_symmetry(board)
    rng = np.random.default_rng(2)
    for _ in range(4):
        planted = rng.integers(0, 4, size=len(obs.images))
        dets = [
            relabel_detection(d, board, np.linalg.matrix_power(q, int(-k) % 4)) for d, k in zip(obs.detections, planted)
        ]
        t2c = np.array([estimate_target2cam(d, obs.camera)[0] for d in dets])
        # PnP on relabelled ids is the pose turned: detected @ Q^-k
        for t, t0, k in zip(t2c, obs.target2cam, planted):
            dt, dr = transform_difference(t, t0 @ np.linalg.matrix_power(q, int(-k) % 4))
            assert dt < 1e-6 and dr < 1e-6
        _, res = resolve_observation_flips(replace(obs, detections=dets, target2cam=t2c), board)
        assert res.order == 4 and res.ambiguous == [] and res.pair_agreement > 0.99
        # the found turns undo the planted ones up to one common turn
        assert len(set(((res.turns - planted) % 4).tolist())) == 1, (res.turns, planted)
        assert res.other_rotation_deg.min() > 80.0  # the nearest wrong order is a quarter turn off
    result = solve_observations(obs)
    truth = yaml.safe_load((square_session / "ground_truth.yaml").read_text())
    dt, dr = transform_difference(result.transform, np.array(truth["transform"]["matrix"]))
    assert dt * 1000 < 0.5 and np.rad2deg(dr) < 0.05, (dt * 1000, np.rad2deg(dr))
    assert res.n_flipped and "grid point order turned in" in res.describe()


def test_square_board_solves_through_the_cli(square_session, tmp_path):
    from click.testing import CliRunner

    from handeye_cli.app.cli import main

    res = CliRunner().invoke(main, ["solve", str(square_session), "-o", str(tmp_path / "r.yaml")])
    assert res.exit_code == 0, res.output
    got = yaml.safe_load((tmp_path / "r.yaml").read_text())
    truth = yaml.safe_load((square_session / "ground_truth.yaml").read_text())
    dt, dr = transform_difference(np.array(got["transform"]["matrix"]), np.array(truth["transform"]["matrix"]))
    assert dt * 1000 < 0.5 and np.rad2deg(dr) < 0.05


def test_large_sessions_vote_on_a_subset_and_place_the_rest(monkeypatch):
    """Beyond SPECTRAL_MAX_IMAGES the votes are solved on a spread subset; the other images
    are placed by their votes with it, and come out as with the whole N x N problem."""
    import handeye_cli.core.flips as flips

    rng = np.random.default_rng(12)
    rig = default_rig("eye-in-hand", board=SQUARE)
    sim = simulate_poses(rig, 40, rng)
    noise = [transform_from_pose_rotvec(np.r_[rng.normal(0, 3e-4, 3), rng.normal(0, 2e-3, 3)]) for _ in sim.target2cam]
    t2c = np.array([t @ d for t, d in zip(sim.target2cam, noise)])
    q, order = board_symmetry(SQUARE)
    planted = rng.integers(0, order, size=40)
    observed = np.array([t @ np.linalg.matrix_power(q, int(k)) for t, k in zip(t2c, planted)])
    whole = resolve_turns(sim.gripper2base_reported, observed, q, order)
    monkeypatch.setattr(flips, "SPECTRAL_MAX_IMAGES", 9)
    monkeypatch.setattr(flips, "MEDOID_CANDIDATES", 7)
    subset = resolve_turns(sim.gripper2base_reported, observed, q, order)
    np.testing.assert_array_equal(subset.turns, whole.turns)
    # and the turns undo the planted ones (up to one common turn)
    assert len(set(((subset.turns + planted) % order).tolist())) == 1
    dt, dr = transform_difference(subset.x, rig.cam2hand)
    assert dt < 0.005 and np.rad2deg(dr) < 0.5
