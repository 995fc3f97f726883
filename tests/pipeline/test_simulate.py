"""The simulator's rigs are rigs that can exist, and ``simulate_session`` leaves nothing behind when it fails.

Geometry is checked through the world chain (robot pose, hand-eye transform, board
mount), not through the sampled board-in-camera poses alone, over many views and seeds:

- every rendered view shows the board's printed face: the camera centre lies on the
  board's front side (z < 0 in the target frame, whose z points into the board);
- eye-to-hand: the board faces out along the tool axis, and the camera is in front of the
  tool, never behind the flange: its centre is on the far side of the TCP's xy plane from
  the wrist (z > 0 in the TCP frame), and beyond the board plate (z > the board's z);
- eye-in-hand: the board lies face up on the table and the camera looks down at it from
  in front of the tool.
"""

from __future__ import annotations

import errno
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import invert_transform
from handeye_cli.pipeline import simulate as sim_mod
from handeye_cli.pipeline.simulate import (
    MAX_BLUR_PX,
    MAX_IMAGE_MEGAPIXELS,
    MAX_IMAGE_SIDE_PX,
    MAX_SENSOR_NOISE,
    MAX_SIMULATED_POSES,
    PRINT_MARGIN_M,
    ImageQuality,
    SimulateOptions,
    check_image_size,
    default_rig,
    simulate_poses,
    simulate_session,
)

SAMPLE = Path(__file__).resolve().parents[2] / "calib_data"
SEEDS = range(5)
VIEWS = 200  # per seed: 1000 views per setup
#: UR5e: shoulder axis 162.5 mm above the base, reach 850 mm from it (UR's data sheet).
UR5E_SHOULDER = np.array([0.0, 0.0, 0.1625])
UR5E_REACH_M = 0.85


def views(setup: str, seed: int):
    """(rig, gripper2base, cam2base, target2base), all (N, 4, 4) from the true robot poses."""
    rig = default_rig(setup)
    sim = simulate_poses(rig, VIEWS, np.random.default_rng(seed))
    g2b = sim.gripper2base_true
    if setup == "eye-in-hand":
        cam2base = g2b @ rig.cam2hand
        target2base = np.broadcast_to(rig.target2world, g2b.shape)
    else:
        cam2base = np.broadcast_to(rig.cam2hand, g2b.shape)
        target2base = g2b @ rig.target2world
    # the chain reproduces the view that was rendered
    chained = np.array([invert_transform(c) @ t for c, t in zip(cam2base, target2base)])
    assert np.abs(chained - sim.target2cam).max() < 1e-9
    return rig, g2b, cam2base, target2base


