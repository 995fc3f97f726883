"""``handeye capture`` (the capture loop) against the RTDE controller emulator and a video file as the camera.

The emulator (tests/support/rtde_emulator.py) runs as a separate process on its own
127.0.0.N (ur_rtde always uses port 30004) and replays scripted stations; the real
ur_rtde 1.6.5 client talks to it. The camera is an MJPG video rendered for the same
stations: while the robot dwells at station k the video shows the view of station k,
while it moves a plain grey frame (no board). Video and emulator keep step because
both run against the wall clock from the moment capture opens them (the camera a few
milliseconds before the robot): station segments of the video last ``dwell / scale``
and ``move / scale`` wall seconds, where ``scale`` is the emulator's --time-scale.
"""

from __future__ import annotations

import itertools
import os
import pty
import select
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.capture import capture
from handeye_cli.app.cli import main
from handeye_cli.capture.loop import CaptureIO, CaptureSettings
from handeye_cli.capture.robot import ROBOT_VARIABLES
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import pose_rotvec_from_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.io.camera_file import write_camera
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS
from handeye_cli.io.session import session_image_times
from handeye_cli.io.session_writer import RobotReading, SessionWriter
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses
from handeye_cli.vision.render import render_view
from handeye_cli.vision.targets import board_texture
from tests.capture.session_files import assert_readable_session, csv_rows, edit_session_yaml, session_files
from tests.support.emulator_process import free_loopback_host, running_emulator

try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_receive = None

needs_ur_rtde = pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")
#: every test here starts the RTDE emulator as a separate process: the slow part of the suite
pytestmark = pytest.mark.slow

IMAGE_SIZE = (640, 480)
FPS = 10.0  # video frame rate
TIME_SCALE = 2.0  # controller seconds per wall second in the emulator
DWELL_S = 2.0  # controller seconds at each station (1 s of wall time)
MOVE_S = 1.0  # controller seconds per move
SETTLE_S = 0.4  # controller seconds
N_GOOD = 8
STOP_AT = 3  # a protective stop station is inserted before good station 3
CLOSE_AFTER = 5  # a station 2 mm from good station 5 follows it


@dataclass
class Scene:
    """Stations, their rendered views, the video and the files a capture needs."""

    good_poses: np.ndarray  # (N_GOOD, 6) gripper2base of the stations to be sampled
    trajectory: dict
    dwell_windows: list[tuple[float, float]]  # controller-time dwell of each good station
    video: Path
    still_video: Path  # one view, looping: the board is always in view
    board_file: Path
    camera_file: Path
    cam2gripper: np.ndarray


