"""Writing session.yaml and the capture session folder: the capture's and the bag import's.

:func:`write_bag_session_file` writes the session.yaml of a session made from a ROS bag.

:class:`SessionWriter` writes a capture session (``handeye capture``): ``images/NNN.png``,
``robot.csv``, ``board.yaml`` (a copy of the board file) and ``session.yaml``: exactly
what ``handeye solve SESSION`` reads (:mod:`handeye_cli.io.session`). Each sample is
committed in this order, every file written atomically (temporary name, then rename):
the image, then ``robot.csv`` rewritten with the new row, then ``session.yaml``. A crash
can leave an image without a row (ignored, and its number never reused) but never a row
without its image. Existing files are never overwritten; ``resume`` appends.

The capture's ``robot.csv`` has the columns
:data:`handeye_cli.io.poses.CAPTURE_CSV_COLUMNS`,
``image,x,y,z,rx,ry,rz,controller_time,host_time,q_base_rad,...,q_wrist3_rad``: the image
file name, the TCP pose ``gripper2base`` as the controller reports it (``actual_TCP_pose``:
metres, rotation vector in radians), the RTDE ``timestamp`` of that pose (seconds since the
controller started), the host's Unix time (seconds) when the image was read, and the joint
angles (``actual_q``, radians, base to wrist 3) of the same data package. Sessions
captured before the joint angles were recorded lack those six columns; resuming one writes
them, empty for its old samples. Its ``session.yaml`` holds ``setup``, the robot host and
controller version, the camera source, tool versions, one entry per run (start, end, why
it stopped) and one per sample (``image``, ``controller_time``, ``host_time``,
``actual_q_rad``, ``corners``, ``run`` and, for a planned capture, ``station``: the
plan's station number, from 1).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.coverage import ViewGeometry
from handeye_cli.core.errors import PoseFileError, SessionError, UsageError, option
from handeye_cli.core.limits import is_whole_number
from handeye_cli.core.model import SETUPS
from handeye_cli.core.records import record
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text
from handeye_cli.io.poses import (
    CAPTURE_CSV_COLUMNS,
    CAPTURE_CSV_COLUMNS_WITHOUT_JOINTS,
    CAPTURE_JOINT_COLUMNS,
    CAPTURE_TIME_COLUMNS,
    POSE_COLUMNS,
    format_robot_csv,
    read_robot_csv,
)
from handeye_cli.io.session import IMAGE_SUFFIXES, list_images, resolve_image_name, session_time_s
from handeye_cli.io.tables import field_value, read_text_rows, shortened
from handeye_cli.io.yamlio import dump_yaml, load_yaml_mapping

Array = NDArray[np.float64]

#: ``format`` of the session.yaml ``handeye capture`` writes (``--resume`` refuses any other).
SESSION_FORMAT = "handeye-capture-session"
#: ``format`` of the session.yaml of a session written from a ROS bag.
BAG_SESSION_FORMAT = "handeye-bag-session"


def write_bag_session_file(root: Path, bag: Path, image_topic: str, robot_poses: str, setup: str | None,
                           images: Sequence[Mapping[str, object]]) -> None:
    """Write the session.yaml of a session made from a ROS bag, atomically.

    Parameters
    ----------
    bag : the bag it was read from.
    robot_poses : where the robot poses came from (the tf chain or the pose topic), as said to the user.
    setup : recorded when given.
    images : one ``{"image": name, "controller_time": stamp_s}`` per image (the stamp, seconds).
    """
    session: dict[str, object] = {"format": BAG_SESSION_FORMAT, "bag": str(bag), "image_topic": image_topic,
                                  "robot_poses": robot_poses}
    if setup is not None:
        session["setup"] = setup
    session["images"] = [dict(entry) for entry in images]
    atomic_write_text(root / "session.yaml", "# handeye session file, written from a ROS bag\n" + dump_yaml(session))


_IMAGE_NUMBER = re.compile(r"^(\d+)\.[A-Za-z0-9]+$")

#: Highest run number a capture session may hold (runs count from 1).
MAX_RUN_NUMBER = 1_000_000
#: Highest plan station number a sample may name (stations count from 1).
MAX_STATION_NUMBER = 1_000_000
#: Largest board tilt or roll in the image (a sample's ``view_deg``), degrees.
MAX_VIEW_ANGLE_DEG = 180.0
#: Largest camera-to-board distance (a sample's ``distance``), metres.
MAX_VIEW_DISTANCE_M = 1000.0
#: Largest joint angle a sample may hold, radians: a UR joint turns +-360 deg (5 deg of slack
#: for readings at the limit).
MAX_JOINT_RAD = math.radians(365.0)

#: The session.yaml keys the capture writer writes itself; any other top-level key
#: (``clock_offset_s``, ``notes``, ...) is kept as it was.
WRITER_KEYS = ("format", "format_version", "setup", "board", "created", "updated", "robot", "camera", "tools",
               "runs", "samples")
#: The keys of a sample's entry the writer writes itself; any other key (a ``note``) is kept as it was.
SAMPLE_KEYS = ("image", "controller_time", "host_time", "run", "actual_q_rad", "station", "corners", "view_deg",
               "distance")

_RESUME_AGAIN = "correct or remove it, then resume again"


@record
class RobotReading:
    """What the controller reported for a sample.

    Attributes
    ----------
    tcp_pose : (6,) gripper2base as x, y, z (metres) and rotation vector (radians).
    controller_time : RTDE timestamp of the pose, seconds since the controller started.
    joints_rad : (6,) joint angles (``actual_q``, radians, base to wrist 3) of the same data package, or None.
    """

    tcp_pose: Array
    controller_time: float | None
    joints_rad: Array | None = None


@record(frozen=False)
class Sample:
    """One committed sample.

    Attributes
    ----------
    image : file name in ``images/``.
    tcp_pose, controller_time, joints_rad : as :class:`RobotReading` (``joints_rad`` None
        when not recorded: sessions of older versions).
    host_time : host Unix time when the image was read, seconds.
    run : which capture run took it (1 for the first; 0 when session.yaml does not say).
    corners : board corners found in the image.
    view : how the board was seen (for hints), when known.
    station : the plan's station number (from 1) in a planned capture, else None.
    extra_keys : keys of the sample's session.yaml entry that the writer does not write
        itself (a ``note``), written back as they were.
    """

    image: str
    tcp_pose: Array
    controller_time: float | None
    host_time: float | None
    run: int
    corners: int | None = None
    view: ViewGeometry | None = None
    joints_rad: Array | None = None
    station: int | None = None
    extra_keys: dict[Any, Any] = field(default_factory=dict)


@record
class SampleEntry:
    """What a capture session.yaml says of one sample (its pose and times are in robot.csv).

    Attributes
    ----------
    run : the run that took it; 0 when not said.
    corners, view, station : as :class:`Sample`.
    extra_keys : the entry's keys beyond :data:`SAMPLE_KEYS`, as written.
    """

    run: int
    corners: int | None
    view: ViewGeometry | None
    station: int | None
    extra_keys: dict[Any, Any]


#: What a robot.csv row without an entry in session.yaml gets.
_NO_ENTRY = SampleEntry(0, None, None, None, {})


@record
class CaptureSessionFile:
    """A capture session's session.yaml, every key the writer reads checked.

    Attributes
    ----------
    setup : ``eye-in-hand`` or ``eye-to-hand``.
    created : the ``created`` value as written (None when absent).
    runs : the ``runs`` entries, each a mapping, as written.
    samples : image file name -> its entry.
    kept : the top-level keys beyond :data:`WRITER_KEYS` (``clock_offset_s``, ``notes``, ...), as written.
    highest_run : the highest run number the file names (in ``runs`` or in a sample's ``run``), 0 for none.
    entries : image file name -> its ``samples`` entry as written (kept as it is when robot.csv
        has no row for the image).
    """

    setup: str
    created: object
    runs: list[dict[Any, Any]]
    samples: dict[str, SampleEntry]
    kept: dict[Any, Any]
    highest_run: int
    entries: dict[str, dict[Any, Any]] = field(default_factory=dict)


class SessionSetupError(UsageError):
    """A session is resumed for another setup than the one it was captured with (exit status 2).

    Attributes
    ----------
    session_file : the session's session.yaml.
    session_setup : the setup it records.
    asked_setup : the setup of the capture that would resume it.
    """

    def __init__(self, session_file: Path, session_setup: str, asked_setup: str) -> None:
        self.session_file = session_file
        self.session_setup = session_setup
        self.asked_setup = asked_setup
        super().__init__(f"{session_file} records an {session_setup} session and this capture is {asked_setup}: resume "
                         f"it with an {session_setup} capture, or capture {asked_setup} into a new folder")


def _shown(value: object) -> str:
    """``repr(value)`` cut to 40 characters for a message."""
    return shortened(repr(value))


def _is_number(value: object) -> bool:
    """True for a finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class _Keys:
    """Typed reads of one mapping of a session.yaml; every error names the file and the key.

    An absent key and an explicit ``null`` both read as None.
    """

    def __init__(self, data: Mapping[Any, Any], file: Path, path: str = "") -> None:
        self.data = data
        self.file = file
        self.path = path

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, expected: str, value: object) -> SessionError:
        return SessionError(f"{self.file}: {self.name(key)} must be {expected}, got {_shown(value)}: {_RESUME_AGAIN}")

    def whole(self, key: str, low: int, high: int) -> int | None:
        value = self.data.get(key)
        if value is None:
            return None
        if not is_whole_number(value) or not low <= value <= high:
            raise self.fail(key, f"a whole number from {low} to {high}", value)
        return value

    def number(self, key: str, low: float, high: float) -> float | None:
        value = self.data.get(key)
        if value is None:
            return None
        if not _is_number(value) or not low <= value <= high:
            raise self.fail(key, f"a number from {low:g} to {high:g}", value)
        return float(value)

    def numbers(self, key: str, count: int, bound: float) -> list[float] | None:
        value = self.data.get(key)
        if value is None:
            return None
        if not (isinstance(value, list) and len(value) == count and all(_is_number(v) and abs(v) <= bound
                                                                           for v in value)):
            raise self.fail(key, f"a list of {count} numbers within +-{bound:g}", value)
        return [float(v) for v in value]

    def time(self, key: str) -> None:
        """Check that the value is a time ``handeye solve`` reads (seconds or ISO 8601), or absent."""
        value = self.data.get(key)
        if value is not None:
            try:
                session_time_s(value, f"{self.file}: {self.name(key)}")
            except SessionError as err:
                raise SessionError(f"{err}: {_RESUME_AGAIN}") from err

    def mappings(self, key: str) -> list[dict[Any, Any]]:
        """A list of mappings; absent is empty."""
        value = self.data.get(key)
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.fail(key, "a list of mappings (one per entry)", value)
        for k, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.fail(f"{key}[{k}]", "a mapping of keys", item)
        return value


