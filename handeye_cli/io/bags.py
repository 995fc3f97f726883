"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 ``.db3`` and MCAP ``.mcap``): images, camera_info, robot poses.

Read with `rosbags <https://gitlab.com/ternaris/rosbags>`_ (pure Python), the optional
extra ``ros`` (``pip install 'handeye-cli[ros]'``); without it :func:`import_rosbags`
raises :class:`MissingExtraError` naming the extra.

What a bag holds, as read here:

* images: ``sensor_msgs/Image`` (``mono8``, ``bgr8``, ``rgb8``, ``bgra8``, ``rgba8``,
  ``mono16``) and ``sensor_msgs/CompressedImage`` (any format OpenCV decodes), each with
  its ``header.stamp`` (the bag's receive time where the stamp is zero), seconds;
* ``sensor_msgs/CameraInfo``: the intrinsics (``plumb_bob`` / ``rational_polynomial``
  distortion, the OpenCV model);
* the robot pose ``gripper2base`` over time, either the tf chain ``base_frame <- tool_frame``
  composed from ``/tf`` and ``/tf_static`` (each moving link interpolated, linear in
  translation and slerp in rotation, at the union of the times its links were published)
  or the samples of a ``geometry_msgs/PoseStamped`` topic;
* the joint angles of ``sensor_msgs/JointState`` messages, by joint name (each joint a
  series of its own, so joint states published by several nodes on one topic read
  alike), and the robot's URDF from a ``std_msgs/String`` topic (``/robot_description``,
  as ROS 2's robot_state_publisher publishes it; a ROS 1 bag holds it only when it was
  recorded as a topic, since ROS 1 keeps it in a parameter).

A tf ``TransformStamped`` with ``header.frame_id = parent`` and ``child_frame_id = child``
is ``child2parent``: it maps points in the child frame into the parent frame. The chain
from ``tool_frame`` up to the common ancestor and down to ``base_frame`` gives
``tool2base = inv(base2ancestor) @ tool2ancestor``, which is ``gripper2base``.

Bounds: at most :data:`MAX_TF_SAMPLES` tf samples per link (and joint states per joint) and
:data:`MAX_IMAGE_BYTES` bytes a decoded image. Before rosbags opens anything,
:func:`check_bag` bounds what it will be given (rosbags reads whatever it is handed: a
FIFO blocks it forever, YAML aliases in metadata.yaml keep its parser busy for minutes):
regular files only, a small metadata.yaml with next to no aliases, a bounded number of
storage files. An error of rosbags, SQLite or MCAP while the bag is read (a truncated
or damaged file) is one :class:`DataError` naming the bag.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import field
from pathlib import Path, PurePath
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import ROS_DISTORTION_MODELS, CameraIntrinsics, check_intrinsics_bounds
from handeye_cli.core.errors import DataError, Metavar, MissingExtraError, option
from handeye_cli.core.geometry import rotation_from_quaternion_wxyz
from handeye_cli.core.records import record
from handeye_cli.io.atomic import input_file_problem
from handeye_cli.io.bag_paths import BAG_SUFFIXES as BAG_SUFFIXES  # re-exported: the bag format's names
from handeye_cli.io.bag_paths import is_bag as is_bag
from handeye_cli.io.yamlio import load_yaml_mapping

if TYPE_CHECKING:
    from handeye_cli.core.timesync import PoseTrack

Array = NDArray[np.float64]

#: File name endings of bag files; a ROS 2 bag folder holds a ``metadata.yaml``.
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
#: The type of a ``robot_description`` topic (the URDF as text).
STRING_TYPE = "std_msgs/msg/String"
#: The topics a bag's joint states and URDF are looked for on first.
JOINT_STATES_TOPIC = "/joint_states"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf", "/tf_static")
#: Raw image encodings read, and their channels and bytes per channel.
ENCODINGS = {"mono8": (1, 1), "8uc1": (1, 1), "bgr8": (3, 1), "rgb8": (3, 1), "bgra8": (4, 1), "rgba8": (4, 1),
             "mono16": (1, 2), "16uc1": (1, 2)}
