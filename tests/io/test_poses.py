import numpy as np
import pytest
from scipy.spatial.transform import Rotation  # reference for the conversions only

from handeye_cli.core.errors import PoseFileError, UsageError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.io.poses import (
    parse_time_value,
    read_pose_table,
    read_robot_csv,
    rotations_from_euler,
    write_robot_csv,
)


def test_round_trip(tmp_path, rng):
    poses = np.c_[rng.uniform(-0.8, 0.8, (5, 3)), rng.uniform(-2, 2, (5, 3))]
    names = [f"{k}.png" for k in range(5)]
    write_robot_csv(tmp_path / "robot.csv", names, poses)
    read = read_robot_csv(tmp_path / "robot.csv")
    assert read.image_names == names
    assert np.allclose(read.gripper2base, transform_from_pose_rotvec(poses), atol=1e-8)


@pytest.mark.parametrize("delim", [",", ";", "\t", "  "])
def test_delimiters_and_column_order(tmp_path, delim):
    header = delim.join(["rz", "ry", "rx", "z", "y", "x", "extra"])
    row = delim.join(["0.3", "0.2", "0.1", "0.5", "0.4", "0.25", "junk"])
    (tmp_path / "p.csv").write_text(header + "\n" + row + "\n")
    read = read_robot_csv(tmp_path / "p.csv")
    assert read.image_names is None
    assert np.allclose(read.gripper2base[0], transform_from_pose_rotvec([0.25, 0.4, 0.5, 0.1, 0.2, 0.3]))


@pytest.mark.parametrize(
    "text, message",
    [
        ("x,y,z,rx,ry\n1,2,3,4,5\n", r"p.csv:1: missing column\(s\) rz"),
        # no header: the first pose read as column names
        ("0.39,0.002,0.72,-1.93,2.43,-0.49\n0.14,-0.1,0.55,-1.6,2.1,-0.6\n",
         r"p.csv:1: the first line holds numbers, not column names: the file has no header; add one naming the "
         r"columns, e.g. image,x,y,z,rx,ry,rz"),
        ("000.png,0.39,0.002,0.72,-1.93,2.43,-0.49\n", "the file has no header"),
        ("a,b,c,1,2,3,4\n000.png,0.39,0.002,0.72,-1.93,2.43,-0.49\n", r"missing column\(s\) x, y, z"),
        ("x,y,z,rx,ry,rz\n", "no pose rows"),
        ("x,y,z,rx,ry,rz\n400,200,300,0,0,0\n", r"p.csv:2: column 'x' is 400 m: positions.*look like millimetres"),
        ("image,x,y,z,rx,ry,rz\na.png,0,0,0,0,0,0\na.png,0,0,0,0,0,0\n", "appears on more than one row"),
    ],
)
def test_bad_pose_files(tmp_path, text, message):
    (tmp_path / "p.csv").write_text(text)
    with pytest.raises(PoseFileError, match=message):
        read_robot_csv(tmp_path / "p.csv")


# ------------------------------------------------------------- other pose formats
# The same poses written in every supported format must read back as the same gripper2base.


def _poses(rng, n=6):
    rotvec = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_rotvec()
    return np.c_[rng.uniform(-0.8, 0.8, (n, 3)), rotvec]


def _write(path, header, rows, delim=","):
    path.write_text(delim.join(header) + "\n" + "".join(delim.join(f"{v:.12g}" for v in r) + "\n" for r in rows))
    return path


@pytest.mark.parametrize("order", ["qx,qy,qz,qw", "qw,qx,qy,qz", "qz,qw,qy,qx"])
@pytest.mark.parametrize("delim", [",", ";", "\t", " "])
def test_quaternion_columns_are_read_by_name(tmp_path, rng, order, delim):
    poses = _poses(rng)
    xyzw = Rotation.from_rotvec(poses[:, 3:]).as_quat()
    comp = {"qx": xyzw[:, 0], "qy": xyzw[:, 1], "qz": xyzw[:, 2], "qw": xyzw[:, 3]}
    cols = order.split(",")
    rows = np.c_[np.stack([comp[c] for c in cols], axis=1), poses[:, :3]]
    table = read_pose_table(_write(tmp_path / "q.csv", [*cols, "x", "y", "z"], rows, delim))
    assert table.rotation_format == "quaternion"
    np.testing.assert_allclose(table.gripper2base, transform_from_pose_rotvec(poses), atol=1e-10)


