"""Issue 17: hostile but realistic input never loses a file, never runs without bound and
never ends in an internal error.

Every case runs the command as a user would and checks the exit status, that stderr is
one line with no traceback, and that the session's files are byte-identical afterwards.
The cases about bounded work run the installed ``handeye`` in a subprocess under a
4 GB address-space limit and check what it used: its peak RSS and CPU time from
``wait4``, and that the refusal came before the expensive step (the message says which
check refused). The bounds asserted are loose ceilings, the measured figures are far
below. No case asserts on wall time: a 120 s hang guard kills a run that does not end,
and that fails its test.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app import cli
from handeye_cli.app.cli import main
from handeye_cli.io import atomic

from ..conftest import one_line_error

#: runs the installed command on hostile sessions under memory and time limits: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow

HANDEYE = Path(sys.executable).with_name("handeye")
MEMORY_LIMIT = 4_000_000_000


#: A run still going after this many seconds is killed and its test fails (a hang guard,
#: not a bound on how long the work takes: the slowest case ends in about a second).
HANG_GUARD_S = 120.0


@dataclass
class Run:
    """What a bounded run of ``handeye`` did.

    ``cpu_s`` is the CPU time (user + system, every thread) of the whole run;
    ``cpu_after_interrupt_s`` the part of it spent after the interrupt (None without one).
    """

    code: int
    stdout: str
    stderr: str
    peak_mb: float
    cpu_s: float
    cpu_after_interrupt_s: float | None = None

    def one_error_line(self, prefix: str = "error: ") -> str:
        assert "Traceback" not in self.stderr and "internal error" not in self.stderr, self.stderr
        lines = [ln for ln in self.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith(prefix), self.stderr
        return lines[0]


def _cpu_s(pid: int) -> float:
    """CPU time (user + system, all threads) a running process has used so far, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _high_water_kb(pid: int) -> int:
    """Peak resident memory of a running process so far (``VmHWM``), KB; 0 once it has exited.

    Not wait4's ``ru_maxrss``: Linux carries a process's high-water mark over fork and exec,
    so a child of a pytest worker that has grown to 350 MB would report 350 MB however
    little it used itself. ``VmHWM`` belongs to the memory of the program the child runs.
    """
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    line = next((ln for ln in status.splitlines() if ln.startswith("VmHWM:")), None)
    return int(line.split()[1]) if line else 0


def run_bounded(*args: object, interrupt_after: float | None = None, env: dict[str, str] | None = None) -> Run:
    """``handeye ARGS`` in a subprocess limited to 4 GB of address space; its peak RSS (polled) and CPU time from wait4.

    ``interrupt_after``: send SIGINT once the run has been going this long, and measure
    the CPU time it spends after it. A run that has not ended after :data:`HANG_GUARD_S`
    is killed, and the test fails.
    """
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))

    environment = {k: v for k, v in os.environ.items() if k not in ("HANDEYE_DEBUG", "OPENCV_LOG_LEVEL")}
    environment.update(env or {})
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([str(HANDEYE), *map(str, args)], stdout=out, stderr=err, preexec_fn=limit,
                                env=environment)
        hung = threading.Event()

        def kill() -> None:
            hung.set()
            proc.kill()

        killer = threading.Timer(HANG_GUARD_S, kill)
        killer.start()
        cpu_at_interrupt = None
        if interrupt_after is not None:
            time.sleep(interrupt_after)
            cpu_at_interrupt = _cpu_s(proc.pid)
            proc.send_signal(signal.SIGINT)
        peak_kb = 0
        try:
            while True:  # the child's own high-water mark, read while it runs (see _high_water_kb)
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    break
                peak_kb = max(peak_kb, _high_water_kb(proc.pid))
                time.sleep(0.005)
        finally:
            killer.cancel()
        if hung.is_set():
            pytest.fail(f"handeye {' '.join(map(str, args))} did not end within {HANG_GUARD_S:g} s (killed)")
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        cpu = usage.ru_utime + usage.ru_stime
        return Run(proc.returncode, out.read().decode(errors="replace"), err.read().decode(errors="replace"),
                   peak_kb / 1024, cpu, None if cpu_at_interrupt is None else cpu - cpu_at_interrupt)


def digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def png_bomb(path: Path, width: int, height: int) -> Path:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    comp = zlib.compressobj(9)
    row = b"\x00" * (width + 1)
    body = b"".join(comp.compress(row) for _ in range(height)) + comp.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", body) + chunk(b"IEND", b""))
    return path