def _write_video(path: Path, segments: list[tuple[np.ndarray, float]]) -> None:
    """MJPG .avi at FPS showing each (grey image, wall seconds) segment in turn."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, IMAGE_SIZE)
    assert writer.isOpened(), "MJPG/AVI writer unavailable in this OpenCV build"
    start = 0.0
    written = 0
    for image, seconds in segments:
        end_frame = round((start + seconds) * FPS)
        bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        while written < end_frame:
            writer.write(bgr)
            written += 1
        start += seconds
    writer.release()


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Scene:
    folder = tmp_path_factory.mktemp("capture-scene")
    rig = default_rig("eye-in-hand", camera=default_camera(IMAGE_SIZE))
    rig = replace(rig, distance_m=(0.35, 0.6))  # 22 mm markers stay well resolved at 640x480
    sim = simulate_poses(rig, N_GOOD + 1, np.random.default_rng(5))
    poses = pose_rotvec_from_transform(sim.gripper2base_true)
    texture = board_texture(rig.board, px_per_square=120)
    views = [
        render_view(texture, rig.board.size_m, t2c,
                    CameraIntrinsics(rig.camera.camera_matrix, rig.camera.dist_coeffs, IMAGE_SIZE),
                    np.random.default_rng(100 + k))
        for k, t2c in enumerate(sim.target2cam)
    ]
    grey = np.full(IMAGE_SIZE[::-1], 128, np.uint8)
    good = list(range(N_GOOD))
    # station list: (pose, view, extra keys); good stations in order, a protective stop
    # (its own view and pose) before good station STOP_AT, and a station 2 mm from good
    # station CLOSE_AFTER right after it (too little motion for a new sample)
    stations: list[tuple[np.ndarray, np.ndarray, dict, int | None]] = []
    for k in good:
        if k == STOP_AT:
            stations.append((poses[N_GOOD], views[N_GOOD], {"safety_mode": 3}, None))
        stations.append((poses[k], views[k], {}, k))
        if k == CLOSE_AFTER:
            close = poses[k].copy()
            close[0] += 0.002
            stations.append((close, views[k], {}, None))
    for a, b in itertools.pairwise(good):  # consecutive samples must be far apart for --min-motion 5,25
        dt, dr = transform_difference(transform_from_pose_rotvec(poses[a]), transform_from_pose_rotvec(poses[b]))
        assert np.degrees(dr) > 10 or dt > 0.05
    trajectory = {"move_s": MOVE_S, "start_time_s": 1000.0, "stations": [
        {"pose": pose.tolist(), "dwell_s": DWELL_S, "q": station_q(index), **extra}
        for index, (pose, _, extra, _) in enumerate(stations)
    ]}
    windows = []
    segments = []
    for index, (_, view, _, k) in enumerate(stations):
        arrival = index * (DWELL_S + MOVE_S)
        if index > 0:
            segments.append((grey, MOVE_S / TIME_SCALE))
        hold = DWELL_S / TIME_SCALE + (5.0 if index == len(stations) - 1 else 0.0)
        segments.append((view, hold))
        if k is not None:
            windows.append((1000.0 + arrival, 1000.0 + arrival + DWELL_S))
    video = folder / "stations.avi"
    _write_video(video, segments)
    still_video = folder / "still.avi"
    _write_video(still_video, [(views[0], 1.0)])
    board_file = folder / "board.yaml"
    write_board(board_file, rig.board)
    camera_file = folder / "camera.yaml"
    write_camera(camera_file, rig.camera)
    return Scene(poses[:N_GOOD], trajectory, windows, video, still_video, board_file, camera_file, rig.cam2hand)


def station_q(index: int) -> list[float]:
    """Joint angles the emulator reports at station ``index`` (distinct per station), radians."""
    return [0.1 * index + 0.01 * j - 1.0 for j in range(6)]


def simple_trajectory(scene: Scene, n: int, dwell_s: float = 1.2, move_s: float = 0.6) -> dict:
    return {"move_s": move_s, "stations": [{"pose": p.tolist(), "dwell_s": dwell_s} for p in scene.good_poses[:n]]}


def run_capture_cli(*args: object):
    return CliRunner().invoke(capture, [str(a) for a in args])


def capture_argv(*args: object) -> list[str]:
    """The capture command as a subprocess (``python -m handeye_cli capture ...``)."""
    return [sys.executable, "-m", "handeye_cli", "capture"] + [str(a) for a in args]


def one_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]



# --------------------------------------------------------------------------------------
# A full session in --auto, then solve
# --------------------------------------------------------------------------------------


@needs_ur_rtde
def test_auto_capture_against_emulator_then_solve_recovers_truth(tmp_path, scene):
    host = free_loopback_host()
    out = tmp_path / "session"
    before = time.time()
    with running_emulator(scene.trajectory, host, time_scale=TIME_SCALE) as emulator:
        result = run_capture_cli("--robot", host, "--camera", scene.video, "--out", out, "--board", scene.board_file,
                                 "--auto", "--count", N_GOOD, "--settle", SETTLE_S, "--min-motion", "5,25")
        log = emulator.log_text()
    after = time.time()
    assert result.exit_code == 0, result.output + result.stderr
    assert result.stderr == ""
    output = result.output
    assert "robot: protective stop: no capture until it is cleared on the pendant" in output
    assert "still, but only 0.0 deg and 2.0 mm from the last sample" in output
    assert f"sample {N_GOOD}/{N_GOOD}: 007.png, 54 of 54 corners" in output
    assert "next: " in output and "spread " in output
    assert "stopped: count reached; 8 samples" in output
    # ur_rtde subscribed exactly the capture's variable list
    assert "variables at 125 Hz: " + ",".join(ROBOT_VARIABLES) in log

    rows = csv_rows(out)
    assert [r["image"] for r in rows] == [f"{k:03d}.png" for k in range(N_GOOD)]
    # every sample is a good station, in order (not the stop, not the 2 mm neighbour),
    # with the pose exactly as the controller reported it
    recorded = np.array([[float(r[c]) for c in ("x", "y", "z", "rx", "ry", "rz")] for r in rows])
    np.testing.assert_allclose(recorded, scene.good_poses, rtol=0, atol=1e-12)
    # the joint angles (actual_q) of the same data package: those of the station
    joints = np.array([[float(r[c]) for c in CAPTURE_JOINT_COLUMNS] for r in rows])
    station_of_sample = [next(i for i, st in enumerate(scene.trajectory["stations"])
                              if np.allclose(st["pose"], pose, rtol=0, atol=1e-12)) for pose in scene.good_poses]
    np.testing.assert_allclose(joints, [station_q(i) for i in station_of_sample], rtol=0, atol=1e-12)
    # no sample while the trajectory moves: each pose was read during its station's
    # dwell, after the arm had been still for --settle seconds
    for row, (arrive, leave) in zip(rows, scene.dwell_windows, strict=True):
        assert arrive + SETTLE_S - 1e-6 <= float(row["controller_time"]) <= leave, (row, arrive, leave)
    host_times = [float(r["host_time"]) for r in rows]
    assert before < host_times[0] and host_times == sorted(host_times) and host_times[-1] < after

    meta = yaml.safe_load((out / "session.yaml").read_text())
    assert meta["setup"] == "eye-in-hand"
    assert meta["robot"] == {"host": host, "controller_version": "5.11.6.0"}
    assert meta["camera"]["source"] == str(scene.video) and meta["camera"]["kind"] == "file"
    assert meta["tools"]["handeye"] and meta["tools"]["ur_rtde"] and meta["tools"]["opencv"] == cv2.__version__
    assert meta["runs"][0]["stopped"] == "count reached"
    assert [s["controller_time"] for s in meta["samples"]] == [float(r["controller_time"]) for r in rows]
    assert [s["actual_q_rad"] for s in meta["samples"]] == joints.tolist()
    assert (out / "board.yaml").read_bytes() == scene.board_file.read_bytes()
    assert_readable_session(out, N_GOOD)

    # the session is what `handeye solve SESSION` reads; with the true intrinsics added
    shutil.copy(scene.camera_file, out / "camera.yaml")
    solved = CliRunner().invoke(main, ["solve", str(out), "--jobs", "1"])
    assert solved.exit_code == 0, solved.output + solved.stderr
    res = yaml.safe_load((out / "handeye.yaml").read_text())
    assert res["transform"]["name"] == "cam2gripper" and len(res["images"]["used"]) == N_GOOD
    dt, dr = transform_difference(np.array(res["transform"]["matrix"]), scene.cam2gripper)
    # Robot poses are exact here (the emulator replays the true poses), so what is left
    # is the board-pose error of 8 rendered 640x480 views through MJPG: measured 0.073 mm
    # and 0.011 deg. The same renders solved without capture give 0.043 mm / 0.004 deg
    # from lossless PNGs and 0.071 mm / 0.008 deg through MJPG, so capture adds nothing
    # beyond the video codec. An image from the wrong station (a stale or early frame)
    # would be off by centimetres; the bound keeps 3x room over the measurement.
    assert dt * 1000 < 0.25 and np.degrees(dr) < 0.03, (dt * 1000, np.degrees(dr))


# --------------------------------------------------------------------------------------
# A dying controller, then --resume
# --------------------------------------------------------------------------------------


@needs_ur_rtde
def test_killed_emulator_keeps_samples_then_resume_appends(tmp_path, scene):
    out = tmp_path / "session"
    host = free_loopback_host()
    with running_emulator(simple_trajectory(scene, 6), host, time_scale=TIME_SCALE) as emulator:
        process = subprocess.Popen(
            capture_argv("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                         scene.board_file, "--auto", "--count", 6, "--settle", SETTLE_S),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        lines = []
        try:
            assert process.stdout is not None
            for line in process.stdout:
                lines.append(line)
                if line.startswith("sample 2/6"):
                    emulator.process.kill()  # the controller vanishes mid-session
                    break
            rest, stderr = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    lines += rest.splitlines(keepends=True)
    taken = [ln for ln in lines if ln.startswith("sample ")]
    assert process.returncode == 1, "".join(lines) + stderr
    message = one_error_line(stderr)
    assert message.startswith(f"error: lost the connection to the robot at {host}")
    assert f"keeps all {len(taken)} samples" in message and "rerun with --resume" in message
    assert 2 <= len(taken) < 6
    assert_readable_session(out, len(taken))
    meta = yaml.safe_load((out / "session.yaml").read_text())
    assert meta["runs"][-1]["stopped"] == "robot connection lost"
    old_images = {p.name: p.read_bytes() for p in (out / "images").iterdir()}

    # an existing session is never overwritten without --resume
    refused = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--auto")
    assert refused.exit_code == 2
    assert "exists and is not empty: pass --resume" in one_error_line(refused.stderr)

    host2 = free_loopback_host()
    wanted = len(taken) + 2
    with running_emulator(simple_trajectory(scene, 6), host2, time_scale=TIME_SCALE):
        resumed = run_capture_cli("--robot", host2, "--camera", scene.still_video, "--out", out, "--auto",
                                  "--count", wanted, "--settle", SETTLE_S, "--resume")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr
    assert f"resumed with {len(taken)} samples" in resumed.output
    rows = csv_rows(out)
    assert [r["image"] for r in rows] == [f"{k:03d}.png" for k in range(wanted)]
    for name, data in old_images.items():
        assert (out / "images" / name).read_bytes() == data  # nothing overwritten
    assert_readable_session(out, wanted)
    meta = yaml.safe_load((out / "session.yaml").read_text())
    assert [r["robot_host"] for r in meta["runs"]] == [host, host2]
    assert [s["run"] for s in meta["samples"]] == [1] * len(taken) + [2, 2]
    # the first new sample is far from the last old one (--min-motion counts from it)
    last_old, first_new = (transform_from_pose_rotvec([float(r[c]) for c in ("x", "y", "z", "rx", "ry", "rz")])
                           for r in rows[len(taken) - 1:len(taken) + 1])
    dt, dr = transform_difference(last_old, first_new)
    assert np.degrees(dr) >= 5 or dt >= 0.025


@needs_ur_rtde
def test_silent_controller_is_noticed_and_samples_kept(tmp_path, scene):
    out = tmp_path / "session"
    host = free_loopback_host()
    # the stream stops after 1.5 s of wall time but the sockets stay open (a cable pull)
    with running_emulator(simple_trajectory(scene, 6), host, time_scale=TIME_SCALE, die_after=1.5, die_mode="hang"):
        result = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                                 scene.board_file, "--auto", "--count", 6, "--settle", SETTLE_S)
    assert result.exit_code == 1, result.output + result.stderr
    line = one_error_line(result.stderr)
    assert f"lost the connection to the robot at {host}" in line and "stopped, without reconnecting" in line
    n = len(csv_rows(out))
    assert 1 <= n < 6 and f"keeps all {n} sample" in line
    assert_readable_session(out, n)


@needs_ur_rtde
def test_ctrl_c_finishes_the_session_cleanly(tmp_path, scene):
    out = tmp_path / "session"
    host = free_loopback_host()
    with running_emulator(simple_trajectory(scene, 6), host, time_scale=TIME_SCALE):
        # A shell that runs pytest in the background starts it with SIGINT ignored, and a
        # child would inherit that: while it starts, SIGINT has a handler here, which exec
        # turns into the default action in the child.
        previous_sigint = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            process = subprocess.Popen(
                capture_argv("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                             scene.board_file, "--auto", "--count", 6, "--settle", SETTLE_S),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        finally:
            signal.signal(signal.SIGINT, previous_sigint)
        try:
            assert process.stdout is not None
            for line in process.stdout:
                if line.startswith("sample 1/6"):
                    process.send_signal(signal.SIGINT)
                    break
            stdout, stderr = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    assert process.returncode == 130, stdout + stderr
    assert stderr == ""
    n = len(csv_rows(out))
    assert f"stopped: interrupted; {n} sample" in stdout
    assert_readable_session(out, n)
    assert yaml.safe_load((out / "session.yaml").read_text())["runs"][0]["stopped"] == "interrupted"


# --------------------------------------------------------------------------------------
# Interactive mode through a pseudo-terminal
# --------------------------------------------------------------------------------------


class Terminal:
    """The master side of a pseudo-terminal running a child process."""

    def __init__(self, argv: list[str]) -> None:
        self.master, slave = pty.openpty()
        self.process = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=subprocess.PIPE,
                                        start_new_session=True)
        os.close(slave)
        self.text = ""

    def expect(self, needle: str, timeout_s: float = 15.0, start: int = 0) -> int:
        """Wait until ``needle`` appears after offset ``start``; return the offset after it."""
        deadline = time.monotonic() + timeout_s
        while needle not in self.text[start:]:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.process.poll() is not None and not self._read(0.1):
                raise AssertionError(f"{needle!r} not seen; terminal so far:\n{self.text}")
            self._read(min(remaining, 0.1))
        return self.text.index(needle, start) + len(needle)

    def _read(self, timeout_s: float) -> bool:
        ready, _, _ = select.select([self.master], [], [], timeout_s)
        if not ready:
            return False
        try:
            data = os.read(self.master, 4096)
        except OSError:  # the child closed the terminal
            return False
        self.text += data.decode("utf-8", "replace")
        return bool(data)

    def send(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def converse(self, steps: list[tuple[str, str]], start: int = 0) -> int:
        """Send each (keys, reply) pair's keys, then wait for its reply; return the offset after the last."""
        for keys, reply in steps:
            self.send(keys)
            start = self.expect(reply, start=start)
        return start

    def quit(self, summary: str, start: int = 0) -> None:
        """Press q; the capture prints ``summary`` and exits 0 with nothing on stderr."""
        self.send("q")
        self.expect(summary, start=start)
        assert self.process.wait(timeout=15) == 0
        assert self.process.stderr is not None
        assert self.process.stderr.read() == b""

    def close(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()
        os.close(self.master)


@needs_ur_rtde
def test_interactive_enter_undo_quit_through_a_terminal(tmp_path, scene):
    out = tmp_path / "session"
    host = free_loopback_host()
    a, b, c = scene.good_poses[:3]
    trajectory = {"move_s": 1.0, "stations": [
        {"pose": a.tolist(), "dwell_s": 6.0},
        {"pose": b.tolist(), "dwell_s": 3.0, "safety_mode": 3},
        {"pose": c.tolist(), "dwell_s": 120.0},
    ]}
    with running_emulator(trajectory, host, time_scale=TIME_SCALE):
        term = Terminal(capture_argv("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                                     scene.board_file, "--count", 5, "--settle", SETTLE_S))
        try:
            at = term.expect("Enter captures, u undoes the last sample, q finishes")
            at = term.expect("robot: still", start=at)
            at = term.converse([
                ("\r", "sample 1/5: 000.png, 54 of 54 corners"),
                ("u", "removed 000.png (0 samples left)"),
                ("u", "nothing to undo in this run"),
                ("\r", "sample 1/5: 000.png"),
            ], start=at)
            at = term.expect("robot: protective stop", start=at)
            term.send("\r")
            at = term.expect("no capture: protective stop", start=at)
            at = term.expect("robot: still", start=at)
            term.send("\r")
            at = term.expect("sample 2/5: 001.png", start=at)
            term.quit("stopped: finished; 2 samples", start=at)
        finally:
            term.close()
    rows = csv_rows(out)
    assert [r["image"] for r in rows] == ["000.png", "001.png"]
    recorded = np.array([[float(r[k]) for k in ("x", "y", "z", "rx", "ry", "rz")] for r in rows])
    np.testing.assert_allclose(recorded, [a, c], rtol=0, atol=1e-12)
    assert sorted(p.name for p in (out / "images").iterdir()) == ["000.png", "001.png"]
    assert_readable_session(out, 2)
    assert yaml.safe_load((out / "session.yaml").read_text())["runs"][0]["mode"] == "interactive"


# --------------------------------------------------------------------------------------
# Resume after hand edits: nothing earlier is lost, undone or mislabelled
# --------------------------------------------------------------------------------------


def _auto_capture(out: Path, scene: Scene, count: int, *extra: object) -> None:
    """Capture ``count`` samples in --auto against a fresh emulator (the first run of a session)."""
    host = free_loopback_host()
    with running_emulator(simple_trajectory(scene, count), host, time_scale=TIME_SCALE):
        result = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                                 scene.board_file, "--auto", "--count", count, "--settle", SETTLE_S, *extra)
    assert result.exit_code == 0, result.output + result.stderr
    assert_readable_session(out, count)


@needs_ur_rtde
def test_resume_of_a_session_without_runs_undoes_only_its_own_samples(tmp_path, scene):
    out = tmp_path / "session"
    _auto_capture(out, scene, 3)
    edit_session_yaml(out, lambda meta: meta.pop("runs"))  # the runs: key deleted by hand
    before = session_files(out)
    old_rows = csv_rows(out)
    host = free_loopback_host()
    trajectory = {"move_s": 1.0, "stations": [{"pose": scene.good_poses[4].tolist(), "dwell_s": 120.0}]}
    with running_emulator(trajectory, host, time_scale=TIME_SCALE):
        term = Terminal(capture_argv("--robot", host, "--camera", scene.still_video, "--out", out, "--resume",
                                     "--count", 30, "--settle", SETTLE_S))
        try:
            at = term.expect("resumed with 3 samples")
            at = term.expect("robot: still", start=at)
            at = term.converse([
                ("u", "nothing to undo in this run"),  # the earlier run's samples are not this run's
                ("\r", "sample 4/30: 003.png"),
                ("u", "removed 003.png (3 samples left)"),
                ("u", "nothing to undo in this run"),
                ("\r", "sample 4/30: 003.png"),
            ], start=at)
            term.quit("stopped: finished; 4 samples (1 added this run)", start=at)
        finally:
            term.close()
    after = session_files(out)
    for name, data in before.items():
        if name.startswith("images/"):
            assert after[name] == data, name  # every earlier image still there, byte for byte
    assert sorted(n for n in after if n.startswith("images/")) == [f"images/{k:03d}.png" for k in range(4)]
    rows = csv_rows(out)
    assert rows[:3] == old_rows and rows[3]["image"] == "003.png"  # every earlier row, unchanged
    assert after["robot.csv"].startswith(before["robot.csv"])
    np.testing.assert_allclose([float(rows[3][c]) for c in ("x", "y", "z", "rx", "ry", "rz")], scene.good_poses[4],
                               rtol=0, atol=1e-12)
    meta = yaml.safe_load(after["session.yaml"])
    assert [s["run"] for s in meta["samples"]] == [1, 1, 1, 2]  # a new run number, above the samples' 1
    assert [(r["run"], r["samples_added"], r["stopped"]) for r in meta["runs"]] == [(2, 1, "finished")]
    assert_readable_session(out, 4)


@needs_ur_rtde
def test_resume_keeps_the_clock_offset_and_the_notes(tmp_path, scene):
    out = tmp_path / "session"
    _auto_capture(out, scene, 2)

    def annotate(meta: dict) -> None:
        meta["clock_offset_s"] = 1000.0 - meta["samples"][0]["host_time"]  # as measured by hand
        meta["notes"] = "lens refocused before 001.png"
        meta["samples"][1]["note"] = "board partly in shadow"
        meta["samples"][0]["checked_by"] = {"name": "operator", "ok": True}

    edit_session_yaml(out, annotate)
    before = session_files(out)
    old = yaml.safe_load(before["session.yaml"])
    host = free_loopback_host()
    with running_emulator(simple_trajectory(scene, 6), host, time_scale=TIME_SCALE):
        resumed = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--auto",
                                  "--count", 4, "--settle", SETTLE_S, "--resume")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr
    assert "stopped: count reached; 4 samples (2 added this run)" in resumed.output
    after = session_files(out)
    for name in ("images/000.png", "images/001.png"):
        assert after[name] == before[name]
    meta = yaml.safe_load(after["session.yaml"])
    assert meta["clock_offset_s"] == old["clock_offset_s"] and meta["notes"] == old["notes"]
    assert meta["samples"][:2] == old["samples"]  # the notes and every recorded value of the earlier samples
    assert [s["run"] for s in meta["samples"]] == [1, 1, 2, 2]
    assert_readable_session(out, 4)
    # solve reads the offset that was kept
    times = session_image_times(meta, [s["image"] for s in meta["samples"]], "session.yaml")
    assert times.clock_offset_s == old["clock_offset_s"]


def _session_of_three(out: Path, scene: Scene, setup: str = "eye-in-hand") -> None:
    """A captured session of 3 samples written by the session writer itself (no robot needed to refuse it)."""
    board = load_board(scene.board_file)
    writer = SessionWriter.create(out, setup, board, scene.board_file)
    writer.begin_run({"robot_host": "earlier"})
    for k in range(3):
        ok, png = cv2.imencode(".png", np.full((8, 8), 40 * k, np.uint8))
        writer.add(png.tobytes(), RobotReading(scene.good_poses[k], 1000.0 + k), 1.7e9 + k, board.corner_count, None)
    writer.end_run("finished")
    writer.close()


@needs_ur_rtde  # the capture command asks for the ur extra first
@pytest.mark.parametrize(("edit", "key"), [
    (lambda meta: meta.update(samples=5), "samples"),
    (lambda meta: meta.update(runs=7), "runs"),
    (lambda meta: meta["samples"][1].update(run="abc"), "samples[1].run"),
    (lambda meta: meta["samples"][0].update(view_deg=["a", "b", "c"]), "samples[0].view_deg"),
])
def test_plain_resume_of_a_bad_session_yaml_is_one_line_exit_1(tmp_path, scene, edit, key):
    out = tmp_path / "session"
    _session_of_three(out, scene)
    edit_session_yaml(out, edit)
    before = session_files(out)
    result = run_capture_cli("--robot", "127.0.0.1", "--camera", scene.still_video, "--out", out, "--auto",
                             "--resume", "--count", 5)
    assert result.exit_code == 1, result.output + result.stderr
    line = one_error_line(result.stderr)
    assert line.startswith(f"error: {out / 'session.yaml'}: {key} must be ") and "resume again" in line, line
    assert session_files(out) == before


@needs_ur_rtde  # the capture command asks for the ur extra first
def test_plain_resume_for_another_setup_names_the_option(tmp_path, scene):
    out = tmp_path / "session"
    _session_of_three(out, scene, "eye-to-hand")
    before = session_files(out)
    result = run_capture_cli("--robot", "127.0.0.1", "--camera", scene.still_video, "--out", out, "--auto",
                             "--resume", "--count", 5, "--setup", "eye-in-hand")
    assert result.exit_code == 2, result.output + result.stderr
    assert one_error_line(result.stderr) == (
        f"error: --setup eye-in-hand contradicts {out / 'session.yaml'}, which records an eye-to-hand session: "
        "leave out --setup to resume it, or capture eye-in-hand into a new folder"
    )
    assert session_files(out) == before


# --------------------------------------------------------------------------------------
# Bad input: one line, an exit status, nothing written
# --------------------------------------------------------------------------------------


@needs_ur_rtde
def test_unreachable_robot_is_one_line_exit_1(tmp_path, scene):
    host = free_loopback_host()  # nobody listens there
    out = tmp_path / "session"
    result = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                             scene.board_file, "--auto")
    assert result.exit_code == 1
    line = one_error_line(result.stderr)
    assert f"cannot reach the robot controller at {host}:30004 (connection refused)" in line
    assert not out.exists()


