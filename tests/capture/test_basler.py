"""``--camera basler[:SERIAL]`` through the real pypylon, against pylon's own camera emulation.

pylon emulates cameras when ``PYLON_CAMEMU=N`` is set (serials ``0815-0000``...); its
image-file feature (``ImageFileMode=On``, ``ImageFilename=FOLDER``) makes each frame from
the image files in the folder, decoded when the frame is made. The end-to-end test keeps
that folder showing the view of the digital twin of test_planned.py at the TCP pose the
RTDE emulator reports once the arm is still, and a blank grey image while it moves, each
swapped in atomically: the Basler camera sees what the twin's camera would, and a frame
made before the arm stopped shows no board (a stale frame would lose its station). The
capture runs through ``handeye capture-plan --execute`` and is solved against the twin's
truth.

Enumeration is filtered to the emulation's device class while ``PYLON_CAMEMU`` is set
(no GigE discovery is sent from these tests).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.capture.camera import CameraSource
from handeye_cli.capture.sim_camera import PX_PER_SQUARE
from handeye_cli.core.geometry import transform_difference, transform_from_pose_rotvec
from handeye_cli.io.poses import POSE_COLUMNS
from handeye_cli.io.rig_file import load_rig
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M
from handeye_cli.vision.render import RenderStyle, render_view
from handeye_cli.vision.targets import board_texture
from tests.capture.session_files import csv_rows, solve_error_mm_deg
from tests.conftest import one_line_error
from tests.support.emulator_process import free_loopback_host, running_emulator

pylon = pytest.importorskip("pypylon.pylon", reason="pypylon (the basler extra) is not installed")

EMULATED = "0815-0000"
#: wall seconds the reported TCP pose must stay the same for the feeder to take the arm as still
#: (several of the emulator's 125 Hz packets)
STILL_S = 0.04

try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_receive = None
needs_ur_rtde = pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")


@pytest.fixture(autouse=True)
def emulated_cameras(monkeypatch):
    """Two emulated Basler cameras (pylon reads the variable at each enumeration)."""
    monkeypatch.setenv("PYLON_CAMEMU", "2")


def image_file_options(folder: Path, fps: float = 10.0) -> list[str]:
    """Camera options making the emulated camera show the image file in ``folder``, ``fps`` frames a second."""
    return ["TestImageSelector=Off", "ImageFileMode=On", f"ImageFilename={folder}", "PixelFormat=Mono8",
            f"AcquisitionFrameRate={fps:g}"]


def write_frame(folder: Path, image: np.ndarray, spare: Path) -> None:
    """Make ``image`` the view of ``folder``'s two files, each atomically (written beside it, then renamed in).

    Two: pylon decodes the file of every frame anew from a folder of several files, but
    keeps the image of a folder holding one file (measured with pypylon 26.10).
    """
    for name in ("a.png", "b.png"):
        assert cv2.imwrite(str(spare), image)
        os.replace(spare, folder / name)


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


# --------------------------------------------------------------------------------------
# The frame thread over a Basler camera: newest frames only
# --------------------------------------------------------------------------------------


def test_a_fresh_frame_is_one_made_after_the_instant_asked(tmp_path):
    """The view changes at one instant; a fresh frame asked for after it shows the new view, pixel for pixel."""
    folder, spare = tmp_path / "images", tmp_path / "spare.png"
    folder.mkdir()
    rng = np.random.default_rng(7)
    first, second = (rng.integers(0, 256, (240, 320), dtype=np.uint8) for _ in range(2))
    write_frame(folder, first, spare)
    camera = CameraSource(f"basler:{EMULATED}", options=image_file_options(folder, fps=20.0))
    camera.open()
    try:
        assert camera.image_size == (320, 240)
        assert "Basler Emulation (serial 0815-0000)" in camera.describe()
        np.testing.assert_array_equal(camera.fresh_frame(after=time.monotonic()).image, first)
        write_frame(folder, second, spare)
        switched = time.monotonic()
        for _ in range(5):  # every fresh frame after the switch is the new view, never a buffered old one
            frame = camera.fresh_frame(after=switched)
            np.testing.assert_array_equal(frame.image, second)
            switched = frame.monotonic
        meta = camera.metadata()
        assert meta["backend"] == "basler" and meta["serial"] == EMULATED and meta["model"] == "Emulation"
        assert meta["settings"]["ImageFileMode"] == "On" and meta["settings"]["AcquisitionFrameRate"] == 20.0
    finally:
        camera.close()


# --------------------------------------------------------------------------------------
# The whole capture: RTDE emulator, capture-plan --execute with the Basler camera, solve
# --------------------------------------------------------------------------------------


class TwinFeeder(threading.Thread):
    """The Basler camera's image folder kept showing the twin's view: blank while the arm moves, its view when still.

    The views at the plan's stations are rendered beforehand (a 960x720 render takes about
    0.4 s here, longer than the arm settles): when the arm is still at a station's pose
    (within 1 um and 1 urad) its view is swapped in within about 10 ms; at any other still
    pose the view is rendered there and then.
    """

    def __init__(self, rig_file: Path, host: str, folder: Path, station_poses: list[list[float]]) -> None:
        super().__init__(name="twin-feeder", daemon=True)
        self.folder, self.spare = folder, folder.parent / "spare.png"
        self.rig = load_rig(rig_file)
        self.texture = board_texture(self.rig.board, px_per_square=PX_PER_SQUARE)
        self.views = [(np.asarray(pose), self.render(pose, k)) for k, pose in enumerate(station_poses)]
        self.receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, ["actual_TCP_pose"])
        self.stop = threading.Event()
        self.live_renders = 0
        self.error: BaseException | None = None
        self.blank = np.full_like(self.views[0][1], 128)
        write_frame(folder, self.view_at(list(self.receiver.getActualTCPPose())), self.spare)

    def render(self, pose: list[float], seed: int) -> np.ndarray:
        camera = self.rig.camera
        assert camera.image_size is not None
        return render_view(self.texture, self.rig.board.size_m,
                           self.rig.target2cam(transform_from_pose_rotvec(np.asarray(pose))), camera,
                           np.random.default_rng(seed), RenderStyle(margin_m=PRINT_MARGIN_M))

    def view_at(self, pose: list[float]) -> np.ndarray:
        for station_pose, view in self.views:
            dt, dr = transform_difference(transform_from_pose_rotvec(station_pose), transform_from_pose_rotvec(pose))
            if dt < 1e-6 and dr < 1e-6:
                return view
        self.live_renders += 1
        return self.render(pose, 1000 + self.live_renders)

    def run(self) -> None:
        try:
            last, since, shown = None, time.monotonic(), None
            while not self.stop.wait(0.005):
                pose = list(self.receiver.getActualTCPPose())
                if pose != last:  # moving: a blank frame at once (a blurred view shows no board)
                    last, since = pose, time.monotonic()
                    if shown != "blank":
                        write_frame(self.folder, self.blank, self.spare)
                        shown = "blank"
                elif shown != pose and time.monotonic() - since > STILL_S:  # still: the view from here
                    write_frame(self.folder, self.view_at(pose), self.spare)
                    shown = pose
        except BaseException as err:  # noqa: BLE001 - reported by the test
            self.error = err


@pytest.mark.slow
def test_capture_plan_with_an_emulated_basler_camera_then_solve_lands_on_the_truth(tmp_path):
    pytest.importorskip("rtde_control")
    from tests.capture.test_planned import STATIONS, TIME_SCALE, Twin, make_plan

    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin")
    folder = tmp_path / "basler-images"
    folder.mkdir()
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        plan = make_plan(twin, host, tmp_path / "plan.yaml")
        feeder = TwinFeeder(twin.folder / "rig.yaml", host, folder, [s["tcp_pose"] for s in plan["stations"]])
        feeder.start()
        try:
            options = [a for o in image_file_options(folder) for a in ("--camera-option", o)]
            # --settle 4 controller s (1 s of wall time): the feeder has swapped the still view in by then
            # (within ~10 ms on an idle machine; a station was missed once in 4 runs with 0.3 s at a load of 14)
            res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", f"basler:{EMULATED}",
                      *options, "--out", session, "--execute", "--yes", "--settle", 4.0)
        finally:
            feeder.stop.set()
            feeder.join(5.0)
        journal = emulator.commands()
    assert feeder.error is None, feeder.error
    assert res.exit_code == 0, res.output + res.stderr
    assert f"stopped: plan done; {STATIONS} samples ({STATIONS} added this run)" in res.output
    assert "camera basler:0815-0000 (960x720, Basler Emulation (serial 0815-0000))" in res.output
    assert ("note: Basler Emulation (serial 0815-0000) reports no intrinsics: calibrate the camera with handeye "
            "intrinsics") in res.output
    assert not (session / "camera.yaml").exists()
    # the controller received one moveJ per station; a sample was taken at each
    assert len([e for e in journal if e["command"] == "moveJ"]) == STATIONS
    rows = csv_rows(session)
    assert len(rows) == STATIONS
    for row, station in zip(rows, plan["stations"], strict=True):  # so each image is the view at its pose
        dt, dr = transform_difference(transform_from_pose_rotvec([float(row[c]) for c in POSE_COLUMNS]),
                                      transform_from_pose_rotvec(station["tcp_pose"]))
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    run_meta = yaml.safe_load((session / "session.yaml").read_text())["runs"][0]["camera"]
    assert run_meta["backend"] == "basler" and run_meta["serial"] == EMULATED and run_meta["kind"] == "basler"
    assert run_meta["settings"]["ImageFilename"] == str(folder)
    images = sorted((session / "images").iterdir())
    assert len(images) == STATIONS and cv2.imread(str(images[0]), cv2.IMREAD_UNCHANGED).shape == (720, 960)
    # solve with the twin's intrinsics: the twin's truth within the 0.3 mm / 0.03 deg
    shutil.copy(twin.folder / "camera.yaml", session / "camera.yaml")
    mm, deg, _ = solve_error_mm_deg(session, twin.cam2hand)
    assert mm < 0.3 and deg < 0.03, (mm, deg)


# --------------------------------------------------------------------------------------
# Bad input: one line, the right exit status, nothing written
# --------------------------------------------------------------------------------------


def capture_args(tmp_path: Path, camera: str, *options: str) -> list[str]:
    """``handeye capture`` with a board and a robot address nothing listens on (the camera is opened first)."""
    from handeye_cli.io.board_file import write_board
    from handeye_cli.pipeline.simulate import default_rig

    write_board(tmp_path / "board.yaml", default_rig("eye-in-hand").board)
    flags = [a for o in options for a in ("--camera-option", o)]
    return ["capture", "--robot", "127.0.0.1", "--camera", camera, *flags,
            "--out", str(tmp_path / "session"), "--board", str(tmp_path / "board.yaml"), "--auto"]


@needs_ur_rtde  # capture asks for the ur extra first
@pytest.mark.parametrize(("camera", "options", "code", "expected"), [
    ("basler:4711-0000", (), 1, "error: no Basler camera with serial 4711-0000 (cameras found: 0815-0000, 0815-0001): "
                                "check the cable and the serial (handeye cameras lists them)"),
    (f"basler:{EMULATED}", ("ExposureTime=0.5",), 2,
     f"error: camera basler:{EMULATED}: cannot set ExposureTime: 0.5 is outside the camera's range 1 to 1e+07 us"),
    (f"basler:{EMULATED}", ("Gain=100",), 2,
     f"error: camera basler:{EMULATED}: cannot set Gain: 100 is outside the camera's range 0 to 48 dB"),
    (f"basler:{EMULATED}", ("ExposureTme=5000",), 2,
     f"error: camera basler:{EMULATED}: cannot set ExposureTme: the camera has no such feature"),
    (f"basler:{EMULATED}", ("ExposureTime",), 2,
     "error: camera option 'ExposureTime' is not KEY=VALUE: give it as --camera-option ExposureTime=5000"),
    ("0", ("ExposureTime=5000",), 2, "error: camera 0: options are settings of a device camera (basler[:SERIAL]"),
])
def test_bad_basler_cameras_and_options_are_one_line(tmp_path, camera, options, code, expected):
    res = run(*capture_args(tmp_path, camera, *options))
    assert res.exit_code == code, res.output + res.stderr
    assert one_line_error(res).startswith(expected), one_line_error(res)
    assert not (tmp_path / "session").exists()


REFUSE_PYPYLON = textwrap.dedent("""
    import sys

    class RefusePypylon:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "pypylon":
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, RefusePypylon())
""")


def test_without_pypylon_the_error_names_the_basler_extra(tmp_path):
    """pypylon made unimportable in a subprocess, as in an install without the basler extra."""
    if rtde_receive is None:
        pytest.skip("ur_rtde is not installed")
    args = capture_args(tmp_path, f"basler:{EMULATED}")
    code = REFUSE_PYPYLON + f"sys.argv = ['handeye', *{args!r}]\nfrom handeye_cli.app.cli import run\nrun()\n"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL, env={**os.environ, "PYLON_CAMEMU": "1"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        "error: camera basler[:SERIAL] needs the basler extra (pypylon, Basler's pylon SDK): "
        "pip install 'handeye-cli[basler]'"]
    assert not (tmp_path / "session").exists()
