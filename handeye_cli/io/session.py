"""Session folders: where the images, robot poses, board and camera files are.

Layout (what ``handeye capture`` and ``handeye simulate`` write)::

    SESSION/
      images/          the board images
      robot.csv        robot poses, one row per image (see :mod:`handeye_cli.io.poses`)
      board.yaml       the target
      camera.yaml      optional intrinsics (OpenCV FileStorage or ROS camera_info)
      session.yaml     optional: setup (eye-in-hand | eye-to-hand) and metadata
      handeye.yaml     the result written by ``handeye solve``

:func:`resolve_session` finds the files, :func:`scan_images` lists the images,
:func:`resolve_image_name` keeps a pose file's image names inside the images folder, and
:func:`read_session_setup` and :func:`session_image_times` read session.yaml. The
session.yaml files the capture and the bag import write are written by
:mod:`handeye_cli.io.session_writer`.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import Metavar, SessionError, UsageError, option
from handeye_cli.core.model import SETUPS
from handeye_cli.core.records import record
from handeye_cli.io.atomic import input_file_problem
from handeye_cli.io.poses import MAX_IMAGE_ROWS
from handeye_cli.io.timestamps import parse_time_value

Array = NDArray[np.float64]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
#: session.yaml keys of an image's controller (robot clock) time and of its capture host time.
_CONTROLLER_KEYS = ("controller_time_s", "controller_time", "robot_time_s", "robot_time")
_HOST_KEYS = ("host_time_s", "host_time", "time_s", "time")


@record
class SessionPaths:
    """Files of one calibration session (None where absent); ``output`` is the default result file."""

    images_dir: Path
    robot_poses: Path
    board_file: Path | None = None
    camera_file: Path | None = None
    session_file: Path | None = None
    output: Path | None = None

    def input_files(self) -> list[Path]:
        """Every file a run on this session reads: pose file, board, camera, session.yaml, images."""
        named = [self.robot_poses, self.board_file, self.camera_file, self.session_file]
        return [p for p in named if p is not None] + list_images(self.images_dir)


def natural_key(name: str) -> list[Any]:
    """Sort key that orders ``img2.png`` before ``img10.png``."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


#: Most images in a session folder (video frames of half an hour at 50 fps).
MAX_SESSION_IMAGES = MAX_IMAGE_ROWS


def scan_images(images_dir: Path) -> tuple[list[Path], dict[str, str]]:
    """Image files in a folder (not recursive), in natural order, and those left out.

    A file whose name is not valid UTF-8 is left out, not renamed in the output: its
    name could not be written to a result file or matched against a pose file's
    ``image`` column, and a name changed for printing would name no file. Things named
    like images that are not regular files (folders, FIFOs) are left out too.

    Returns
    -------
    images : the image files.
    left_out : printable name (see :func:`~handeye_cli.io.yamlio.display_name`) -> why it was left out.

    Raises
    ------
    SessionError
        More than :data:`MAX_SESSION_IMAGES` images.
    """
    from handeye_cli.io.yamlio import display_name  # not at import: it loads PyYAML (a help text needs none)

    files: list[Path] = []
    left_out: dict[str, str] = {}
    for p in images_dir.iterdir():
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        problem = input_file_problem(p)
        if problem is not None:
            if problem != "does not exist":  # a dangling link is not an image either
                left_out[display_name(p.name)] = f"{problem.removeprefix('is ')}: left out"
            continue
        if display_name(p.name) != p.name:
            left_out[display_name(p.name)] = "the file name is not valid UTF-8: left out (rename the file)"
            continue
        files.append(p)
        if len(files) > MAX_SESSION_IMAGES:
            raise SessionError(f"{images_dir} holds more than {MAX_SESSION_IMAGES} images, the most handeye reads: "
                               "calibrate from a subset")
    return sorted(files, key=lambda p: natural_key(p.name)), left_out


def list_images(images_dir: Path) -> list[Path]:
    """Image files in a folder (not recursive), in natural file-name order (see :func:`scan_images`)."""
    return scan_images(images_dir)[0]