def read_capture_session_file(session_file: Path, corner_count: int) -> CaptureSessionFile:
    """Read and check the session.yaml of a capture session (what resuming it needs).

    Every key the writer reads or writes back is checked: ``format``, ``format_version``,
    ``setup``, ``clock_offset_s`` (which solve reads), ``runs`` (a list of mappings, each
    ``run`` a whole number) and ``samples`` (a list of mappings with an ``image`` each, their
    ``run``, ``station`` and ``corners`` whole numbers within bounds, times as solve reads
    them, ``actual_q_rad`` and ``view_deg`` lists of finite numbers, ``distance`` a number of
    metres within bounds). Keys the writer does not know are returned as they were, to be kept.

    Parameters
    ----------
    session_file : the session.yaml.
    corner_count : corners of the session's board (the most a sample's ``corners`` may be).

    Raises
    ------
    SessionError
        Not a capture session, or a value that is not what the key holds (one line naming
        the file and the key).
    """
    meta = load_yaml_mapping(session_file, "session", SessionError)
    if meta.get("format") != SESSION_FORMAT:
        raise SessionError(f"{session_file} was not written by handeye capture (format {_shown(meta.get('format'))}): "
                           "capture into a new folder")
    if meta.get("format_version", 1) != 1:
        raise SessionError(
            f"{session_file}: format_version {_shown(meta['format_version'])} is not 1, the version this handeye "
            "writes: resume it with the handeye that wrote it, or capture into a new folder"
        )
    setup = meta.get("setup")
    if setup not in SETUPS:
        raise SessionError(f"{session_file}: setup must be eye-in-hand or eye-to-hand, got {_shown(setup)}: "
                           "correct it, then resume again")
    top = _Keys(meta, session_file)
    top.time("clock_offset_s")
    runs = top.mappings("runs")
    run_numbers = [_Keys(run, session_file, f"runs[{k}]").whole("run", 1, MAX_RUN_NUMBER) or 0
                   for k, run in enumerate(runs)]
    samples: dict[str, SampleEntry] = {}
    entries: dict[str, dict[Any, Any]] = {}
    first_at: dict[str, int] = {}
    for k, entry in enumerate(top.mappings("samples")):
        keys = _Keys(entry, session_file, f"samples[{k}]")
        image = entry.get("image")
        if not isinstance(image, str) or not image:
            raise keys.fail("image", "the file name of the sample's image", image)
        if image in first_at:
            raise SessionError(f"{session_file}: samples[{k}].image {image!r} is also samples[{first_at[image]}]: "
                               "remove one of the two entries, then resume again")
        first_at[image] = k
        entries[image] = entry
        keys.time("controller_time")
        keys.time("host_time")
        keys.numbers("actual_q_rad", 6, MAX_JOINT_RAD)  # checked only: robot.csv holds the joint angles
        view_deg = keys.numbers("view_deg", 3, MAX_VIEW_ANGLE_DEG)
        distance_m = keys.number("distance", 0.0, MAX_VIEW_DISTANCE_M)
        view = None
        if view_deg is not None:
            tilt_x_deg, tilt_y_deg, roll_deg = view_deg
            view = ViewGeometry(tilt_x_deg, tilt_y_deg, roll_deg, 1.0 if distance_m is None else distance_m)
        extra_keys = {key: value for key, value in entry.items() if key not in SAMPLE_KEYS}
        samples[image] = SampleEntry(keys.whole("run", 0, MAX_RUN_NUMBER) or 0, keys.whole("corners", 0, corner_count),
                                     view, keys.whole("station", 1, MAX_STATION_NUMBER), extra_keys)
    highest_run = max([len(runs), *run_numbers, *(s.run for s in samples.values())])
    if highest_run >= MAX_RUN_NUMBER:
        raise SessionError(f"{session_file}: run {highest_run} is the last run a session may hold: "
                           "capture into a new folder")
    return CaptureSessionFile(setup, meta.get("created"), runs, samples,
                              {key: v for key, v in meta.items() if key not in WRITER_KEYS}, highest_run, entries)