@needs_ur_rtde
def test_controller_refusing_to_stream_is_one_line_exit_1(tmp_path, scene):
    host = free_loopback_host()
    out = tmp_path / "session"
    with running_emulator(simple_trajectory(scene, 1), host, refuse_start=True):
        result = run_capture_cli("--robot", host, "--camera", scene.still_video, "--out", out, "--board",
                                 scene.board_file, "--auto")
    assert result.exit_code == 1
    assert "accepted the connection but did not start streaming data" in one_error_line(result.stderr)
    assert not out.exists()


@needs_ur_rtde  # the capture command asks for the ur extra first
@pytest.mark.parametrize(("camera", "code", "text"), [
    ("9", 1, "cannot open camera device 9"),
    ("no_such_video.avi", 2, "is no device index, existing file, URL"),
    ("rtsp://127.0.0.1:9/stream", 1, "cannot open the camera stream rtsp://127.0.0.1:9/stream"),
    ("no_such_element ! appsink", 1, "GStreamer pipeline"),
])
def test_unknown_camera_is_one_line(tmp_path, scene, camera, code, text):
    out = tmp_path / "session"
    result = run_capture_cli("--robot", "127.0.0.1", "--camera", camera, "--out", out, "--board",
                             scene.board_file, "--auto")
    assert result.exit_code == code, result.stderr
    assert text in one_error_line(result.stderr)
    assert not out.exists()