@pytest.mark.parametrize("style", ["r", "m"])
def test_matrix_columns(tmp_path, rng, style):
    poses = _poses(rng)
    g2b = transform_from_pose_rotvec(poses)
    if style == "r":
        header = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)] + ["tx", "ty", "tz"]
        rows = np.c_[g2b[:, :3, :3].reshape(-1, 9), g2b[:, :3, 3]]
    else:  # m00..m23, row-major 3x4, deliberately in a shuffled column order
        header = [f"m{i}{j}" for i in range(3) for j in range(4)][::-1]
        rows = g2b[:, :3, :4].reshape(-1, 12)[:, ::-1]
    table = read_pose_table(_write(tmp_path / "m.csv", header, rows))
    assert table.rotation_format == "matrix"
    np.testing.assert_allclose(table.gripper2base, g2b, atol=1e-10)


@pytest.mark.parametrize("seq", ["xyz", "zyx", "XYZ", "ZYX", "yxz", "ZYZ", "xzx"])
def test_euler_sequences_match_scipy(rng, seq):
    angles = rng.uniform(-1.5, 1.5, (20, 3))
    np.testing.assert_allclose(rotations_from_euler(angles, seq), Rotation.from_euler(seq, angles).as_matrix(),
                               atol=1e-12)


def test_extrinsic_and_intrinsic_are_different_and_as_documented():
    a, b, c = 0.3, -0.2, 0.5
    rx = Rotation.from_rotvec([a, 0, 0]).as_matrix()
    ry = Rotation.from_rotvec([0, b, 0]).as_matrix()
    rz = Rotation.from_rotvec([0, 0, c]).as_matrix()
    # lower case: fixed axes, R = Rz(c) Ry(b) Rx(a) (ROS roll-pitch-yaw); upper case: moving axes
    np.testing.assert_allclose(rotations_from_euler([[a, b, c]], "xyz")[0], rz @ ry @ rx, atol=1e-12)
    np.testing.assert_allclose(rotations_from_euler([[a, b, c]], "XYZ")[0], rx @ ry @ rz, atol=1e-12)


@pytest.mark.parametrize(
    "seq, header",
    [("xyz", ["rx", "ry", "rz"]), ("ZYX", ["roll", "pitch", "yaw"]), ("ZYX", ["a", "b", "c"]),
     ("ZYZ", ["e1", "e2", "e3"])],
)
def test_euler_angle_files_in_degrees_and_millimetres(tmp_path, rng, seq, header):
    n = 5
    pos_m = rng.uniform(-0.8, 0.8, (n, 3))
    ang = rng.uniform(-80, 80, (n, 3))  # degrees, values of the three columns
    if header == ["e1", "e2", "e3"]:
        seq_angles = ang  # in the order of the sequence
    elif header == ["a", "b", "c"]:  # KUKA: A about z, B about y, C about x
        seq_angles = np.stack([{"x": ang[:, 2], "y": ang[:, 1], "z": ang[:, 0]}[ax] for ax in seq.lower()], axis=1)
    else:  # the angle about x, y, z
        seq_angles = np.stack([ang[:, "xyz".index(ax)] for ax in seq.lower()], axis=1)
    expected = Rotation.from_euler(seq, seq_angles, degrees=True).as_matrix()
    path = _write(tmp_path / "e.csv", ["x", "y", "z", *header], np.c_[pos_m * 1000, ang])
    table = read_pose_table(path, euler=seq, pose_units="mm", angle_units="deg")
    assert table.rotation_format == "euler"
    np.testing.assert_allclose(table.gripper2base[:, :3, :3], expected, atol=1e-10)
    np.testing.assert_allclose(table.gripper2base[:, :3, 3], pos_m, atol=1e-12)


def test_rotation_vector_in_degrees_and_mm(tmp_path, rng):
    poses = _poses(rng)
    rows = np.c_[poses[:, :3] * 1000, np.rad2deg(poses[:, 3:])]
    read = read_robot_csv(_write(tmp_path / "p.csv", ["x", "y", "z", "rx", "ry", "rz"], rows),
                          pose_units="mm", angle_units="deg")
    np.testing.assert_allclose(read.gripper2base, transform_from_pose_rotvec(poses), atol=1e-10)


def test_time_column_seconds_and_iso8601(tmp_path):
    (tmp_path / "log.csv").write_text(
        "time;x;y;z;rx;ry;rz\n"
        "2024-05-01T12:30:05.250Z;0.4;0;0.3;0;3;0\n"
        "2024-05-01T12:30:06.250+00:00;0.4;0;0.3;0;3;0\n"
    )
    table = read_pose_table(tmp_path / "log.csv")
    assert table.image_names is None
    np.testing.assert_allclose(table.times_s, [1714566605.25, 1714566606.25])
    assert parse_time_value("1234.5") == 1234.5
    # file-name friendly and basic forms, zones
    assert parse_time_value("2024-05-01T12-30-05.250") == pytest.approx(1714566605.25)
    assert parse_time_value("20240501T123005") == pytest.approx(1714566605.0)
    assert parse_time_value("2024-05-01T14:30:05+02:00") == pytest.approx(1714566605.0)
    with pytest.raises(ValueError, match="neither seconds nor an ISO 8601"):
        parse_time_value("yesterday")