@record
class _CsvRow:
    """One row of a capture robot.csv, checked."""

    image: str
    tcp_pose: Array
    controller_time: float | None
    host_time: float | None
    joints_rad: Array | None


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _board_mapping_without_paths(board: Board) -> dict[str, Any]:
    from handeye_cli.io.board_file import board_to_mapping  # loads OpenCV: not when this module is imported

    data = board_to_mapping(board)
    if isinstance(data.get("dictionary"), dict) and "file" in data["dictionary"]:
        data["dictionary"] = {"file": Path(data["dictionary"]["file"]).name}
    return data


class SessionWriter:
    """Writes one capture session folder; every sample is committed atomically.

    Build with :meth:`create` (a new folder) or :meth:`resume` (an existing one). The run
    this writer records gets a number above every run number the session names, and
    :meth:`undo` removes only samples this writer added: what it added is its own record,
    never read back from the files. Keys of session.yaml the writer does not know (at the
    top or in a sample's entry) are written back as they were.

    Attributes
    ----------
    root : the session folder.
    setup : the session's setup.
    board : the session's board.
    samples : every sample of the session, in robot.csv's order.
    run : this writer's run number.
    orphans : image files (resume) that robot.csv has no row for.
    """

    def __init__(self, root: Path, board: Board, session: CaptureSessionFile, samples: list[Sample],
                 first_free_number: int) -> None:
        self.root = root
        self.images_dir = root / "images"
        self.setup = session.setup
        self.board = board
        self.samples = samples
        self.run = session.highest_run + 1
        self.orphans: list[str] = []
        self._created = session.created
        self._runs = list(session.runs)
        self._kept = dict(session.kept)
        self._unmatched: list[dict[Any, Any]] = []  # session.yaml entries without a row in robot.csv
        self._run_entry: dict[str, Any] | None = None  # this writer's entry in runs, after begin_run
        self._added: list[Sample] = []  # the samples this writer committed (undos removed)
        self._next_number = first_free_number
        self._lock: Any = None

    # -- opening ------------------------------------------------------------------------

    @staticmethod
    def check_new(root: Path) -> None:
        """Raise :class:`UsageError` unless ``root`` can hold a new session."""
        if root.exists() and not root.is_dir():
            raise UsageError(f"{root} exists and is not a folder: choose a new session folder")
        if root.is_dir() and any(root.iterdir()):
            raise UsageError(
                f"{root} exists and is not empty: pass {option('resume')} to add samples to that session, or choose "
                "a new folder"
            )

    @classmethod
    def create(cls, root: Path, setup: str, board: Board, board_file: Path) -> SessionWriter:
        """Make a new session folder: images/, board.yaml, an empty robot.csv, session.yaml."""
        cls.check_new(root)
        if setup not in SETUPS:
            raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")
        (root / "images").mkdir(parents=True, exist_ok=True)
        writer = cls(root, board, CaptureSessionFile(setup, _now_iso(), [], {}, {}, 0), [], 0)
        writer._acquire_lock()
        _copy_board(board_file, board, root)
        writer._write_csv()
        writer._write_meta()
        return writer

    @classmethod
    def resume(cls, root: Path, setup: str | None, board_file: Path | None) -> SessionWriter:
        """Open an existing capture session to append to it.

        Parameters
        ----------
        root : the session folder.
        setup : the setup this capture is for; None takes the session's.
        board_file : the board this capture is for; None takes the session's.

        Raises
        ------
        UsageError
            No such folder, or ``board_file`` contradicts the session.
        SessionSetupError
            ``setup`` is not the session's.
        SessionError
            The folder is not a capture session, or a file of it is inconsistent or holds a
            value that is not what its key holds (see :func:`read_capture_session_file`).
        """
        from handeye_cli.io.board_file import load_board  # loads OpenCV: not when this module is imported

        if not root.is_dir():
            raise UsageError(f"{root} does not exist: nothing to resume (leave out {option('resume')} to start it)")
        session_file = root / "session.yaml"
        if not session_file.is_file():
            raise SessionError(f"{root} has no session.yaml: it is not a handeye capture session, cannot resume it")
        own_board_file = root / "board.yaml"
        if not own_board_file.is_file():
            raise SessionError(f"{root} has no board.yaml: the session is incomplete")
        board = load_board(own_board_file)
        session = read_capture_session_file(session_file, board.corner_count)
        if setup is not None and setup != session.setup:
            raise SessionSetupError(session_file, session.setup, setup)
        if board_file is not None:
            given = load_board(board_file)
            if _board_mapping_without_paths(given) != _board_mapping_without_paths(board):
                raise UsageError(f"the board file {board_file} differs from the session's board.yaml "
                                 f"({board.describe()}): leave out {option('board_file')} to use the session's board, "
                                 "or capture into a new folder")
        images_dir = root / "images"
        if not images_dir.is_dir():
            raise SessionError(f"{root} has no images/ folder: the session is incomplete")
        samples = []
        for row in _read_capture_csv(root / "robot.csv", images_dir):
            entry = session.samples.get(row.image, _NO_ENTRY)
            samples.append(Sample(row.image, row.tcp_pose, row.controller_time, row.host_time, entry.run,
                                  entry.corners, entry.view, row.joints_rad, entry.station, dict(entry.extra_keys)))
        numbers = [int(m.group(1)) for p in images_dir.iterdir() if (m := _IMAGE_NUMBER.match(p.name))]
        numbers += [int(m.group(1)) for name in [*(s.image for s in samples), *session.entries]
                    if (m := _IMAGE_NUMBER.match(name))]  # never a name session.yaml already holds
        writer = cls(root, board, session, samples, max(numbers, default=-1) + 1)
        named = {s.image for s in samples}
        # an entry whose image has no row in robot.csv (a row the user removed, a crash in an
        # undo) is kept as it was: its times and notes are the user's
        writer._unmatched = [entry for name, entry in session.entries.items() if name not in named]
        writer.orphans = sorted(
            p.name for p in images_dir.iterdir() if _IMAGE_NUMBER.match(p.name) and p.name not in named
        )
        writer._acquire_lock()
        return writer

    def _acquire_lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on POSIX: no lock
            return
        handle = open(self.root / ".capture.lock", "a")  # held until close()
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            handle.close()
            raise UsageError(f"another handeye capture is writing to {self.root}: stop it first") from err
        self._lock = handle

    def close(self) -> None:
        """Release the session lock."""
        if self._lock is not None:
            try:
                os.unlink(self._lock.name)
            except OSError:
                pass
            self._lock.close()
            self._lock = None

    # -- samples --------------------------------------------------------------------------

    def begin_run(self, info: dict[str, Any]) -> None:
        """Record this writer's capture run in session.yaml (number :attr:`run`)."""
        self._run_entry = {"run": self.run, "started": _now_iso(), **info, "samples_added": 0}
        self._runs.append(self._run_entry)
        self._write_meta()

    def end_run(self, stopped: str) -> None:
        """Record when and why this writer's run ended (after :meth:`begin_run`)."""
        if self._run_entry is not None:
            self._run_entry["ended"] = _now_iso()
            self._run_entry["stopped"] = stopped
            self._write_meta()

    def next_image_name(self) -> str:
        while True:
            name = f"{self._next_number:03d}.png"
            if not any((self.images_dir / f"{self._next_number:03d}{s}").exists() for s in (".png", ".jpg")):
                return name
            self._next_number += 1

    def add(self, png: bytes, robot: RobotReading, host_time: float | None, corners: int,
            view: ViewGeometry | None, station: int | None = None) -> Sample:
        """Commit one sample: the image, then its row in robot.csv, then session.yaml.

        Parameters
        ----------
        png : the image, PNG-encoded.
        robot : the controller's pose, time and joints of the sample.
        host_time : host Unix time when the image was read, seconds.
        corners : board corners found in the image.
        view : how the board was seen (for hints), when known.
        station : the plan's station number (from 1) in a planned capture.
        """
        name = self.next_image_name()
        path = self.images_dir / name
        if path.exists():  # pragma: no cover - next_image_name skips existing files
            raise SessionError(f"{path} exists: never overwritten")
        atomic_write_bytes(path, png)
        self._next_number += 1
        joints = None if robot.joints_rad is None else np.asarray(robot.joints_rad, dtype=float).copy()
        if view is not None and not _view_within_bounds(view):
            view = None  # a hint only: left out rather than written beyond what resume reads back
        pose = np.asarray(robot.tcp_pose, dtype=float).copy()
        sample = Sample(name, pose, robot.controller_time, host_time, self.run, corners, view, joints, station)
        self.samples.append(sample)
        try:
            self._write_csv()
        except BaseException:
            self.samples.pop()  # the image stays as an orphan; robot.csv is unchanged
            raise
        self._added.append(sample)
        self._count_run_samples()
        self._write_meta()
        return sample

    def undo(self) -> Sample | None:
        """Remove the last sample this writer added: its row first, then its image.

        Returns None (and changes nothing) when this writer has added none, or none is
        left after earlier undos: samples of other runs are never removed.
        """
        if not self._added or not self.samples or self.samples[-1] is not self._added[-1]:
            return None
        sample = self.samples.pop()
        try:
            self._write_csv()
        except BaseException:
            self.samples.append(sample)  # robot.csv still holds it: so does this writer
            raise
        self._added.pop()
        try:
            (self.images_dir / sample.image).unlink()
        except FileNotFoundError:
            pass
        self._next_number = min(self._next_number, int(Path(sample.image).stem))
        self._count_run_samples()
        self._write_meta()
        return sample

    def samples_this_run(self) -> int:
        """Samples this writer added (after its undos)."""
        return len(self._added)

    def _count_run_samples(self) -> None:
        if self._run_entry is not None:
            self._run_entry["samples_added"] = len(self._added)

    # -- files ----------------------------------------------------------------------------

    def _write_csv(self) -> None:
        text = format_robot_csv([s.image for s in self.samples], np.array([s.tcp_pose for s in self.samples]),
                                [(s.controller_time, s.host_time) for s in self.samples], decimals=None,
                                joints_rad=[s.joints_rad for s in self.samples])
        atomic_write_text(self.root / "robot.csv", text)

    def _write_meta(self) -> None:
        data: dict[Any, Any] = {"format": SESSION_FORMAT, "format_version": 1, "setup": self.setup,
                                "board": "board.yaml"}
        if self._created is not None:
            data["created"] = self._created
        data["updated"] = _now_iso()
        last = self._run_entry if self._run_entry is not None else (self._runs[-1] if self._runs else None)
        if last is not None:
            data["robot"] = {"host": last.get("robot_host"), "controller_version": last.get("controller_version")}
            data["camera"] = last.get("camera")
            data["tools"] = last.get("tools")
        data.update(self._kept)
        data["runs"] = self._runs
        data["samples"] = [_sample_meta(s) for s in self.samples] + self._unmatched
        atomic_write_text(self.root / "session.yaml",
                          "# handeye capture session: read by `handeye solve` (setup) and `handeye capture --resume`\n"
                          "# controller_time: RTDE timestamp (s since controller start); host_time: Unix time (s)\n"
                          + dump_yaml(data))