@needs_ur_rtde  # the capture command asks for the ur extra first
def test_bad_options_are_one_line_exit_2(tmp_path, scene):
    common = ["--robot", "127.0.0.1", "--camera", scene.still_video, "--board", scene.board_file]
    cases = [
        (["--out", tmp_path / "a", "--auto", "--min-motion", "5"], "expected DEG,MM such as 5,25"),
        (["--out", tmp_path / "b", "--auto", "--resume"], "nothing to resume"),
        (["--out", tmp_path / "c"], "interactive capture needs a terminal"),  # CliRunner's stdin is no tty
        (["--out", tmp_path / "d", "--auto", "--board", tmp_path / "none.yaml"], "board file"),
    ]
    for extra, text in cases:  # through main, which makes click's own usage errors one line too
        result = CliRunner().invoke(main, ["capture", *map(str, common + extra)])
        assert result.exit_code == 2, (extra, result.stderr)
        assert text in one_error_line(result.stderr)
    assert not any(tmp_path.iterdir())




def test_capture_settings_refuse_what_no_capture_can_do(tmp_path):
    """Checked once, where the settings are made, naming the keyword (the command line shows the flag)."""
    io = CaptureIO("127.0.0.1", "0", tmp_path / "session")
    for bad, keyword in (({"min_rotation_deg": -1.0}, "min_rotation_deg"), ({"min_translation_mm": float("nan")},
                         "min_rotation_deg"), ({"count": 0}, "count")):
        with pytest.raises(UsageError, match=f"`{keyword}`"):
            CaptureSettings(io, **bad)
    with pytest.raises(UsageError, match="`settle_s`"):
        CaptureIO("127.0.0.1", "0", tmp_path / "session", settle_s=-0.5)
    with pytest.raises(UsageError, match="`camera_source=SOURCE`"):
        CaptureSettings(CaptureIO("127.0.0.1", None, tmp_path / "session"))
