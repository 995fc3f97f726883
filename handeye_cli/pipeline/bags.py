"""A ROS bag becomes a session folder, so that one pipeline calibrates bags and sessions alike.

:func:`session_from_bag` reads a bag (:mod:`handeye_cli.io.bags`) and writes::

    OUT_DIR/
      images/frame_<stamp seconds>.png   one per image message, named by header.stamp
                                         (PNG, lossless; JPEG/PNG compressed images as they came)
      robot.csv        pose log ``time,x,y,z,qw,qx,qy,qz``: gripper2base on the bag's clock
                       (the tf chain base_frame <- tool_frame, or the PoseStamped samples);
                       from joint states: one row per image (see below)
      robot_description.urdf   the bag's URDF, when the poses came from joint states
      camera.yaml      from camera_info, when the bag has a calibrated one
      board.yaml       a copy of the board file, when one is given or lies beside the bag
      session.yaml     the bag, topics and frames; each image's ``controller_time`` (= its
                       stamp: images and tf share the bag's clock)

:func:`extracted_bag` does this in a temporary folder, which
:func:`handeye_cli.pipeline.session_input.open_session` opens as any session: robot poses
are matched to the images by time exactly as for recordings (interpolated at each image's
time, images taken while the arm moved left out, the clock offset applied).

Joint states instead of tf
--------------------------
A bag whose tf does not give the chain (a bag of ``/joint_states`` and the
``robot_description`` only, with no robot_state_publisher recorded) gives the poses from
the URDF's forward kinematics (:func:`handeye_cli.io.robot_model.robot_model_from_urdf`,
``base_frame`` -> ``tool_frame``, by default the URDF reader's ``base_link`` -> ``tool0``).
The choice (:func:`_pose_source`): ``pose_topic`` when given; else tf when the chain of
the frames (given, or the URDF reader's defaults when the bag has joint states) is in tf
and moves; else the joint states, which ``joint_state_topic`` also chooses outright. Each
joint of the URDF chain is matched to the JointState's joint of the same **name** (never by
position; other joints are ignored) and interpolated linearly at each image's stamp
between the two joint states around it, which must be at most
:data:`MAX_JOINT_STATE_GAP_S` apart: a driver publishes at 100-500 Hz, so at a dwell the
two are equal and in slow motion the error is second order in the interval (the nearest
sample's is first order). Images taken while the TCP moved faster than the default
still-frame limit (:class:`~handeye_cli.core.still.SpeedLimit`) are left out, as the
session opener leaves them out of a pose log. ``robot.csv`` is then per image::

    image,x,y,z,rx,ry,rz,controller_time,host_time,q_base_rad,...,q_wrist3_rad

the pose columns the URDF's ``tcp2base(q)`` (base frame, metres, rotation vector), the
joint columns ``q`` (radians, the URDF chain's order, base joint first), every number
exact; with ``robot_description.urdf`` beside it a joint-space solve can read it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import DataError, HandEyeError, Metavar, SessionError, UsageError, option
from handeye_cli.core.geometry import pose_rotvec_from_transform
from handeye_cli.core.records import record
from handeye_cli.core.still import DEFAULT_WINDOW_S
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text, input_file_problem
from handeye_cli.io.bags import (
    CAMERA_INFO_TYPE,
    IMAGE_TYPES,
    JOINT_STATE_TYPE,
    JOINT_STATES_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    STRING_TYPE,
    BagImage,
    BagReader,
    is_bag,
)
from handeye_cli.io.poses import format_pose_log, format_robot_csv
from handeye_cli.io.tables import shortened
from handeye_cli.pipeline.bag_options import BagOptions, check_bag_arguments  # noqa: F401 - re-exported: a bag's options

if TYPE_CHECKING:
    from handeye_cli.core.kinematics import RobotModel
    from handeye_cli.core.timesync import PoseTrack

Array = NDArray[np.float64]

#: The longest interval between the two joint states around an image's stamp, seconds (a
#: driver publishes every 2-10 ms; 0.1 s is ten messages lost at 100 Hz).
MAX_JOINT_STATE_GAP_S = 0.1
#: The name of the bag's URDF in the session folder.
ROBOT_DESCRIPTION_FILE = "robot_description.urdf"


@record
class BagSession:
    """What :func:`session_from_bag` wrote.

    Attributes
    ----------
    root : the session folder.
    bag : the bag it came from.
    images : number of images written.
    board_file : the copy of the board file, or None.
    camera_file : camera.yaml from camera_info, or None.
    robot_model_file : robot_description.urdf when the poses came from joint states, else None.
    notes : lines for the user (topics and frames read, what was left out).
    """

    root: Path
    bag: Path
    images: int
    board_file: Path | None
    camera_file: Path | None
    robot_model_file: Path | None = None
    notes: list[str] = field(default_factory=list)

    def name_the_bag(self, text: str) -> str:
        """``text`` with the session's files named as parts of the bag (the folder may be temporary)."""
        for inner, outer in ((self.root / "robot.csv", f"{self.bag} (robot poses)"),
                             (self.root / "session.yaml", f"{self.bag} (image stamps)"),
                             (self.root / ROBOT_DESCRIPTION_FILE, f"{self.bag} (robot_description)"),
                             (self.root / "images", f"{self.bag} (images)"), (self.root, str(self.bag))):
            text = text.replace(str(inner), outer)
        return text