@pytest.fixture(scope="module")
def bomb_30k(tmp_path_factory) -> Path:
    """The issue's PNG: 0.9 MB that decodes to 30000 x 30000 (900 megapixels)."""
    return png_bomb(tmp_path_factory.mktemp("bomb") / "bomb.png", 30000, 30000)


@pytest.fixture
def solved(session_copy) -> Path:
    res = invoke("solve", session_copy, "--jobs", "2")
    assert res.exit_code == 0, res.output
    return session_copy


# ---------------------------------------------------------------- unbounded work


def test_alias_bomb_in_a_result_file_is_refused_at_once(solved):
    text = (solved / "handeye.yaml").read_text()
    bomb = 'lol0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for k in range(1, 9):
        bomb += f"lol{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]\n"
    data = yaml.safe_load(text)
    data["images"]["used"] = "BOMB"
    (solved / "bomb.yaml").write_text(bomb + yaml.safe_dump(data).replace("used: BOMB", "used: [*l8, *l8]"))
    before = digests(solved)
    run = run_bounded("verify", solved / "bomb.yaml", solved)
    assert run.code == 1
    line = run.one_error_line()
    assert line.startswith(f"error: {solved / 'bomb.yaml'}: YAML aliases (*name) expand this") and "alias bomb" in line
    # refused from the alias count, before anything is expanded (it ran for minutes before)
    assert run.peak_mb < 400  # measured: 75 MB
    assert digests(solved) == before


@pytest.mark.parametrize(
    "dictionary, message",
    [("{generate: {markers: 1000000, bits: 5}}", "markers must be 1 to 1024, got 1000000"),
     ("{generate: {markers: 30, bits: 1000}}", "must be 3 to 7, got 1000")],
)
def test_generated_dictionaries_beyond_opencv_limits(session_copy, dictionary, message):
    (session_copy / "board.yaml").write_text(
        "type: charuco\nsquares_x: 10\nsquares_y: 7\nsquare_length: 0.03\nmarker_length: 0.022\n"
        f"dictionary: {dictionary}\n")
    before = digests(session_copy)
    run = run_bounded("solve", session_copy, "-j", "2")
    # refused by the board file's bounds, before OpenCV generates a marker (minutes for 1000000)
    assert run.code == 1 and message in run.one_error_line()
    assert run.peak_mb < 400 and digests(session_copy) == before  # measured: 70 MB


@pytest.mark.parametrize("corners", ["100000", "5000"])
def test_a_chessboard_beyond_any_print(session_copy, corners):
    (session_copy / "board.yaml").write_text(
        f"type: chessboard\ninner_corners_x: {corners}\ninner_corners_y: {corners}\nsquare_length: 0.02\n")
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 1
    assert f"{corners}x{corners} inner corners is more than 1000 squares along a side" in run.one_error_line()
    assert run.peak_mb < 400  # measured: 70 MB (MemoryError / 3 GB before)


def test_a_decompression_bomb_image_is_skipped_from_its_header(session_copy, bomb_30k):
    shutil.copy(bomb_30k, session_copy / "images" / "005.png")
    before = digests(session_copy)
    run = run_bounded("solve", session_copy, "-j", "2", "-o", session_copy.parent / "out.yaml")
    assert run.code == 0, run.stderr
    assert ("skipped 005.png: 30000x30000 pixels (900 megapixels), more than the 100 megapixels handeye decodes"
            in run.stdout)
    assert run.stderr == ""
    assert run.peak_mb < 400  # measured: 80 MB (2.7 GB before)
    assert digests(session_copy) == before


def test_board_check_refuses_the_bomb(session_copy, bomb_30k):
    run = run_bounded("board", "check", bomb_30k, "--board", session_copy / "board.yaml")
    assert run.code == 1
    assert run.one_error_line() == (f"error: {bomb_30k}: 30000x30000 pixels (900 megapixels), more than the 100 "
                                    "megapixels handeye decodes: not a calibration image")
    assert run.peak_mb < 300  # measured: 55 MB (4.3 GB before): refused from the PNG header