def _view_within_bounds(view: ViewGeometry) -> bool:
    """True when ``view`` holds what :func:`read_capture_session_file` reads back."""
    angles = (view.tilt_x_deg, view.tilt_y_deg, view.roll_deg)
    return (all(_is_number(a) and abs(a) <= MAX_VIEW_ANGLE_DEG for a in angles)
            and _is_number(view.distance_m) and 0.0 <= view.distance_m <= MAX_VIEW_DISTANCE_M)


def _sample_meta(sample: Sample) -> dict[Any, Any]:
    entry: dict[Any, Any] = {"image": sample.image, "controller_time": sample.controller_time,
                             "host_time": sample.host_time, "run": sample.run}
    if sample.joints_rad is not None:
        entry["actual_q_rad"] = [float(v) for v in sample.joints_rad]
    if sample.station is not None:
        entry["station"] = sample.station
    if sample.corners is not None:
        entry["corners"] = sample.corners
    if sample.view is not None:
        entry["view_deg"] = [round(sample.view.tilt_x_deg, 3), round(sample.view.tilt_y_deg, 3),
                             round(sample.view.roll_deg, 3)]
        entry["distance"] = round(sample.view.distance_m, 5)
    entry.update(sample.extra_keys)
    return entry


def _copy_board(board_file: Path, board: Board, root: Path) -> None:
    """Copy the board file into the session (with its dictionary file, if it has one)."""
    if board.referenced_files:
        for name in board.referenced_files:
            atomic_write_bytes(root / Path(name).name, Path(name).read_bytes())
        mapping = _board_mapping_without_paths(board)
        atomic_write_text(root / "board.yaml", f"# copied by handeye capture from {board_file}\n" + dump_yaml(mapping))
        return
    atomic_write_bytes(root / "board.yaml", board_file.read_bytes())


