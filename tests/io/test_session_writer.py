"""The capture session writer (:class:`handeye_cli.io.session_writer.SessionWriter`): atomic samples, resume.

The session checks (``tests/capture/session_files.py``) are the capture tests' own.
"""

from __future__ import annotations

import re
import time

import cv2
import numpy as np
import pytest
import yaml

from handeye_cli.core.coverage import ViewGeometry
from handeye_cli.core.errors import SessionError, UsageError
from handeye_cli.io import session_writer
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.io.session import session_image_times
from handeye_cli.io.session_writer import RobotReading, SessionWriter
from handeye_cli.pipeline.simulate import default_rig
from tests.capture.session_files import assert_readable_session, csv_rows, edit_session_yaml, session_files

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
    writer.add(PNG, RobotReading(np.array([0.1, -0.0, 1 / 3, 0.0, 3.1, 1e-12]), 1000.0 + 1 / 3, joints), None, 54, None,
               4)
    writer.add(PNG, RobotReading(np.array([0.2, 0.0, 0.3, 0.0, 3.1, 0.0]), 1001.0), None, 54, None)  # joints unknown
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
    writer.add(PNG, RobotReading(np.array([0.1, 0.0, 0.3, 0.0, 3.1, 0.0]), 1000.0), None, 54, None)
    writer.close()
    rows = (out / "robot.csv").read_text().splitlines()
    old = [rows[0].replace("," + JOINTS_HEADER, ""), rows[1][:-6]]  # as sessions without joints were written
    (out / "robot.csv").write_text("\n".join(old) + "\n")
    resumed = SessionWriter.resume(out, None, None)
    resumed.begin_run({"robot_host": "test"})
    resumed.add(PNG, RobotReading(np.array([0.2, 0.0, 0.3, 0.0, 3.1, 0.0]), 1001.0, np.arange(6.0)), None, 54, None)
    resumed.close()
    rows = (out / "robot.csv").read_text().splitlines()
    assert rows[0].endswith(JOINTS_HEADER) and rows[1].endswith(",,,,,,")
    assert rows[2].endswith(",0.0,1.0,2.0,3.0,4.0,5.0")
    (out / "robot.csv").write_text((out / "robot.csv").read_text().replace(",0.0,1.0,2.0,", ",0.0,nan,2.0,"))
    with pytest.raises(SessionError, match=r"robot.csv:3: column 'q_shoulder_rad' is nan .*every value must be finite"):
        SessionWriter.resume(out, None, None)


def test_crash_between_image_and_row_leaves_no_row_without_image(tmp_path, board_file, monkeypatch):
    out = tmp_path / "session"
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    writer.begin_run({"robot_host": "test"})
    writer.add(PNG, RobotReading(np.array([0.4, 0, 0.3, 0, 3.1, 0]), 1000.0), time.time(), 54, None)

    def crash(*args, **kwargs):
        raise OSError("disk pulled")

    monkeypatch.setattr(session_writer, "atomic_write_text", crash)
    with pytest.raises(OSError, match="disk pulled"):
        writer.add(PNG, RobotReading(np.array([0.5, 0, 0.3, 0, 3.1, 0]), 1000.0), time.time(), 54, None)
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
    with pytest.raises(UsageError, match="records an eye-in-hand session and this capture is eye-to-hand"):
        SessionWriter.resume(out, "eye-to-hand", None)
    (out / "images" / "000.png").unlink()
    with pytest.raises(SessionError, match="image '000.png' not found in .*: restore the image"):
        SessionWriter.resume(out, None, None)


# --------------------------------------------------------------------------------------
# Resume: the run number, undo, the keys the writer does not know
# --------------------------------------------------------------------------------------


def _png(k: int) -> bytes:
    """A small PNG whose bytes differ for each ``k`` (so that a swapped file shows)."""
    return cv2.imencode(".png", np.full((4, 4), k, np.uint8))[1].tobytes()


