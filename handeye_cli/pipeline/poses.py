"""Robot poses matched to images: one pose per image, from whatever pose file the user has.

:func:`load_poses_for_images` reads the pose file (:mod:`handeye_cli.io.poses`,
:mod:`handeye_cli.io.recordings`) with the pose-source options (:class:`PoseSourceOptions`)
and decides which pose belongs to which image:

* a per-image table (an ``image`` column, or neither image nor time column: rows in
  natural file order) is used row by row, as ``robot.csv`` always was;
* a recording (ur_rtde, record.py text or binary) or a pose log with a time column is
  matched by time (:mod:`handeye_cli.core.timesync`): image times from the
  ``image_time_regex``, else from session.yaml (``controller_time`` = the robot clock;
  ``host_time`` with ``clock_offset_s``), else the files' modification times
  (unreliable); the clock offset from ``time_offset`` (seconds, or ``"auto"``: estimated
  from the board poses of :func:`board_poses_from_detection`), else from session.yaml,
  else 0 when the image times fall inside the recording, else an error that asks for it.
  Images taken while the arm moved faster than ``max_speed`` are left out and named.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import DataError, DetectionError, Metavar, SessionError, UsageError, option
from handeye_cli.core.limits import is_real_number
from handeye_cli.core.records import record
from handeye_cli.core.still import DEFAULT_WINDOW_S, MAX_WINDOW_S, SpeedLimit
from handeye_cli.io.poses import RobotPoses, read_pose_table
from handeye_cli.io.recordings import PoseRecording, read_recording, recording_from_table, sniff_recording
from handeye_cli.io.session import resolve_image_name, session_image_times
from handeye_cli.io.timestamps import compile_image_time_regex, image_times_from_regex

if TYPE_CHECKING:
    from handeye_cli.core.timesync import OffsetEstimate

Array = NDArray[np.float64]


BoardPoses = Mapping[str, Array] | Callable[[list[Path]], Mapping[str, Array]]


POSE_FORMATS = ("auto", "csv", "ur-rtde", "record")


@record
class PoseSourceOptions:
    """How to read robot poses and match them to images (the command-line options).

    Attributes
    ----------
    pose_format : ``auto``, ``csv``, ``ur-rtde`` or ``record`` (text or binary).
    pose_field : recordings: ``actual_TCP_pose`` or ``target_TCP_pose`` (None: actual).
    euler : Euler sequence for plain CSV Euler angles (``xyz`` extrinsic, ``XYZ`` intrinsic).
    pose_units : ``m`` or ``mm`` (plain CSV).
    angle_units : ``rad`` or ``deg`` (plain CSV).
    image_time_regex : regex with a named group ``t`` giving each image's time.
    time_offset : seconds (``t_robot = t_image + offset``), ``"auto"``, or None (session.yaml / 0).
    max_speed : images taken while the TCP moved faster are left out.
    window_s : half-width of the time window around an image that must be still.
    """

    pose_format: str = "auto"
    pose_field: str | None = None
    euler: str | None = None
    pose_units: str = "m"
    angle_units: str = "rad"
    image_time_regex: str | None = None
    time_offset: float | str | None = None
    max_speed: SpeedLimit = field(default_factory=SpeedLimit)
    window_s: float = DEFAULT_WINDOW_S


def parse_time_offset(text: str | None) -> float | str | None:
    """``"auto"``, seconds as a float, or None; raises ValueError otherwise."""
    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


def parse_max_speed(text: str | None) -> SpeedLimit:
    """``"5"`` (mm/s), ``"5,1"`` (mm/s, deg/s) or ``"none"``; raises ValueError otherwise."""
    if text is None:
        return SpeedLimit()
    if text.strip().lower() in ("none", "off", "inf"):
        return SpeedLimit(math.inf, math.inf)
    parts = [p.strip() for p in text.split(",")]
    if len(parts) > 2 or not parts[0]:
        raise ValueError("expected MM_PER_S[,DEG_PER_S]")
    lin_mm = float(parts[0])
    ang_deg = float(parts[1]) if len(parts) == 2 else math.degrees(SpeedLimit().angular_rad_s)
    if not (lin_mm > 0 and ang_deg > 0):
        raise ValueError("speeds must be positive")
    return SpeedLimit(lin_mm / 1000.0, math.radians(ang_deg))


def _coerce(options: PoseSourceOptions | Mapping[str, Any] | None) -> PoseSourceOptions:
    if options is None:
        return PoseSourceOptions()
    if isinstance(options, PoseSourceOptions):
        return options
    values = dict(options)
    if isinstance(values.get("time_offset"), str):
        values["time_offset"] = parse_time_offset(values["time_offset"])
    if values.get("max_speed") is None or isinstance(values.get("max_speed"), str):
        values["max_speed"] = parse_max_speed(values.get("max_speed"))
    return PoseSourceOptions(**values)


def check_time_options(opts: PoseSourceOptions) -> None:
    """Refuse time options that no pose file could use, whatever the pose file (as ``image_time_regex``).

    ``time_offset`` seconds (finite), ``"auto"`` or None; ``window_s`` above 0 and at most
    :data:`~handeye_cli.core.still.MAX_WINDOW_S`; ``max_speed`` a
    :class:`~handeye_cli.core.still.SpeedLimit` of speeds above 0 (``inf``: no limit).

    Raises
    ------
    UsageError
        Naming the setting and the value given.
    """
    offset = opts.time_offset
    if not (offset is None or offset == "auto" or (is_real_number(offset) and math.isfinite(offset))):
        raise UsageError(f"{option('time_offset')} must be the clock offset in seconds (a finite number) "
                         f"or {option('time_offset', 'auto')}, got {offset!r}")
    if not (is_real_number(opts.window_s) and 0.0 < opts.window_s <= MAX_WINDOW_S):
        # no flag sets it: named as the Python API's field
        raise UsageError(f"PoseSourceOptions.window_s, the half-width of the still window around an image, must be "
                         f"seconds above 0 and at most {MAX_WINDOW_S:g}, got {opts.window_s!r}")
    speed = opts.max_speed
    speeds = (speed.linear_m_s, speed.angular_rad_s) if isinstance(speed, SpeedLimit) else ()
    if not (speeds and all(is_real_number(v) and v > 0 for v in speeds)):
        raise UsageError(f"{option('max_speed')} must be a speed limit whose two speeds are above 0 (inf: no limit), "
                         f"got {speed!r}")


def load_poses_for_images(images: Sequence[Path], pose_path: Path, session_file: Path | None,
                          options: PoseSourceOptions | Mapping[str, Any] | None = None,
                          board_poses_fn: BoardPoses | None = None) -> tuple[RobotPoses, list[str], dict[str, str]]:
    """One robot pose per image, from whatever pose file the user has.

    Parameters
    ----------
    images : the image files (in natural file-name order, as ``list_images`` gives).
    pose_path : per-image CSV, pose log with a time column, or RTDE recording.
    session_file : session.yaml (capture times, clock offset) or None.
    options : the pose-source options (or a mapping of their fields).
    board_poses_fn : only for ``--time-offset auto``: the board pose ``target2cam``
        (4, 4) per image name, as a mapping or a callable taking the image paths.

    Returns
    -------
    poses : ``RobotPoses`` with ``image_names`` set, one per usable image, in the order
        of ``images``; ``gripper2base`` (K, 4, 4), base -> TCP.
    notes : lines for the user (what was read, image times, clock offset, ...).
    skipped : image name -> why it got no pose (moving, outside the recording, no time, ...).

    Raises
    ------
    UsageError
        Contradicting options (exit status 2).
    DataError
        Bad files, or no image got a pose (exit status 1).
    """
    opts = _coerce(options)
    check_time_options(opts)  # refused even where the pose file does not need them
    if opts.image_time_regex is not None:
        compile_image_time_regex(opts.image_time_regex)
    images = [Path(p) for p in images]
    notes: list[str] = []
    fmt = opts.pose_format
    if fmt not in POSE_FORMATS:
        raise UsageError(f"{option('pose_format')} must be one of {', '.join(POSE_FORMATS)}, got {fmt!r}")
    if fmt == "auto":
        fmt = "recording" if sniff_recording(pose_path) else "csv"
    recording: PoseRecording
    if fmt in ("ur-rtde", "record", "recording"):
        if opts.euler is not None or opts.pose_units != "m" or opts.angle_units != "rad":
            raise UsageError(
                f"{option('euler')}, {option('pose_units')} and {option('angle_units')} apply to plain CSV pose "
                "files; RTDE recordings are always metres and rotation vectors"
            )
        recording = read_recording(pose_path, opts.pose_field or "actual_TCP_pose",
                                   "auto" if fmt == "recording" else fmt)
        notes.append(recording.summary())
        if recording.mixed_rows:
            notes.append(
                f"{pose_path}: {recording.mixed_rows} repeated rows differed from the first row of their timestamp "
                "(written while a new package arrived); the first was kept"
            )
        notes += recording.notes
    else:
        if opts.pose_field is not None:
            raise UsageError(f"{option('pose_field')} applies to RTDE recordings; this pose file is a plain CSV")
        table = read_pose_table(pose_path, euler=opts.euler, pose_units=opts.pose_units, angle_units=opts.angle_units)
        notes += table.notes
        if table.image_names is not None or table.times_s is None:
            if opts.image_time_regex is not None or opts.time_offset is not None:
                notes.append(f"{pose_path} has one pose per image: {option('image_time_regex')} and "
                             f"{option('time_offset')} are not used")
            return poses_per_image(table.robot_poses(), images, notes)
        recording = recording_from_table(str(pose_path), table.times_s, table.gripper2base, table.lines)
        notes.append(f"{pose_path}: pose log with a time column, {len(recording.track.times_s)} samples "
                     f"({table.rotation_format}); matched to images by time")
    return _by_time(recording, images, session_file, opts, board_poses_fn, notes)


def poses_per_image(poses: RobotPoses, images: list[Path],
                    notes: list[str]) -> tuple[RobotPoses, list[str], dict[str, str]]:
    """A per-image pose table's rows matched to ``images``: by its image names, else row k to image k.

    Returns what :func:`load_poses_for_images` returns (``notes`` passed on); images without
    a row are skipped with the reason.

    Raises
    ------
    SessionError
        No image names and a row count other than the image count; a name that is no
        image file of the folder (or outside it).
    """
    names = [p.name for p in images]
    folder = images[0].parent if images else Path(".")
    if poses.image_names is None:
        if len(names) != len(poses.gripper2base):
            raise SessionError(
                f"{len(names)} images in {folder} but {len(poses.gripper2base)} poses in {poses.source}: "
                "add an 'image' column to the pose file to say which pose belongs to which image"
            )
        return replace(poses, image_names=names), notes, {}
    row_of = {name: k for k, name in enumerate(poses.image_names)}
    present = set(names)
    for name, line in zip(poses.image_names, poses.lines):
        # untrusted names: must be plain files inside the images folder
        resolve_image_name(folder, name, f"{poses.source}:{line}")
        if name not in present:
            raise SessionError(f"{poses.source}:{line}: image {name!r} is not an image file in {folder}")
    keep = [n for n in names if n in row_of]
    skipped = {n: f"no row in {Path(poses.source).name}" for n in names if n not in row_of}
    idx = [row_of[n] for n in keep]
    return (
        RobotPoses(poses.gripper2base[idx], keep, poses.source, [poses.lines[k] for k in idx],
                   None if poses.pose_vectors is None else poses.pose_vectors[idx]),
        notes,
        skipped,
    )


def _image_times(images: list[Path], session_file: Path | None, opts: PoseSourceOptions,
                 notes: list[str]) -> tuple[Array, float | None, str]:
    """(image times (K,), offset known from the source or None, description)."""
    from handeye_cli.io.yamlio import load_yaml_mapping

    names = [p.name for p in images]
    session = None
    if session_file is not None and Path(session_file).is_file():
        data = load_yaml_mapping(session_file, "session", SessionError)
        session = session_image_times(data, names, str(session_file))
    if opts.image_time_regex is not None:
        times, unmatched = image_times_from_regex(names, opts.image_time_regex)
        if unmatched:
            notes.append(f"{len(unmatched)} image names do not match {option('image_time_regex')} "
                         f"(e.g. {unmatched[0]})")
        return times, None, f"file names ({option('image_time_regex')})"
    if session is not None and np.isfinite(session.controller_s).any():
        return session.controller_s, 0.0, f"{session_file} (controller_time, the robot clock)"
    if session is not None and np.isfinite(session.host_s).any():
        return session.host_s, session.clock_offset_s, f"{session_file} (host_time)"
    times = np.array([p.stat().st_mtime for p in images], dtype=float)
    if len(times) > 1 and np.ptp(times) == 0:
        raise DataError(
            f"no capture times: no {option('image_time_regex')}, no times in session.yaml, and every image in "
            f"{images[0].parent} has the same modification time: give {option('image_time_regex')}"
        )
    notes.append("image times from file modification times: UNRELIABLE (copying or syncing files changes them); "
                 f"prefer {option('image_time_regex')} or session.yaml capture times")
    return times, None, "file modification times"


def _board_poses(board_poses_fn: BoardPoses | None, images: list[Path]) -> Mapping[str, Array]:
    if board_poses_fn is None:
        raise UsageError(
            f"{option('time_offset', 'auto')} needs the board poses found in the images, and none were given: "
            f"give {option('time_offset', Metavar('SECONDS'))}"
        )
    if callable(board_poses_fn):
        return board_poses_fn(images)
    return board_poses_fn


def _by_time(recording: PoseRecording, images: list[Path], session_file: Path | None, opts: PoseSourceOptions,
             board_poses_fn: BoardPoses | None, notes: list[str]) -> tuple[RobotPoses, list[str], dict[str, str]]:
    track = recording.track
    names = [p.name for p in images]
    times, known_offset, described = _image_times(images, session_file, opts, notes)
    notes.append(f"image times from {described}")
    if opts.time_offset == "auto":
        t2c = _board_poses(board_poses_fn, images)
        use = [k for k, n in enumerate(names) if n in t2c and np.isfinite(times[k])]
        from handeye_cli.core.timesync import estimate_clock_offset  # not at import: pose logs only

        estimate = estimate_clock_offset(
            track,
            times[use],
            np.array([np.asarray(t2c[names[k]], dtype=float) for k in use]).reshape(-1, 4, 4),
            limit=opts.max_speed if math.isfinite(opts.max_speed.linear_m_s) else SpeedLimit(),
            window_s=opts.window_s,
        )
        offset = estimate.offset_s
        notes.append(_estimate_note(estimate))
    elif opts.time_offset is not None:
        offset = float(opts.time_offset)
        notes.append(f"clock offset {offset:+.4f} s ({option('time_offset')}): t_robot = t_image + offset")
    elif known_offset is not None:
        offset = known_offset
        if offset != 0.0:
            notes.append(f"clock offset {offset:+.4f} s from {session_file} (clock_offset_s)")
    else:
        offset = 0.0
        finite = times[np.isfinite(times)]
        t0, t1 = track.span_s
        if finite.size and not np.any((finite >= t0) & (finite <= t1)):
            raise DataError(
                f"the image times ({finite.min():.3f}..{finite.max():.3f} s, from {described}) lie outside the "
                f"robot recording ({t0:.3f}..{t1:.3f} s): the clocks differ; give "
                f"{option('time_offset', Metavar('SECONDS'))} "
                f"(t_robot = t_image + SECONDS) or {option('time_offset', 'auto')}"
            )
    from handeye_cli.core.timesync import match_images_to_track  # not at import: pose logs only

    match = match_images_to_track(track, names, times, offset, opts.max_speed, opts.window_s)
    skipped = dict(match.skipped)
    moving = [n for n, r in skipped.items() if r.startswith("taken while the arm moved")]
    if moving:
        notes.append(
            f"{len(moving)} image(s) taken while the arm moved faster than {opts.max_speed.describe()} left out "
            f"({', '.join(moving[:5])}{', ...' if len(moving) > 5 else ''}); {option('max_speed')} changes the limit"
        )
    if not match.names:
        reasons = Counter(r.split(" (")[0].split(":")[0] for r in skipped.values()).most_common(2)
        advice = (
            f"the arm never moved slower than {opts.max_speed.describe()} at an image: for a video of a moving "
            f"arm raise {option('max_speed')} (e.g. 50) or give {option('max_speed', Metavar('none'))}"
            if moving and len(moving) * 2 >= len(skipped) else f"check the image times and {option('time_offset')}"
        )
        raise DataError(f"no image got a robot pose from {recording.source}: "
                        + "; ".join(f"{count} {reason}" for reason, count in reasons)
                        + f": {advice}")
    poses = RobotPoses(match.gripper2base, match.names, recording.source, match.lines)
    return poses, notes, skipped


def _estimate_note(estimate: OffsetEstimate) -> str:
    text = (f"clock offset estimated ({estimate.method}): {estimate.offset_s:+.4f} s, equally good "
            f"{estimate.low_s:+.4f}..{estimate.high_s:+.4f} s, confidence {estimate.confidence:.2f}; {estimate.detail}")
    if estimate.confidence < 0.5:
        text += f"; DOUBTFUL: check it, or give {option('time_offset', Metavar('SECONDS'))}"
    return text


def board_poses_from_detection(board: Any, camera: Any | None, jobs: int | None = None,
                               keep: dict[str, Any] | None = None) -> Callable[[list[Path]], dict[str, Array]]:
    """A ``board_poses_fn`` for :func:`load_poses_for_images`: detect the board, PnP per image.

    ``camera`` None calibrates the intrinsics from the same images first (as ``solve``
    does). Images without a usable board are left out of the mapping. ``keep``, when
    given, receives each image's :class:`handeye_cli.core.model.DetectionOutcome` by file
    name, for :func:`handeye_cli.pipeline.observe.gather_observations` to reuse (no second detection).
    """

    def compute(paths: list[Path]) -> dict[str, Array]:
        from handeye_cli.vision.detect import detect_images, estimate_target2cam
        from handeye_cli.vision.intrinsics import calibrate_detections

        outcomes = detect_images(paths, board, jobs=jobs)
        if keep is not None:
            keep.update({Path(p).name: o for p, o in zip(paths, outcomes)})
        found = [o.detection for o in outcomes if o.detection is not None]
        cam = camera
        if cam is None:
            sizes = {d.image_size for d in found}
            if len(sizes) != 1:
                return {}
            try:
                cam = calibrate_detections(found, sizes.pop(), board=board).camera
            except DetectionError:
                return {}
        out: dict[str, Array] = {}
        for det in found:
            try:
                out[det.image], _ = estimate_target2cam(det, cam)
            except ValueError:
                continue
        return out

    return compute
