"""ROS 2 bags of ``/joint_states`` and ``/robot_description`` (no tf of the arm), written from a twin session.

:func:`write_joint_bag` turns a joint-space twin session (``simulate_joint_session``: images
of the true arm, the nominal model's poses and the joint angles in robot.csv) into a ROS 2
bag with rosbags' own writer: the images, camera_info, ``sensor_msgs/JointState`` at
:data:`JOINT_HZ` along a joint-space trajectory that dwells at each station (the joints in
the alphabetical order ROS 2's joint_state_broadcaster publishes, plus a gripper joint that
is not on the chain), a ``std_msgs/String`` ``/robot_description`` holding a URDF laid out
as ur_description's from the UR5e preset's DH (:func:`tests.io.test_robot_model.ur_description_urdf`),
and a ``/tf_static`` that does not reach the arm. Images are stamped mid-dwell between two
joint states, and one more while the arm moves.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.errors import DataError
from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, transform_difference
from handeye_cli.core.kinematics import PRESETS, PerturbedArm
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.robot_model import load_robot_model
from handeye_cli.pipeline.bags import BagOptions, session_from_bag
from handeye_cli.pipeline.joint_poses import read_joint_samples, read_joint_space_poses
from tests.conftest import one_line_error
from tests.io.test_bags import _header, camera_info_msg, image_msg
from tests.io.test_robot_model import BILLION_LAUGHS, ur_description_urdf

pytest.importorskip("rosbags")

T0_S = 1_718_000_000.0
JOINT_HZ = 100.0
DWELL_S = 1.0
MOVE_S = 0.8
IMAGE_DELAY_S = 0.5037  # between two joint states
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
#: ur_description's base_link is the controller's base turned by pi about z
TURN_Z = np.diag([-1.0, -1.0, 1.0, 1.0])


def _joints_at(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 6) the joint trajectory through the stations ``q`` (N, 6): dwell, then a smooth move to the next."""
    period = DWELL_S + MOVE_S
    k = np.clip(np.floor(t / period).astype(int), 0, len(q) - 1)
    frac = np.clip((t - k * period - DWELL_S) / MOVE_S, 0.0, 1.0)
    frac = np.where(k >= len(q) - 1, 0.0, 0.5 - 0.5 * np.cos(np.pi * frac))[:, None]
    return q[k] * (1 - frac) + q[np.minimum(k + 1, len(q) - 1)] * frac