def in_frame(a2b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (N, 3) given in frame b, expressed in frame a, for each of N transforms a2b."""
    inv = np.array([invert_transform(t) for t in a2b])
    return np.einsum("nij,nj->ni", inv[:, :3, :3], points_b) + inv[:, :3, 3]


def board_corners(rig) -> np.ndarray:
    """(4, 3) the printed sheet's corners in the target frame."""
    w, h = rig.board.size_m
    m = PRINT_MARGIN_M
    return np.array([[-m, -m, 0], [w + m, -m, 0], [w + m, h + m, 0], [-m, h + m, 0]], dtype=float)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("seed", SEEDS)
def test_the_camera_sees_the_printed_face_of_the_board_in_every_view(setup, seed):
    rig, _, cam2base, target2base = views(setup, seed)
    cam_centre = cam2base[:, :3, 3]
    # the camera centre on the board's front side: z < 0 in the target frame (z points into
    # the board); at least 0.3 m in front of it (distances 0.45-0.9 m, tilts up to 40 deg)
    cam_in_target = in_frame(target2base, cam_centre)
    assert cam_in_target[:, 2].max() < -0.3, cam_in_target[:, 2].max()
    # the same seen from the board: its front normal (-z) points at the camera, within 60 deg
    centre_t = np.r_[np.asarray(rig.board.size_m) / 2, 0.0]
    board_centre = np.einsum("nij,j->ni", target2base[:, :3, :3], centre_t) + target2base[:, :3, 3]
    to_cam = cam_centre - board_centre
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    front_normal = -target2base[:, :3, 2]
    assert np.einsum("ni,ni->n", front_normal, to_cam).min() > np.cos(np.deg2rad(60))
    # and the board is ahead of the camera (positive depth of every sheet corner)
    corners_base = np.einsum("nij,kj->nki", target2base[:, :3, :3], board_corners(rig)) + target2base[:, None, :3, 3]
    for k in range(4):
        assert in_frame(cam2base, corners_base[:, k])[:, 2].min() > 0.2


@pytest.mark.parametrize("seed", SEEDS)
def test_eye_to_hand_board_faces_out_and_the_camera_is_in_front_of_the_tool(seed):
    rig, g2b, cam2base, target2base = views("eye-to-hand", seed)
    target2gripper = rig.target2world
    # the board's printed face points out along the tool axis: its front normal (-z) is TCP +z
    assert np.allclose(-target2gripper[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    board_z = target2gripper[2, 3]
    assert board_z > 0  # the plate is out in front of the flange
    # Criterion: the camera centre is on the far side of the TCP's xy plane from the wrist
    # (TCP z > 0), and beyond the board plate too (TCP z > the board's z): it looks at the
    # board's face, not through the wrist.
    cam_in_gripper = in_frame(g2b, cam2base[:, :3, 3])
    assert cam_in_gripper[:, 2].min() > board_z + 0.3, cam_in_gripper[:, 2].min()
    # A cell that can exist: the camera on a stand outside the arm's reach, the TCP within a
    # UR5e's reach, the whole board above the table (base z = 0) in every view.
    assert np.linalg.norm(rig.cam2hand[:3, 3] - UR5E_SHOULDER) > UR5E_REACH_M + 0.3
    reach = np.linalg.norm(g2b[:, :3, 3] - UR5E_SHOULDER, axis=1)
    assert reach.max() < UR5E_REACH_M, reach.max()
    corners_base = np.einsum("nij,kj->nki", target2base[:, :3, :3], board_corners(rig)) + target2base[:, None, :3, 3]
    assert corners_base[..., 2].min() > 0.05, corners_base[..., 2].min()


@pytest.mark.parametrize("seed", SEEDS)
def test_eye_in_hand_board_lies_face_up_and_the_camera_looks_down_from_the_tool(seed):
    rig, g2b, cam2base, _ = views("eye-in-hand", seed)
    target2base = rig.target2world
    # face up: the front normal (-z) points up (3.7 deg off vertical: a board not quite flat)
    assert -target2base[2, 2] > np.cos(np.deg2rad(5.0))
    # the camera on the tool's front (TCP z > 0), looking along the tool axis (within 5 deg)
    assert rig.cam2hand[2, 3] > 0 and rig.cam2hand[2, 2] > np.cos(np.deg2rad(5.0))
    # the camera is above the board in every view, and the board ahead of the tool
    assert (cam2base[:, 2, 3] - target2base[2, 3]).min() > 0.3
    board_centre = target2base[:3, :3] @ np.r_[np.asarray(rig.board.size_m) / 2, 0.0] + target2base[:3, 3]
    assert in_frame(g2b, np.broadcast_to(board_centre, (len(g2b), 3)))[:, 2].min() > 0.3


def test_eye_to_hand_board_is_centred_on_the_tool_axis_for_any_board():
    from handeye_cli.vision.targets import Chessboard

    for board in (default_rig("eye-to-hand").board, Chessboard(9, 6, 0.025)):
        rig = default_rig("eye-to-hand", board=board)
        centre = rig.target2world @ np.r_[np.asarray(board.size_m) / 2, 0.0, 1.0]
        assert np.allclose(centre[:3], [0.0, 0.0, 0.08], atol=1e-12)


def test_the_eye_in_hand_rig_still_renders_the_sample_session(tmp_path):
    # calib_data/ was rendered by `handeye simulate calib_data --poses 20 --seed 2026
    # --image-size 1280x960`: the same draw gives its robot.csv and its first image byte
    # for byte (a full re-render reproduces all 20 images; it takes 10 s, so it is not here).
    from handeye_cli.core.geometry import pose_rotvec_from_transform
    from handeye_cli.io.poses import format_robot_csv
    from handeye_cli.vision.targets import board_texture

    seed = 2026
    rig = default_rig("eye-in-hand", camera=sim_mod.default_camera((1280, 960)))
    sim = simulate_poses(rig, 20, np.random.default_rng(seed))
    names = [f"{k:03d}.png" for k in range(20)]
    robot_csv = format_robot_csv(names, pose_rotvec_from_transform(sim.gripper2base_reported))
    assert robot_csv == (SAMPLE / "robot.csv").read_text()
    texture = board_texture(rig.board, px_per_square=120)
    path = tmp_path / "000.png"
    sim_mod._render_to_file(texture, rig.board.size_m, rig.camera, sim.target2cam[0], seed * 100003, str(path),
                            ImageQuality())
    assert path.read_bytes() == (SAMPLE / "images" / "000.png").read_bytes()


# ------------------------------------------------------------- arguments, failed runs


@pytest.mark.parametrize("kwargs, message", [
    ({"image_size": (MAX_IMAGE_SIDE_PX + 1, 100)}, f"at most {MAX_IMAGE_SIDE_PX} px a side"),
    ({"image_size": (8000, 8000)}, f"{MAX_IMAGE_MEGAPIXELS} megapixels"),
    ({"image_size": (63, 480)}, "too small"),
    ({"robot_noise_mm": float("nan")}, "`robot_noise_mm` must be a finite number >= 0"),
    ({"robot_noise_deg": float("inf")}, "`robot_noise_deg` must be a finite number >= 0"),
    ({"robot_noise_mm": -0.1}, "`robot_noise_mm`"),
    ({"seed": -1}, "`seed` must be an integer >= 0"),
    ({"n_poses": 2}, "`n_poses` must be at least 3"),
    ({"n_poses": MAX_SIMULATED_POSES + 1}, f"`n_poses` must be at most {MAX_SIMULATED_POSES}, got 100001"),
    ({"bad_poses": 20}, "`bad_poses` must be between 0 and 19"),
    ({"setup": "eye-on-hand"}, "`setup` must be eye-in-hand or eye-to-hand"),
])
def test_bad_options_are_usage_errors_naming_the_keyword(kwargs, message):
    with pytest.raises(UsageError) as err:
        SimulateOptions(**kwargs)
    assert message in str(err.value)


@pytest.mark.parametrize("kwargs, message", [
    ({"blur_px": float("nan")}, "`blur_px` must be a finite number from 0 to"),
    ({"blur_px": MAX_BLUR_PX + 1}, "`blur_px`"),
    ({"sensor_noise": float("inf")}, "`sensor_noise`"),
    ({"sensor_noise": MAX_SENSOR_NOISE + 1}, "255 grey levels"),
])
def test_bad_image_quality_is_a_usage_error_naming_the_keyword(kwargs, message):
    with pytest.raises(UsageError) as err:
        ImageQuality(**kwargs)
    assert message in str(err.value)


def test_check_image_size_accepts_the_limits():
    assert check_image_size((MAX_IMAGE_SIDE_PX, MAX_IMAGE_MEGAPIXELS * 1_000_000 // MAX_IMAGE_SIDE_PX)) == (
        MAX_IMAGE_SIDE_PX, MAX_IMAGE_MEGAPIXELS * 1_000_000 // MAX_IMAGE_SIDE_PX)
    assert check_image_size((64, 64)) == (64, 64)


def test_out_dir_that_is_a_file_or_under_a_file(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    for out, message in ((afile, "is a file, not a folder"), (afile / "sub", "is a file, not a folder")):
        with pytest.raises(UsageError, match=message):
            simulate_session(out, SimulateOptions(n_poses=3, image_size=(320, 240)))
    assert afile.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def failing_render(after: int):
    """A _render_to_file that writes ``after`` images, then fails as a full disk does."""
    real = sim_mod._render_to_file
    calls = []

    def render(*args, **kwargs):
        calls.append(1)
        if len(calls) > after:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(*args, **kwargs)

    return render


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "empty-folder"])
def test_a_failed_run_leaves_nothing_behind(tmp_path, monkeypatch, existing):
    out = tmp_path / "a" / "b" / "session"
    if existing:
        out.mkdir(parents=True)
        out.chmod(0o750)
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    monkeypatch.setattr(sim_mod, "_render_to_file", failing_render(after=2))
    with pytest.raises(UsageError, match="cannot write .*No space left on device"):
        simulate_session(out, SimulateOptions(n_poses=5, image_size=(320, 240)), jobs=1)
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before
    if existing:
        assert out.stat().st_mode & 0o777 == 0o750
    # the rerun is not refused and writes the whole session
    monkeypatch.undo()
    simulate_session(out, SimulateOptions(n_poses=5, image_size=(320, 240)), jobs=1)
    assert sorted(p.name for p in (out / "images").iterdir()) == [f"{k:03d}.png" for k in range(5)]
    assert not list(tmp_path.rglob("*.tmp"))


def test_an_interrupted_run_leaves_nothing_behind(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim_mod, "_render_to_file", interrupted)
    with pytest.raises(KeyboardInterrupt):
        simulate_session(tmp_path / "s", SimulateOptions(n_poses=3, image_size=(320, 240)), jobs=2)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("seed", range(3))
def test_scara_poses_are_4dof_and_the_camera_sees_the_printed_face_from_above_or_below(setup, seed):
    """A SCARA reports x, y, z and a yaw about base z, the tool pointing down; its true poses
    differ by the robot noise. Eye-in-hand the camera looks down at the board on the table,
    eye-to-hand up at the board under the flange; every view shows the printed face."""
    rig = sim_mod.scara_rig(setup)
    sim = simulate_poses(rig, 100, np.random.default_rng(seed))
    rep = sim.gripper2base_reported
    assert np.abs(rep[:, :3, 2] - [0.0, 0.0, -1.0]).max() < 1e-12  # tool z = base -z: rotations about base z only
    yaw = np.rad2deg(np.arctan2(rep[:, 1, 0], rep[:, 0, 0]))
    assert yaw.max() - yaw.min() > 120.0
    off = np.array([np.linalg.norm(invert_transform(r) @ t - np.eye(4)) for r, t in zip(rep, sim.gripper2base_true)])
    assert 0 < off.max() < 1e-3  # the robot noise, in all six axes
    g2b = sim.gripper2base_true
    if setup == "eye-in-hand":
        cam2base, target2base = g2b @ rig.cam2hand, np.broadcast_to(rig.target2world, g2b.shape)
    else:
        cam2base, target2base = np.broadcast_to(rig.cam2hand, g2b.shape), g2b @ rig.target2world
    cam_in_target = in_frame(target2base, cam2base[:, :3, 3])
    assert np.all(cam_in_target[:, 2] < 0)  # on the board's front side
    above = cam2base[:, 2, 3] - target2base[:, 2, 3]
    assert np.all(above > 0.3) if setup == "eye-in-hand" else np.all(above < -0.3)
    # in view with the sampler's 25-px margin from the reported pose: the true one is off by the
    # noise (0.1 mm, 0.01 deg at 0.75 m: under 1 px), so 20 px are left
    assert all(sim_mod.board_in_view(rig, t2c, margin_px=20.0) for t2c in sim.target2cam)


def test_an_unknown_robot_is_refused():
    with pytest.raises(UsageError, match="robot"):
        SimulateOptions(robot="delta")