def _read_capture_csv(path: Path, images_dir: Path) -> list[_CsvRow]:
    """The rows of an existing capture session's robot.csv, each checked.

    The file must be what ``handeye capture`` writes and what ``handeye solve`` reads: its
    header, numbers in every pose column (the solve reader's checks), times empty or
    finite seconds, joint angles empty or 6 numbers within :data:`MAX_JOINT_RAD`, and every
    image a plain file name of an image in ``images_dir`` (the rule of solve:
    :func:`resolve_image_name`, and an image file the folder lists).

    Raises
    ------
    SessionError
        Any of these does not hold (one line naming the file and the line).
    """
    if not path.is_file():
        raise SessionError(f"{path.parent} has no robot.csv: the session is incomplete")
    try:
        rows, _ = read_text_rows(path, "robot pose file")
        header_line, header = rows[0]
        if tuple(header) not in (CAPTURE_CSV_COLUMNS, CAPTURE_CSV_COLUMNS_WITHOUT_JOINTS):
            raise SessionError(f"{path}:{header_line}: header is not {','.join(CAPTURE_CSV_COLUMNS)}: robot.csv was "
                               "not written by handeye capture, cannot resume; capture into a new folder")
        if len(rows) > 1:
            read_robot_csv(path)  # the solve reader accepts it: values, names, units
        listed = {p.name for p in list_images(images_dir)}
        out = [_capture_csv_row(path, line, row, header, images_dir, listed) for line, row in rows[1:]]
    except PoseFileError as err:
        raise SessionError(f"{err}: correct robot.csv, or capture into a new folder; cannot resume") from err
    return out