def _pose(k: int) -> np.ndarray:
    return np.array([0.1 + 0.01 * k, 0.0, 0.3, 0.0, 3.1, 0.0])


def _capture(out, board_file, n: int = 5) -> None:
    """A session of ``n`` samples taken in one run, as ``handeye capture`` writes it."""
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    writer.begin_run({"robot_host": "first"})
    for k in range(n):
        writer.add(_png(k), RobotReading(_pose(k), 1000.0 + k, np.full(6, 0.1 * k)), 1.7e9 + k, 54,
                   ViewGeometry(10.0 + k, -5.0, 30.0, 0.5))
    writer.end_run("finished")
    writer.close()


def _images(files: dict[str, bytes]) -> dict[str, bytes]:
    return {name: data for name, data in files.items() if name.startswith("images/")}


RUNS_GONE = {
    "runs deleted": lambda meta: meta.pop("runs"),
    "runs: []": lambda meta: meta.update(runs=[]),
    "runs: null": lambda meta: meta.update(runs=None),
}


@pytest.mark.parametrize("edit", RUNS_GONE.values(), ids=RUNS_GONE.keys())
def test_a_resumed_run_never_undoes_an_earlier_runs_sample(tmp_path, board_file, edit):
    out = tmp_path / "session"
    _capture(out, board_file)
    edit_session_yaml(out, edit)
    before = session_files(out)
    writer = SessionWriter.resume(out, None, None)
    assert writer.run == 2  # above the run 1 the samples name, though runs no longer says so
    writer.begin_run({"robot_host": "second"})
    assert writer.undo() is None and writer.samples_this_run() == 0
    added = writer.add(_png(9), RobotReading(_pose(9), 2000.0), 1.8e9, 54, None)
    assert (added.image, added.run, writer.samples_this_run()) == ("005.png", 2, 1)
    assert writer.undo() is added  # its own sample, and then nothing more
    assert writer.undo() is None and writer.samples_this_run() == 0
    writer.end_run("finished")
    writer.close()
    after = session_files(out)
    assert _images(after) == _images(before)  # every earlier image, byte for byte
    assert after["robot.csv"] == before["robot.csv"]
    meta = yaml.safe_load(after["session.yaml"])
    assert [s["run"] for s in meta["samples"]] == [1] * 5
    assert [(r["run"], r["samples_added"], r["stopped"]) for r in meta["runs"]] == [(2, 0, "finished")]
    assert_readable_session(out, 5)


NAMED_RUNS = {
    "runs say 7": (lambda meta: meta["runs"][0].update(run=7), 8),
    "a sample says 9": (lambda meta: meta["samples"][2].update(run=9), 10),
    "the last sample says 2": (lambda meta: meta["samples"][4].update(run=2), 3),
}


@pytest.mark.parametrize(("edit", "run"), NAMED_RUNS.values(), ids=NAMED_RUNS.keys())
def test_the_resumed_run_is_numbered_above_every_run_the_session_names(tmp_path, board_file, edit, run):
    out = tmp_path / "session"
    _capture(out, board_file)
    edit_session_yaml(out, edit)
    before = session_files(out)
    writer = SessionWriter.resume(out, None, None)
    assert writer.run == run
    writer.begin_run({"robot_host": "second"})
    assert writer.undo() is None  # the last sample is not this writer's, whatever its run says
    writer.end_run("finished")
    writer.close()
    assert _images(session_files(out)) == _images(before) and (out / "robot.csv").read_bytes() == before["robot.csv"]
    assert yaml.safe_load((out / "session.yaml").read_text())["runs"][-1]["run"] == run


def _add_own_keys(meta: dict) -> None:
    meta["clock_offset_s"] = 12.5 - 1.7e9
    meta["notes"] = ["lens refocused after 001.png", {"by": "operator"}]
    meta["operator"] = "A. N. Other"
    meta["samples"][1]["note"] = "board slightly blurred"
    meta["samples"][1]["flags"] = {"blur": True, "retake": [1, 2]}
    meta["runs"][0]["comment"] = "first run"


