"""ROS bags: real bags written with rosbags' own writers (ROS 1, ROS 2 sqlite3 and MCAP), read back.

:func:`write_bag` turns a rendered session (``simulate_session``) into a bag: the images
stamped while the robot dwells, a tf tree ``world -> base_link -> shoulder -> forearm ->
tool0`` published at :data:`TF_HZ` along a trajectory that dwells at each pose (a fixed
base offset and, eye-to-hand, the camera mount on ``/tf_static``), camera_info and a
``PoseStamped`` of the TCP. The image stamps fall between tf messages, so the chain is
interpolated at them.
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from handeye_cli.core.errors import DataError, MissingExtraError, UsageError
from handeye_cli.core.geometry import (
    quaternion_wxyz_from_rotation,
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_difference,
    transform_from_pose_rotvec,
)
from handeye_cli.core.timesync import PoseTrack, interpolate_gripper2base
from handeye_cli.io.bags import BagReader, is_bag
from handeye_cli.io.poses import read_pose_table
from handeye_cli.io.session import session_image_times
from handeye_cli.pipeline.bags import BagOptions, session_from_bag

rosbags = pytest.importorskip("rosbags")

T0_S = 1_718_000_000.0  # bag clock: Unix seconds
TF_HZ = 50.0
DWELL_S = 1.0
MOVE_S = 0.8
#: images are stamped this long after the start of each dwell: between two tf messages
IMAGE_DELAY_S = 0.5037
KINDS = ("ros1", "sqlite3", "mcap")


def _stamp(types: dict, t: float) -> object:
    sec = int(np.floor(t))
    return types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _header(kind: str, types: dict, t: float, frame: str) -> object:
    header = types["std_msgs/msg/Header"]
    if kind == "ros1":
        return header(seq=0, stamp=_stamp(types, t), frame_id=frame)
    return header(stamp=_stamp(types, t), frame_id=frame)


def _transform_msg(types: dict, a2b: np.ndarray) -> object:
    q = quaternion_wxyz_from_rotation(a2b[:3, :3])
    return types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=a2b[0, 3], y=a2b[1, 3], z=a2b[2, 3]),
        rotation=types["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
    )


def _pose_at(poses: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 4, 4) the trajectory through ``poses`` (N, 4, 4): dwell DWELL_S at each, move MOVE_S between."""
    period = DWELL_S + MOVE_S
    k = np.clip(np.floor(t / period).astype(int), 0, len(poses) - 1)
    frac = np.clip((t - k * period - DWELL_S) / MOVE_S, 0.0, 1.0)
    frac = np.where(k >= len(poses) - 1, 0.0, frac)
    frac = 0.5 - 0.5 * np.cos(np.pi * frac)  # smooth start and stop
    track = PoseTrack(np.arange(len(poses), dtype=float), poses)
    out, _, _ = interpolate_gripper2base(track, k + frac)
    return out