def test_a_78_mb_robot_csv_fails_on_its_bad_row_at_once(session_copy):
    text = (session_copy / "robot.csv").read_text().splitlines()
    with open(session_copy / "robot.csv", "w") as fh:
        fh.write("\n".join(text[:21] + ["bad.png,0.4,abc,0.3,0,3,0"]) + "\n")
        fh.write("x.png,0.4,0.1,0.3,0,3,0\n" * 3_250_000)  # 78 MB
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 1
    # line 12, not the 100000-row cap the 3250000 rows after it would reach: the rows after
    # the bad one are never parsed
    assert f"{session_copy / 'robot.csv'}:12: column 'y': 'abc' is not a number" in run.one_error_line()
    assert run.peak_mb < 300  # measured: 75 MB (3 GB before)


# ---------------------------------------------------------------- write failures


def test_solve_output_that_is_a_folder(session_copy):
    before = digests(session_copy)
    res = invoke("solve", session_copy, "-o", session_copy / "images")
    assert res.exit_code == 2 and f"-o {session_copy / 'images'} is a folder: give a file name" in one_line_error(res)
    assert digests(session_copy) == before


@pytest.mark.parametrize(
    "args",
    [["solve", "{s}", "-o", "/dev/full", "-j", "2"], ["verify", "{s}/handeye.yaml", "{s}", "-o", "/dev/full"],
     ["verify", "{s}/handeye.yaml", "{s}", "--report", "/dev/full"]],
)
def test_a_full_disk_is_one_line_naming_the_file(solved, args):
    before = digests(solved)
    res = invoke(*(a.format(s=solved) for a in args))
    assert res.exit_code == 1
    assert one_line_error(res) == "error: cannot write /dev/full: the disk is full (no space left on device)"
    assert digests(solved) == before


def test_a_failed_write_keeps_the_earlier_result(solved, monkeypatch):
    before = digests(solved)

    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    res = invoke("solve", solved, "-j", "2")
    assert res.exit_code == 1
    assert one_line_error(res) == (f"error: cannot write {solved / 'handeye.yaml'}: the disk is full (no space left "
                                   "on device); the existing file is unchanged")
    assert digests(solved) == before


@pytest.mark.skipif(os.geteuid() != 0 or not Path("/sys").is_dir(), reason="as root only sysfs refuses new files")
def test_overlays_where_no_folder_can_be_made(solved):
    res = invoke("verify", solved / "handeye.yaml", solved, "--overlays", "/sys/handeye-overlays")
    assert res.exit_code == 1
    assert one_line_error(res) == "error: /sys/handeye-overlays: operation not permitted"


@pytest.mark.parametrize("option", ["-o", "--image"])
def test_board_create_onto_a_full_disk(tmp_path, option):
    page = tmp_path / "page.png"
    page.symlink_to("/dev/full")  # --image needs a .png name: a link to the device
    args = ["board", "create", "--squares", "8x6", "--square-mm", "30", "--force"]
    args += ["-o", "/dev/full"] if option == "-o" else ["-o", tmp_path / "b.yaml", "--image", page]
    res = invoke(*args)
    assert res.exit_code == 1
    target = "/dev/full" if option == "-o" else page
    assert one_line_error(res) == f"error: cannot write {target}: the disk is full (no space left on device)"
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


# ------------------------------------------------ internal errors made clear errors


def test_a_file_name_that_is_not_utf8(session_copy):
    odd = os.fsencode(str(session_copy / "images")) + b"/010\xff.png"
    shutil.copy(session_copy / "images" / "009.png", os.fsdecode(odd))
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 0, run.stderr
    assert "skipped 010\\xff.png: the file name is not valid UTF-8: left out (rename the file)" in run.stdout
    assert "010\\xff.png" in (session_copy / "handeye.yaml").read_text(encoding="utf-8")


def test_a_camera_matrix_header_that_disagrees_with_its_data(session_copy):
    (session_copy / "camera.yaml").write_text(
        "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 5\n   dt: d\n"
        "   data: [ 1056.0, 0.0, 476.5, 0.0 ]\n")
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 1
    assert run.one_error_line() == (f"error: {session_copy / 'camera.yaml'}: 'camera_matrix' says rows 3 x cols 5 "
                                    "but its data hold 4 values: fix rows/cols or the data")


def test_an_overlong_csv_field(session_copy):
    with open(session_copy / "robot.csv", "a") as fh:
        fh.write('"' + "a" * 200_000 + '",0.4,0.1,0.3,0,3,0\n')
    res = invoke("solve", session_copy, "-j", "2")
    assert res.exit_code == 1
    assert one_line_error(res) == (f"error: {session_copy / 'robot.csv'}:12: not a valid CSV row (field larger "
                                   "than field limit (131072))")