#: Most samples of one tf link (an hour at 500 Hz).
MAX_TF_SAMPLES = 2_000_000
#: Largest decoded image, bytes (an 8K colour image).
MAX_IMAGE_BYTES = 8192 * 8192 * 4
#: Largest metadata.yaml of a ROS 2 bag folder, bytes. 2000 topics and 2000 split storage
#: files take about 1 MB; rosbags parses the file again with ruamel.yaml, about 3 s a MB.
MAX_METADATA_BYTES = 2**20
#: Most nodes YAML aliases may add to metadata.yaml: ROS 2 and rosbags write none, and
#: rosbags' parser takes time in the expanded size (20 000 chained merge keys take minutes).
MAX_METADATA_ALIAS_NODES = 1000
#: Most storage files of one bag folder (a bag split every minute for 16 hours); rosbags
#: opens all of them at once, one file descriptor and database each.
MAX_STORAGE_FILES = 1000
#: What to do about a metadata.yaml that cannot be read.
_REINDEX = "ros2 bag reindex rebuilds metadata.yaml from the storage files"


def check_bag(path: str | os.PathLike[str]) -> list[Path]:
    """The files rosbags will open for the bag at ``path``, checked so that reading them ends.

    A bag file must be a regular file. A ROS 2 bag folder's ``metadata.yaml`` must be a
    regular file of at most :data:`MAX_METADATA_BYTES`, its aliases adding at most
    :data:`MAX_METADATA_ALIAS_NODES` nodes, and list at most :data:`MAX_STORAGE_FILES`
    storage files (``rosbag2_bagfile_information.relative_file_paths``, looked up by
    name in the folder as rosbags does), each a regular file. Nothing is opened but
    metadata.yaml.

    Returns
    -------
    The bag file, or metadata.yaml followed by the storage files.

    Raises
    ------
    DataError
        One line naming the file and what to do.
    """
    p = Path(path)
    if not p.is_dir():
        problem = input_file_problem(p)
        if problem is not None:
            raise DataError(f"bag {p} {problem}: give the bag file itself (a regular file)")
        return [p]
    metadata = p / "metadata.yaml"
    try:
        data = load_yaml_mapping(metadata, "ROS 2 bag metadata", DataError, max_bytes=MAX_METADATA_BYTES,
                                 max_alias_nodes=MAX_METADATA_ALIAS_NODES)
    except DataError as err:
        raise DataError(f"{err}; {_REINDEX}") from err
    info = data.get("rosbag2_bagfile_information")
    names = info.get("relative_file_paths") if isinstance(info, dict) else None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataError(f"{metadata}: expected rosbag2_bagfile_information.relative_file_paths, a list of the bag's "
                        f"storage files; {_REINDEX}")
    if len(names) > MAX_STORAGE_FILES:
        raise DataError(f"{metadata} lists {len(names)} storage files, more than the {MAX_STORAGE_FILES} read: "
                        "merge them into one with ros2 bag convert")
    files = [p / PurePath(name).name for name in names]
    for file in files:
        problem = input_file_problem(file)
        if problem is not None:
            raise DataError(f"{p}: storage file {file.name} (listed in metadata.yaml) {problem}: give the bag folder "
                            f"with its storage files as regular files (copy the whole folder again; {_REINDEX})")
    return [metadata, *files]


def bag_files(path: str | os.PathLike[str]) -> list[Path]:
    """The files of a bag (the bag file, or every file of a ROS 2 bag folder), for output checks."""
    p = Path(path)
    return sorted(q for q in p.iterdir() if q.is_file()) if p.is_dir() else [p]


def import_rosbags() -> ModuleType:
    """``rosbags.highlevel``, which the ``ros`` extra installs.

    Raises
    ------
    MissingExtraError
        rosbags is not installed, or is installed but cannot be imported.
    """
    try:
        import rosbags.highlevel
    except ImportError as err:
        absent = isinstance(err, ModuleNotFoundError) and (err.name or "").split(".")[0] == "rosbags"
        raise MissingExtraError("ros", "reading ROS bags", "the rosbags bag reader",
                                None if absent else str(err)) from err
    return rosbags.highlevel