def find_bag_board(bag: str | os.PathLike[str], board: str | os.PathLike[str] | None) -> Path:
    """The board file: ``board``, else ``board.yaml`` in a bag folder or beside the bag.

    Raises
    ------
    UsageError
        ``board`` is not a readable file.
    SessionError
        No board file.
    """
    if board is not None:
        problem = input_file_problem(board)
        if problem is not None:
            raise UsageError(f"board file {board} {problem}")
        return Path(board)
    p = Path(bag)
    for folder in ([p] if p.is_dir() else []) + [p.parent]:
        if input_file_problem(folder / "board.yaml") is None:
            return folder / "board.yaml"
    raise SessionError(
        f"no board.yaml beside {p}: describe the target in a board file and pass {option('board', Metavar('FILE'))}"
    )


def default_bag_output(bag: str | os.PathLike[str]) -> Path:
    """Where ``handeye solve BAG`` writes by default: ``<bag name without suffix>.handeye.yaml`` beside it."""
    p = Path(bag)
    stem = p.name if p.is_dir() else p.stem
    return p.parent / f"{stem}.handeye.yaml"


def _image_topic(reader: BagReader, options: BagOptions) -> str:
    if options.image_topic is not None:
        return options.image_topic
    topics = reader.topics_of(IMAGE_TYPES)
    if len(topics) == 1:
        return topics[0]
    listed = ", ".join(topics) if topics else "none"
    raise UsageError(f"{reader.path}: give {option('image_topic')}; the image topics in the bag are: {listed}")


def _camera_info_topic(reader: BagReader, options: BagOptions, image_topic: str) -> str | None:
    if options.camera_info_topic is not None:
        return options.camera_info_topic
    topics = reader.topics_of((CAMERA_INFO_TYPE,))
    beside = image_topic.rsplit("/", 1)[0] + "/camera_info"
    if beside in topics:
        return beside
    return topics[0] if len(topics) == 1 else None


@record
class _JointSource:
    """Joint states and the URDF they turn into poses (what :func:`_pose_source` chose)."""

    topic: str
    description_topic: str
    urdf_text: str
    model: RobotModel
    series: dict[str, tuple[Array, Array]]
    why: str


def _joint_topics(reader: BagReader, options: BagOptions) -> tuple[str, str] | None:
    """The JointState and robot_description topics, or None when the bag lacks either (unless asked for)."""
    topics = reader.topics()
    joints = options.joint_state_topic
    if joints is None:
        of_type = reader.topics_of((JOINT_STATE_TYPE,))
        joints = JOINT_STATES_TOPIC if JOINT_STATES_TOPIC in of_type else (of_type[0] if len(of_type) == 1 else None)
    descriptions = [t for t in reader.topics_of((STRING_TYPE,)) if t.endswith("robot_description")]
    description = ROBOT_DESCRIPTION_TOPIC if topics.get(ROBOT_DESCRIPTION_TOPIC) == STRING_TYPE else (
        descriptions[0] if len(descriptions) == 1 else None)
    if options.joint_state_topic is not None and description is None:
        raise DataError(f"{reader.path} has no robot_description (a std_msgs/String topic {ROBOT_DESCRIPTION_TOPIC}): "
                        f"joint states give no poses without the robot's URDF; record it with the joint states")
    if joints is None or description is None:
        return None
    return joints, description