def test_opencv_and_decoder_messages_do_not_reach_stderr(session_copy):
    images = session_copy / "images"
    jpeg = cv2.imencode(".jpg", cv2.imread(str(images / "003.png")))[1].tobytes()
    (images / "003.png").unlink()
    half = len(jpeg) // 2
    (images / "003.jpg").write_bytes(jpeg[:half] + jpeg[half + 50:])  # libjpeg: "Corrupt JPEG data: premature end"
    rows = (session_copy / "robot.csv").read_text().replace("003.png", "003.jpg")
    (session_copy / "robot.csv").write_text(rows)
    damaged = bytearray((images / "004.png").read_bytes())
    damaged[60] ^= 0xFF  # libpng: "IDAT: incorrect data check"
    (images / "004.png").write_bytes(bytes(damaged))
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 0 and run.stderr == "", run.stderr
    assert "skipped 004.png: unreadable image file" in run.stdout
    debug = run_bounded("solve", session_copy, "-j", "2", env={"HANDEYE_DEBUG": "1"})
    assert "Corrupt JPEG data" in debug.stderr and "libpng error" in debug.stderr


def test_ctrl_c_during_detection_exits_130_at_once(session_copy):
    # A chessboard that is not in the ChArUco images: each image takes ~1.5 s (classic, then
    # SB), so the detection threads are busy with an image each when the interrupt comes.
    (session_copy / "board.yaml").write_text(
        "type: chessboard\ninner_corners_x: 11\ninner_corners_y: 8\nsquare_length: 0.03\n")
    before = digests(session_copy)
    run = run_bounded("solve", session_copy, "-j", "2", interrupt_after=2.5)
    assert run.code == 130
    assert run.one_error_line(prefix="interrupted") == "interrupted"
    # no image is detected after the interrupt: the whole detection takes 21.6 s of CPU,
    # 4.2 s of it before the interrupt (it finished every image, then exited 1, before)
    assert run.cpu_after_interrupt_s is not None and run.cpu_after_interrupt_s < 1.0  # measured: 0.04 s
    assert digests(session_copy) == before


@pytest.mark.parametrize("value, shown", [("0", False), ("no", False), ("", False), ("false", False),
                                          ("1", True), ("TRUE", True), ("yes", True)])
def test_handeye_debug_only_for_yes_values(monkeypatch, capsys, value, shown):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(cli, "main", broken)
    monkeypatch.setenv("HANDEYE_DEBUG", value)
    if shown:
        with pytest.raises(RuntimeError, match="boom"):
            cli.run_command()
        return
    with pytest.raises(SystemExit) as done:
        cli.run_command()
    assert done.value.code == 1
    err = capsys.readouterr().err
    assert err.startswith("internal error: RuntimeError: boom (rerun with HANDEYE_DEBUG=1") and err.count("\n") == 1


# ----------------------------------------------------------- wrong or silent answers


@pytest.mark.parametrize(
    "args, message",
    [
        (["solve", "{s}", "--robot-sigma-mm", "nan"], "'--robot-sigma-mm': 'nan' is not finite"),
        (["solve", "{s}", "--robot-sigma-mm", "inf"], "'--robot-sigma-mm': 'inf' is not finite"),
        (["solve", "{s}", "--robot-sigma-mm", "-1"], "-1 is out of range: expected a finite number (mm) >= 1e-06"),
        (["solve", "{s}", "--robot-sigma-deg", "NaN"], "'--robot-sigma-deg': 'NaN' is not finite"),
        (["solve", "{s}", "--robot-sigma-mm", "1e9"], "1e+09 is out of range: expected a finite number (mm) >= 1e-06 "
                                                      "and <= 100"),
        (["solve", "{s}", "--robot-sigma-deg", "45"], "45 is out of range: expected a finite number (deg) >= 1e-07 "
                                                      "and <= 10"),
        (["verify", "{s}/handeye.yaml", "--max-rms-px", "nan"], "'--max-rms-px': 'nan' is not finite"),
        (["board", "create", "--squares", "8x6", "--square-mm", "nan"], "'--square-mm': 'nan' is not finite"),
        (["board", "create", "--squares", "8x6", "--square-mm", "30", "--marker-mm", "-inf"], "is not finite"),
        (["solve", "{s}", "--refine-intrinsics", "all", "--fixed-intrinsics"],
         "--refine-intrinsics all and --fixed-intrinsics contradict each other"),
        (["solve", "{s}", "--image-time-regex", "frame_(?P<t>[0-9.]+"],
         "--image-time-regex 'frame_(?P<t>[0-9.]+' is not a valid regular expression (missing ), unterminated"),
    ],
)
def test_bad_options_are_refused(solved, tmp_path, args, message):
    before = digests(solved)
    res = CliRunner().invoke(main, [a.format(s=solved) for a in args], catch_exceptions=False)
    assert res.exit_code == 2, res.output
    assert message in one_line_error(res)
    assert digests(solved) == before and not (tmp_path / "board.yaml").exists()


