"""Planned capture through the real ur_rtde control client, against a digital twin.

The twin: the RTDE emulator (a separate process) in control mode, which ur_rtde's own
``RTDEControlInterface`` drives (dashboard, uploaded control script, register protocol),
with a UR5e's kinematics and a safety box; and the simulated camera ``--camera sim:RIG``,
which renders the rig's board from the TCP pose the emulator reports. The chain is the
one a user runs: ``handeye plan --robot`` -> ``handeye capture-plan`` (dry run) ->
``--execute`` -> ``handeye solve``, and the answer is compared with the rig's truth.
"""

from __future__ import annotations

import copy
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import (
    invert_transform,
    pose_rotvec_from_transform,
    transform_difference,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import write_camera
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS, POSE_COLUMNS
from handeye_cli.io.result_file import transform_block
from handeye_cli.pipeline.simulate import default_camera, default_rig, scara_pose, scara_rig
from tests.capture.session_files import csv_rows
from tests.capture.test_loop import one_error_line
from tests.conftest import one_line_error
from tests.support import ur_kinematics
from tests.support.emulator_process import free_loopback_host, running_emulator

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
pytestmark = pytest.mark.slow

IMAGE_SIZE = (960, 720)
STATIONS = 8
TIME_SCALE = 4.0  # controller seconds per wall second: the moves take a quarter of their time
SETTLE_S = 0.3


class Twin:
    """Files of the digital twin: rig, board, camera, and the emulator's control section.

    eye-in-hand: simulate's rig with the board nearer the base; eye-to-hand: simulate's rig
    (camera on a stand 1.1 m from the base) with the start 0.5 m in front of the camera.
    Every station of the plans below is then within the UR5e's reach.
    """

    def __init__(self, folder: Path, setup: str = "eye-in-hand", image_size: tuple[int, int] = IMAGE_SIZE) -> None:
        rig = default_rig(setup, camera=default_camera(image_size))
        if setup == "eye-in-hand":  # the board flat on the table, printed side up
            rig = replace(rig, target2world=transform_from_pose_rotvec([0.30, -0.25, 0.01, math.pi, 0.0, 0.1]))
        self.setup = setup
        self.folder = folder
        self.cam2hand = rig.cam2hand  # cam2gripper or cam2base
        self.target2world = rig.target2world  # target2base or target2gripper
        write_board(folder / "board.yaml", rig.board)
        write_camera(folder / "camera.yaml", rig.camera)
        (folder / "rig.yaml").write_text(yaml.safe_dump({
            "setup": setup, "camera": "camera.yaml", "board": "board.yaml",
            "transform": transform_block(TRANSFORM_NAMES[setup], rig.cam2hand),
            "target": transform_block(TARGET_NAMES[setup], rig.target2world),
        }))
        # the start: the board's centre straight ahead of the camera, its face square to the optical axis
        w, h = rig.board.size_m
        distance = 0.45 if setup == "eye-in-hand" else 0.5
        target2cam = invert_transform(transform_from_rotation_translation(np.eye(3), [w / 2, h / 2, -distance]))
        if setup == "eye-in-hand":  # target2base = gripper2base @ cam2gripper @ target2cam
            self.start_g2b = rig.target2world @ invert_transform(rig.cam2hand @ target2cam)
        else:  # target2cam = cam2base^-1 @ gripper2base @ target2gripper
            self.start_g2b = rig.cam2hand @ target2cam @ invert_transform(rig.target2world)
        self.start_pose = pose_rotvec_from_transform(self.start_g2b)
        start_q = ur_kinematics.inverse_kinematics(list(self.start_pose), list(ur_kinematics_seed()))
        assert start_q is not None, "the twin's start pose is out of the UR5e's reach"
        self.start_q = [float(v) for v in start_q]

    @property
    def camera(self) -> str:
        """The simulated camera's --camera source."""
        return f"sim:{self.folder / 'rig.yaml'}"

    def control(self, **extra: object) -> dict:
        return {"control": {"start_q": self.start_q, **extra}}

    def rough(self) -> list[str]:
        """plan's pose options: the rough answer (the truth off by ~5 mm and ~1 deg) and the board pose."""
        off = transform_from_pose_rotvec([0.004, -0.003, 0.002, 0.01, -0.012, 0.008])
        return [f"--{TRANSFORM_NAMES[self.setup]}", _pose_text(self.cam2hand @ off),
                f"--{TARGET_NAMES[self.setup]}", _pose_text(self.target2world)]


def ur_kinematics_seed() -> tuple[float, ...]:
    """Joint angles near the twin's start (elbow up, wrist down) to seed its inverse kinematics."""
    return (-0.3, -1.4, 1.7, -1.9, -1.57, 0.0)


def _pose_text(a2b: np.ndarray) -> str:
    return ",".join(repr(float(v)) for v in pose_rotvec_from_transform(a2b))


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def twin(tmp_path_factory) -> Twin:
    return Twin(tmp_path_factory.mktemp("twin"))


def make_plan(twin: Twin, host: str, out: Path, stations: int = STATIONS, *extra: object) -> dict:
    """``handeye plan`` for the twin (``extra``: more of plan's options); the plan file's mapping."""
    res = run("plan", "--robot", host, "--board", twin.folder / "board.yaml", "--camera", twin.folder / "camera.yaml",
              *twin.rough(), "--stations", stations, "--max-travel-mm", 150, "--max-rotation-deg", 35, *extra,
              "-o", out)
    assert res.exit_code == 0, res.output + res.stderr
    return yaml.safe_load(out.read_text())


def capture_plan_argv(*args: object) -> list[str]:
    """``handeye capture-plan ...`` as a subprocess (``python -m handeye_cli capture-plan ...``)."""
    return [sys.executable, "-m", "handeye_cli", "capture-plan", *map(str, args)]


def execute_argv(plan: Path, host: str, camera: str, session: Path, *extra: object) -> list[str]:
    """``handeye capture-plan ... --execute`` as a subprocess, settling SETTLE_S at each station."""
    return capture_plan_argv(plan, "--robot", host, "--camera", camera, "--out", session, "--execute",
                        "--settle", SETTLE_S, *extra)


def poses_received(journal: list[dict]) -> list[tuple[str, np.ndarray]]:
    """Every TCP pose the controller received: (command, pose (6,)); moveJ's joint targets through the UR5e's FK."""
    out = []
    for entry in journal:
        if "pose" in entry:
            out.append((entry["command"], np.array(entry["pose"])))
        if entry["command"] == "moveJ":
            out.append(("moveJ", np.array(ur_kinematics.forward_kinematics(entry["q"]))))
    return out


def beyond_the_plans_limits(journal: list[dict], plan: dict) -> list[str]:
    """What the controller received beyond the plan's own travel and rotation limits from its start (+1 mm, 0.1 deg)."""
    c = plan["constraints"]
    start = transform_from_pose_rotvec(plan["start"]["tcp_pose"])
    out = []
    for command, pose in poses_received(journal):
        travel_m, rotation_rad = transform_difference(transform_from_pose_rotvec(pose), start)
        if travel_m * 1000 > c["max_travel_mm"] + 1.0 or math.degrees(rotation_rad) > c["max_rotation_deg"] + 0.1:
            out.append(f"{command}: {travel_m * 1000:.0f} mm, {math.degrees(rotation_rad):.1f} deg from the start")
    return out


def write_plan_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def tcp_pose_now(host: str) -> np.ndarray:
    receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, ["actual_TCP_pose", "actual_TCP_speed"])
    try:
        return np.array(receiver.getActualTCPPose())
    finally:
        del receiver