def _pose_source(reader: BagReader, options: BagOptions) -> tuple[PoseTrack, str] | _JointSource:
    """Where the robot poses come from: ``pose_topic``, else tf when it gives the chain, else the joint states."""
    from handeye_cli.io.robot_model import DEFAULT_BASE_FRAME, DEFAULT_TOOL_FRAMES, robot_model_from_urdf
    if options.pose_topic is not None:
        if options.base_frame is not None or options.tool_frame is not None or options.joint_state_topic is not None:
            raise UsageError(
                f"{option('pose_topic')} and {option('base_frame')}/{option('tool_frame')} or "
                f"{option('joint_state_topic')} are two robot pose sources: give one"
            )
        return reader.pose_track(options.pose_topic), f"{options.pose_topic} (PoseStamped)"
    joints = _joint_topics(reader, options)
    why = f"{option('joint_state_topic')} given"
    if options.joint_state_topic is None:
        base, tool = options.base_frame, options.tool_frame
        if joints is not None:  # the URDF reader's defaults (its first tool frame that tf has)
            frames = reader.tf_tree().frames()
            base = base or DEFAULT_BASE_FRAME
            tool = tool or next((f for f in DEFAULT_TOOL_FRAMES if f in frames), DEFAULT_TOOL_FRAMES[0])
        if base is None or tool is None:
            frames = reader.tf_tree().frames()
            pose_topics = reader.topics_of(("geometry_msgs/msg/PoseStamped",))
            raise UsageError(
                f"{reader.path}: give {option('base_frame')} and {option('tool_frame')} (the frames in /tf and "
                f"/tf_static: {', '.join(frames) or 'none'}) or {option('pose_topic')} "
                f"(PoseStamped topics: {', '.join(pose_topics) or 'none'}), or record {JOINT_STATES_TOPIC} and "
                f"{ROBOT_DESCRIPTION_TOPIC}"
            )
        try:
            track, chain = reader.tf_track(base, tool)
            return track, f"tf {' -> '.join(chain)}"
        except DataError:
            if joints is None:
                raise
        why = f"tf has no moving chain {base} -> {tool}"
    assert joints is not None  # _joint_topics refuses a joint_state_topic without a robot_description
    topic, description_topic = joints
    text = reader.robot_description(description_topic)
    model = robot_model_from_urdf(text, f"{reader.path}: {description_topic}", base_frame=options.base_frame,
                                  tool_frame=options.tool_frame)
    series = reader.joint_states(topic)
    names = model.chain.joint_names
    missing = [n for n in names if n not in series]
    if missing:
        raise DataError(
            f"{reader.path}: {topic} has no joint state of {shortened(', '.join(missing), 200)} (the URDF chain "
            f"{model.name.split(': ', 1)[-1]} turns {', '.join(names)}; the joint states name "
            f"{shortened(', '.join(sorted(series)), 200) or 'no joint'}): the joint states are not of the "
            "robot_description's robot"
        )
    return _JointSource(topic, description_topic, text, model, series, why)


def _joints_at(source: _JointSource, stamps_s: Array, where: str) -> Array:
    """(N, 6) the chain's joint angles at ``stamps_s`` (N,), each interpolated linearly between its two samples.

    Raises
    ------
    DataError
        A stamp without a joint state of some joint at it, or within :data:`MAX_JOINT_STATE_GAP_S`
        on both sides.
    """
    names = source.model.chain.joint_names
    q = np.empty((len(stamps_s), len(names)))
    for j, name in enumerate(names):
        times, values = source.series[name]
        right = np.clip(np.searchsorted(times, stamps_s, side="left"), 0, len(times) - 1)
        left = np.clip(right - 1, 0, len(times) - 1)
        exact = times[right] == stamps_s
        near = ((times[left] <= stamps_s) & (stamps_s <= times[right])
                & (times[right] - times[left] <= MAX_JOINT_STATE_GAP_S))
        bad = np.flatnonzero(~(exact | near))
        if bad.size:
            stamp = float(stamps_s[bad[0]])
            raise DataError(
                f"{where} at {stamp:.9f} s has no joint state of {name!r} within {MAX_JOINT_STATE_GAP_S:g} s on both "
                f"sides ({source.topic} holds it from {times[0]:.3f} to {times[-1]:.3f} s, {len(times)} samples; "
                f"{bad.size} of the {len(stamps_s)} images lack one): record the joint states all the while the "
                "images are taken"
            )
        q[:, j] = np.interp(stamps_s, times, values)
    return q