def resolve_session(
    first: str | os.PathLike[str], robot_poses: str | os.PathLike[str] | None = None,
    board: str | os.PathLike[str] | None = None, camera: str | os.PathLike[str] | None = None
) -> SessionPaths:
    """Find a session's files from ``SESSION_DIR`` or from ``IMAGES_DIR ROBOT_POSES``.

    Without explicit ``board``/``camera``, ``board.yaml``/``camera.yaml`` are looked
    for in the session folder, or beside ROBOT_POSES.

    Raises
    ------
    UsageError
        A named folder or file does not exist (exit status 2).
    SessionError
        The session folder lacks images/, robot.csv or a board file.
    """
    def given(path: Path, what: str) -> Path:
        problem = input_file_problem(path)
        if problem is not None:
            raise UsageError(f"{what} {path} {problem}")
        return path

    first_path = Path(first)
    if not first_path.exists():
        raise UsageError(f"{first_path} does not exist: give a session folder or an images folder")
    if not first_path.is_dir():
        raise UsageError(f"{first_path} is not a folder: give a session folder or an images folder")
    if robot_poses is None:
        root = first_path
        images_dir = root / "images"
        poses = root / "robot.csv"
        if not images_dir.is_dir():
            raise SessionError(f"{root} has no images/ folder: give a session folder (images/, robot.csv, board.yaml) "
                               "or IMAGES_DIR ROBOT_POSES")
        if not poses.exists():
            raise SessionError(f"{root} has no robot.csv: give the robot pose file as a second argument")
        if input_file_problem(poses) is not None:
            raise SessionError(f"{poses} {input_file_problem(poses)}: the robot poses must be a file")
    else:
        images_dir = first_path
        poses = given(Path(robot_poses), "robot pose file")
        root = poses.parent
    candidates = [root] if robot_poses is None else [poses.parent, images_dir.parent]

    def find(name: str) -> Path | None:
        for folder in candidates:
            problem = input_file_problem(folder / name)
            if problem is None:
                return folder / name
            if problem != "does not exist":  # a camera.yaml folder or FIFO must not be skipped silently
                raise SessionError(f"{folder / name} {problem}: remove or rename it, or pass the file explicitly")
        return None

    if board is not None:
        board_file: Path | None = given(Path(board), "board file")
    else:
        board_file = find("board.yaml")
        if board_file is None:
            raise SessionError(f"no board.yaml in {root}: describe the target in a board file and pass "
                               f"{option('board', Metavar('FILE'))}")
    if camera is not None:
        camera_file: Path | None = given(Path(camera), "camera file")
    else:
        camera_file = find("camera.yaml")
    session_file = find("session.yaml")
    return SessionPaths(images_dir, poses, board_file, camera_file, session_file, root / "handeye.yaml")


def read_session_setup(session_file: Path | None) -> str | None:
    """The ``setup`` recorded in session.yaml, or None."""
    if session_file is None:
        return None
    from handeye_cli.io.yamlio import load_yaml_mapping

    data = load_yaml_mapping(session_file, "session", SessionError)
    setup = data.get("setup")
    if setup is None:
        return None
    if setup not in SETUPS:
        raise SessionError(f"{session_file}: setup must be eye-in-hand or eye-to-hand, got {setup!r}")
    return str(setup)


def resolve_image_name(images_dir: Path, name: str, where: str) -> Path:
    """The file an ``image`` entry of a pose file names, which must lie inside ``images_dir``.

    Raises
    ------
    SessionError
        The name is absolute, escapes the folder (``..``, links) or does not exist.
    """
    if not name or Path(name).is_absolute() or "\\" in name:
        raise SessionError(f"{where}: image name {name!r} must be a file name relative to {images_dir}")
    root = images_dir.resolve()
    candidate = (images_dir / name).resolve()
    if root != candidate.parent and root not in candidate.parents:
        raise SessionError(f"{where}: image name {name!r} points outside the images folder {images_dir}")
    problem = input_file_problem(candidate)
    if problem == "does not exist":
        raise SessionError(f"{where}: image {name!r} not found in {images_dir}")
    if problem is not None:
        raise SessionError(f"{where}: image {name!r} in {images_dir} {problem}")
    return candidate