def write_joint_bag(session: Path, bag: Path, kind: str = "sqlite3", *, description: str | None = None,
                    names: tuple[str, ...] = UR_JOINTS, drop_position: bool = False,
                    joints_until_s: float | None = None, tf: bool = False) -> dict:
    """Write the twin session at ``session`` as a ROS 2 bag; return the image stamps and the joint angles.

    ``description`` replaces the URDF; ``names`` the joint names published (in that
    order's alphabetical order); ``drop_position`` publishes one position fewer than
    names; ``joints_until_s`` stops the joint states that long after the start; ``tf``
    also publishes ``base_link -> tool0`` on ``/tf`` with every joint state (as
    robot_state_publisher would).
    """
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    samples = read_joint_samples(session / "robot.csv")
    assert samples.image_names is not None
    q = samples.q_rad
    n = len(q)
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    period = DWELL_S + MOVE_S
    joint_rel = np.arange(0.0, (n - 1) * period + DWELL_S + 1e-9, 1.0 / JOINT_HZ)
    if joints_until_s is not None:
        joint_rel = joint_rel[joint_rel <= joints_until_s]
    image_rel = np.arange(n) * period + IMAGE_DELAY_S
    moving_rel = DWELL_S + 0.5 * MOVE_S  # one image mid-move, between stations 0 and 1
    q_joint = _joints_at(q, joint_rel)
    order = sorted(range(len(names)), key=lambda j: names[j])  # joint_state_broadcaster: alphabetical
    published = [names[j] for j in order] + ["finger_joint"]
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        conn = {
            "joints": writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store),
            "description": writer.add_connection("/robot_description", "std_msgs/msg/String", typestore=store),
            "image": writer.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=store),
            "info": writer.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=store),
            "static": writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=store),
            "tf": writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=store),
        }

        def write(name: str, t: float, msg: object, msgtype: str) -> None:
            writer.write(conn[name], int(round(t * 1e9)), store.serialize_cdr(msg, msgtype))

        text = ur_description_urdf() if description is None else description
        write("description", T0_S, types["std_msgs/msg/String"](data=text), "std_msgs/msg/String")
        def transform(a2b: np.ndarray) -> object:
            qw, qx, qy, qz = quaternion_wxyz_from_rotation(a2b[:3, :3])
            return types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](x=a2b[0, 3], y=a2b[1, 3], z=a2b[2, 3]),
                rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

        static = types["geometry_msgs/msg/TransformStamped"](
            header=_header(kind, types, T0_S, "world"), child_frame_id="base_link",
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.0),
                rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        write("static", T0_S, types["tf2_msgs/msg/TFMessage"](transforms=[static]), "tf2_msgs/msg/TFMessage")
        images = [(T0_S + t, k) for k, t in enumerate(image_rel)] + [(T0_S + moving_rel, 0)]
        events = [(T0_S + t, "joints", k) for k, t in enumerate(joint_rel)] + [(t, "image", k) for t, k in images]
        for t, what, k in sorted(events):
            if what == "joints":
                position = np.r_[q_joint[k][order], 0.01]
                if drop_position:
                    position = position[:-2]
                msg = types["sensor_msgs/msg/JointState"](
                    header=_header(kind, types, t, ""), name=published, position=position,
                    velocity=np.zeros(0), effort=np.zeros(0))
                write("joints", t, msg, "sensor_msgs/msg/JointState")
                if tf:
                    link = types["geometry_msgs/msg/TransformStamped"](
                        header=_header(kind, types, t, "base_link"), child_frame_id="tool0",
                        transform=transform(TURN_Z @ PRESETS["ur5e"].tcp2base(q_joint[k])))
                    write("tf", t, types["tf2_msgs/msg/TFMessage"](transforms=[link]), "tf2_msgs/msg/TFMessage")
                continue
            gray = cv2.imread(str(session / "images" / samples.image_names[k]), cv2.IMREAD_GRAYSCALE)
            header = _header(kind, types, t, "camera")
            write("image", t, image_msg(kind, types, header, gray, "mono8"), "sensor_msgs/msg/Image")
            write("info", t, camera_info_msg(kind, types, header, truth["camera"]), "sensor_msgs/msg/CameraInfo")
    return {"image_s": T0_S + image_rel, "q_rad": q, "names": samples.image_names}


def _twin(tmp_path_factory, n_poses: int, size: tuple[int, int]) -> Path:
    from handeye_cli.pipeline.simulate_joints import JointSessionOptions, simulate_joint_session

    out = tmp_path_factory.mktemp(f"twin{n_poses}") / "session"
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(7))
    simulate_joint_session(out, JointSessionOptions(n_poses=n_poses, seed=4, image_size=size), arm, jobs=2)
    return out


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return _twin(tmp_path_factory, 10, (640, 480))