@pytest.mark.parametrize(
    "edit, message",
    [(lambda d: d["transform"]["translation"].__setitem__(2, 0.5), "'transform.translation' is"),
     (lambda d: d.__setitem__("format_version", 99), "format_version 99 is not the version 1")],
)
def test_a_result_that_contradicts_itself_is_not_verified(solved, edit, message):
    data = yaml.safe_load((solved / "handeye.yaml").read_text())
    edit(data)
    (solved / "edited.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    res = invoke("verify", solved / "edited.yaml", solved)
    assert res.exit_code == 1 and message in one_line_error(res)


@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_camera_yaml_that_is_not_a_file_is_not_ignored(session_copy, kind):
    (session_copy / "camera.yaml").unlink()
    if kind == "folder":
        (session_copy / "camera.yaml").mkdir()
    else:
        os.mkfifo(session_copy / "camera.yaml")
    res = invoke("solve", session_copy, "-j", "2")
    assert res.exit_code == 1
    assert "camera.yaml is a" in one_line_error(res) and "remove or rename it" in one_line_error(res)
    assert not (session_copy / "handeye.yaml").exists()


def test_copies_of_every_image_and_pose_are_noticed(session_copy):
    lines = (session_copy / "robot.csv").read_text().splitlines()
    extra = []
    for line in lines[1:]:
        name, rest = line.split(",", 1)
        for c in range(14):  # 15 of each: the stated sigma would be 4x too small
            copy = f"{Path(name).stem}_{c}.png"
            shutil.copy(session_copy / "images" / name, session_copy / "images" / copy)
            extra.append(f"{copy},{rest}")
    (session_copy / "robot.csv").write_text("\n".join(lines + extra) + "\n")
    res = invoke("solve", session_copy, "-j", "2")
    assert res.exit_code == 0, res.output
    assert "images: 10 used, 140 skipped" in res.output
    assert "note: 140 image(s) are copies of others (identical board corners and robot pose" in res.output


# --------------------------------------------------------------- misleading hints


def test_an_absurd_position_gets_no_millimetre_hint(session_copy):
    rows = (session_copy / "robot.csv").read_text().splitlines()
    name, _, y, z, rx, ry, rz = rows[1].split(",")
    rows[1] = ",".join([name, "1e308", y, z, rx, ry, rz])
    (session_copy / "robot.csv").write_text("\n".join(rows) + "\n")
    line = one_line_error(invoke("solve", session_copy))
    assert "column 'x' is 1e+308 m" in line and "check the pose columns" in line
    assert "--pose-units mm" not in line and len(line) < 300


@pytest.mark.parametrize("values, header, fix", [
    ("xyzw", "qw,qx,qy,qz", "qx,qy,qz,qw"),  # ROS's order under the names of w first
    ("wxyz", "qx,qy,qz,qw", "qw,qx,qy,qz"),
])
def test_quaternion_columns_named_in_another_order_are_named(session_copy, values, header, fix):
    """A pose file of quaternions whose header names the columns in another order than the values
    (the file is read by the names): the convention check names it and the header that reads it right."""
    from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, transform_from_pose_rotvec

    rows = [line.split(",") for line in (session_copy / "robot.csv").read_text().splitlines()]
    assert rows[0] == ["image", "x", "y", "z", "rx", "ry", "rz"]
    lines = []
    for name, *numbers in rows[1:]:
        w, x, y, z = quaternion_wxyz_from_rotation(transform_from_pose_rotvec([float(v) for v in numbers])[:3, :3])
        quaternion = (x, y, z, w) if values == "xyzw" else (w, x, y, z)
        lines.append(",".join([name, *numbers[:3], *(f"{v:.12f}" for v in quaternion)]))
    (session_copy / "robot.csv").write_text("\n".join(["image,x,y,z," + header, *lines]) + "\n")
    res = invoke("solve", session_copy, "--jobs", "2")
    line = one_line_error(res)
    assert res.exit_code == 1
    order = ", ".join(values)
    assert f"far better if the quaternion columns hold ({order}) under the names {header}" in line, line
    assert f"name the pose file's quaternion columns in the order of their values ({fix})" in line
    # named so, the same file solves
    (session_copy / "robot.csv").write_text("\n".join(["image,x,y,z," + fix, *lines]) + "\n")
    assert invoke("solve", session_copy, "--jobs", "2").exit_code == 0


def test_robot_poses_one_image_late_are_named_and_the_advice_mends_them(session_copy):
    """A capture script that read the robot's pose before the robot reached each station: each
    row holds the pose of the image before it. The solve names it (not "do not fit one rigid chain")
    and says how to pair them; the file mended that way solves."""
    header, *rows = (session_copy / "robot.csv").read_text().splitlines()
    names = [row.split(",", 1)[0] for row in rows]
    values = [row.split(",", 1)[1] for row in rows]
    late = [f"{names[k]},{values[k - 1]}" for k in range(1, len(rows))]  # the first image has no pose
    (session_copy / "robot.csv").write_text("\n".join([header, *late]) + "\n")
    res = invoke("solve", session_copy, "--jobs", "2")
    line = one_line_error(res)
    assert res.exit_code == 1
    assert "far better if each image's robot pose is the one given for the next image" in line, line
    assert "move the poses one row up" in line
    # moved one row up as the advice says: every image but the last gets the next row's pose
    up = [f"{name},{late[k + 1].split(',', 1)[1]}" for k, name in enumerate(names[1:-1])]
    (session_copy / "robot.csv").write_text("\n".join([header, *up]) + "\n")
    assert invoke("solve", session_copy, "--jobs", "2").exit_code == 0


def test_a_fifo_named_like_an_image_is_not_called_missing(session_copy):
    (session_copy / "images" / "000.png").unlink()
    os.mkfifo(session_copy / "images" / "000.png")
    line = one_line_error(invoke("solve", session_copy, "-j", "2"))
    assert "image '000.png' in" in line and r"is a FIFO (named pipe), not a regular file" in line


def test_board_check_of_a_fifo_says_what_it_is(session_copy):
    os.mkfifo(session_copy / "pipe.png")
    res = invoke("board", "check", session_copy / "pipe.png", "--board", session_copy / "board.yaml")
    assert res.exit_code == 2
    assert "pipe.png is a FIFO (named pipe), not a regular file: give an image file" in one_line_error(res)
    res = invoke("board", "check", session_copy / "images" / "000.png", "--board", session_copy / "pipe.png")
    assert res.exit_code == 2 and "board file" in one_line_error(res) and "is a FIFO" in one_line_error(res)


def test_solve_without_a_camera_file_does_not_mention_one(session_copy):
    (session_copy / "camera.yaml").unlink()
    res = invoke("solve", session_copy, "-j", "2")
    assert res.exit_code == 0, res.output
    assert "kept from the camera file" not in res.output
    focal = [ln for ln in res.output.splitlines() if ln.startswith("focal length:")]
    assert all("kept from the calibration on these images" in ln for ln in focal)


def test_messages_with_line_breaks_stay_one_line(session_copy):
    rows = (session_copy / "robot.csv").read_text().splitlines()
    rows.append('"evil\nerror: forged.png",0.4,0.1,0.3,0,3,0')
    (session_copy / "robot.csv").write_text("\n".join(rows) + "\n")
    line = one_line_error(invoke("solve", session_copy, "-j", "2"))
    assert "evil\\nerror: forged.png" in line


def test_peak_memory_of_a_normal_solve_for_reference(session_copy):
    run = run_bounded("solve", session_copy, "-j", "2")
    assert run.code == 0 and run.stderr == ""
    assert run.peak_mb < 400


@pytest.mark.parametrize("cv2_first", [False, True])
def test_opencv_log_lines_are_silenced_by_the_command_line(cv2_first):
    code = ("import cv2\n" if cv2_first else "") + (
        "from handeye_cli.app.cli import _prepare_process\n_prepare_process()\n"
        "import cv2\ncv2.imread('/nonexistent/x.png')\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("HANDEYE_DEBUG", "OPENCV_LOG_LEVEL")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0 and done.stderr == ""
    loud = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**env, "HANDEYE_DEBUG": "1"})
    assert "[ WARN" in loud.stderr  # the line exists: debugging shows it