def test_resume_keeps_every_key_it_does_not_write(tmp_path, board_file):
    out = tmp_path / "session"
    _capture(out, board_file, 3)
    edit_session_yaml(out, _add_own_keys)
    old = yaml.safe_load((out / "session.yaml").read_text())
    for _ in range(2):  # a rewrite of a rewrite keeps them too
        writer = SessionWriter.resume(out, None, None)
        writer.begin_run({"robot_host": "again"})
        writer.add(_png(7), RobotReading(_pose(7), 2000.0), 1.8e9, 54, None)
        writer.undo()
        writer.add(_png(8), RobotReading(_pose(8), 2001.0), 1.8e9 + 1, 54, None)
        writer.end_run("finished")
        writer.close()
    meta = yaml.safe_load((out / "session.yaml").read_text())
    for key in ("clock_offset_s", "notes", "operator", "created"):
        assert meta[key] == old[key], key
    assert meta["samples"][:3] == old["samples"]  # earlier entries whole, the note and flags included
    assert [set(s) - set(session_writer.SAMPLE_KEYS) for s in meta["samples"][3:]] == [set(), set()]
    assert meta["runs"][0] == old["runs"][0] and [r["run"] for r in meta["runs"]] == [1, 2, 3]
    # what solve reads of it: the clock offset
    times = session_image_times(meta, ["000.png"], "session.yaml")
    assert times.clock_offset_s == 12.5 - 1.7e9


# --------------------------------------------------------------------------------------
# Resume: bad values are one line naming the file and the key; nothing is written
# --------------------------------------------------------------------------------------


def _yaml_edit(edit):
    return lambda out: edit_session_yaml(out, edit)


def _sample(key, value, k=0):
    return _yaml_edit(lambda meta: meta["samples"][k].update({key: value}))


def _top(key, value):
    return _yaml_edit(lambda meta: meta.update({key: value}))


def _csv_edit(old: bytes, new: bytes):
    def edit(out):
        path = out / "robot.csv"
        data = path.read_bytes()
        assert old in data
        path.write_bytes(data.replace(old, new, 1))
    return edit


