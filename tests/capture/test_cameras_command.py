"""``handeye cameras`` and the missing-extra errors of the camera backends, with the real SDKs or without them.

An install without an extra is simulated in a subprocess whose import system refuses the
SDK's top-level module (as tests/app/test_packaging.py does for ur_rtde).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from handeye_cli.capture.cameras import BACKENDS
from handeye_cli.io.board_file import write_board
from handeye_cli.pipeline.simulate import default_rig

REFUSE = textwrap.dedent("""
    import sys

    class Refuse:
        def __init__(self, refused, error):
            self.refused, self.error = refused, error

        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in self.refused:
                if self.error:
                    raise ImportError(self.error)
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None

    sys.meta_path.insert(0, Refuse({refused!r}, {error!r}))
    sys.argv = ['handeye', *{args!r}]
    from handeye_cli.app.cli import run
    run()
""")


def handeye_refusing(refused: list[str], args: list[str], cwd: Path, error: str = "") -> subprocess.CompletedProcess:
    """``handeye ARGS`` in a subprocess where the modules ``refused`` cannot be imported (``error``: as broken)."""
    env = {k: v for k, v in os.environ.items() if k != "HANDEYE_DEBUG"}
    env["PYLON_CAMEMU"] = "2"  # pylon, where importable, lists only its emulation (no GigE discovery)
    code = REFUSE.format(refused=refused, error=error, args=args)
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env=env, stdin=subprocess.DEVNULL)


def test_cameras_says_which_extras_are_missing(tmp_path):
    proc = handeye_refusing(["pypylon", "pyrealsense2", "harvesters", "genicam"], ["cameras"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert proc.stdout.splitlines() == [
        "basler: not installed; camera basler[:SERIAL] needs the basler extra (pypylon, Basler's pylon SDK): "
        "pip install 'handeye-cli[basler]'",
        "realsense: not installed; camera realsense[:SERIAL or :RECORDING.db3/.bag] needs the realsense extra "
        "(pyrealsense2, Intel's RealSense SDK): pip install 'handeye-cli[realsense]'",
        "genicam: not installed; camera genicam:PRODUCER.cti[:SERIAL] needs the genicam extra (harvesters, a GenTL "
        "consumer): pip install 'handeye-cli[genicam]'",
    ]


def test_cameras_lists_pylons_emulated_cameras(tmp_path):
    pytest.importorskip("pypylon.pylon", reason="pypylon (the basler extra) is not installed")
    proc = handeye_refusing(["pyrealsense2", "harvesters", "genicam"], ["cameras"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[:3] == ["basler: 2 cameras",
                         "  basler:0815-0000  Basler Emulation, serial 0815-0000, up to 4096x4096; emulated "
                         "(PYLON_CAMEMU)",
                         "  basler:0815-0001  Basler Emulation, serial 0815-0001, up to 4096x4096; emulated "
                         "(PYLON_CAMEMU)"]


@pytest.mark.parametrize("name", ["realsense", "genicam"])
def test_capture_without_an_extra_names_it(tmp_path, name):
    pytest.importorskip("rtde_receive", reason="capture asks for the ur extra first")
    write_board(tmp_path / "board.yaml", default_rig("eye-in-hand").board)
    camera = {"realsense": "realsense", "genicam": f"genicam:{tmp_path / 'x.cti'}"}[name]
    refused = {"realsense": ["pyrealsense2"], "genicam": ["harvesters", "genicam"]}[name]
    args = ["capture", "--robot", "127.0.0.1", "--camera", camera, "--out", str(tmp_path / "session"), "--board",
            str(tmp_path / "board.yaml"), "--auto"]
    proc = handeye_refusing(refused, args, tmp_path)
    backend = BACKENDS[name]
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [f"error: camera {backend.syntax} needs the {name} extra ({backend.provides}): "
                                        f"pip install 'handeye-cli[{name}]'"]
    assert not (tmp_path / "session").exists()


def test_a_realsense_sdk_without_libusb_says_to_install_libusb(tmp_path):
    pytest.importorskip("rtde_receive", reason="capture asks for the ur extra first")
    write_board(tmp_path / "board.yaml", default_rig("eye-in-hand").board)
    args = ["capture", "--robot", "127.0.0.1", "--camera", "realsense", "--out", str(tmp_path / "session"), "--board",
            str(tmp_path / "board.yaml"), "--auto"]
    proc = handeye_refusing(["pyrealsense2"], args, tmp_path,
                            error="libusb-1.0.so.0: cannot open shared object file: No such file or directory")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        "error: camera realsense needs the system's libusb-1.0, which pyrealsense2 cannot load: install it "
        "(Debian, Ubuntu: apt-get install libusb-1.0-0)"]