def _capture_csv_row(path: Path, line: int, row: list[str], header: list[str], images_dir: Path,
                     listed: set[str]) -> _CsvRow:
    """One row of a capture robot.csv (see :func:`_read_capture_csv`); ``listed``: the images of ``images_dir``."""
    where = f"{path}:{line}"
    if len(row) != len(header):
        raise SessionError(f"{where}: expected {len(header)} columns, got {len(row)}: correct the row, then resume "
                           "again")
    column = {name: k for k, name in enumerate(header)}
    name = row[column["image"]]
    try:
        resolve_image_name(images_dir, name, where)
    except SessionError as err:
        raise SessionError(f"{err}: restore the image, or correct or remove its row, then resume again") from err
    if name not in listed:
        raise SessionError(f"{where}: image {name!r} is not an image file of {images_dir} (a plain file name "
                           f"ending {', '.join(IMAGE_SUFFIXES)}): correct or remove its row, then resume again")

    def number(key: str) -> float:
        return field_value(path, line, row, column[key], key, len(header))

    controller_time, host_time = (number(key) if row[column[key]] else None for key in CAPTURE_TIME_COLUMNS)
    joints = None
    if any(row[column[key]] for key in CAPTURE_JOINT_COLUMNS if key in column):
        joints = np.array([number(key) for key in CAPTURE_JOINT_COLUMNS])
        if not np.all(np.abs(joints) <= MAX_JOINT_RAD):
            raise SessionError(f"{where}: the joint angles {','.join(f'{v:g}' for v in joints)} are not 6 numbers "
                               f"within +-{MAX_JOINT_RAD:.4f} rad (a UR joint turns +-360 deg): correct the row, "
                               "then resume again")
    return _CsvRow(name, np.array([number(key) for key in POSE_COLUMNS]), controller_time, host_time, joints)