BAD_VALUES = {
    # the nine of issue 24
    "non-UTF-8 byte in robot.csv": (_csv_edit(b"001.png", b"001\xff.png"), r"robot.csv:3: .*not UTF-8"),
    "controller_time: abc": (_sample("controller_time", "abc"), r"samples\[0\].controller_time: 'abc'"),
    "samples: 5": (_top("samples", 5), r"samples must be a list of mappings .*got 5"),
    "runs: 'abc'": (_top("runs", "abc"), r"runs must be a list of mappings .*got 'abc'"),
    "runs: 7": (_top("runs", 7), r"runs must be a list of mappings .*got 7"),
    "run: abc": (_sample("run", "abc"), r"samples\[0\].run must be a whole number .*got 'abc'"),
    "view_deg: [a,b,c]": (_sample("view_deg", ["a", "b", "c"]), r"samples\[0\].view_deg must be a list of 3 numbers"),
    "distance: far": (_sample("distance", "far"), r"samples\[0\].distance must be a number from 0 to .*got 'far'"),
    # their neighbours
    "runs: [x]": (_top("runs", ["x"]), r"runs\[0\] must be a mapping of keys, got 'x'"),
    "runs[0].run: x": (_yaml_edit(lambda meta: meta["runs"][0].update(run="x")), r"runs\[0\].run must be a whole"),
    "runs[0].run: 1e30": (_yaml_edit(lambda meta: meta["runs"][0].update(run=10**30)), r"runs\[0\].run must be"),
    "runs[0].run: true": (_yaml_edit(lambda meta: meta["runs"][0].update(run=True)), r"runs\[0\].run must be"),
    "runs[0].run: 0": (_yaml_edit(lambda meta: meta["runs"][0].update(run=0)), r"runs\[0\].run must be .* from 1"),
    "samples: [5]": (_top("samples", [5]), r"samples\[0\] must be a mapping of keys, got 5"),
    "samples: {a: 1}": (_top("samples", {"a": 1}), r"samples must be a list of mappings"),
    "run: nan": (_sample("run", float("nan")), r"samples\[0\].run must be a whole number .*got nan"),
    "run: 2.5": (_sample("run", 2.5), r"samples\[0\].run must be a whole number"),
    "run: -1": (_sample("run", -1), r"samples\[0\].run must be a whole number from 0"),
    "run at the most": (_yaml_edit(lambda meta: meta["samples"][0].update(run=session_writer.MAX_RUN_NUMBER)),
                        r"run \d+ is the last run a session may hold"),
    "station: x": (_sample("station", "x", 2), r"samples\[2\].station must be a whole number from 1"),
    "station: 0": (_sample("station", 0), r"samples\[0\].station must be a whole number from 1"),
    "corners: -3": (_sample("corners", -3), r"samples\[0\].corners must be a whole number from 0 to 54, got -3"),
    "corners: 55": (_sample("corners", 55), r"samples\[0\].corners must be a whole number from 0 to 54, got 55"),
    "image: 7": (_sample("image", 7), r"samples\[0\].image must be the file name"),
    "image missing": (_yaml_edit(lambda meta: meta["samples"][1].pop("image")), r"samples\[1\].image must be"),
    "image twice": (_sample("image", "000.png", 3), r"samples\[3\].image '000.png' is also samples\[0\]"),
    "host_time: [1]": (_sample("host_time", [1]), r"samples\[0\].host_time must be a time"),
    "host_time: inf": (_sample("host_time", float("inf")), r"samples\[0\].host_time must be finite"),
    "clock_offset_s: soon": (_top("clock_offset_s", "soon"), r"clock_offset_s: 'soon' is neither seconds"),
    "actual_q_rad: [1, 2]": (_sample("actual_q_rad", [1, 2]), r"samples\[0\].actual_q_rad must be a list of 6"),
    "actual_q_rad: 1e308": (_sample("actual_q_rad", [1e308] * 6), r"samples\[0\].actual_q_rad must be a list of 6"),
    "view_deg: 1e308": (_sample("view_deg", [1e308, 0, 0]), r"samples\[0\].view_deg must be a list of 3 numbers"),
    "view_deg: 3 of nan": (_sample("view_deg", [float("nan")] * 3), r"samples\[0\].view_deg must be a list of 3"),
    "view_deg: x": (_sample("view_deg", "x"), r"samples\[0\].view_deg must be a list of 3 numbers"),
    "distance: -1": (_sample("distance", -1), r"samples\[0\].distance must be a number from 0 to"),
    "distance: nan": (_sample("distance", float("nan")), r"samples\[0\].distance must be a number from 0 to"),
    "distance: 1e308": (_sample("distance", 1e308), r"samples\[0\].distance must be a number from 0 to"),
    "format_version: 2": (_top("format_version", 2), r"format_version 2 is not 1"),
    "setup: [eye-in-hand]": (_top("setup", ["eye-in-hand"]), r"setup must be eye-in-hand or eye-to-hand"),
    "robot.csv controller_time abc": (_csv_edit(b",1001.0,", b",abc,"), r"robot.csv:3: column 'controller_time'"),
    "robot.csv host_time inf": (_csv_edit(b",1700000002.0,", b",inf,"), r"robot.csv:4: column 'host_time' is inf"),
    "robot.csv joints 1e308": (_csv_edit(b",0.2,0.2,0.2,", b",1e308,0.2,0.2,"), r"robot.csv:4: the joint angles"),
    "robot.csv joints 6.4 rad": (_csv_edit(b",0.2,0.2,0.2,", b",-6.4,0.2,0.2,"), r"robot.csv:4: the joint angles"),
    "robot.csv row too short": (_csv_edit(b"\n003.png,", b"\n003.png,1,2\n004.png,"),
                                r"robot.csv:5: column 'z' is empty"),
    "robot.csv row too long": (_csv_edit(b"\n003.png,", b"\n003.png,1,"), r"robot.csv:5: expected 15 columns, got 16"),
}