@pytest.fixture(scope="module")
def small_twin(tmp_path_factory):
    return _twin(tmp_path_factory, 3, (320, 240))


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_joint_states_and_the_urdf_give_the_session_robot_csv_and_the_urdf(tmp_path, small_twin):
    bag = tmp_path / "run"
    written = write_joint_bag(small_twin, bag)
    out = tmp_path / "extracted"
    session = session_from_bag(bag, BagOptions(), out, board=small_twin / "board.yaml")
    assert session.images == 3  # the image taken while the arm moved is left out
    assert len(list((out / "images").iterdir())) == 3
    notes = " | ".join(session.notes)
    assert ("robot poses from /joint_states (JointState) through the URDF on /robot_description, base_link -> tool0: "
            "tf has no moving chain base_link -> tool0; joints shoulder_pan_joint, shoulder_lift_joint, elbow_joint, "
            "wrist_1_joint, wrist_2_joint, wrist_3_joint matched by name, interpolated linearly") in notes
    assert "1 images on /camera/image_raw taken while the arm moved were left out" in notes
    assert session.robot_model_file == out / "robot_description.urdf"
    assert session.robot_model_file.read_text() == ur_description_urdf()
    # the joint columns: the session's joint angles at the image stamps (dwelling: exact)
    samples = read_joint_samples(out / "robot.csv")
    assert samples.image_names is not None
    stamps = [float(name.removeprefix("frame_").removesuffix(".png")) for name in samples.image_names]
    np.testing.assert_allclose(np.array(stamps) - T0_S, written["image_s"] - T0_S, atol=1e-6)
    np.testing.assert_allclose(samples.q_rad, written["q_rad"], rtol=0, atol=1e-12)
    # the pose columns: the URDF's FK, base_link -> tool0 = the controller's poses turned about z
    reported = read_robot_csv(small_twin / "robot.csv").gripper2base
    for got, want in zip(read_robot_csv(out / "robot.csv").gripper2base, reported, strict=True):
        dt, dr = transform_difference(got, TURN_Z @ want)
        assert dt < 1e-9 and dr < 1e-9
    # and a joint-space read of the folder (robot.csv's joints through the saved URDF) gives them again
    through_urdf = read_joint_space_poses(out / "robot.csv", load_robot_model(session.robot_model_file))
    np.testing.assert_allclose(through_urdf.gripper2base, TURN_Z @ PRESETS["ur5e"].tcp2base(written["q_rad"]),
                               rtol=0, atol=1e-9)


@pytest.mark.slow
def test_a_bag_from_the_twin_solves_to_the_session_folders_cam2gripper(tmp_path, twin):
    bag = tmp_path / "twin_bag"
    write_joint_bag(twin, bag, "mcap")
    from_session, from_bag = tmp_path / "session.yaml", tmp_path / "bag.yaml"
    res = run("solve", twin, "-o", from_session)
    assert res.exit_code == 0, res.output + res.stderr
    # the bag brings its robot_description, and so a robot model: no correction, as the folder without one
    res = run("solve", bag, "--board", twin / "board.yaml", "--kinematics", "none", "-o", from_bag)
    assert res.exit_code == 0, res.output + res.stderr
    assert "robot poses from /joint_states (JointState) through the URDF on /robot_description" in res.output
    assert "images: 10 used, 0 skipped" in res.output
    a = np.array(yaml.safe_load(from_session.read_text())["transform"]["matrix"])
    b = np.array(yaml.safe_load(from_bag.read_text())["transform"]["matrix"])
    dt, dr = transform_difference(a, b)
    print(f"bag vs session folder cam2gripper: {dt * 1e3:.3g} mm, {np.degrees(dr):.3g} deg")
    assert dt < 1e-6 and dr < 1e-6


def test_tf_still_wins_when_it_has_the_chain(tmp_path, small_twin):
    """With base_link -> tool0 in tf the joint states are not read (a robot_description that is no URDF is ignored)."""
    bag = tmp_path / "run"
    write_joint_bag(small_twin, bag, tf=True, description="not a URDF")
    session = session_from_bag(bag, BagOptions(), tmp_path / "s")
    assert session.robot_model_file is None and not (tmp_path / "s" / "robot_description.urdf").exists()
    assert "robot poses from tf tool0 -> base_link (" in session.notes[0]
    # the joint states chosen outright: then the robot_description is read, and refused
    with pytest.raises(DataError, match=r"/robot_description:1: not valid XML"):
        session_from_bag(bag, BagOptions(joint_state_topic="/joint_states"), tmp_path / "j")
    assert not (tmp_path / "j").exists()
    # poses from tf bring no robot model: a correction asked for without one is refused, one line
    res = run("solve", bag, "--board", small_twin / "board.yaml", "--kinematics", "joint-offsets",
              "-o", tmp_path / "r.yaml")
    assert res.exit_code == 2 and "corrects the robot's kinematic model, and none was given" in res.output + res.stderr
    assert not (tmp_path / "r.yaml").exists()


def _not_urdf(text: str) -> dict:
    return {"description": text}