def _still_images(source: _JointSource, names: list[str], stamps_s: Array) -> dict[str, str]:
    """The images taken while the TCP moved faster than the default still-frame limit, and why."""
    from handeye_cli.core.timesync import PoseTrack, match_images_to_track  # not at import: bags of joint states

    chain = source.model.chain.joint_names
    times = np.unique(np.concatenate([source.series[n][0] for n in chain]))
    reach = DEFAULT_WINDOW_S + MAX_JOINT_STATE_GAP_S
    near = np.zeros(len(times), dtype=bool)
    for lo, hi in zip(np.searchsorted(times, stamps_s - reach), np.searchsorted(times, stamps_s + reach, side="right")):
        near[lo:hi] = True
    start = max(float(source.series[n][0][0]) for n in chain)
    end = min(float(source.series[n][0][-1]) for n in chain)
    times = times[near & (times >= start) & (times <= end)]
    if len(times) < 2:
        return {}
    q = np.stack([np.interp(times, *source.series[n]) for n in chain], axis=1)
    track = PoseTrack(times, source.model.tcp2base(q))
    skipped = match_images_to_track(track, names, stamps_s, 0.0).skipped
    return {name: why for name, why in skipped.items() if why.startswith("taken while the arm moved")}


def _joint_robot_csv(source: _JointSource, entries: list[dict[str, object]],
                     where: str) -> tuple[str, dict[str, str]]:
    """The per-image robot.csv of the images in ``entries`` (module docstring), and the images left out."""
    names = [str(e["image"]) for e in entries]
    stamps = np.array([float(e["controller_time"]) for e in entries])  # type: ignore[arg-type]
    q = _joints_at(source, stamps, where)
    moving = _still_images(source, names, stamps)
    keep = [k for k, name in enumerate(names) if name not in moving]
    poses = pose_rotvec_from_transform(source.model.tcp2base(q[keep])) if keep else np.zeros((0, 6))
    text = format_robot_csv([names[k] for k in keep], poses, [(float(stamps[k]), None) for k in keep], decimals=None,
                            joints_rad=[q[k] for k in keep])
    return text, moving


def _write_image(path: Path, image: BagImage) -> None:
    if image.encoded is not None or image.pixels is None:
        atomic_write_bytes(path, image.encoded or b"")
        return
    import cv2

    ok, buf = cv2.imencode(".png", image.pixels)
    if not ok:  # pragma: no cover - PNG encodes any uint8/uint16 image
        raise SessionError(f"cannot encode {path.name} as PNG")
    atomic_write_bytes(path, buf.tobytes())


