"""``--camera genicam:PRODUCER.cti[:SERIAL]`` through the real harvesters and a real GenTL producer.

The only GenTL producer a package brings here is ``viky.cti``, inside the ``genicam``
wheel that harvesters depends on: three simulated cameras (serials 0, 1, 2) drawing a
bouncing ball, with ``Width``/``Height`` 100-800, ``PixelFormat`` RGBa8 or Mono8 and
``AcquisitionFrameRate`` 1-200 Hz, no ``ExposureTime`` or ``Gain``. It cannot show a
board, so no capture runs through it: these tests open it, set its features, read its
frames and check the errors. docs/capture.md says the backend was not tested against a
GenICam camera.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.capture.camera import CameraSource
from handeye_cli.io.board_file import write_board
from handeye_cli.pipeline.simulate import default_rig

genicam = pytest.importorskip("genicam", reason="harvesters (the genicam extra) is not installed")
pytest.importorskip("harvesters.core", reason="harvesters (the genicam extra) is not installed")

VIKY = Path(genicam.__file__).with_name("viky.cti")
if not VIKY.is_file():  # pragma: no cover - a genicam wheel without its sample producer
    pytest.skip(f"no GenTL producer here ({VIKY} is missing)", allow_module_level=True)

try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_receive = None


def test_a_genicam_camera_opens_with_its_features_set_and_delivers_frames():
    camera = CameraSource(f"genicam:{VIKY}:1", options=["Width=640", "PixelFormat=Mono8", "AcquisitionFrameRate=20"])
    camera.open()
    try:
        frame = camera.fresh_frame(after=time.monotonic())
        assert frame.image.shape == (400, 640) and frame.image.dtype.name == "uint8"
        assert camera.image_size == (640, 400)
        assert "Machine Vision Games Ltd. Viky (serial 1, GenTL producer viky.cti)" in camera.describe()
        meta = camera.metadata()
        assert meta["backend"] == "genicam" and meta["serial"] == "1" and meta["producer"] == str(VIKY.resolve())
        assert meta["settings"] == {"Width": 640, "PixelFormat": "Mono8", "AcquisitionFrameRate": 20.0}
    finally:
        camera.close()
    # RGBa8 frames arrive as BGR; the first camera without a serial
    camera = CameraSource(f"genicam:{VIKY}")
    camera.open()
    try:
        assert camera.fresh_frame(after=time.monotonic()).image.shape == (400, 400, 3)
        assert "(serial 0," in camera.describe()
    finally:
        camera.close()


@pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")  # capture asks for the ur extra first
@pytest.mark.parametrize(("target", "options", "code", "expected"), [
    ("{viky}:7", (), 1, "error: no camera with serial 7 on the GenTL producer viky.cti (cameras: 0, 1, 2)"),
    ("{tmp}/missing.cti", (), 1, "error: no GenTL producer file {tmp}/missing.cti: give the .cti file"),
    ("{tmp}/board.cti", (), 1, "error: {tmp}/board.cti is not a GenTL producer ("),
    ("{viky}:1", ("Width=100000",), 2,
     "error: camera genicam:{viky}:1: cannot set Width: 100000 is outside the camera's range 100 to 800"),
    ("{viky}:1", ("ExposureTime=5000",), 2,
     "error: camera genicam:{viky}:1: cannot set ExposureTime: the camera has no such feature"),
    ("{viky}:1", ("PixelFormat=YUV422",), 2,
     "error: camera genicam:{viky}:1: cannot set PixelFormat: 'YUV422' is not one of RGBa8, Mono8"),
    ("producer", (), 2, "error: camera genicam:producer: give the GenTL producer file and the serial, "
                        "genicam:PRODUCER.cti[:SERIAL]"),
])
def test_bad_genicam_sources_and_options_are_one_line(tmp_path, target, options, code, expected):
    write_board(tmp_path / "board.yaml", default_rig("eye-in-hand").board)
    (tmp_path / "board.cti").write_text("not a shared object\n")
    fill = {"tmp": tmp_path, "viky": VIKY}
    flags = [a for o in options for a in ("--camera-option", o)]
    proc = subprocess.run(
        [sys.executable, "-m", "handeye_cli", "capture", "--robot", "127.0.0.1", "--camera",
         f"genicam:{target.format(**fill)}", *flags, "--out", str(tmp_path / "session"), "--board",
         str(tmp_path / "board.yaml"), "--auto"],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k != "HANDEYE_DEBUG"})
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(expected.format(**fill)), proc.stderr
    assert proc.stdout == "" and not (tmp_path / "session").exists()


def test_the_cameras_command_lists_the_producers_cameras(monkeypatch):
    monkeypatch.setenv("GENICAM_GENTL64_PATH", str(VIKY.parent))
    monkeypatch.setenv("PYLON_CAMEMU", "1")  # pylon, if installed, lists only its emulation (no GigE discovery)
    res = CliRunner().invoke(main, ["cameras"])
    assert res.exit_code == 0, res.output + res.stderr
    lines = res.output.splitlines()
    start = lines.index("genicam: 3 cameras")
    assert lines[start + 1:start + 4] == [
        f"  genicam:{VIKY}:{serial}  Machine Vision Games Ltd. Viky, serial {serial}; producer viky.cti"
        for serial in "012"]


def test_a_camera_held_by_an_open_capture_is_refused_in_one_line():
    """The producer lends its cameras to one holder: while a capture holds Viky's camera 1, opening it again says so.

    (Viky is an in-process producer: another process gets cameras of its own, so the
    other-process case of a real GigE or USB3 camera is not reproduced here.)
    """
    from handeye_cli.capture.cameras import DeviceCameraError

    holder = CameraSource(f"genicam:{VIKY}:1")
    holder.open()
    try:
        second = CameraSource(f"genicam:{VIKY}:1")
        with pytest.raises(DeviceCameraError) as refused:
            second.open()
        assert str(refused.value) == ("no camera with serial 1 on the GenTL producer viky.cti (cameras: none): check "
                                      "the cable and the serial, and that no other program holds the camera")
    finally:
        holder.close()
    again = CameraSource(f"genicam:{VIKY}:1")  # released: it opens again
    again.open()
    again.close()


def test_ctrl_c_still_interrupts_while_a_genicam_camera_is_open():
    """The Viky producer installs its own SIGINT handler when loaded: a capture must keep Ctrl-C (it stops the arm)."""
    import os
    import signal

    camera = CameraSource(f"genicam:{VIKY}:1")
    camera.open()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the interrupt arrives within it, or the test fails
    finally:
        camera.close()
    with pytest.raises(KeyboardInterrupt):  # and after it is closed
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)