BAD = [
    ({"names": tuple(f"ur_{n}" for n in UR_JOINTS)},
     r"/joint_states has no joint state of shoulder_pan_joint, .*wrist_3_joint \(the URDF chain base_link -> tool0 "
     r"turns shoulder_pan_joint, .*; the joint states name finger_joint, ur_elbow_joint, .*\): the joint states are "
     r"not of the robot_description's robot"),
    ({"names": UR_JOINTS[:5] + ("gripper_joint",)},
     r"/joint_states has no joint state of wrist_3_joint \(the URDF chain"),
    ({"drop_position": True}, r"/joint_states at 1718000000\.000000000 s names 7 joints but holds 5 positions"),
    (_not_urdf("just some text, no XML"), r"/robot_description:1: not valid XML \(syntax error\)"),
    (_not_urdf("<html><body>robot</body></html>"), r"/robot_description:1: the root element is <html>, not <robot>"),
    (_not_urdf(BILLION_LAUGHS), r"/robot_description:2: a document type declaration \(<!DOCTYPE>\): a URDF has none"),
    ({"joints_until_s": 2 * (DWELL_S + MOVE_S) + 0.2},
     r"the image on /camera/image_raw at 1718000004\.10\d* s has no joint state of 'shoulder_pan_joint' within 0\.1 s "
     r"on both sides \(/joint_states holds it from 1718000000\.000 to 1718000003\.800 s"),
]


@pytest.mark.parametrize(("change", "match"), BAD, ids=["prefixed-names", "a-joint-missing", "fewer-positions",
                                                          "not-xml", "not-a-urdf", "entity-bomb", "no-joint-state"])
def test_bad_joint_states_or_robot_description_one_line_exit_1_nothing_written(tmp_path, small_twin, change, match):
    bag = tmp_path / "run"
    write_joint_bag(small_twin, bag, **change)
    out = tmp_path / "extracted"
    with pytest.raises(DataError, match=match) as err:
        session_from_bag(bag, BagOptions(), out, board=small_twin / "board.yaml")
    assert "\n" not in str(err.value)
    assert not out.exists()  # nothing half-written
    res = run("solve", bag, "--board", small_twin / "board.yaml")
    assert res.exit_code == 1, res.output + res.stderr
    assert re.search(match, one_line_error(res))
    assert not (tmp_path / "run.handeye.yaml").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_joint_state_topic_without_a_robot_description_is_refused(tmp_path, small_twin):
    from tests.io.test_bags import write_bag

    bag = tmp_path / "run.mcap"
    write_bag(small_twin, bag, "mcap")
    with pytest.raises(DataError, match=r"has no robot_description \(a std_msgs/String topic /robot_description\)"):
        session_from_bag(bag, BagOptions(image_topic="/camera/image_raw", joint_state_topic="/joint_states"),
                         tmp_path / "s")
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_a_correction_of_a_joint_state_bag_uses_its_robot_description(tmp_path, twin):
    """No robot model given: the bag's URDF is the model the joint-offset correction corrects,
    as the same URDF given with the session folder."""
    bag = tmp_path / "twin_bag"
    write_joint_bag(twin, bag)
    urdf = tmp_path / "ur5e.urdf"
    urdf.write_text(ur_description_urdf())
    from_session, from_bag = tmp_path / "session.yaml", tmp_path / "bag.yaml"
    res = run("solve", twin, "--robot-model", urdf, "--kinematics", "joint-offsets", "-o", from_session)
    assert res.exit_code == 0, res.output + res.stderr
    res = run("solve", bag, "--board", twin / "board.yaml", "--kinematics", "joint-offsets", "-o", from_bag)
    assert res.exit_code == 0, res.output + res.stderr
    results = [yaml.safe_load(path.read_text()) for path in (from_session, from_bag)]
    assert [r["refinement"]["kinematics"] for r in results] == ["joint-offsets", "joint-offsets"]
    for k in (2, 3, 4, 5):
        key = f"joint_offset_{k}_deg"
        assert results[1]["refinement"][key] == pytest.approx(results[0]["refinement"][key], abs=1e-7), key
    dt, dr = transform_difference(*(np.array(r["transform"]["matrix"]) for r in results))
    assert dt < 1e-6 and dr < 1e-6
    # the bag's model is a URDF: no DH parameters to correct, one line
    res = run("solve", bag, "--board", twin / "board.yaml", "--kinematics", "dh", "-o", tmp_path / "dh.yaml")
    assert res.exit_code == 1 and "has no DH parameters" in res.output + res.stderr
    assert not (tmp_path / "dh.yaml").exists()