def _links(n_poses: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """shoulder2base_link and forearm2shoulder over time: joints that dwell with the TCP."""
    period = DWELL_S + MOVE_S
    phase = np.clip(t / period, 0, n_poses - 1)
    k = np.floor(phase)
    frac = np.clip((t - k * period - DWELL_S) / MOVE_S, 0.0, 1.0)
    frac = np.where(k >= n_poses - 1, 0.0, 0.5 - 0.5 * np.cos(np.pi * frac))
    joint = 0.15 * (k + frac)  # radians, one step per pose
    shoulder = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
    shoulder[:, :3, :3] = rotation_from_rotvec(np.c_[0 * joint, 0 * joint, joint])
    shoulder[:, 2, 3] = 0.163
    forearm = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
    forearm[:, :3, :3] = rotation_from_rotvec(np.c_[0 * joint, -0.7 * joint, 0 * joint])
    forearm[:, 0, 3] = -0.425
    return shoulder, forearm


def write_bag(
    session: Path,
    bag: Path,
    kind: str,
    *,
    compressed: bool = False,
    encoding: str = "mono8",
    camera_info: bool = True,
    extra_tree: bool = True,
    camera: dict | None = None,
) -> dict:
    """Write the session at ``session`` (from simulate_session) as a bag of ``kind`` at ``bag``.

    ``camera``: the intrinsics its camera_info states (ground_truth.yaml's layout), else the true ones.

    Returns the times: ``image_s`` (N,) the image stamps, ``gripper2base`` (N, 4, 4) the
    true poses, ``tf_s`` the tf message times.
    """
    from rosbags.typesys import Stores, get_typestore

    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    names = sorted(truth["gripper2base_true"])
    poses = np.array([transform_from_pose_rotvec(truth["gripper2base_true"][n]) for n in names])
    cam = camera or truth["camera"]
    n = len(names)
    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    if kind == "ros1":  # the Noetic store lacks tf2_msgs; ROS 1 bags carry the definition
        from rosbags.typesys import get_types_from_msg

        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    types = store.types
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(bag)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(bag, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    period = DWELL_S + MOVE_S
    tf_rel = np.arange(0.0, (n - 1) * period + DWELL_S + 1e-9, 1.0 / TF_HZ)
    image_rel = np.arange(n) * period + IMAGE_DELAY_S
    world2base = transform_from_pose_rotvec([0.1, -0.2, 0.05, 0.0, 0.0, 0.3])  # fixed base offset
    shoulder, forearm = _links(n, tf_rel)
    g2b = _pose_at(poses, tf_rel)
    tool0 = np.linalg.inv(forearm) @ np.linalg.inv(shoulder) @ g2b  # tool0 -> forearm
    msg_types = {
        "tf": "tf2_msgs/msg/TFMessage", "image": "sensor_msgs/msg/CompressedImage" if compressed
        else "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo", "pose": "geometry_msgs/msg/PoseStamped",
    }
    with writer:
        conn = {
            "tf": writer.add_connection("/tf", msg_types["tf"], typestore=store),
            "static": writer.add_connection("/tf_static", msg_types["tf"], typestore=store),
            "image": writer.add_connection(
                "/camera/image_raw/compressed" if compressed else "/camera/image_raw", msg_types["image"],
                typestore=store),
            "other_image": writer.add_connection("/depth/image_raw", "sensor_msgs/msg/Image", typestore=store),
            "pose": writer.add_connection("/tcp_pose", msg_types["pose"], typestore=store),
        }
        if camera_info:
            conn["info"] = writer.add_connection("/camera/camera_info", msg_types["info"], typestore=store)

        def tfs(t: float, links: list[tuple[str, str, np.ndarray]]) -> object:
            return types["tf2_msgs/msg/TFMessage"](transforms=[
                types["geometry_msgs/msg/TransformStamped"](
                    header=_header(kind, types, t, parent), child_frame_id=child, transform=_transform_msg(types, m))
                for parent, child, m in links])

        def write(name: str, t: float, msg: object, msgtype: str) -> None:
            writer.write(conn[name], int(round(t * 1e9)), serialize(msg, msgtype))

        static = [("world", "base_link", world2base)]
        if truth["setup"] == "eye-to-hand":
            cam2base = np.array(truth["transform"]["matrix"])
            static.append(("world", "camera_link", world2base @ cam2base))
        if extra_tree:
            static.append(("odom", "lidar", transform_from_pose_rotvec([1, 0, 0, 0, 0, 0])))
        write("static", T0_S, tfs(T0_S, static), msg_types["tf"])
        events: list[tuple[float, str, int]] = [(T0_S + t, "tf", k) for k, t in enumerate(tf_rel)]
        events += [(T0_S + t, "image", k) for k, t in enumerate(image_rel)]
        for t, what, k in sorted(events):
            if what == "tf":
                write("tf", t, tfs(t, [("base_link", "shoulder", shoulder[k]), ("shoulder", "forearm", forearm[k]),
                                       ("forearm", "tool0", tool0[k])]), msg_types["tf"])
                q = quaternion_wxyz_from_rotation(g2b[k][:3, :3])
                pose = types["geometry_msgs/msg/Pose"](
                    position=types["geometry_msgs/msg/Point"](x=g2b[k][0, 3], y=g2b[k][1, 3], z=g2b[k][2, 3]),
                    orientation=types["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]))
                write("pose", t, types["geometry_msgs/msg/PoseStamped"](
                    header=_header(kind, types, t, "base_link"), pose=pose), msg_types["pose"])
                continue
            gray = cv2.imread(str(session / "images" / names[k]), cv2.IMREAD_GRAYSCALE)
            header = _header(kind, types, t, "camera")
            if compressed:
                ok, buf = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, 98])
                assert ok
                msg = types["sensor_msgs/msg/CompressedImage"](header=header, format="jpeg",
                                                               data=np.frombuffer(buf.tobytes(), np.uint8))
            else:
                msg = image_msg(kind, types, header, gray, encoding)
            write("image", t, msg, msg_types["image"])
            if k == 0:
                write("other_image", t, image_msg(kind, types, header, gray[:8, :8], "mono8"), "sensor_msgs/msg/Image")
            if camera_info:
                write("info", t, camera_info_msg(kind, types, header, cam), msg_types["info"])
    return {"image_s": T0_S + image_rel, "gripper2base": poses, "tf_s": T0_S + tf_rel, "names": names}


def image_msg(kind: str, types: dict, header: object, gray: np.ndarray, encoding: str) -> object:
    """A sensor_msgs/Image of ``gray`` (H, W) uint8 in ``encoding``."""
    if encoding in ("bgr8", "rgb8"):
        pixels = np.repeat(gray[:, :, None], 3, axis=2)
    elif encoding == "mono16":
        pixels = gray.astype(np.uint16) * 257
    else:
        pixels = gray
    data = np.frombuffer(np.ascontiguousarray(pixels).tobytes(), np.uint8)
    h, w = gray.shape
    return types["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                                          step=data.size // h, data=data)


def camera_info_msg(kind: str, types: dict, header: object, cam: dict) -> object:
    k = np.array(cam["camera_matrix"], dtype=float).ravel()
    d = np.array(cam["distortion_coefficients"], dtype=float)
    p = np.c_[np.array(cam["camera_matrix"]), np.zeros(3)].ravel()
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    fields = {"D": d, "K": k, "R": np.eye(3).ravel(), "P": p}
    if kind != "ros1":
        fields = {key.lower(): value for key, value in fields.items()}
    return types["sensor_msgs/msg/CameraInfo"](
        header=header, height=cam["image_height"], width=cam["image_width"], distortion_model="plumb_bob",
        binning_x=0, binning_y=0, roi=roi, **fields)


def bag_path(tmp_path: Path, kind: str) -> Path:
    return tmp_path / {"ros1": "run.bag", "sqlite3": "run_sqlite3", "mcap": "run_mcap"}[kind]


@pytest.fixture(scope="module")
def small_session(tmp_path_factory):
    from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session

    out = tmp_path_factory.mktemp("bag_session") / "session"
    simulate_session(out, SimulateOptions(setup="eye-in-hand", n_poses=4, image_size=(320, 240), robot_noise_mm=0,
                                          robot_noise_deg=0))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_tf_chain_is_the_tcp_pose_at_the_image_stamps(tmp_path, small_session, kind):
    bag = bag_path(tmp_path, kind)
    written = write_bag(small_session, bag, kind)
    assert is_bag(bag)
    with BagReader(bag) as reader:
        track, chain = reader.tf_track("base_link", "tool0")
        pose_track = reader.pose_track("/tcp_pose")
    assert chain == ["tool0", "forearm", "shoulder", "base_link"]
    assert len(track.times_s) == len(written["tf_s"])
    # relative time: stamps are written in nanoseconds, read back exactly to 1e-6 s at 1.7e9 s
    np.testing.assert_allclose(track.times_s - T0_S, written["tf_s"] - T0_S, atol=1e-6)
    for t_track in (track, pose_track):
        at_images, inside, _ = interpolate_gripper2base(t_track, written["image_s"])
        assert inside.all()
        for got, want in zip(at_images, written["gripper2base"], strict=True):
            dt, dr = transform_difference(got, want)
            assert dt < 1e-9 and dr < 1e-9  # dwelling: every link is constant around the stamp


def test_tf_links_are_interpolated_between_messages(tmp_path, small_session):
    bag = bag_path(tmp_path, "mcap")
    write_bag(small_session, bag, "mcap")
    with BagReader(bag) as reader:
        tree = reader.tf_tree()
    times, shoulder = tree.moving[("base_link", "shoulder")]
    mid = 0.5 * (times[60] + times[61])  # while moving
    got, _, _ = interpolate_gripper2base(PoseTrack(times, shoulder), [mid])
    angle = 0.5 * (rotvec_from_rotation(shoulder[60][:3, :3])[2] + rotvec_from_rotation(shoulder[61][:3, :3])[2])
    np.testing.assert_allclose(rotvec_from_rotation(got[0][:3, :3]), [0, 0, angle], atol=1e-12)
    assert ("world", "base_link") in tree.static and ("odom", "lidar") in tree.static


def test_frames_not_connected_lists_the_frames_that_are(tmp_path, small_session):
    bag = bag_path(tmp_path, "ros1")
    write_bag(small_session, bag, "ros1")
    with BagReader(bag) as reader:
        with pytest.raises(DataError) as err:
            reader.tf_track("base_link", "lidar")
        assert "base_link, forearm, shoulder, tool0, world" in str(err.value)
        assert "not connected" in str(err.value) and "\n" not in str(err.value)
        with pytest.raises(DataError, match="frame 'tool1' is not in /tf or /tf_static; the frames are: base_link"):
            reader.tf_track("base_link", "tool1")


def test_missing_image_topic_lists_the_image_topics(tmp_path, small_session):
    bag = bag_path(tmp_path, "sqlite3")
    write_bag(small_session, bag, "sqlite3")
    with BagReader(bag) as reader:
        with pytest.raises(DataError, match="no topic /cam/image: give `image_topic` with one of the image topics in "
                                            "the bag: /camera/image_raw, /depth/image_raw"):
            list(reader.images("/cam/image"))
    with pytest.raises(UsageError, match="give `image_topic`; the image topics in the bag are: /camera/image_raw, "
                                         "/depth/image_raw"):
        session_from_bag(bag, BagOptions(base_frame="base_link", tool_frame="tool0"), tmp_path / "s")


@pytest.mark.parametrize("encoding", ["mono8", "bgr8", "rgb8", "mono16"])
def test_raw_image_encodings_read_back_exactly(tmp_path, small_session, encoding):
    bag = bag_path(tmp_path, "ros1")
    write_bag(small_session, bag, "ros1", encoding=encoding)
    gray = cv2.imread(str(small_session / "images" / "000.png"), cv2.IMREAD_GRAYSCALE)
    with BagReader(bag) as reader:
        first = next(reader.images("/camera/image_raw"))
    assert first.encoded is None and first.pixels is not None
    want = gray.astype(np.uint16) * 257 if encoding == "mono16" else gray
    got = first.pixels if first.pixels.ndim == 2 else first.pixels[:, :, 1]
    np.testing.assert_array_equal(got, want)


def test_session_from_bag_writes_a_session_folder(tmp_path, small_session):
    bag = bag_path(tmp_path, "mcap")
    written = write_bag(small_session, bag, "mcap", compressed=True)
    out = tmp_path / "from_bag"
    options = BagOptions(image_topic="/camera/image_raw/compressed", base_frame="base_link", tool_frame="tool0")
    session = session_from_bag(bag, options, out,
                               board=small_session / "board.yaml", setup="eye-in-hand")
    names = sorted(p.name for p in (out / "images").iterdir())
    assert session.images == 4 and len(names) == 4 and all(n.endswith(".jpg") for n in names)  # as they came
    assert names[0] == f"frame_{written['image_s'][0]:.9f}.jpg"
    table = read_pose_table(out / "robot.csv")
    assert table.image_names is None and table.times_s is not None and len(table.times_s) == len(written["tf_s"])
    data = yaml.safe_load((out / "session.yaml").read_text())
    assert data["setup"] == "eye-in-hand" and data["image_topic"] == "/camera/image_raw/compressed"
    times = session_image_times(data, names, "session.yaml")
    np.testing.assert_allclose(times.controller_s - T0_S, written["image_s"] - T0_S, atol=1e-6)
    cam = yaml.safe_load((small_session / "ground_truth.yaml").read_text())["camera"]
    from handeye_cli.io.camera_file import load_camera

    camera = load_camera(out / "camera.yaml")
    np.testing.assert_allclose(camera.camera_matrix, cam["camera_matrix"])
    np.testing.assert_allclose(camera.dist_coeffs, cam["distortion_coefficients"])
    assert camera.image_size == (cam["image_width"], cam["image_height"])
    assert (out / "board.yaml").read_bytes() == (small_session / "board.yaml").read_bytes()
    assert any("/camera/camera_info" in note for note in session.notes)


def test_no_frames_given_lists_the_frames(tmp_path, small_session):
    bag = bag_path(tmp_path, "ros1")
    write_bag(small_session, bag, "ros1")
    with pytest.raises(UsageError, match=r"give `base_frame` and `tool_frame` \(the frames in /tf and /tf_static: "
                                         r"base_link, forearm, lidar, odom, shoulder, tool0, world\) or `pose_topic` "
                                         r"\(PoseStamped topics: /tcp_pose\)"):
        session_from_bag(bag, BagOptions(image_topic="/camera/image_raw"), tmp_path / "s")


def open_without_rosbags(bag: Path) -> str:
    """What ``BagReader(bag)`` raises (type: message) in a Python where rosbags cannot be imported."""
    code = textwrap.dedent(f"""
        import sys
        class Refuse:
            def find_spec(self, name, path=None, target=None):
                if name == "rosbags" or name.startswith("rosbags."):
                    raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
                return None
        sys.meta_path.insert(0, Refuse())
        from handeye_cli.core.errors import HandEyeError
        from handeye_cli.io.bags import BagReader
        try:
            BagReader({str(bag)!r})
        except HandEyeError as err:
            print(f"{{type(err).__name__}}: {{err}}")
    """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          timeout=120).stdout


def test_without_rosbags_one_line_names_the_extra(tmp_path):
    (tmp_path / "run.bag").write_bytes(b"")  # a bag file: the extra is what is missing
    assert open_without_rosbags(tmp_path / "run.bag") == (
        "MissingExtraError: reading ROS bags needs the ros extra (the rosbags bag reader): "
        "pip install 'handeye-cli[ros]'\n")
    assert issubclass(MissingExtraError, UsageError)


# --------------------------------------------------------------------------------------
# Hostile bags: bounded before rosbags reads anything, damage reported in one line
# --------------------------------------------------------------------------------------


def _custom_data(bag: Path, yaml_text: str) -> None:
    """Put ``yaml_text`` (indented YAML lines) under ``custom_data`` of a ROS 2 bag's metadata.yaml."""
    metadata = bag / "metadata.yaml"
    text = metadata.read_text()
    assert "  custom_data: null\n" in text
    metadata.write_text(text.replace("  custom_data: null\n", "  custom_data:\n" + yaml_text))


@pytest.mark.parametrize("bomb", ["aliases", "merge_chain"])
def test_metadata_alias_bombs_are_refused_before_rosbags_is_asked(tmp_path, small_session, bomb):
    # rosbags parses metadata.yaml with ruamel.yaml, whose time grows with the expanded
    # document: chained merge keys grow quadratically (2000 links took 4 s, 20000 minutes).
    bag = bag_path(tmp_path, "sqlite3")
    write_bag(small_session, bag, "sqlite3")
    if bomb == "aliases":  # 20 000 aliases of one list: 80 000 nodes once expanded
        _custom_data(bag, "    list: &a [1, 2, 3]\n    copies: [" + ", ".join(["*a"] * 20000) + "]\n")
    else:
        _custom_data(bag, "    k0: &k0 {v0: 0}\n" + "".join(
            f"    k{i}: &k{i} {{<<: *k{i - 1}, v{i}: {i}}}\n" for i in range(1, 2000)))
    with pytest.raises(DataError) as err:
        BagReader(bag)
    line = str(err.value)
    assert line.startswith(f"{bag / 'metadata.yaml'}: YAML aliases (*name) expand") and "\n" not in line
    assert "more than the 1000 extra nodes allowed" in line and "ros2 bag reindex" in line
    # the refusal comes before rosbags is imported: where it cannot be, the answer is the same
    assert open_without_rosbags(bag) == f"DataError: {line}\n"


def _many_storage_files(bag: Path, count: int) -> None:
    """List ``count`` storage files in metadata.yaml, hard links of the bag's one."""
    metadata = bag / "metadata.yaml"
    data = yaml.safe_load(metadata.read_text())
    info = data["rosbag2_bagfile_information"]
    (db3,) = info["relative_file_paths"]
    for k in range(count):
        (bag / f"part_{k}.db3").hardlink_to(bag / db3)
    info["relative_file_paths"] = [f"part_{k}.db3" for k in range(count)]
    metadata.write_text(yaml.safe_dump(data))


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda bag: (bag / "metadata.yaml").write_text((bag / "metadata.yaml").read_text() + "#" * 2**20),
         "metadata.yaml: the ROS 2 bag metadata file is larger than 1 MB"),
        (lambda bag: (bag / "metadata.yaml").write_bytes(b"\xff\xfe" + (bag / "metadata.yaml").read_bytes()),
         "metadata.yaml:1: the ROS 2 bag metadata file is not UTF-8 text"),
        (lambda bag: _many_storage_files(bag, 1001),
         "metadata.yaml lists 1001 storage files, more than the 1000 read: merge them into one with ros2 bag convert"),
        (lambda bag: (bag / "run_sqlite3.db3").unlink() or (bag / "run_sqlite3.db3").mkdir(),
         "storage file run_sqlite3.db3 (listed in metadata.yaml) is a folder, not a regular file"),
    ],
    ids=["huge_metadata", "metadata_not_utf8", "thousand_storage_files", "storage_is_a_folder"],
)
def test_bag_folders_beyond_bounds_are_one_line(tmp_path, small_session, damage, message):
    bag = bag_path(tmp_path, "sqlite3")
    write_bag(small_session, bag, "sqlite3")
    damage(bag)
    with pytest.raises(DataError) as err:
        BagReader(bag)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(str(bag))