def session_from_bag(bag: str | os.PathLike[str], options: BagOptions | None, out_dir: str | os.PathLike[str], *,
                     board: str | os.PathLike[str] | None = None, setup: str | None = None) -> BagSession:
    """Write a session folder from a ROS bag (the layout in the module docstring).

    Parameters
    ----------
    bag : a ``.bag``, ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder.
    options : topics and frames (see :class:`BagOptions`).
    out_dir : a new or empty folder.
    board : the board file copied in (None: ``board.yaml`` beside the bag, if any).
    setup : recorded in session.yaml when given (``eye-in-hand`` or ``eye-to-hand``).

    Raises
    ------
    MissingExtraError
        rosbags (the ``ros`` extra) is not installed.
    UsageError
        No such topic or frame option fits (the message lists what the bag holds).
    DataError
        The bag cannot be read, the frames are not connected, no images; with joint states
        (module docstring): a robot_description that is not a URDF of a 6-joint chain, joint
        states that lack a joint of the chain or are malformed, an image without joint states
        around its stamp. Nothing is written then (the folder is staged).
    """
    opts = options or BagOptions()
    bag_path = Path(bag)
    if not is_bag(bag_path):
        raise UsageError(f"{bag_path} is not a ROS bag (a .bag, .db3 or .mcap file, or a folder with metadata.yaml)")
    root = Path(out_dir)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise UsageError(f"{root} must be a new or empty folder")
    try:
        board_file: Path | None = find_bag_board(bag_path, board)
    except SessionError:
        board_file = None
    from handeye_cli.io.session_writer import write_bag_session_file
    from handeye_cli.pipeline.simulate import staged_folder  # not at import: it loads OpenCV

    notes: list[str] = []
    with staged_folder(root) as staging, BagReader(bag_path) as reader:
        image_topic = _image_topic(reader, opts)
        reader.check_image_topic(image_topic)  # before the poses are read
        source = _pose_source(reader, opts)
        info_topic = _camera_info_topic(reader, opts, image_topic)
        camera = reader.camera_info(info_topic) if info_topic is not None else None
        (staging / "images").mkdir()
        entries: list[dict[str, object]] = []
        duplicates = 0
        for image in reader.images(image_topic):
            name = f"frame_{image.stamp_s:.9f}{image.suffix}"
            if (staging / "images" / name).exists():
                duplicates += 1
                continue
            _write_image(staging / "images" / name, image)
            entries.append({"image": name, "controller_time": image.stamp_s})
        if not entries:
            raise SessionError(f"{bag_path}: no messages on {image_topic}")
        robot_model_file = None
        if isinstance(source, _JointSource):
            text, moving = _joint_robot_csv(source, entries, f"{bag_path}: the image on {image_topic}")
            if len(moving) == len(entries):
                first = next(iter(moving.items()))
                raise SessionError(f"{bag_path}: every image on {image_topic} was taken while the arm moved "
                                   f"({first[0]}: {first[1]})")
            for name in moving:
                (staging / "images" / name).unlink()
            entries = [e for e in entries if e["image"] not in moving]
            atomic_write_text(staging / "robot.csv", text)
            atomic_write_text(staging / ROBOT_DESCRIPTION_FILE, source.urdf_text)
            robot_model_file = root / ROBOT_DESCRIPTION_FILE
            chain = source.model.chain.joint_names
            described = (f"{source.topic} (JointState) through the URDF on {source.description_topic}, "
                         f"{source.model.name.split(': ', 1)[-1]}")
            samples = min(len(source.series[n][0]) for n in chain)
            notes.append(f"{bag_path}: {len(entries)} images from {image_topic}, robot poses from {described}: "
                         f"{source.why}; joints {', '.join(chain)} matched by name, interpolated linearly at each "
                         f"image's stamp ({samples} joint states)")
            if moving:
                notes.append(f"{bag_path}: {len(moving)} images on {image_topic} taken while the arm moved were "
                             f"left out")
        else:
            track, described = source
            atomic_write_text(staging / "robot.csv", format_pose_log(track.times_s, track.gripper2base))
            notes.append(f"{bag_path}: {len(entries)} images from {image_topic}, robot poses from {described} "
                         f"({len(track.times_s)} samples, {track.span_s[1] - track.span_s[0]:.1f} s)")
        if duplicates:
            notes.append(f"{bag_path}: {duplicates} images on {image_topic} repeated a stamp and were left out")
        camera_file = None
        if camera is not None:
            from handeye_cli.io.camera_file import write_camera

            camera_file = root / "camera.yaml"
            write_camera(staging / "camera.yaml", camera)
            notes.append(f"{bag_path}: intrinsics from {info_topic}")
        elif info_topic is not None:
            notes.append(f"{bag_path}: {info_topic} holds no calibration (K is zero)")
        copied = None
        if board_file is not None:
            copied = root / "board.yaml"
            atomic_write_bytes(staging / "board.yaml", board_file.read_bytes())
        write_bag_session_file(staging, bag_path, image_topic, described, setup, entries)
    return BagSession(root, bag_path, len(entries), copied, camera_file, robot_model_file, notes)


@contextmanager
def extracted_bag(bag: str | os.PathLike[str], options: BagOptions | None, *,
                  board: str | os.PathLike[str] | None = None, setup: str | None = None) -> Iterator[BagSession]:
    """:func:`session_from_bag` into a temporary folder, removed on exit; the board file is required.

    Raises
    ------
    SessionError
        No ``board`` and no board.yaml beside the bag; else as :func:`session_from_bag`.
    """
    board_file = find_bag_board(bag, board)
    with tempfile.TemporaryDirectory(prefix="handeye-bag-") as tmp:
        session = session_from_bag(bag, options, Path(tmp) / "session", board=board_file, setup=setup)
        try:
            yield session
        except HandEyeError as err:  # name the bag, not the folder about to be removed
            if len(err.args) == 1 and isinstance(err.args[0], str):
                err.args = (session.name_the_bag(err.args[0]),)
            raise