def test_plan_dry_run_execute_solve_lands_on_the_twins_truth(twin, tmp_path):
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        plan = make_plan(twin, host, tmp_path / "plan.yaml")
        np.testing.assert_allclose(plan["start"]["tcp_pose"], twin.start_pose, atol=1e-9)
        # dry run: every station checked on the controller, nothing moves
        dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        assert f"{STATIONS} stations: {STATIONS} can be reached, 0 refused" in dry.output
        assert dry.output.count(": ok, largest joint move") == STATIONS
        assert "dry run: nothing moved" in dry.output
        np.testing.assert_allclose(tcp_pose_now(host), twin.start_pose, atol=1e-9)
        assert not session.exists()
        # execute: the arm moves through the stations, a sample at each
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
        journal = emulator.commands()
    assert res.exit_code == 0, res.output + res.stderr
    assert f"stopped: plan done; {STATIONS} samples ({STATIONS} added this run)" in res.output
    assert "the arm's TCP is 0.0 mm and 0.00 deg from the plan's start pose" in dry.output
    # what the controller received: one moveJ per station, at the speeds asked, every pose within the plan's limits
    moves = [e for e in journal if e["command"] == "moveJ"]
    assert len(moves) == STATIONS and all(e["program_running"] for e in moves)
    assert {(e["speed"], e["acceleration"], e["asynchronous"]) for e in moves} == {(math.radians(20.0),
                                                                                    math.radians(40.0), True)}
    assert beyond_the_plans_limits(journal, plan) == []
    rows = csv_rows(session)
    assert len(rows) == STATIONS
    # each sample was taken at its station: the recorded TCP pose is the plan's
    for row, station in zip(rows, plan["stations"], strict=True):
        recorded = transform_from_pose_rotvec([float(row[c]) for c in POSE_COLUMNS])
        dt, dr = transform_difference(recorded, transform_from_pose_rotvec(station["tcp_pose"]))
        assert dt < 2e-4 and dr < math.radians(0.05), (dt, dr)
        # and the joint angles of the same package reach it: forward kinematics of actual_q
        q = [float(row[c]) for c in CAPTURE_JOINT_COLUMNS]
        fk = transform_from_pose_rotvec(ur_kinematics.forward_kinematics(q))
        dt, dr = transform_difference(fk, recorded)
        assert dt < 1e-9 and dr < 1e-9, (dt, dr)
    meta = yaml.safe_load((session / "session.yaml").read_text())
    assert [s["station"] for s in meta["samples"]] == list(range(1, STATIONS + 1))
    assert meta["runs"][0]["mode"] == "planned" and meta["runs"][0]["joint_speed_deg_s"] == 20.0
    # solve with the camera's intrinsics: the twin's truth
    shutil.copy(twin.folder / "camera.yaml", session / "camera.yaml")
    solved = run("solve", session, "--jobs", "1")
    assert solved.exit_code == 0, solved.output + solved.stderr
    result = yaml.safe_load((session / "handeye.yaml").read_text())
    dt, dr = transform_difference(np.array(result["transform"]["matrix"]), twin.cam2hand)
    # the robot poses are exact (the emulator reports its kinematics), so what is left is the
    # board-pose error of 8 rendered 960x720 views: measured 0.025 mm / 0.0025 deg; the issue's
    # bound is 0.3 mm / 0.03 deg
    assert dt * 1000 < 0.3 and math.degrees(dr) < 0.03, (dt * 1000, math.degrees(dr))