def _zero_middle_third(path: Path) -> None:
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.seek(size // 3)
        fh.write(bytes(size // 3))


def _truncate_within_last_page(path: Path) -> None:
    # SQLite rounds the file size up to whole pages: it opens the database and meets
    # the missing bytes when the messages are read (apsw.CorruptError)
    os.truncate(path, path.stat().st_size - 2000)


def _overwrite_an_mcap_message_length(path: Path) -> None:
    # MCAP: magic (8 bytes), then records of opcode (uint8) and length (uint64 LE).
    # Inside the one chunk (opcode 0x06: start, end, uncompressed size, crc, compression,
    # records length, records), the 11th message record (0x05) gets a length of 2**63 - 1.
    data = bytearray(path.read_bytes())
    pos = 8
    while data[pos] != 0x06:
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    pos += 9 + 8 + 8 + 8 + 4
    pos += 4 + struct.unpack_from("<I", data, pos)[0] + 8
    messages = 0
    while True:
        if data[pos] == 0x05:
            messages += 1
            if messages == 11:
                break
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    struct.pack_into("<Q", data, pos + 1, 2**63 - 1)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "kind, storage, damage",
    [
        ("sqlite3", "run_sqlite3/run_sqlite3.db3", _truncate_within_last_page),
        ("ros1", "run.bag", _zero_middle_third),
        ("mcap", "run_mcap/run_mcap.mcap", _overwrite_an_mcap_message_length),
    ],
)
def test_damaged_storage_read_is_one_error_naming_the_bag(tmp_path, small_session, kind, storage, damage):
    bag = bag_path(tmp_path, kind)
    write_bag(small_session, bag, kind)
    damage(tmp_path / storage)
    with pytest.raises(DataError) as err:
        with BagReader(bag) as reader:  # opens: the damage is met when the messages are read
            list(reader.images("/camera/image_raw"))
            reader.tf_tree()
    line = str(err.value)
    assert line.startswith(f"{bag}: the bag is damaged or cut short: reading ") and "\n" not in line
    assert line.endswith("copy or record it again")


def test_check_bag_lists_the_files_rosbags_opens(tmp_path, small_session):
    from handeye_cli.io.bags import check_bag

    bag = bag_path(tmp_path, "mcap")
    write_bag(small_session, bag, "mcap")
    (bag / "notes.txt").write_text("not part of the bag")
    assert check_bag(bag) == [bag / "metadata.yaml", bag / "run_mcap.mcap"]
    assert check_bag(bag / "run_mcap.mcap") == [bag / "run_mcap.mcap"]


@pytest.mark.parametrize("entry, value, message", [
    ((0, 0), 1e308, r"camera_matrix fx is 1e\+308 px, outside \[1, 1e\+06\] px"),
    ((0, 2), -1e5, r"camera_matrix cx is -100000 px, outside \[-320, 640\] px"),
    (0, 1e308, r"distortion_coefficients k1 is 1e\+308, beyond 1e\+06 by magnitude"),
])
def test_camera_info_beyond_physical_bounds_is_one_error_naming_bag_and_topic(tmp_path, small_session, entry, value,
                                                                              message):
    cam = yaml.safe_load((small_session / "ground_truth.yaml").read_text())["camera"]
    if isinstance(entry, tuple):
        cam["camera_matrix"][entry[0]][entry[1]] = value
    else:
        cam["distortion_coefficients"][entry] = value
    bag = bag_path(tmp_path, "mcap")
    write_bag(small_session, bag, "mcap", camera=cam)
    # main: read as they are (1e308 px focal lengths reached the solve)
    with BagReader(bag) as reader, pytest.raises(DataError) as err:
        reader.camera_info("/camera/camera_info")
    line = str(err.value)
    assert line.startswith(f"{bag}: /camera/camera_info: ") and "\n" not in line
    assert re.search(message, line), line