@record
class SessionTimes:
    """Capture times recorded in session.yaml.

    Attributes
    ----------
    controller_s : (K,) controller (robot clock) time of each image, NaN where unknown.
    host_s : (K,) capture host time (Unix seconds) of each image, NaN where unknown.
    clock_offset_s : ``controller - host`` as the capture tool measured it, or None.
    """

    controller_s: Array
    host_s: Array
    clock_offset_s: float | None


def session_image_times(data: Mapping[str, object], names: Sequence[str], where: str) -> SessionTimes:
    """Image capture times from a decoded session.yaml.

    The keys read (all optional)::

        clock_offset_s: 1234.5          # controller_time = host_time + clock_offset_s
        images:                         # a mapping by file name ...
          000.png: {host_time_s: 1718000000.25, controller_time_s: 1010.125}
        samples:                        # ... or a list (what ``handeye capture`` writes)
          - {image: 000.png, host_time: 1718000000.25, controller_time: 1010.125}

    A list may be under ``images`` or ``samples``.

    ``controller_time_s`` (also ``controller_time``, ``robot_time_s``) is on the robot's
    clock, ``host_time_s`` (also ``host_time``, ``time_s``) on the capture host's; numbers
    are seconds, strings may be ISO 8601.

    Raises
    ------
    SessionError
        Malformed entries (the message names the file and the image).
    """
    controller = np.full(len(names), np.nan)
    host = np.full(len(names), np.nan)
    offset_raw = data.get("clock_offset_s")
    offset = None if offset_raw is None else session_time_s(offset_raw, f"{where}: clock_offset_s")
    key_name = "images" if data.get("images") is not None else "samples"
    entries = data.get(key_name)
    if entries is None:
        return SessionTimes(controller, host, offset)
    per_name: dict[str, Mapping[str, object]] = {}
    if isinstance(entries, Mapping):
        for key, value in entries.items():
            if not isinstance(value, Mapping):
                raise SessionError(
                    f"{where}: {key_name}.{key} must be a mapping with controller_time_s and/or host_time_s"
                )
            per_name[str(key)] = value
    elif isinstance(entries, list):
        for k, value in enumerate(entries):
            if not isinstance(value, Mapping) or "image" not in value:
                raise SessionError(f"{where}: {key_name}[{k}] must be a mapping with an image key and capture times")
            per_name[str(value["image"])] = value
    else:
        raise SessionError(f"{where}: {key_name} must be a mapping by file name or a list, "
                           f"got {type(entries).__name__}")
    index = {n: k for k, n in enumerate(names)}
    for name, entry in per_name.items():
        if name not in index:
            continue
        for keys, target in ((_CONTROLLER_KEYS, controller), (_HOST_KEYS, host)):
            key = next((k for k in keys if k in entry), None)
            if key is not None and entry[key] is not None:
                target[index[name]] = session_time_s(entry[key], f"{where}: {key_name}.{name}.{key}")
    return SessionTimes(controller, host, offset)


def session_time_s(value: object, where: str) -> float:
    """A time of session.yaml in seconds: a number, a string of seconds or ISO 8601, or a YAML date-time.

    Raises
    ------
    SessionError
        Anything else, or a time that is not finite (``where`` starts the message).
    """
    if isinstance(value, bool):
        raise SessionError(f"{where} must be a time in seconds, got {value!r}")
    if isinstance(value, (int, float)):
        if not math.isfinite(float(value)):
            raise SessionError(f"{where} must be finite, got {value!r}")
        return float(value)
    if isinstance(value, str):
        try:
            return float(parse_time_value(value))
        except ValueError as err:
            raise SessionError(f"{where}: {err}") from err
    # yaml.safe_load turns unquoted ISO date-times into datetime objects
    if isinstance(value, _dt.datetime):
        if value.tzinfo is None:
            value = value.replace(tzinfo=_dt.timezone.utc)
        return float(value.timestamp())
    raise SessionError(f"{where} must be a time in seconds or ISO 8601, got {value!r}")