def test_stations_outside_the_safety_limits_are_refused(twin, tmp_path):
    host = free_loopback_host()
    start = twin.start_pose
    # a safety box whose top is 20 mm above the start: stations higher than that are refused
    box = {"min": [start[0] - 1, start[1] - 1, 0.0], "max": [start[0] + 1, start[1] + 1, start[2] + 0.02]}
    with running_emulator(twin.control(safety_box=box), host, time_scale=TIME_SCALE):
        plan = make_plan(twin, host, tmp_path / "plan.yaml")
        high = [k + 1 for k, s in enumerate(plan["stations"]) if s["tcp_pose"][2] > start[2] + 0.02]
        assert high, "the plan should have stations above the box"
        dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        for k in high:
            assert f"station {k:2d}: refused: outside the robot's safety limits" in dry.output
        assert f"{len(high)} refused" in dry.output
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", tmp_path / "session", "--execute", "--yes")
        assert res.exit_code == 1
        assert f"{len(high)} of {STATIONS} stations refused by the controller" in one_line_error(res)
        assert not (tmp_path / "session").exists()
        np.testing.assert_allclose(tcp_pose_now(host), start, atol=1e-9)  # nothing moved


def test_execute_needs_a_terminal_or_yes_and_options_are_checked(twin, tmp_path):
    (tmp_path / "plan.yaml").write_text("format: handeye-plan\n")
    res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--camera", "0", "--out",
              tmp_path / "s", "--execute")
    assert res.exit_code == 2 and "without a terminal to ask in, add --yes" in one_line_error(res)
    res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--execute", "--yes")
    assert res.exit_code == 2 and "--execute captures: give --camera SOURCE and --out" in one_line_error(res)
    res = run("capture", "--robot", "127.0.0.1", "--camera", "0", "--out", tmp_path / "s", "--execute")
    assert res.exit_code == 2
    assert "--execute is an option of a planned capture: handeye capture-plan" in one_line_error(res)
    res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--resume")
    assert res.exit_code == 2 and "--resume continues an executed plan" in one_line_error(res)
    res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--view", "0")
    assert res.exit_code == 2 and "--view shows a capture: add --execute" in one_line_error(res)
    for option in (["--auto"], ["--setup", "eye-in-hand"]):  # the plan says its setup and when to capture
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", *option)
        assert res.exit_code == 2 and f"No such option '{option[0]}'" in one_line_error(res)
    for option, value, message in (("--joint-speed-deg-s", "nan", "--joint-speed-deg-s"),
                                   ("--joint-speed-deg-s", "500", "--joint-speed-deg-s"),
                                   ("--max-joint-move-deg", "0", "--max-joint-move-deg")):
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", option, value)
        assert res.exit_code == 2 and message in one_line_error(res), (option, value, res.output)
    res = run("capture-plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1")
    assert res.exit_code == 1 and "plan.yaml" in one_line_error(res)  # not a plan file: one line, exit 1
    # a 1e6-station plan: refused on its size, before it is parsed (on main: 199 s and 4.67 GB)
    station = "- {station: 1, tcp_pose: [0.4, 0.0, 0.3, 0.0, 3.1, 0.0]}\n"
    (tmp_path / "huge.yaml").write_text("format: handeye-plan\nformat_version: 1\nsetup: eye-in-hand\nstations:\n"
                                        + station * 1_000_000)
    res = run("capture-plan", tmp_path / "huge.yaml", "--robot", "127.0.0.1")
    assert res.exit_code == 1 and "the plan file is larger than 524288 bytes" in one_line_error(res)


def test_ctrl_c_stops_the_arm_keeps_the_samples_and_resume_finishes(twin, tmp_path):
    host = free_loopback_host()
    session = tmp_path / "session"
    rig = twin.camera
    with running_emulator(twin.control(), host, time_scale=1.0) as emulator:
        make_plan(twin, host, tmp_path / "plan.yaml", stations=5)
        argv = execute_argv(tmp_path / "plan.yaml", host, rig, session, "--yes", "--joint-speed-deg-s", 10)
        process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (session / "images" / "001.png").exists():
                time.sleep(0.05)
            assert (session / "images" / "001.png").exists(), "two samples within 60 s"
            time.sleep(0.8)  # on the way to station 3 (10 deg/s: every move takes over a second)
            process.send_signal(signal.SIGINT)
            out, err = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
        assert process.returncode == 130, out + err
        assert "interrupted: the arm was stopped (stopJ)" in out and "Traceback" not in err
        held = len(csv_rows(session))
        assert held >= 2
        stopped_at = tcp_pose_now(host)
        time.sleep(0.5)
        np.testing.assert_allclose(tcp_pose_now(host), stopped_at, atol=1e-9)  # the arm is at rest
        assert "stopj" in emulator.log_text().lower()
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", rig, "--out", session,
                  "--execute", "--yes", "--resume", "--settle", SETTLE_S)
    assert res.exit_code == 0, res.output + res.stderr
    assert "resumed: the session holds stations" in res.output
    meta = yaml.safe_load((session / "session.yaml").read_text())
    assert sorted(s["station"] for s in meta["samples"]) == [1, 2, 3, 4, 5]
    assert len(csv_rows(session)) == 5


def test_a_protective_stop_pauses_with_its_reason_then_goes_on(twin, tmp_path):
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(protective_stop_on_move=[2], auto_unlock_s=1.0), host,
                          time_scale=TIME_SCALE):
        make_plan(twin, host, tmp_path / "plan.yaml", stations=4)
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
    assert res.exit_code == 0, res.output + res.stderr
    assert "station 2/4: the arm stopped: protective stop" in res.output
    assert "paused: clear the stop on the pendant" in res.output and "the stop is cleared: going on" in res.output
    meta = yaml.safe_load((session / "session.yaml").read_text())
    assert [s["station"] for s in meta["samples"]] == [1, 2, 3, 4]


