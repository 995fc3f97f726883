"""``handeye solve`` and ``handeye verify`` on ROS bags: ROS 1, ROS 2 sqlite3 and MCAP, raw and compressed.

The bags are written by rosbags' own writers from a rendered session
(:func:`tests.io.test_bags.write_bag`): images stamped while the robot dwells, tf at 50 Hz
along the trajectory, so the solve goes through the tf chain, its interpolation and the
still-frame selection of a recording.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import transform_difference
from tests.conftest import load_truth, one_line_error
from tests.io.test_bags import bag_path, write_bag

pytest.importorskip("rosbags")

#: noise-free robot, rendered 640x480 images: the solve lands within these of the truth
MAX_ERROR_MM = 0.3
MAX_ERROR_DEG = 0.03
TF_OPTIONS = ("--base-frame", "base_link", "--tool-frame", "tool0")


def run(*args: object) -> CliRunner.invoke:
    return CliRunner().invoke(main, [str(a) for a in args])


def _session(tmp_path_factory, setup: str):
    from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session

    out = tmp_path_factory.mktemp(f"bag_{setup}") / "session"
    simulate_session(out, SimulateOptions(setup=setup, n_poses=12, image_size=(640, 480), robot_noise_mm=0,
                                          robot_noise_deg=0, seed=3))
    return out


@pytest.fixture(scope="module")
def in_hand(tmp_path_factory):
    return _session(tmp_path_factory, "eye-in-hand")


@pytest.fixture(scope="module")
def to_hand(tmp_path_factory):
    return _session(tmp_path_factory, "eye-to-hand")


def error_to_truth(session, result_file) -> tuple[float, float]:
    truth = load_truth(session)
    res = yaml.safe_load(result_file.read_text())
    dt, dr = transform_difference(np.array(res["transform"]["matrix"]), np.array(truth["transform"]["matrix"]))
    return dt * 1000, float(np.rad2deg(dr))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "compressed"])
def test_solve_bag_recovers_truth(request, tmp_path, kind, compressed):
    setup = "eye-to-hand" if (kind == "sqlite3") != compressed else "eye-in-hand"
    session = request.getfixturevalue("to_hand" if setup == "eye-to-hand" else "in_hand")
    bag = bag_path(tmp_path, kind)
    encoding = {"ros1": "mono8", "sqlite3": "bgr8", "mcap": "rgb8"}[kind]
    write_bag(session, bag, kind, compressed=compressed, encoding=encoding)
    topic = "/camera/image_raw/compressed" if compressed else "/camera/image_raw"
    res = run("solve", bag, "--image-topic", topic, *TF_OPTIONS, "--board", session / "board.yaml",
              "--setup", setup)
    assert res.exit_code == 0, res.output + res.stderr
    out = tmp_path / f"{bag.stem}.handeye.yaml"  # the default: beside the bag
    assert out.is_file()
    assert "images: 12 used, 0 skipped" in res.output
    assert "robot poses from tf tool0 -> forearm -> shoulder -> base_link" in res.output
    assert "intrinsics from /camera/camera_info" in res.output
    dt_mm, dr_deg = error_to_truth(session, out)
    print(f"{kind} {'compressed' if compressed else 'raw'} {setup}: {dt_mm:.4f} mm, {dr_deg:.5f} deg")
    assert dt_mm < MAX_ERROR_MM and dr_deg < MAX_ERROR_DEG


@pytest.mark.slow
def test_solve_bag_with_pose_topic_and_camera_file_then_verify(tmp_path, in_hand):
    bag = bag_path(tmp_path, "mcap")
    write_bag(in_hand, bag, "mcap", camera_info=False)
    (tmp_path / "board.yaml").write_bytes((in_hand / "board.yaml").read_bytes())  # found beside the bag
    out = tmp_path / "he.yaml"
    res = run("solve", bag, "--image-topic", "/camera/image_raw", "--pose-topic", "/tcp_pose",
              "--camera", in_hand / "camera.yaml", "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    assert "robot poses from /tcp_pose (PoseStamped)" in res.output
    dt_mm, dr_deg = error_to_truth(in_hand, out)
    print(f"mcap raw pose-topic: {dt_mm:.4f} mm, {dr_deg:.5f} deg")
    assert dt_mm < MAX_ERROR_MM and dr_deg < MAX_ERROR_DEG
    report = tmp_path / "verify.yaml"
    res = run("verify", out, bag, "--image-topic", "/camera/image_raw", *TF_OPTIONS, "-o", report)
    assert res.exit_code == 0, res.output + res.stderr
    assert f"on {bag} (12 images checked, 0 skipped)" in res.output
    assert "PASS" in res.output and report.is_file()
    # the report names the bag, not the temporary folder it was extracted into
    assert yaml.safe_load(report.read_text())["session"] == {"images": str(bag), "robot_poses": str(bag)}


@pytest.mark.slow
def test_time_offset_applies_to_bags(tmp_path, in_hand):
    bag = bag_path(tmp_path, "ros1")
    write_bag(in_hand, bag, "ros1")
    # a second off: every image falls into a motion or outside the dwell it was taken in
    res = run("solve", bag, *TF_OPTIONS, "--image-topic", "/camera/image_raw", "--board", in_hand / "board.yaml",
              "--time-offset", "0.9")
    assert res.exit_code == 1
    assert "\n" not in one_line_error(res)


def test_frames_not_connected_one_line_lists_the_frames(tmp_path, in_hand):
    bag = bag_path(tmp_path, "ros1")
    write_bag(in_hand, bag, "ros1")
    res = run("solve", bag, "--image-topic", "/camera/image_raw", "--base-frame", "base_link", "--tool-frame", "lidar",
              "--board", in_hand / "board.yaml")
    assert res.exit_code == 1
    line = one_line_error(res)
    assert "not connected" in line and "connected to base_link: base_link, forearm, shoulder, tool0, world" in line
    assert "to lidar: lidar, odom" in line


def test_missing_image_topic_one_line_lists_the_image_topics(tmp_path, in_hand):
    bag = bag_path(tmp_path, "sqlite3")
    write_bag(in_hand, bag, "sqlite3", compressed=True)
    res = run("solve", bag, "--image-topic", "/camera/image_raw", *TF_OPTIONS, "--board", in_hand / "board.yaml")
    assert res.exit_code == 1
    line = one_line_error(res)
    assert line.endswith("the image topics in the bag: /camera/image_raw/compressed, /depth/image_raw")


def test_bag_without_board_and_bag_options_without_bag(tmp_path, in_hand):
    bag = bag_path(tmp_path, "ros1")
    write_bag(in_hand, bag, "ros1")
    res = run("solve", bag, "--image-topic", "/camera/image_raw", *TF_OPTIONS)
    assert res.exit_code == 1
    assert "no board.yaml beside" in one_line_error(res) and "--board FILE" in one_line_error(res)
    res = run("solve", in_hand, "--image-topic", "/camera/image_raw")
    assert res.exit_code == 2
    assert "--image-topic apply to ROS bags" in one_line_error(res)
    res = run("solve", bag, in_hand / "robot.csv", *TF_OPTIONS)
    assert res.exit_code == 2
    assert "give no ROBOT_POSES" in one_line_error(res)


@pytest.mark.parametrize(
    "kind, fifo",
    [
        ("sqlite3", "run_sqlite3/run_sqlite3.db3"),
        ("mcap", "run_mcap/run_mcap.mcap"),
        ("sqlite3", "run_sqlite3/metadata.yaml"),
        ("ros1", "run.bag"),
    ],
)
def test_a_fifo_in_a_bag_is_refused_in_one_line(tmp_path, in_hand, kind, fifo):
    # reading a FIFO blocks until a writer comes: the command runs in its own process,
    # so that a regression fails this test (the timeout) rather than hanging the suite
    bag = bag_path(tmp_path, kind)
    write_bag(in_hand, bag, kind)
    os.remove(tmp_path / fifo)
    os.mkfifo(tmp_path / fifo)
    exe = Path(sys.executable).with_name("handeye")
    proc = subprocess.run([str(exe), "solve", str(bag), "--image-topic", "/camera/image_raw", *TF_OPTIONS,
                           "--board", str(in_hand / "board.yaml")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in proc.stderr
    assert f"{Path(fifo).name} " in lines[0] and "is a FIFO (named pipe), not a regular file" in lines[0]
    assert not list(tmp_path.glob("*.handeye.yaml"))


def test_truncated_sqlite3_bag_is_one_line_naming_the_bag(tmp_path, in_hand):
    bag = bag_path(tmp_path, "sqlite3")
    write_bag(in_hand, bag, "sqlite3")
    db3 = bag / "run_sqlite3.db3"
    os.truncate(db3, db3.stat().st_size - 2000)  # less than a page: SQLite opens it, the messages are cut
    res = run("solve", bag, "--image-topic", "/camera/image_raw", *TF_OPTIONS, "--board", in_hand / "board.yaml")
    assert res.exit_code == 1
    line = one_line_error(res)
    assert line.startswith(f"error: {bag}: the bag is damaged or cut short: reading ")
    assert "CorruptError: database disk image is malformed" in line and line.endswith("copy or record it again")
    assert not (tmp_path / "run_sqlite3.handeye.yaml").exists()