@record
class BagImage:
    """One image message.

    Attributes
    ----------
    stamp_s : ``header.stamp`` in seconds (the bag's receive time where the stamp is 0).
    pixels : (H, W) or (H, W, 3) uint8/uint16 image, BGR channel order; None when ``encoded`` is set.
    encoded : the compressed bytes as they came when they are JPEG or PNG, else None.
    suffix : ``".jpg"`` or ``".png"``: the file ending to write them with.
    """

    stamp_s: float
    pixels: NDArray[Any] | None
    encoded: bytes | None
    suffix: str


@record
class TfTree:
    """The links of ``/tf`` and ``/tf_static``.

    Attributes
    ----------
    moving : (parent, child) -> (times (M,), child2parent (M, 4, 4)), sorted by time.
    static : (parent, child) -> child2parent (4, 4).
    """

    moving: dict[tuple[str, str], tuple[Array, Array]] = field(default_factory=dict)
    static: dict[tuple[str, str], Array] = field(default_factory=dict)

    def frames(self) -> list[str]:
        """Every frame named, sorted."""
        return sorted({f for link in (*self.moving, *self.static) for f in link})

    def connected_to(self, frame: str) -> list[str]:
        """The frames linked to ``frame`` (itself included when it is in the tree), sorted."""
        neighbours: dict[str, set[str]] = {}
        for parent, child in (*self.moving, *self.static):
            neighbours.setdefault(parent, set()).add(child)
            neighbours.setdefault(child, set()).add(parent)
        if frame not in neighbours:
            return []
        seen, todo = {frame}, [frame]
        while todo:
            for nxt in neighbours[todo.pop()] - seen:
                seen.add(nxt)
                todo.append(nxt)
        return sorted(seen)


def _seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _transform(translation: Any, rotation: Any) -> Array:
    out = np.eye(4)
    q_wxyz = np.array([rotation.w, rotation.x, rotation.y, rotation.z], dtype=float)
    norm = float(np.linalg.norm(q_wxyz))
    if not np.isfinite(norm) or abs(norm - 1.0) > 0.01:
        raise ValueError(f"quaternion (w, x, y, z) {q_wxyz.tolist()} is not of unit norm")
    out[:3, :3] = rotation_from_quaternion_wxyz(q_wxyz / norm)
    out[:3, 3] = [translation.x, translation.y, translation.z]
    if not np.all(np.isfinite(out)):
        raise ValueError(f"translation {out[:3, 3].tolist()} is not finite")
    return out


def _frame(name: str) -> str:
    return name.lstrip("/")  # ROS 1 tf frames may carry a leading slash