def test_in_a_terminal_execute_asks_before_the_first_move(twin, tmp_path):
    """Without --yes the capture asks on the terminal; 'n' moves nothing, 'y' goes through the plan."""
    from tests.capture.test_loop import Terminal

    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE):
        make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        argv = execute_argv(tmp_path / "plan.yaml", host, twin.camera, session)
        term = Terminal(argv)
        try:
            term.expect("move the arm to station 1 (", timeout_s=30)
            term.expect("[y/N]:")
            term.send("n\n")
            term.expect("declined: nothing moved")
            assert term.process.wait(timeout=30) == 0
        finally:
            term.close()
        np.testing.assert_allclose(tcp_pose_now(host), twin.start_pose, atol=1e-9)  # nothing moved
        assert not session.exists()  # nor written
        term = Terminal(argv)
        try:
            term.expect("[y/N]:")
            term.send("y\n")
            term.expect("stopped: plan done; 3 samples", timeout_s=60)
            assert term.process.wait(timeout=30) == 0
        finally:
            term.close()
    assert len(csv_rows(session)) == 3


def test_eye_to_hand_twin_refuses_a_flip_and_solves_with_the_rest(tmp_path):
    """Eye-to-hand: the board on the flange in front of a fixed camera. A station whose joint
    solution needs a turn beyond --max-joint-move-deg is refused as a configuration flip;
    --skip-refused captures the others, and the solve lands on the twin's cam2base."""
    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin", "eye-to-hand")
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE):
        res = run("plan", "--setup", "eye-to-hand", "--robot", host, "--board", twin.folder / "board.yaml",
                  "--camera", twin.folder / "camera.yaml", *twin.rough(), "--stations", STATIONS,
                  "--max-travel-mm", 150, "--max-rotation-deg", 35, "-o", tmp_path / "plan.yaml")
        assert res.exit_code == 0, res.output + res.stderr
        dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        flips = dry.output.count("joint would turn")
        assert flips >= 1 and "more than 120, --max-joint-move-deg): a configuration flip" in dry.output
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--skip-refused", "--settle", SETTLE_S)
    assert res.exit_code == 0, res.output + res.stderr
    taken = STATIONS - flips
    assert f"stopped: plan done; {taken} samples" in res.output
    shutil.copy(twin.folder / "camera.yaml", session / "camera.yaml")
    solved = run("solve", session, "--jobs", "1")
    assert solved.exit_code == 0, solved.output + solved.stderr
    result = yaml.safe_load((session / "handeye.yaml").read_text())
    assert result["transform"]["name"] == "cam2base"
    dt, dr = transform_difference(np.array(result["transform"]["matrix"]), twin.cam2hand)
    # measured with 7 of 8 stations: 0.041 mm / 0.0026 deg
    assert dt * 1000 < 0.3 and math.degrees(dr) < 0.03, (dt * 1000, math.degrees(dr))


def test_controllers_without_the_inverse_kinematics_check_are_refused():
    from handeye_cli.capture.mover import check_controller_version
    from handeye_cli.core.errors import RobotConnectionError

    for ok in ("5.10.0.0", "5.11.6.0", "3.15.7.0", "10.7.0.0", None, "garbled"):
        check_controller_version(ok, "robot")
    for old in ("5.9.4.0", "3.14.1.0", "1.8.0.0"):
        with pytest.raises(RobotConnectionError, match=f"runs PolyScope {old}: a planned capture needs 5.10"):
            check_controller_version(old, "robot")


def test_an_old_controller_is_refused_before_anything_moves(twin, tmp_path):
    host = free_loopback_host()
    with running_emulator(twin.control(), host, controller_version="5.9.4.0"):
        make_plan(twin, host, tmp_path / "plan.yaml", stations=4)
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
    assert res.exit_code == 1 and "runs PolyScope 5.9.4.0" in one_line_error(res)