def test_several_rotation_column_sets_use_one_and_say_which(tmp_path):
    (tmp_path / "p.csv").write_text("x,y,z,rx,ry,rz,qw,qx,qy,qz\n0.4,0,0.3,0,0,0,1,0,0,0\n")
    table = read_pose_table(tmp_path / "p.csv")
    assert table.rotation_format == "quaternion"
    assert any("also has rotation-vector" in n for n in table.notes)


def test_radians_given_as_degrees_is_noted(tmp_path):
    rows = "\n".join(f"0.4,0,0.3,0.1,{v},0.2" for v in (3.0, 3.1, 2.9))
    (tmp_path / "p.csv").write_text("x,y,z,rx,ry,rz\n" + rows + "\n")
    table = read_pose_table(tmp_path / "p.csv", angle_units="deg")
    assert any("look like" in n or "if these are radians" in n for n in table.notes)


@pytest.mark.parametrize(
    "text, kwargs, message",
    [
        ("x,y,z,qw,qx,qy,qz\n0.4,0,0.3,1,0,0,0\n0.4,0,0.3,0.5,0.5,0,0\n", {},
         r"p.csv:3: quaternion \(columns qw,qx,qy,qz\) has norm 0.707"),
        ("r11,r12,r13,r21,r22,r23,r31,r32,r33,tx,ty,tz\n1,0,0,0,1,0,0,0,-1,0.4,0,0.3\n", {},
         r"p.csv:2: columns r11..r33 are not a rotation matrix \(.*determinant -1"),
        ("x,y,z,rx,ry,rz\n0.4,0,0.3,0,180,0\n", {}, r"p.csv:2: rotation vector of 180 rad.*pass `angle_units='deg'`"),
        ("x,y,z,u,v,w\n0.4,0,0.3,0,1,0\n", {"euler": "xyz"}, r"p.csv:1: `euler='xyz'` needs three angle columns"),
        ("x,y,z,rx,ry,rz\n0.4,0,0.3,0,1,0\n", {"euler": "zyz"},
         r"p.csv:1: `euler='zyz'` needs three angle columns \(e1,e2,e3\)"),
        ("x,y,z,rx,ry,rz\n0.4,0,0.3,0,1,0\n", {"pose_units": "mm"}, r"p.csv: with `pose_units='mm'` every position"),
        ("time,x,y,z,rx,ry,rz\nnoon,0.4,0,0.3,0,1,0\n", {}, r"p.csv:2: column 'time' \(field 1\): 'noon' is neither"),
        ("image,x,y,z,rx,ry,rz\na.png,0.4,0,0.3,0,1,0\nb.png,0.4,0,0.3,0,1,0\na.png,0.4,0,0.3,0,1,0\n", {},
         r"p.csv:4: image 'a.png' appears on more than one row \(also line 2\)"),
    ],
)
def test_bad_pose_tables_name_file_line_and_column(tmp_path, text, kwargs, message):
    (tmp_path / "p.csv").write_text(text)
    with pytest.raises(PoseFileError, match=message):
        read_pose_table(tmp_path / "p.csv", **kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [({"euler": "xYz"}, "all lower case"), ({"euler": "xxy"}, "same axis twice"), ({"euler": "xy"}, "3 axis letters"),
     ({"pose_units": "cm"}, "m or mm"), ({"angle_units": "grad"}, "rad or deg")],
)
def test_bad_reader_arguments_are_usage_errors(tmp_path, kwargs, message):
    (tmp_path / "p.csv").write_text("x,y,z,rx,ry,rz\n0.4,0,0.3,0,1,0\n")
    with pytest.raises(UsageError, match=message):
        read_pose_table(tmp_path / "p.csv", **kwargs)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("cell", ["1e308", "-1.7e308"])
def test_a_rotation_vector_beyond_any_float_length_is_refused_without_overflow(tmp_path, cell):
    """rx = 1e308 squared overflowed in the rotation check (a RuntimeWarning, found by the randomized test)."""
    from handeye_cli.io.poses import read_robot_csv

    path = tmp_path / "robot.csv"
    path.write_text(f"image,x,y,z,rx,ry,rz\n0.png,0.4,0,0.3,0,3.1,0\n1.png,0.4,0,0.3,{cell},3.1,0\n")
    with pytest.raises(PoseFileError, match=r"robot.csv:3: rotation vector of .*e\+308 rad"):
        read_robot_csv(path)
