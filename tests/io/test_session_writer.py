"""The capture session writer (:class:`handeye_cli.io.session.SessionWriter`): atomic samples, resume.

It lives in ``io`` (the session folder format has one owner); these tests sit beside
the capture tests because they share their session checks.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import yaml

from handeye_cli.core.errors import SessionError, UsageError
from handeye_cli.io import session
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.io.session import SessionWriter
from handeye_cli.pipeline.simulate import default_rig
from tests.capture.session_files import assert_readable_session, csv_rows

PNG = cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes()


@pytest.fixture
def board_file(tmp_path):
    path = tmp_path / "board.yaml"
    write_board(path, default_rig("eye-in-hand").board)
    return path


JOINTS_HEADER = "q_base_rad,q_shoulder_rad,q_elbow_rad,q_wrist1_rad,q_wrist2_rad,q_wrist3_rad"


def test_robot_csv_holds_the_numbers_exactly(tmp_path, board_file):
    out = tmp_path / "session"
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    header = f"image,x,y,z,rx,ry,rz,controller_time,host_time,{JOINTS_HEADER}\n"
    assert (out / "robot.csv").read_text() == header
    writer.begin_run({"robot_host": "test"})
    joints = np.array([0.0, -np.pi / 2, 1 / 3, -1.5, -1e-12, 6.0])
    writer.add(PNG, np.array([0.1, -0.0, 1 / 3, 0.0, 3.1, 1e-12]), 1000.0 + 1 / 3, None, 54, None, joints, 4)
    writer.add(PNG, np.array([0.2, 0.0, 0.3, 0.0, 3.1, 0.0]), 1001.0, None, 54, None)  # joints unknown
    writer.close()
    assert (out / "robot.csv").read_text() == (
        header
        + "000.png,0.1,-0.0,0.3333333333333333,0.0,3.1,1e-12,1000.3333333333334,,"
        "0.0,-1.5707963267948966,0.3333333333333333,-1.5,-1e-12,6.0\n"
        "001.png,0.2,0.0,0.3,0.0,3.1,0.0,1001.0,,,,,,,\n"
    )
    meta = yaml.safe_load((out / "session.yaml").read_text())
    assert meta["samples"][0]["actual_q_rad"] == joints.tolist() and meta["samples"][0]["station"] == 4
    assert "actual_q_rad" not in meta["samples"][1] and "station" not in meta["samples"][1]
    resumed = SessionWriter.resume(out, None, None)  # the joints and stations read back exactly
    assert np.array_equal(resumed.samples[0].joints_rad, joints) and resumed.samples[0].station == 4
    assert resumed.samples[1].joints_rad is None and resumed.samples[1].station is None
    resumed.close()


def test_sessions_without_joint_columns_resume_and_gain_them(tmp_path, board_file):
    out = tmp_path / "session"
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    writer.begin_run({"robot_host": "test"})
    writer.add(PNG, np.array([0.1, 0.0, 0.3, 0.0, 3.1, 0.0]), 1000.0, None, 54, None)
    writer.close()
    rows = (out / "robot.csv").read_text().splitlines()
    old = [rows[0].replace("," + JOINTS_HEADER, ""), rows[1][:-6]]  # as sessions without joints were written
    (out / "robot.csv").write_text("\n".join(old) + "\n")
    resumed = SessionWriter.resume(out, None, None)
    resumed.begin_run({"robot_host": "test"})
    resumed.add(PNG, np.array([0.2, 0.0, 0.3, 0.0, 3.1, 0.0]), 1001.0, None, 54, None, np.arange(6.0))
    resumed.close()
    rows = (out / "robot.csv").read_text().splitlines()
    assert rows[0].endswith(JOINTS_HEADER) and rows[1].endswith(",,,,,,")
    assert rows[2].endswith(",0.0,1.0,2.0,3.0,4.0,5.0")
    (out / "robot.csv").write_text((out / "robot.csv").read_text().replace(",0.0,1.0,2.0,", ",0.0,nan,2.0,"))
    with pytest.raises(SessionError, match="joint angles .* are not 6 finite numbers"):
        SessionWriter.resume(out, None, None)


def test_crash_between_image_and_row_leaves_no_row_without_image(tmp_path, board_file, monkeypatch):
    out = tmp_path / "session"
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    writer.begin_run({"robot_host": "test"})
    writer.add(PNG, np.array([0.4, 0, 0.3, 0, 3.1, 0]), 1000.0, time.time(), 54, None)

    def crash(*args, **kwargs):
        raise OSError("disk pulled")

    monkeypatch.setattr(session, "atomic_write_text", crash)
    with pytest.raises(OSError, match="disk pulled"):
        writer.add(PNG, np.array([0.5, 0, 0.3, 0, 3.1, 0]), 1000.0, time.time(), 54, None)
    monkeypatch.undo()
    writer.close()
    # the image of the failed sample exists, its row does not; every row has its image
    assert sorted(p.name for p in (out / "images").iterdir()) == ["000.png", "001.png"]
    assert [r["image"] for r in csv_rows(out)] == ["000.png"]
    assert_readable_session(out, 1)
    # resuming notices the orphan and never reuses its number
    resumed = SessionWriter.resume(out, None, None)
    assert resumed.orphans == ["001.png"] and resumed.next_image_name() == "002.png"
    resumed.close()
    with pytest.raises(UsageError, match="contradicts the session's setup"):
        SessionWriter.resume(out, "eye-to-hand", None)
    (out / "images" / "000.png").unlink()
    with pytest.raises(SessionError, match="000.png is not in"):
        SessionWriter.resume(out, None, None)