def test_the_live_view_watches_a_planned_capture(twin, tmp_path):
    """--view with --execute: the page shows the robot moving, the log and the samples; it takes none itself."""
    import json
    import urllib.request

    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE):
        make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        argv = execute_argv(tmp_path / "plan.yaml", host, twin.camera, session, "--yes", "--view", "127.0.0.1:0")
        process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            url = None
            assert process.stdout is not None
            for line in process.stdout:
                found = re.search(r"live view: (http://127\.0\.0\.1:\d+/); watch only", line)
                if found:
                    url = found.group(1)
                    break
            assert url is not None, "no live view line"
            states = []
            while process.poll() is None:
                try:
                    with urllib.request.urlopen(url + "state.json", timeout=5) as reply:
                        states.append(json.loads(reply.read()))
                except OSError:  # the capture closed the page at its end
                    break
                time.sleep(0.1)
            out, err = process.communicate(timeout=60)
        finally:
            if process.poll() is None:
                process.kill()
    assert process.returncode == 0, out + err
    assert "stopped: plan done; 3 samples" in out
    assert states and all(not s["actions"]["allowed"] for s in states)
    seen = {s["robot"]["category"] for s in states if s["robot"]}
    assert {"moving", "ready"} <= seen, seen
    assert any("station 2/3: moving" in line for s in states for line in s["log"])


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("HANDEYE_TEST_ROBOT"), reason="no robot: set HANDEYE_TEST_ROBOT=HOST")
def test_a_real_controller_checks_a_plan_without_moving(tmp_path):
    """On a real UR controller or URSim (in remote control): plan --robot, then the dry run. Nothing moves."""
    host = os.environ["HANDEYE_TEST_ROBOT"]
    twin = Twin(tmp_path, "eye-in-hand")  # its board and camera files; the board is placed below the TCP
    before = tcp_pose_now(host)
    board_below = transform_from_pose_rotvec(before) @ transform_from_pose_rotvec([0, 0, 0.45, 0, 0, 0])
    res = run("plan", "--robot", host, "--board", tmp_path / "board.yaml", "--camera", tmp_path / "camera.yaml",
              "--cam2gripper", _pose_text(twin.cam2hand), "--target2base", _pose_text(board_below),
              "--stations", 5, "--max-travel-mm", 100, "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
    assert dry.exit_code == 0, dry.output + dry.stderr
    assert "5 stations: " in dry.output and "dry run: nothing moved" in dry.output
    np.testing.assert_allclose(tcp_pose_now(host), before, atol=1e-4)


def test_plan_check_on_robot_checks_the_chain_the_dry_run_checks(tmp_path):
    """plan --robot --check-on-robot on the eye-to-hand twin, 17 stations with the default limits: on
    main the plan checked each station from the start joints while the dry run checks each from the
    one before, and the dry run refused 6 of the stations the plan had passed (configuration flips).
    Now the plan orders its stations for the arm and checks that chain, which the dry run repeats
    command for command: every station reachable, and the chain's moves shorter."""
    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin", "eye-to-hand")
    host = free_loopback_host()
    args = ["plan", "--setup", "eye-to-hand", "--robot", host, "--board", twin.folder / "board.yaml",
            "--camera", twin.folder / "camera.yaml", *twin.rough(), "--stations", 17]
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        res = run(*args, "--check-on-robot", "-o", tmp_path / "plan.yaml")
        assert res.exit_code == 0, res.output + res.stderr
        planned = emulator.commands()
        dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        assert "17 stations: 17 can be reached, 0 refused" in dry.output
        checked = emulator.commands()[len(planned):]
        np.testing.assert_allclose(tcp_pose_now(host), twin.start_pose, atol=1e-9)  # planning moved nothing
    assert f"note: start pose read from {host}: " in res.output
    assert "note: stations in the order the arm moves through them" in res.output
    # the dry run asked the controller what the plan's last chain check asked, in the same order
    def questions(journal: list[dict]) -> list[tuple]:
        return [(e["command"], e["pose"], e.get("qnear")) for e in journal if "pose" in e]

    asked = questions(checked)
    assert len(asked) == 3 * 17 and asked == questions(planned)[-len(asked):]
    assert [e["command"] for e in checked if "pose" not in e] == ["stopScript"]
    # and the order is the chain's: each station's joint move from the one before stays small
    moves = [float(m) for m in re.findall(r": ok, largest joint move +([0-9.]+) deg", dry.output)]
    assert len(moves) == 17 and max(moves) < 120
    res = run(*args, "--start-pose", "0,0,0,0,0,0", "--check-on-robot", "-o", tmp_path / "x.yaml")
    assert res.exit_code == 2 and "(not both)" in one_line_error(res)
    res = run("plan", "--start-pose", "0.4,0,0.4,0,3.1,0", "--check-on-robot", "--board", twin.folder / "board.yaml",
              "--camera", twin.folder / "camera.yaml", *twin.rough(), "-o", tmp_path / "x.yaml")
    assert res.exit_code == 2 and "--check-on-robot asks the robot: give --robot HOST" in one_line_error(res)


def test_values_beyond_physical_bounds_never_reach_the_controller(twin, tmp_path):
    """1e308 in a station's rotation vector (on main: 2 of 3 runs hung past 40 s, ignoring SIGINT), in
    its x, in the start pose; booleans read as metres; a setup that is a list: each is one line, exit 1,
    before the robot is asked anything. And past the plan file, the mover itself refuses to hand such
    a value to ur_rtde: the emulator's journal shows that the controller received nothing."""
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        plan = make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        assert emulator.commands() == []  # plan --robot only reads the start pose
        bad = tmp_path / "bad.yaml"
        rotated = copy.deepcopy(plan)
        rotated["stations"][0]["tcp_pose"][3] = 1e308
        write_plan_yaml(bad, rotated)
        for extra in ((), ("--camera", twin.camera, "--out", tmp_path / "s", "--execute", "--yes")):
            done = subprocess.run(capture_plan_argv(bad, "--robot", host, *extra), capture_output=True,
                                  text=True, timeout=60)
            assert done.returncode == 1, done.stdout + done.stderr
            assert "stations[0].tcp_pose has a rotation vector of 1e+308 rad" in one_error_line(done.stderr)
        for change, message in (
                (lambda d: d["stations"][0]["tcp_pose"].__setitem__(0, 1e308), "stations[0].tcp_pose lies 1e+308 m"),
                (lambda d: d["start"]["tcp_pose"].__setitem__(0, 1e308), "start.tcp_pose lies 1e+308 m"),
                (lambda d: d["stations"][1].__setitem__("tcp_pose", [True, False, True, 0, 3, 0]),
                 "stations[1].tcp_pose must be 6 numbers"),
                (lambda d: d.__setitem__("setup", ["eye-in-hand"]), "'setup' must be eye-in-hand or eye-to-hand")):
            data = copy.deepcopy(plan)
            change(data)
            res = run("capture-plan", write_plan_yaml(bad, data), "--robot", host)
            assert res.exit_code == 1 and message in one_line_error(res), (message, res.output, res.stderr)
        assert emulator.commands() == []  # nothing reached the controller
        assert not (tmp_path / "s").exists()

        # the mover's last-line guard: nothing beyond bounds is handed to ur_rtde
        from handeye_cli.capture.mover import RobotMover, UnsafeCommandError
        from handeye_cli.capture.robot import RobotSource

        robot, mover = RobotSource(host), RobotMover(host)
        robot.open()
        mover.open()
        try:
            q = np.array(twin.start_q)
            good = np.array(plan["stations"][0]["tcp_pose"])
            for pose, near in ((np.r_[good[:3], 1e308, 0, 0], q), (np.r_[1e308, good[1:]], q),
                               (np.r_[good[:5], np.nan], q), (good, np.r_[q[:5], np.inf]), (good, q + 7.0)):
                with pytest.raises(UnsafeCommandError, match="refusing to send"):
                    mover.check_station(pose, near, 120.0)
            for joints, speed, acceleration in ((q + [7.0, 0, 0, 0, 0, 0], 0.3, 0.7), (np.r_[q[:5], np.nan], 0.3, 0.7),
                                                (q, 1e308, 0.7), (q, 0.3, float("inf")), (q, -0.3, 0.7), (q, 0.3, 0.0)):
                with pytest.raises(UnsafeCommandError, match="refusing to send moveJ"):
                    mover.move_joints(joints, speed, acceleration, robot, 0.1)
            assert mover.check_station(good, q, 120.0).refused is None  # and a good one is asked
        finally:
            mover.close()
            robot.close()
        journal = emulator.commands()
    assert [e["command"] for e in journal] == ["isPoseWithinSafetyLimits", "getInverseKinematicsHasSolution(args)",
                                               "getInverseKinematics(args)", "stopScript"]
    assert journal[0]["pose"] == plan["stations"][0]["tcp_pose"] and journal[1]["qnear"] == twin.start_q


def test_a_plan_for_another_start_or_beyond_its_own_limits_is_not_moved_through(twin, tmp_path):
    """An eye-to-hand plan run on the eye-in-hand twin (on main: --execute --yes --skip-refused sent 3
    moveJ): refused with --yes, asked in a terminal (the prompt says how far off the arm is), nothing
    moved. A hand-edited station 415 mm from the start of a plan with max_travel_mm 150 (on main:
    reported ok) is refused in the dry run and never sent; --skip-refused moves through the others."""
    from tests.capture.test_loop import Terminal

    (tmp_path / "e2h").mkdir()
    other = Twin(tmp_path / "e2h", "eye-to-hand")
    res = run("plan", "--setup", "eye-to-hand", "--start-pose", _pose_text(other.start_g2b), "--board",
              other.folder / "board.yaml", "--camera", other.folder / "camera.yaml", *other.rough(), "--stations", 3,
              "--max-travel-mm", 150, "--max-rotation-deg", 35, "-o", tmp_path / "e2h.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    away_mm = 1000 * np.linalg.norm(other.start_pose[:3] - twin.start_pose[:3])
    assert away_mm > 500
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        res = run("capture-plan", tmp_path / "e2h.yaml", "--robot", host, "--camera", twin.camera, "--out",
                  session, "--execute", "--yes", "--skip-refused")
        assert res.exit_code == 1
        line = one_line_error(res)
        assert f"the arm's TCP is {away_mm:.1f} mm and " in line
        assert "from the plan's start pose (more than 5 mm" in line
        assert "nothing moved" in line and not session.exists()
        term = Terminal(execute_argv(tmp_path / "e2h.yaml", host, twin.camera, session, "--skip-refused"))
        try:
            term.expect(f"the arm's TCP is {away_mm:.1f} mm and ", timeout_s=30)
            term.expect("move the arm through the plan from where it is anyway? [y/N]:")
            term.send("n\n")
            term.expect("declined: nothing moved")
            assert term.process.wait(timeout=30) == 0
        finally:
            term.close()
        assert emulator.commands("moveJ") == [] and not session.exists()
        np.testing.assert_allclose(tcp_pose_now(host), twin.start_pose, atol=1e-9)

        before = len(emulator.commands())  # what the other plan's checks sent: its stations, the arm's joints
        plan = make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        edited = copy.deepcopy(plan)
        edited["stations"][1]["tcp_pose"][0] += 0.415
        far = edited["stations"][1]["tcp_pose"]
        travel_mm = 1000 * np.linalg.norm(np.array(far[:3]) - np.array(plan["start"]["tcp_pose"][:3]))
        write_plan_yaml(tmp_path / "edited.yaml", edited)
        dry = run("capture-plan", tmp_path / "edited.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        assert (f"station  2: refused: {travel_mm:.0f} mm from the start, beyond the plan's max_travel_mm 150"
                in dry.output)
        assert "3 stations: 2 can be reached, 1 refused" in dry.output
        res = run("capture-plan", tmp_path / "edited.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes")
        assert res.exit_code == 1
        assert "1 of 3 stations refused beyond the plan's own limits (station 2)" in one_line_error(res)
        assert emulator.commands("moveJ") == []
        res = run("capture-plan", tmp_path / "edited.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--skip-refused", "--settle", SETTLE_S)
        journal = emulator.commands()[before:]
    assert res.exit_code == 0, res.output + res.stderr
    assert "stopped: plan done; 2 samples" in res.output
    assert len([e for e in journal if e["command"] == "moveJ"]) == 2
    assert all(e.get("pose") != far for e in journal)  # the edited station was never sent
    assert beyond_the_plans_limits(journal, plan) == []  # nothing beyond the plan's own limits was


@pytest.mark.parametrize("failure", ["freeze", "kill"])
def test_a_controller_that_goes_away_mid_move_ends_the_capture_within_seconds(twin, tmp_path, failure):
    """SIGTERM to the capture while the controller freezes (SIGSTOP) or dies mid-move: on main it stayed
    in ur_rtde's stopJ and stopScript for minutes. Every call has a bounded wait: the capture ends with
    one line that says the stop was not confirmed and gives the arm's last known state."""
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=1.0) as emulator:
        make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        argv = execute_argv(tmp_path / "plan.yaml", host, twin.camera, session, "--yes", "--joint-speed-deg-s", 5)
        process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not emulator.commands("moveJ"):
                time.sleep(0.05)
            assert emulator.commands("moveJ"), "the first move within 60 s"
            time.sleep(0.5)  # moving: 5 deg/s, the first move takes seconds
            if failure == "freeze":
                emulator.freeze()
            else:
                emulator.process.kill()
                emulator.process.wait()
            time.sleep(0.3)
            process.send_signal(signal.SIGTERM)
            out, err = process.communicate(timeout=20)  # a hang guard, not a measure of speed
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate()
            emulator.thaw()
    assert process.returncode == 1, out + err
    line = one_error_line(err)
    assert "the stop (stopJ) was not confirmed" in line and "check the arm on the pendant" in line
    assert "its last known state: moving at " in line and "TCP at (" in line and "joints (" in line
    assert f"the session {session} keeps all 0 samples" in line


def test_the_dry_run_and_plan_give_up_on_a_controller_that_froze(twin, tmp_path):
    """A controller that freezes mid-conversation (the emulator stops itself after a given command):
    the dry run, and plan --check-on-robot, end with one line within a bound instead of waiting for
    ever (on main both hung); a controller frozen before they start is refused at once."""
    def handeye(*args: object) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "handeye_cli", *map(str, args)], capture_output=True, text=True,
                              timeout=25)  # a hang guard, not a measure of speed

    def plan_args(host: str) -> list[object]:
        return ["plan", "--robot", host, "--board", twin.folder / "board.yaml", "--camera", twin.folder / "camera.yaml",
                *twin.rough(), "--stations", 3, "--max-travel-mm", 150, "--max-rotation-deg", 35, "--check-on-robot",
                "-o", tmp_path / "checked.yaml"]

    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE, freeze_on_command=5) as emulator:
        make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        dry = handeye("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert len(emulator.commands()) == 5  # the second station's first check: then it froze
        assert dry.returncode == 1, dry.stdout + dry.stderr
        assert f"the controller at {host} did not answer getInverseKinematicsHasSolution within 3 s" in \
            one_error_line(dry.stderr)
        planned = handeye(*plan_args(host))  # frozen before it starts: its own probe, 3 s
        assert planned.returncode == 1, planned.stdout + planned.stderr
        assert "accepted the connection but did not answer within 3 s" in one_error_line(planned.stderr)
        emulator.thaw()
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE, freeze_on_command=7) as emulator:
        planned = handeye(*plan_args(host))  # frozen while the plan's stations are checked
        assert len(emulator.commands()) == 7
        assert planned.returncode == 1, planned.stdout + planned.stderr
        assert f"the controller at {host} did not answer" in one_error_line(planned.stderr)
        emulator.thaw()
    assert not (tmp_path / "checked.yaml").exists()


