"""The touch test on the digital twin: the real ur_rtde clients against the controller emulator, the sim camera.

The result under test is solved from a session of the twin's rig (rendered views, exact robot
poses: an exact-pose twin). The test knows the rig's true board points in the base frame and
measures where the hovering tip really is (the TCP the emulator reports, plus the tip offset)
against them, and asserts on the commands the emulator received.
"""

from __future__ import annotations

import io
import math
import os
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.capture.touch import TouchPrompts, TouchReport, TouchSettings, run_touch_test, touch_lines
from handeye_cli.core.errors import DataError, DetectionError, UsageError
from handeye_cli.core.geometry import (
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.io.board_file import load_board
from handeye_cli.io.result_file import load_result, transform_block
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses, write_session
from handeye_cli.pipeline.touch import board_points
from tests.capture.test_planned import IMAGE_SIZE, TIME_SCALE, Twin, run, tcp_pose_now
from tests.support.emulator_process import free_loopback_host, running_emulator

rtde_control = pytest.importorskip("rtde_control")
pytestmark = pytest.mark.slow

HOVER_MM = 10.0
TIP_MM = (0.0, 0.0, 60.0)  # a pointed tool 60 mm along the flange's z


@pytest.fixture(scope="module")
def cell(tmp_path_factory) -> tuple[Twin, Path]:
    """The eye-in-hand twin and a result solved from 12 rendered views of its rig with exact robot poses."""
    root = tmp_path_factory.mktemp("touch")
    (root / "twin").mkdir()
    twin = Twin(root / "twin")
    rig = replace(default_rig("eye-in-hand", camera=default_camera(IMAGE_SIZE)), cam2hand=twin.cam2hand,
                  target2world=twin.target2world, robot_noise_mm=0.0, robot_noise_deg=0.0)
    write_session(root / "session", simulate_poses(rig, 12, np.random.default_rng(3)), 3, jobs=2)
    solved = run("solve", root / "session", "--jobs", "1")
    assert solved.exit_code == 0, solved.output + solved.stderr
    return twin, root / "session" / "handeye.yaml"


def true_points(twin: Twin) -> tuple[np.ndarray, np.ndarray]:
    """The rig's true outer corners and centre (5, 3) in the base frame, and the board's normal to its printed side."""
    _, points = board_points(load_board(twin.folder / "board.yaml"))
    rotation, translation = twin.target2world[:3, :3], twin.target2world[:3, 3]
    normal = -rotation[:, 2]  # the board's z points into the table; its printed face up
    return points @ rotation.T + translation, normal


class Measurer:
    """The prompts of a test: at each point, where the tip really is (the emulator's TCP plus the tip offset)."""

    def __init__(self, host: str, tip_mm: tuple[float, float, float] | None, truth: np.ndarray, normal: np.ndarray,
                 answer: bool = True) -> None:
        self.host, self.truth, self.normal, self.answer = host, truth, normal, answer
        self.tip2flange = transform_from_rotation_translation(np.eye(3), np.asarray(tip_mm or (0, 0, 0)) / 1000.0)
        self.asked: list[str] = []
        self.misses_mm: list[float] = []
        self.tips: list[np.ndarray] = []

    def confirm(self, question: str) -> bool:
        self.asked.append(question)
        return self.answer

    def wait(self, prompt: str) -> None:
        tip = (transform_from_pose_rotvec(tcp_pose_now(self.host)) @ self.tip2flange)[:3, 3]
        k = len(self.tips)
        self.tips.append(tip)
        self.misses_mm.append(float(np.linalg.norm(tip - (self.truth[k] + HOVER_MM / 1000.0 * self.normal))) * 1000.0)

    def ask_miss(self, prompt: str) -> float | None:
        return self.misses_mm[-1]

    def prompts(self) -> TouchPrompts:
        return TouchPrompts(self.confirm, self.wait, self.ask_miss)


def settings(twin: Twin, host: str, **extra: object) -> TouchSettings:
    return TouchSettings(robot_host=host, camera_source=twin.camera, board_file=twin.folder / "board.yaml",
                         hover_mm=HOVER_MM, **extra)  # type: ignore[arg-type]


def motions(journal: list[dict]) -> list[dict]:
    return [e for e in journal if e["command"] in ("moveJ", "moveL", "moveJ_IK", "moveL_FK")]


def touch(twin: Twin, result: Path, measurer_args: dict | None = None, control: dict | None = None,
          **extra: object) -> tuple[TouchReport, Measurer, list[dict], list[str]]:
    host = free_loopback_host()
    truth, normal = true_points(twin)
    lines: list[str] = []
    with running_emulator(twin.control(**(control or {})), host, time_scale=TIME_SCALE) as emulator:
        measurer = Measurer(host, extra.get("tip_mm"), truth, normal, **(measurer_args or {}))  # type: ignore[arg-type]
        report = run_touch_test(load_result(result), settings(twin, host, **extra), measurer.prompts(),
                                echo=lines.append)
        journal = emulator.commands()
    return report, measurer, journal, lines


def test_the_tip_hovers_over_the_true_board_points_within_its_stated_sigma(cell):
    twin, result = cell
    report, measurer, journal, lines = touch(twin, result, tip_mm=TIP_MM, measure=True)
    assert report.stopped == "done" and report.error is None
    assert len(measurer.asked) == 1 and "hover 10 mm above 5 points at 50 mm/s" in measurer.asked[0]
    assert [p.name for p in report.points] == ["corner 1", "corner 2", "corner 3", "corner 4", "centre"]
    assert "predicting from the fresh views and the solve's board pose" in "\n".join(lines)
    for point, miss in zip(report.points, measurer.misses_mm, strict=True):
        # exact robot poses and 12 rendered views: the miss is the board pose's error, measured
        # 0.002-0.009 mm against a stated 1-sigma of about 0.02 mm
        assert miss <= 3 * point.sigma_mm and miss < 0.5, (point.name, miss, point.sigma_mm)
        assert point.miss_mm == miss and point.reached_tip_base_m is not None
    # what the controller received: the dry run's checks of 6 poses (5 points, the way back), then
    # one moveL per point and one back, at 50 mm/s, to the poses the dry run checked
    checked = [e["pose"] for e in journal if e["command"] == "isPoseWithinSafetyLimits"]
    moves = motions(journal)
    assert [e["command"] for e in moves] == ["moveL"] * 6
    assert {(e["speed"], e["asynchronous"]) for e in moves} == {(0.05, True)}
    np.testing.assert_allclose([e["pose"] for e in moves], checked, atol=1e-12)
    np.testing.assert_allclose([e["pose"] for e in moves[:5]], [p.commanded_tcp_pose for p in report.points],
                               atol=1e-12)
    np.testing.assert_allclose(moves[5]["pose"], twin.start_pose, atol=1e-9)  # back where it started
    first_motion = journal.index(moves[0])
    assert all(e["command"] != "moveL" for e in journal[:first_motion]) and len(checked) == 6
    # at each point the tip hovered at the hover height above the true board, and every moveL's
    # target (the hover poses share one orientation: the moves between them stay at that height)
    truth, normal = true_points(twin)
    heights = [float(normal @ (tip - truth[4])) * 1000.0 for tip in measurer.tips]
    np.testing.assert_allclose(heights, HOVER_MM, atol=0.05)
    tip2flange = measurer.tip2flange
    sent = [(transform_from_pose_rotvec(e["pose"]) @ tip2flange)[:3, 3] for e in moves]
    assert min(float(normal @ (tip - truth[4])) * 1000.0 for tip in sent) > HOVER_MM - 0.05
    rotations = np.array([transform_from_pose_rotvec(e["pose"])[:3, :3] for e in moves[:5]])
    np.testing.assert_allclose(rotations, np.broadcast_to(rotations[0], rotations.shape), atol=1e-12)
    # the tool (the flange's z) points into the board
    np.testing.assert_allclose(rotations[0][:, 2], -normal, atol=2e-3)
    printed = touch_lines(report)
    assert "touch test: every miss within 3 sigma (5 measured): the result predicts this cell" in printed
    assert printed[-1] == "touch test done: 5 of 5 points visited"


def off_by_5_mm(result: Path, out: Path, start_g2b: np.ndarray | None) -> Path:
    """The result with its camera 5 mm off along the gripper's x (and its board pose moved alike from ``start_g2b``)."""
    data = yaml.safe_load(result.read_text())
    x = np.array(data["transform"]["matrix"], dtype=float)
    x[:3, 3] += [0.005, 0.0, 0.0]
    data["transform"] = transform_block("cam2gripper", x)
    if start_g2b is not None:  # both off alike, as seen from the start pose: the fresh view agrees with the solve
        target = np.array(data["target"]["matrix"], dtype=float)
        target[:3, 3] += start_g2b[:3, :3] @ [0.005, 0.0, 0.0]
        data["target"] = transform_block("target2base", target)
    data.pop("closed_form", None)
    out.write_text(yaml.safe_dump(data))
    return out


def test_a_result_5_mm_off_is_caught_by_the_figures(cell, tmp_path):
    twin, result = cell
    # the answer and the board pose both off: the fresh view agrees, the tip misses by 5 mm
    report, measurer, _, lines = touch(twin, off_by_5_mm(result, tmp_path / "both.yaml", twin.start_g2b), measure=True)
    assert report.stopped == "done"
    for point, miss in zip(report.points, measurer.misses_mm, strict=True):
        assert 4.5 < miss < 5.5 and miss > 10 * point.sigma_mm, (point.name, miss, point.sigma_mm)
    verdict = touch_lines(report)[-2]
    assert verdict.startswith("touch test: 5 of 5 misses beyond 3 sigma") and "does not predict this cell" in verdict
    # the answer off, the board pose not: the fresh views disagree with the solve's board, which is said
    report, measurer, _, lines = touch(twin, off_by_5_mm(result, tmp_path / "answer.yaml", None), measure=True)
    assert report.prediction.used == "fresh views"
    assert report.prediction.fresh_vs_solve_mm is not None and 4.5 < report.prediction.fresh_vs_solve_mm < 5.5
    assert any(line.startswith("note: the board is 5.0 mm") and "it was moved since the calibration, or the result "
               "is off" in line for line in lines), lines
    assert min(measurer.misses_mm) > 4.0 and "does not predict this cell" in touch_lines(report)[-2]


def test_no_board_in_view_moves_nothing(cell):
    twin, result = cell
    turned = list(twin.start_q)
    turned[0] += 1.2  # the base turned away: the camera sees the floor beside the board
    host = free_loopback_host()
    with running_emulator({"control": {"start_q": turned}}, host, time_scale=TIME_SCALE) as emulator:
        with pytest.raises(DetectionError, match="the board is not in view in the fresh frame 1"):
            run_touch_test(load_result(result), settings(twin, host), TouchPrompts(None, print, lambda q: None))
        journal = emulator.commands()
    assert motions(journal) == [] and "isPoseWithinSafetyLimits" not in [e["command"] for e in journal]


def test_a_point_outside_the_safety_limits_is_refused_in_the_dry_run(cell):
    twin, result = cell
    truth, _ = true_points(twin)
    start = twin.start_pose
    # a safety box that ends 20 mm short of the corners with the largest x (corners 2 and 3)
    box = {"min": [start[0] - 1, start[1] - 1, 0.0], "max": [float(truth[:, 0].max()) - 0.02, start[1] + 1, 1.0]}
    host = free_loopback_host()
    with running_emulator(twin.control(safety_box=box), host, time_scale=TIME_SCALE) as emulator:
        lines: list[str] = []
        with pytest.raises(DataError, match=r"2 of 6 moves refused by the controller \(corner 2, corner 3\): "
                                            "nothing moved"):
            run_touch_test(load_result(result), settings(twin, host), TouchPrompts(None, print, lambda q: None),
                           echo=lines.append)
        journal = emulator.commands()
        np.testing.assert_allclose(tcp_pose_now(host), start, atol=1e-9)
    assert "  corner 2: refused: outside the robot's safety limits (the controller's isPoseWithinSafetyLimits)" \
        in lines
    assert "dry run: 6 moves, 4 can be made, 2 refused" in lines
    assert motions(journal) == []


@pytest.mark.parametrize("tip, message", [
    ((math.nan, 0.0, 60.0), "the tip offset must be 3 finite numbers"),
    ((0.0, 0.0, math.inf), "the tip offset must be 3 finite numbers"),
    ((0.0, 0.0, 600.0), "within 500 mm of the flange, got [0.0, 0.0, 600.0]"),
])
def test_a_nan_or_absurd_tip_is_refused_before_the_robot_is_asked(cell, tip, message):
    twin, result = cell
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        with pytest.raises(UsageError, match=message.replace("[", r"\[").replace("]", r"\]")):
            run_touch_test(load_result(result), settings(twin, host, tip_mm=tip), TouchPrompts(None, print,
                                                                                               lambda q: None))
        assert emulator.commands() == []


def test_declined_moves_nothing_and_no_terminal_needs_yes(cell, monkeypatch):
    twin, result = cell
    report, measurer, journal, _ = touch(twin, result, measurer_args={"answer": False})
    assert report.stopped == "declined" and len(measurer.asked) == 1 and measurer.tips == []
    assert motions(journal) == [] and len([e for e in journal if e["command"] == "isPoseWithinSafetyLimits"]) == 6
    from handeye_cli.app.touch_options import terminal_prompts

    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # no terminal: piped input
    with pytest.raises(UsageError, match="without a terminal to ask in, add --yes"):
        terminal_prompts(settings(twin, "127.0.0.1"))
    assert terminal_prompts(settings(twin, "127.0.0.1", yes=True)).confirm is None


def test_ctrl_c_stops_the_arm_and_a_protective_stop_pauses(cell):
    twin, result = cell
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=1.0) as emulator:
        def interrupt() -> None:  # Ctrl-C once the arm is 5 mm into the first move (10 mm/s: it takes seconds)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                try:  # a poll that fails under load is tried again, never ends the thread without its Ctrl-C
                    if emulator.commands("moveL") and np.linalg.norm(
                            tcp_pose_now(host)[:3] - twin.start_pose[:3]) > 0.006:
                        break
                except Exception:  # noqa: BLE001
                    pass
                time.sleep(0.1)
            os.kill(os.getpid(), signal.SIGINT)

        thread = threading.Thread(target=interrupt, daemon=True)
        thread.start()
        report = run_touch_test(load_result(result), settings(twin, host, speed_mm_s=10.0),
                                TouchPrompts(None, print, lambda q: None), echo=lambda line: None)
        thread.join()
        stopped_at = tcp_pose_now(host)
        time.sleep(0.3)
        np.testing.assert_allclose(tcp_pose_now(host), stopped_at, atol=1e-9)  # at rest
        journal = emulator.commands()
    assert report.stopped == "interrupted" and report.error is None and report.visited == []
    assert [e["command"] for e in journal if e["command"] in ("moveL", "stopL", "stopJ")] == ["moveL", "stopL"]
    assert np.linalg.norm(stopped_at[:3] - twin.start_pose[:3]) > 0.005  # it had moved, and stopped on the way

    truth, normal = true_points(twin)
    lines: list[str] = []
    host = free_loopback_host()
    with running_emulator(twin.control(protective_stop_on_move=[2], auto_unlock_s=1.0), host,
                          time_scale=TIME_SCALE) as emulator:
        measurer = Measurer(host, None, truth, normal)
        report = run_touch_test(load_result(result), settings(twin, host), measurer.prompts(), echo=lines.append)
        journal = emulator.commands()
    assert report.stopped == "done" and len(report.visited) == 5
    assert any(line.startswith("point 2/5 (corner 2): the arm stopped: protective stop") for line in lines), lines
    assert "paused: clear the stop on the pendant; the touch test goes on by itself (Ctrl-C ends it)" in lines
    assert [e["command"] for e in motions(journal)] == ["moveL"] * 7  # corner 2's move sent again
    assert max(measurer.misses_mm) < 0.5