@pytest.mark.parametrize(("edit", "message"), BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_resume_refuses_a_bad_value_in_one_line_naming_file_and_key(tmp_path, board_file, edit, message):
    out = tmp_path / "session"
    _capture(out, board_file)
    edit(out)
    before = session_files(out)
    with pytest.raises(SessionError) as caught:
        SessionWriter.resume(out, None, None)
    text = str(caught.value)
    assert "\n" not in text and re.search(message, text), text
    assert text.startswith(f"{out / 'session.yaml'}:") or text.startswith(f"{out / 'robot.csv'}:"), text
    assert "resume again" in text or "capture into a new folder" in text or "with the handeye" in text, text
    assert session_files(out) == before  # nothing written, no lock left behind


@pytest.mark.parametrize("name", ["../board.yaml", "sub/002.png", "/etc/hostname", "notes.txt", "dir.png",
                                  "sub\\002.png"])
def test_resume_refuses_image_names_solve_refuses(tmp_path, board_file, name):
    out = tmp_path / "session"
    _capture(out, board_file)
    (out / "images" / "sub").mkdir()
    (out / "images" / "sub" / "002.png").write_bytes(_png(2))
    (out / "images" / "notes.txt").write_text("not an image")
    (out / "images" / "dir.png").mkdir()
    _csv_edit(b"\n002.png,", f"\n{name},".encode())(out)
    before = session_files(out)
    with pytest.raises(SessionError, match=r"robot.csv:4: image (name )?'.*' .*(remove|restore)") as caught:
        SessionWriter.resume(out, None, None)
    assert "\n" not in str(caught.value)
    assert session_files(out) == before


@pytest.mark.parametrize(("session_setup", "asked"), [("eye-in-hand", "eye-to-hand"), ("eye-to-hand", "eye-in-hand")])
def test_a_setup_contradiction_speaks_of_the_data(tmp_path, board_file, session_setup, asked):
    out = tmp_path / "session"
    SessionWriter.create(out, session_setup, load_board(board_file), board_file).close()
    with pytest.raises(UsageError) as caught:
        SessionWriter.resume(out, asked, None)
    text = str(caught.value)
    # right for a plan's setup as for the one a plain capture asks for: no option named
    assert "--" not in text, text
    assert text == (f"{out / 'session.yaml'} records an {session_setup} session and this capture is {asked}: "
                    f"resume it with an {session_setup} capture, or capture {asked} into a new folder")
    err = caught.value
    assert (err.session_file, err.session_setup, err.asked_setup) == (out / "session.yaml", session_setup, asked)
    SessionWriter.resume(out, session_setup, None).close()  # the same setup resumes


@pytest.mark.parametrize("view", [ViewGeometry(10.0, 5.0, 30.0, 5000.0), ViewGeometry(np.nan, 5.0, 30.0, 0.5)])
def test_a_view_beyond_what_resume_reads_is_not_written(tmp_path, board_file, view):
    out = tmp_path / "session"
    writer = SessionWriter.create(out, "eye-in-hand", load_board(board_file), board_file)
    writer.begin_run({"robot_host": "test"})
    writer.add(_png(0), RobotReading(_pose(0), 1000.0), 1.7e9, 54, view)  # a hint from a degenerate board pose
    writer.close()
    entry = yaml.safe_load((out / "session.yaml").read_text())["samples"][0]
    assert "view_deg" not in entry and "distance" not in entry
    resumed = SessionWriter.resume(out, None, None)  # the session the writer wrote resumes
    assert resumed.samples[0].view is None
    resumed.close()