def test_the_arm_moves_through_the_written_order_the_dry_run_checked_faster_than_greedy(tmp_path):
    """plan --check-on-robot writes the stations in the order of the least move time (on main: greedy
    nearest neighbour in joint space); the dry run checks them in that order, each from the joints of
    the one before, and --execute sends the arm through exactly those joints in that order."""
    from handeye_cli.capture.mover import move_time_s
    from handeye_cli.core.plan import nearest_neighbour_order

    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin", "eye-to-hand")
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        res = run("plan", "--setup", "eye-to-hand", "--robot", host, "--board", twin.folder / "board.yaml",
                  "--camera", twin.folder / "camera.yaml", *twin.rough(), "--stations", 17, "--check-on-robot",
                  "-o", tmp_path / "plan.yaml")
        assert res.exit_code == 0, res.output + res.stderr
        before = len(emulator.commands())
        dry = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        assert dry.exit_code == 0, dry.output + dry.stderr
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
        journal = emulator.commands()[before:]
    assert res.exit_code == 0, res.output + res.stderr
    assert "17 stations: 17 can be reached, 0 refused" in dry.output
    stations = [s["tcp_pose"] for s in yaml.safe_load((tmp_path / "plan.yaml").read_text())["stations"]]
    ends = [k for k, e in enumerate(journal) if e["command"] == "stopScript"]
    checked, executed = journal[:ends[0]], journal[ends[0] + 1:]
    moves = [e["q"] for e in executed if e["command"] == "moveJ"]
    assert len(moves) == 17
    # the moves: to the written stations, in the written order
    for q, pose in zip(moves, stations, strict=True):
        dt, dr = transform_difference(transform_from_pose_rotvec(ur_kinematics.forward_kinematics(q)),
                                      transform_from_pose_rotvec(pose))
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    # the dry run (and the execute's own check) asked about the stations in that order, each
    # solved near the joints the arm reaches the station before with
    for journal_part in (checked, executed):
        solved = [e for e in journal_part if e["command"] == "getInverseKinematics(args)"]
        assert [e["pose"] for e in solved] == stations
        np.testing.assert_allclose([e["qnear"] for e in solved], [twin.start_q] + moves[:-1], atol=1e-12)
    # the dry run's estimate is the time of those moves...
    speed, acceleration = math.radians(20.0), math.radians(40.0)
    path = np.array([twin.start_q] + moves)
    seconds = sum(move_time_s(float(np.max(np.abs(b - a))), speed, acceleration) for a, b in zip(path, path[1:]))
    assert f"the moves take about {seconds:.0f} s" in dry.output
    # ...and less than greedy nearest neighbour would take through the same stations (the
    # controller's inverse kinematics: near the start to order them, near the station before to move)
    near_start = np.array([ur_kinematics.inverse_kinematics(p, twin.start_q) for p in stations])
    greedy, present = 0.0, np.array(twin.start_q)
    for k in nearest_neighbour_order(np.array(twin.start_q), near_start):
        reached = np.array(ur_kinematics.inverse_kinematics(stations[k], list(present)))
        greedy += move_time_s(float(np.max(np.abs(reached - present))), speed, acceleration)
        present = reached
    assert seconds < greedy - 0.5, (seconds, greedy)