def verify_touch(twin: Twin, result: Path, *args: object, stdin: str = "") -> tuple[object, list[dict]]:
    """``handeye verify RESULT --touch ...`` against the emulator: the click result and the commands it received."""
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        res = CliRunner().invoke(main, ["verify", str(result), "--touch", "--robot", host, "--source", twin.camera,
                                        "--board", str(twin.folder / "board.yaml"), "--hover-mm", str(HOVER_MM),
                                        *[str(a) for a in args]], input=stdin)
        journal = emulator.commands()
    return res, journal


def test_verify_touch_and_gate_on_the_twin(cell, tmp_path):
    """handeye verify --touch moves the arm (the commands the emulator received), --gate judges the misses entered."""
    twin, result = cell
    small = "\n0.1\n" * 5  # Enter at each point, then the miss seen there
    res, journal = verify_touch(twin, result, "--yes", "--measure", "--gate", "--max-miss-mm", "0.5", stdin=small)
    assert res.exit_code == 0, res.output + res.stderr
    assert [e["command"] for e in motions(journal)] == ["moveL"] * 6  # 5 points and back
    assert "corner 1: predicted (" in res.output and "miss 0.10 mm" in res.output
    verdict = res.output.strip().splitlines()[-1]
    assert verdict.startswith("DEPLOY: no session checked; 1-sigma ")
    assert "touch misses <= 0.10 mm (5 points)" in verdict
    # misses over the limit: DO NOT DEPLOY, exit 1
    res, _ = verify_touch(twin, result, "--yes", "--measure", "--gate", "--max-miss-mm", "0.5",
                          stdin="\n0.1\n" * 4 + "\n3\n")
    assert res.exit_code == 1, res.output + res.stderr
    assert res.output.strip().splitlines()[-1] == ("DO NOT DEPLOY: touch miss 3.00 mm is over 0.5 mm (1 of 5 points)")
    # a result 5 mm off (the answer only): the fresh views put the board elsewhere; caught without a measured miss
    res, journal = verify_touch(twin, off_by_5_mm(result, tmp_path / "answer.yaml", None), "--yes", "--gate",
                                stdin="\n" * 5)
    assert res.exit_code == 1, res.output + res.stderr
    verdict = res.output.strip().splitlines()[-1]
    assert verdict.startswith("DO NOT DEPLOY: the fresh views put the board 5.0 mm"), verdict
    # no terminal and no --yes: refused before anything is sent
    res, journal = verify_touch(twin, result)
    assert res.exit_code == 2 and "without a terminal to ask in, add --yes" in res.stderr
    assert motions(journal) == [] and "isPoseWithinSafetyLimits" not in [e["command"] for e in journal]