class BagReader:
    """An open bag; use as a context manager.

    Parameters
    ----------
    path : a ``.bag``, ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder.

    Raises
    ------
    DataError
        A file of the bag is not within :func:`check_bag`'s bounds (checked first, before
        rosbags is imported), or the bag cannot be read.
    MissingExtraError
        rosbags is not installed.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        check_bag(self.path)
        self._highlevel = import_rosbags()
        self._reader: Any = None

    def __enter__(self) -> BagReader:
        from rosbags.typesys import Stores, get_typestore

        store = Stores.ROS1_NOETIC if self.path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE
        try:
            self._reader = self._highlevel.AnyReader([self.path], default_typestore=get_typestore(store))
            self._reader.open()
        except Exception as err:  # rosbags raises its own errors, OSError, SQLite's (apsw) and KeyError
            raise self._unreadable(err, "cannot read the bag", "if it was cut short, copy or record it again") from err
        return self

    def _unreadable(self, err: Exception, what: str, advice: str) -> DataError:
        """One line for an error of rosbags or of the storage below it (SQLite, MCAP, the file system)."""
        detail = (str(err).strip().splitlines() or [""])[0][:200]
        return DataError(f"{self.path}: {what} ({type(err).__name__}{': ' + detail if detail else ''}): {advice}")

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()

    def topics(self) -> dict[str, str]:
        """Topic name -> message type (``sensor_msgs/msg/Image``) of every topic."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    def topics_of(self, msgtypes: Sequence[str]) -> list[str]:
        """The topics carrying one of ``msgtypes``, sorted."""
        return sorted({t for t, m in self.topics().items() if m in msgtypes})

    def _messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        stream = self._reader.messages(connections=connections)
        while True:
            try:
                connection, timestamp_ns, raw = next(stream)
            except StopIteration:
                return
            except Exception as err:  # a truncated or damaged storage file: SQLite's CorruptError, rosbags' errors
                raise self._unreadable(err, f"the bag is damaged or cut short: reading {', '.join(topics)} failed",
                                       "copy or record it again") from err
            try:
                msg = self._reader.deserialize(raw, connection.msgtype)
            except Exception as err:
                raise DataError(
                    f"{self.path}: a {connection.msgtype} message on {connection.topic} cannot be decoded ({err})"
                ) from err
            yield connection.topic, int(timestamp_ns), msg

    def _stamp(self, msg: Any, timestamp_ns: int) -> float:
        stamp = _seconds(msg.header.stamp)
        return stamp if stamp > 0 else timestamp_ns * 1e-9

    def _check_topic(self, topic: str, msgtypes: Sequence[str], option: str, what: str) -> None:
        if topic in self.topics() and self.topics()[topic] in msgtypes:
            return
        have = self.topics_of(msgtypes)
        listed = ", ".join(have) if have else "none"
        if topic in self.topics():
            raise DataError(f"{self.path}: {topic} carries {self.topics()[topic]}, not {what}: "
                            f"give {option} with one of the {what} topics in the bag: {listed}")
        raise DataError(f"{self.path} has no topic {topic}: give {option} with one of the {what} topics "
                        f"in the bag: {listed}")

    def check_image_topic(self, topic: str) -> None:
        """Refuse a topic that is not an image topic of the bag (the message lists those that are)."""
        self._check_topic(topic, IMAGE_TYPES, option("image_topic"), "image")

    def images(self, topic: str) -> Iterator[BagImage]:
        """The images of ``topic`` in bag order.

        Raises
        ------
        DataError
            No such image topic (the message lists the image topics), or an image that
            cannot be decoded (unknown encoding, wrong size).
        """
        self.check_image_topic(topic)
        for _, timestamp_ns, msg in self._messages([topic]):
            stamp = self._stamp(msg, timestamp_ns)
            if hasattr(msg, "encoding"):
                yield BagImage(stamp, self._raw_pixels(msg, topic, stamp), None, ".png")
            else:
                yield self._compressed(msg, topic, stamp)

    def _raw_pixels(self, msg: Any, topic: str, stamp: float) -> NDArray[Any]:
        encoding = str(msg.encoding).lower()
        where = f"{self.path}: {topic} image at {stamp:.9f} s"
        if encoding not in ENCODINGS:
            raise DataError(f"{where}: encoding {msg.encoding!r} is not read (read: {', '.join(ENCODINGS)})")
        channels, depth = ENCODINGS[encoding]
        height, width, step = int(msg.height), int(msg.width), int(msg.step)
        row = width * channels * depth
        data = np.asarray(msg.data, dtype=np.uint8)
        if height <= 0 or width <= 0 or step < row or data.size < height * step or height * step > MAX_IMAGE_BYTES:
            raise DataError(f"{where}: {width}x{height}, step {step}, holds {data.size} bytes: not a whole image")
        rows = data[: height * step].reshape(height, step)[:, :row]
        if depth == 2:
            dtype = np.dtype(">u2" if msg.is_bigendian else "<u2")
            pixels: NDArray[Any] = np.ascontiguousarray(rows).view(dtype).astype(np.uint16).reshape(height, width)
        else:
            pixels = rows.reshape(height, width, channels) if channels > 1 else rows.reshape(height, width)
        if encoding.startswith("rgb"):
            pixels = pixels[:, :, [2, 1, 0]] if channels == 3 else pixels[:, :, [2, 1, 0, 3]]
        if channels == 4:
            pixels = pixels[:, :, :3]
        return np.ascontiguousarray(pixels)

    def _compressed(self, msg: Any, topic: str, stamp: float) -> BagImage:
        data = bytes(np.asarray(msg.data, dtype=np.uint8))
        if data[:3] == b"\xff\xd8\xff":
            return BagImage(stamp, None, data, ".jpg")
        if data[:8] == b"\x89PNG\r\n\x1a\n":
            return BagImage(stamp, None, data, ".png")
        import cv2

        pixels = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if pixels is None:
            raise DataError(f"{self.path}: {topic} image at {stamp:.9f} s (format {msg.format!r}) cannot be decoded")
        return BagImage(stamp, np.asarray(pixels), None, ".png")

    def camera_info(self, topic: str) -> CameraIntrinsics | None:
        """The intrinsics of the first ``CameraInfo`` on ``topic`` with a calibration (K not zero), or None.

        Raises
        ------
        DataError
            No such topic (the message lists the camera_info topics), or a distortion
            model that is not OpenCV's (``equidistant``: give --camera).
        """
        self._check_topic(topic, (CAMERA_INFO_TYPE,), option("camera_info_topic"), "camera_info")
        for _, _, msg in self._messages([topic]):
            k = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=float)
            d = np.asarray(getattr(msg, "d", getattr(msg, "D", [])), dtype=float)
            if k.size != 9 or not np.any(k):
                continue
            model = str(msg.distortion_model)
            if model and model not in ROS_DISTORTION_MODELS:  # empty: not said
                raise DataError(f"{self.path}: {topic} has distortion model {model[:40]!r}, not OpenCV's "
                                f"{' or '.join(ROS_DISTORTION_MODELS)}: give the intrinsics with "
                                f"{option('camera', Metavar('FILE'))}")
            try:
                return check_intrinsics_bounds(CameraIntrinsics(k.reshape(3, 3), d if d.size else np.zeros(5),
                                                                (int(msg.width), int(msg.height)),
                                                                f"camera_info {topic}"))
            except ValueError as err:
                raise DataError(f"{self.path}: {topic}: {err}") from err
        return None

    def tf_tree(self) -> TfTree:
        """Every link of ``/tf`` and ``/tf_static``.

        Raises
        ------
        DataError
            A transform that is not finite or whose quaternion is not of unit norm.
        """
        tree = TfTree()
        samples: dict[tuple[str, str], list[tuple[float, Array]]] = {}
        tf_topics = [t for t in TF_TOPICS if self.topics().get(t) == TF_TYPE]
        for topic, timestamp_ns, msg in self._messages(tf_topics):
            for tf in msg.transforms:
                link = (_frame(tf.header.frame_id), _frame(tf.child_frame_id))
                try:
                    child2parent = _transform(tf.transform.translation, tf.transform.rotation)
                except ValueError as err:
                    raise DataError(f"{self.path}: {topic} {link[0]} -> {link[1]}: {err}") from err
                if topic == "/tf_static":
                    tree.static[link] = child2parent
                    continue
                series = samples.setdefault(link, [])
                if len(series) >= MAX_TF_SAMPLES:
                    raise DataError(f"{self.path}: more than {MAX_TF_SAMPLES} samples of {link[0]} -> {link[1]}")
                series.append((self._stamp(tf, timestamp_ns), child2parent))
        for link, series in samples.items():
            series.sort(key=lambda s: s[0])
            times = np.array([s[0] for s in series])
            keep = np.r_[True, np.diff(times) > 0]  # one sample per stamp
            tree.moving[link] = (times[keep], np.array([s[1] for s in series])[keep])
        return tree

    def tf_track(self, base_frame: str, tool_frame: str) -> tuple[PoseTrack, list[str]]:
        """``gripper2base`` = the tf chain ``base_frame <- tool_frame`` over time.

        Returns
        -------
        track : at the union of the times the chain's moving links were published,
            within the span they all cover; each link interpolated there.
        chain : the frames from ``tool_frame`` to ``base_frame``.

        Raises
        ------
        DataError
            No tf, the frames are not connected (the message lists the frames that are),
            or nothing on the chain moves.
        """
        tree = self.tf_tree()
        base_frame, tool_frame = _frame(base_frame), _frame(tool_frame)
        frames = tree.frames()
        if not frames:
            raise DataError(f"{self.path} has no /tf or /tf_static transforms: give {option('pose_topic')}")
        parent_of: dict[str, str] = {}
        for parent, child in (*tree.moving, *tree.static):
            parent_of.setdefault(child, parent)
        for name in (base_frame, tool_frame):
            if name not in frames:
                raise DataError(f"{self.path}: frame {name!r} is not in /tf or /tf_static; the frames are: "
                                f"{', '.join(frames)}")
        up_tool = _ancestors(tool_frame, parent_of)
        up_base = _ancestors(base_frame, parent_of)
        common = next((f for f in up_tool if f in up_base), None)
        if common is None:
            connected = tree.connected_to(base_frame)
            raise DataError(f"{self.path}: frames {base_frame} and {tool_frame} are not connected in /tf and "
                            f"/tf_static; connected to {base_frame}: {', '.join(connected)}; "
                            f"to {tool_frame}: {', '.join(tree.connected_to(tool_frame))}")
        tool_links = list(zip(up_tool[1:up_tool.index(common) + 1], up_tool[:up_tool.index(common)]))
        base_links = list(zip(up_base[1:up_base.index(common) + 1], up_base[:up_base.index(common)]))
        moving = [link for link in tool_links + base_links if link in tree.moving]
        if not moving:
            raise DataError(f"{self.path}: every link between {base_frame} and {tool_frame} is static: the robot never "
                            "moved (is the tool frame right?)")
        spans = [tree.moving[link][0] for link in moving if len(tree.moving[link][0]) > 1] or [
            tree.moving[moving[0]][0]]
        start, end = max(t[0] for t in spans), min(t[-1] for t in spans)
        times = np.unique(np.concatenate([tree.moving[link][0] for link in moving]))
        times = times[(times >= start) & (times <= end)]
        if len(times) < 2:
            raise DataError(f"{self.path}: the moving links between {base_frame} and {tool_frame} were never "
                            "published at overlapping times")

        tool2common = _compose(tool_links, tree, times)
        base2common = _compose(base_links, tree, times)
        gripper2base = np.linalg.inv(base2common) @ tool2common
        chain = up_tool[: up_tool.index(common) + 1] + list(reversed(up_base[: up_base.index(common)]))
        from handeye_cli.core.timesync import PoseTrack  # not at import: a session folder's solve reads no bag

        return PoseTrack(times, gripper2base), chain

    def pose_track(self, topic: str) -> PoseTrack:
        """``gripper2base`` from the ``geometry_msgs/PoseStamped`` samples of ``topic``.

        Raises
        ------
        DataError
            No such topic (the message lists the PoseStamped topics), fewer than 2 samples,
            or a pose that is not finite.
        """
        self._check_topic(topic, (POSE_TYPE,), option("pose_topic"), "PoseStamped")
        times, poses = [], []
        for _, timestamp_ns, msg in self._messages([topic]):
            try:
                poses.append(_transform(msg.pose.position, msg.pose.orientation))
            except ValueError as err:
                raise DataError(f"{self.path}: {topic}: {err}") from err
            times.append(self._stamp(msg, timestamp_ns))
        t = np.array(times)
        order = np.argsort(t, kind="stable")
        t, g = t[order], np.array(poses).reshape(-1, 4, 4)[order]
        keep = np.r_[True, np.diff(t) > 0] if len(t) else np.zeros(0, bool)
        if keep.sum() < 2:
            raise DataError(f"{self.path}: {topic} holds {int(keep.sum())} poses with distinct stamps: need 2 or more")
        from handeye_cli.core.timesync import PoseTrack

        return PoseTrack(t[keep], g[keep])


    def joint_states(self, topic: str) -> dict[str, tuple[Array, Array]]:
        """The angle of every joint ``topic``'s ``sensor_msgs/JointState`` messages name, over time.

        Returns
        -------
        Joint name -> (times (M,) seconds, sorted and distinct; positions (M,) radians as
        published). A joint missing from some messages has fewer samples.

        Raises
        ------
        DataError
            No such topic (the message lists the JointState topics), a message whose
            ``position`` does not hold one number per ``name`` or names a joint twice, a
            position that is not finite, more than :data:`MAX_TF_SAMPLES` of one joint.
        """
        self._check_topic(topic, (JOINT_STATE_TYPE,), option("joint_state_topic"), "JointState")
        samples: dict[str, tuple[list[float], list[float]]] = {}
        for _, timestamp_ns, msg in self._messages([topic]):
            stamp = self._stamp(msg, timestamp_ns)
            names = [str(n) for n in msg.name]
            positions = np.asarray(msg.position, dtype=float).ravel()
            where = f"{self.path}: {topic} at {stamp:.9f} s"
            if len(positions) != len(names):
                raise DataError(f"{where} names {len(names)} joints but holds {len(positions)} positions: "
                                "a JointState holds one position per joint name")
            if len(set(names)) != len(names):
                twice = sorted({n for n in names if names.count(n) > 1})
                raise DataError(f"{where} names joint {twice[0][:80]!r} twice")
            if not np.all(np.isfinite(positions)):
                bad = names[int(np.flatnonzero(~np.isfinite(positions))[0])]
                raise DataError(f"{where}: the position of joint {bad[:80]!r} is not finite")
            for name, value in zip(names, positions):
                times, values = samples.setdefault(name, ([], []))
                if len(times) >= MAX_TF_SAMPLES:
                    raise DataError(f"{self.path}: more than {MAX_TF_SAMPLES} joint states of {name[:80]!r} on {topic}")
                times.append(stamp)
                values.append(float(value))
        out: dict[str, tuple[Array, Array]] = {}
        for name, (times, values) in samples.items():
            t, v = np.array(times), np.array(values)
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
            keep = np.r_[True, np.diff(t) > 0]  # one sample per stamp
            out[name] = (t[keep], v[keep])
        return out

    def robot_description(self, topic: str) -> str:
        """The text of the first ``std_msgs/String`` message on ``topic`` (the URDF of ``robot_description``).

        Raises
        ------
        DataError
            ``topic`` is not a String topic of the bag, or no message on it.
        """
        if self.topics().get(topic) != STRING_TYPE:
            raise DataError(f"{self.path} has no std_msgs/String topic {topic} (a robot_description)")
        for _, _, msg in self._messages([topic]):
            return str(msg.data)
        raise DataError(f"{self.path}: no message on {topic}: the robot_description was not recorded")


def _ancestors(frame: str, parent_of: dict[str, str]) -> list[str]:
    """``frame``, its parent, grand-parent, ... up to the root (cycles stopped)."""
    out = [frame]
    while out[-1] in parent_of and parent_of[out[-1]] not in out:
        out.append(parent_of[out[-1]])
    return out


def _compose(links: list[tuple[str, str]], tree: TfTree, times: Array) -> Array:
    """(K, 4, 4) ``frame2ancestor`` at ``times`` for ``links`` = (parent, child) from the frame upwards."""
    from handeye_cli.core.timesync import PoseTrack, interpolate_gripper2base

    out = np.broadcast_to(np.eye(4), (len(times), 4, 4)).copy()
    for link in links:
        if link in tree.moving:
            link_times, child2parent = tree.moving[link]
            if len(link_times) == 1:
                values: Array = np.broadcast_to(child2parent[0], (len(times), 4, 4))
            else:
                values, _, _ = interpolate_gripper2base(PoseTrack(link_times, child2parent), times)
        else:
            values = np.broadcast_to(tree.static[link], (len(times), 4, 4))
        out = values @ out  # child2ancestor = parent2ancestor-so-far applied after child2parent
    return out