class FourAxisTwin(Twin):
    """The eye-in-hand twin with simulate's SCARA rig: the camera beside the flange, the tool
    pointing down; the start a yaw-only pose 0.45 m from the board, as a 4-axis arm holds it."""

    def __init__(self, folder: Path) -> None:
        rig = scara_rig("eye-in-hand", camera=default_camera(IMAGE_SIZE))
        rig = replace(rig, target2world=transform_from_pose_rotvec([0.30, -0.25, 0.01, math.pi, 0.0, 0.1]))
        self.setup, self.folder = "eye-in-hand", folder
        self.cam2hand, self.target2world = rig.cam2hand, rig.target2world
        write_board(folder / "board.yaml", rig.board)
        write_camera(folder / "camera.yaml", rig.camera)
        (folder / "rig.yaml").write_text(yaml.safe_dump({
            "setup": "eye-in-hand", "camera": "camera.yaml", "board": "board.yaml",
            "transform": transform_block("cam2gripper", rig.cam2hand),
            "target": transform_block("target2base", rig.target2world)}))
        # the camera's optical axis through the board centre, 0.45 m from it, the tool straight down
        w, h = rig.board.size_m
        aim = (rig.target2world @ [w / 2, h / 2, 0.0, 1.0])[:3]
        self.start_g2b = scara_pose(0.0, 0.0, 0.0, 0.0)
        eye = aim - 0.45 * self.start_g2b[:3, :3] @ rig.cam2hand[:3, 2]
        self.start_g2b[:3, 3] = eye - self.start_g2b[:3, :3] @ rig.cam2hand[:3, 3]
        self.start_pose = pose_rotvec_from_transform(self.start_g2b)
        start_q = ur_kinematics.inverse_kinematics(list(self.start_pose), list(ur_kinematics_seed()))
        assert start_q is not None, "the 4-axis twin's start pose is out of the UR5e's reach"
        self.start_q = [float(v) for v in start_q]


def test_a_four_axis_plan_moves_the_arm_by_yaws_only_and_solves_with_the_fixed_z(tmp_path):
    (tmp_path / "twin").mkdir()
    twin = FourAxisTwin(tmp_path / "twin")
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        # the controller checks the chain (its safety box refuses some stations: others replace them)
        res = run("plan", "--robot", host, "--check-on-robot", "--board", twin.folder / "board.yaml",
                  "--camera", twin.folder / "camera.yaml", *twin.rough(), "--robot-dof", 4, "--stations", STATIONS,
                  "--max-travel-mm", 150, "--max-rotation-deg", 35, "-o", tmp_path / "plan.yaml")
        assert res.exit_code == 0, res.output + res.stderr
        plan = yaml.safe_load((tmp_path / "plan.yaml").read_text())
        assert plan["robot_dof"] == 4 and plan["fixed"]["source"] == "assumed"
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
        journal = emulator.commands()
    assert res.exit_code == 0, res.output + res.stderr
    assert f"stopped: plan done; {STATIONS} samples" in res.output
    # what the controller received: a moveJ per station, each target (its joints through the UR5e's
    # forward kinematics) with the tool z along base z: a yaw of the start, as a 4-axis arm moves
    received = [pose for command, pose in poses_received(journal) if command in ("moveJ", "moveL")]
    assert len([e for e in journal if e["command"] == "moveJ"]) == STATIONS and len(received) >= STATIONS
    for pose in received:
        tool_z = transform_from_pose_rotvec(pose)[:3, 2]
        assert np.linalg.norm(tool_z - [0.0, 0.0, -1.0]) < 1e-6, tool_z
    assert beyond_the_plans_limits(journal, plan) == []
    # solve: the motions leave the z open, and the true z given with --fixed gives the rest
    shutil.copy(twin.folder / "camera.yaml", session / "camera.yaml")
    refused = run("solve", session, "--jobs", "1")
    assert refused.exit_code == 1 and "leave the z of cam2gripper's translation" in one_line_error(refused)
    truth_z_mm = twin.cam2hand[2, 3] * 1000
    solved = run("solve", session, "--jobs", "1", "--fixed", f"z={truth_z_mm:.4f}+-1")
    assert solved.exit_code == 0, solved.output + solved.stderr
    result = yaml.safe_load((session / "handeye.yaml").read_text())
    dt, dr = transform_difference(np.array(result["transform"]["matrix"]), twin.cam2hand)
    # the bounds on the observable part with the true z given: 0.3 mm / 0.03 deg
    assert dt * 1000 < 0.3 and math.degrees(dr) < 0.03, (dt * 1000, math.degrees(dr))
