"""RTDE recordings: files written by the real ur_rtde client against the emulator, record.py
text and binary files written here after Universal Robots' own writers, and images matched
to them by time.

One emulator run (module fixture) replays a stop-and-go trajectory through stations where
rendered images were "taken" (``handeye_cli.pipeline.simulate``), recorded by
``RTDEReceiveInterface.startFileRecording`` with all ~157 default columns. Truth comes
from the trajectory definition (station times and poses), never from the reader under test.
"""

from __future__ import annotations

import csv
import math
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.errors import DataError, PoseFileError, UsageError
from handeye_cli.core.geometry import (
    invert_transform,
    transform_difference,
    transform_from_pose_rotvec,
)
from handeye_cli.core.timesync import estimate_offset_video
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.recordings import read_recording, sniff_recording
from handeye_cli.io.session import list_images
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.pipeline.poses import PoseSourceOptions, board_poses_from_detection, load_poses_for_images
from handeye_cli.pipeline.solve import solve_session
from tests.support import rtde_emulator as emu
from tests.support.recorded import (
    N_IMAGES,
    START_S,
    TIME_SCALE,
    TRUE_OFFSET_S,
    needs_ur_rtde,
)
from tests.support.recorded import write_session_times as _write_session_times

# ------------------------------------------------------------------ the ur_rtde file


@needs_ur_rtde
def test_ur_rtde_recording_is_read_by_header_name(recorded):
    header = recorded.recording.read_text().splitlines()[0].split(",")
    assert len(header) > 150 and header.index("actual_TCP_pose_0") > 40  # far from the front
    assert sniff_recording(recorded.recording) == "ur-rtde"
    rec = read_recording(recorded.recording)
    times = rec.timestamps_s
    assert np.all(np.diff(times) > 0)
    period = 0.008 * TIME_SCALE
    assert rec.period_s == pytest.approx(period, abs=1e-9)
    steps = np.diff(times) / period
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # skipped periods are whole periods
    # every row is either kept or a dropped repeat; missing periods are counted
    assert len(times) + rec.repeated_rows == rec.rows_read
    assert rec.missing_samples == int(np.sum(np.round(steps) - 1))
    assert rec.tcp_speed is not None and rec.tcp_speed.shape == (len(times), 6)
    # during every dwell (away from its ends) the recorded pose is the station pose, 6 decimals
    for (lo, hi), station in zip(recorded.dwell_intervals, recorded.trajectory["stations"]):
        inside = (times > lo + 0.05) & (times < hi - 0.05)
        assert inside.sum() >= 5
        expected = transform_from_pose_rotvec(station["pose"])
        for g in rec.gripper2base[inside]:
            dt, dr = transform_difference(g, expected)
            assert dt < 2e-6 and dr < 5e-6
        assert np.abs(rec.tcp_speed[inside]).max() < 1e-9
    # target_TCP_pose is read from its own columns: the transform of the first row of each
    # timestamp's target_TCP_pose_0..5 (the emulator reports it equal to actual, but ur_rtde's
    # recorder writes a row's fields while its receive thread updates them, so under load a row
    # mid-move can hold two packages' values, target from one and actual from the next: the
    # columns themselves are the reference, not the actual pose)
    target = read_recording(recorded.recording, pose_field="target_TCP_pose")
    with open(recorded.recording, newline="") as fh:
        first_rows: dict[float, dict[str, str]] = {}
        for row in csv.DictReader(fh):
            first_rows.setdefault(float(row["timestamp"]), row)  # a repeated timestamp: the first row is kept
    expected = np.array([transform_from_pose_rotvec([float(first_rows[t][f"target_TCP_pose_{k}"]) for k in range(6)])
                         for t in target.timestamps_s])
    np.testing.assert_allclose(target.gripper2base, expected, atol=1e-12)


@needs_ur_rtde
def test_solve_from_the_recording_matches_the_per_image_csv(recorded, tmp_path):
    session_file = tmp_path / "session.yaml"
    _write_session_times(session_file, recorded.image_times)
    poses, notes, skipped = load_poses_for_images(recorded.images, recorded.recording, session_file)
    names = [f"{k:03d}.png" for k in range(N_IMAGES)]
    assert poses.image_names == names
    # the image taken during the move is left out and named, with the speed it moved at
    assert list(skipped) == [recorded.moving_image]
    assert "taken while the arm moved" in skipped[recorded.moving_image]
    assert any("1 image(s) taken while the arm moved" in n for n in notes)
    assert any("controller_time" in n for n in notes)
    # same poses as the per-image CSV (which holds them with 9 decimals, the recording 6)
    csv_poses = read_robot_csv(recorded.root / "robot.csv")
    for g_rec, g_csv in zip(poses.gripper2base, csv_poses.gripper2base):
        dt, dr = transform_difference(g_rec, g_csv)
        assert dt < 2e-6 and dr < 5e-6
    board = load_board(recorded.root / "board.yaml")
    camera = load_camera(recorded.root / "camera.yaml")
    from_recording = solve_session(recorded.root / "images", poses, board, camera, "eye-in-hand", jobs=1)
    from_csv = solve_session(recorded.root / "images", csv_poses, board, camera, "eye-in-hand", jobs=1)
    assert from_recording.images_used == from_csv.images_used == names
    dt, dr = transform_difference(from_recording.transform, from_csv.transform)
    # the only difference is the recording's 6-decimal rounding (1 um, 1 urad) of the poses
    assert dt * 1000 < 0.01 and math.degrees(dr) < 1e-3, (dt * 1000, math.degrees(dr))
    truth_dt, truth_dr = transform_difference(from_recording.transform, recorded.sim.rig.cam2hand)
    assert truth_dt * 1000 < 1.0 and math.degrees(truth_dr) < 0.1


@needs_ur_rtde
def test_stop_and_go_offset_recovered_from_file_name_times(recorded, tmp_path):
    """Host times in file names, a clock offset of -1.7e9 s, estimated with --time-offset auto."""
    images = tmp_path / "images"
    images.mkdir()
    for name, t in recorded.image_times.items():
        if name == recorded.moving_image:
            continue  # the estimate below must put every image in a still period
        shutil.copyfile(recorded.root / "images" / name, images / f"frame_{t - TRUE_OFFSET_S:.3f}.png")
    files = list_images(images)
    board = load_board(recorded.root / "board.yaml")
    camera = load_camera(recorded.root / "camera.yaml")
    options = PoseSourceOptions(image_time_regex=r"frame_(?P<t>[0-9.]+)\.png", time_offset="auto")
    # without an offset the file-name times do not fall in the recording: a clear error
    with pytest.raises(DataError, match="lie outside the robot recording.*`time_offset"):
        load_poses_for_images(files, recorded.recording, None,
                              PoseSourceOptions(image_time_regex=options.image_time_regex))
    with pytest.raises(UsageError, match="needs the board poses"):
        load_poses_for_images(files, recorded.recording, None, options)
    poses, notes, skipped = load_poses_for_images(
        files, recorded.recording, None, options, board_poses_fn=board_poses_from_detection(board, camera, jobs=1)
    )
    note = next(n for n in notes if n.startswith("clock offset estimated (stop-and-go)"))
    low, high = (float(v) for v in note.split("equally good ")[1].split(" s,")[0].split(".."))
    # the true offset lies inside the reported range (3 decimals in the file names: 1 ms)
    assert low - 1e-3 <= TRUE_OFFSET_S <= high + 1e-3, (low, high, TRUE_OFFSET_S)
    assert high - low < 1.0  # one dwell's worth of slack at most
    assert not skipped and len(poses.image_names) == N_IMAGES
    csv_poses = read_robot_csv(recorded.root / "robot.csv")
    for g_rec, g_csv in zip(poses.gripper2base, csv_poses.gripper2base):
        assert transform_difference(g_rec, g_csv)[0] < 2e-6


@needs_ur_rtde
def test_video_rate_offset_within_one_sample_period(recorded):
    """30 fps board poses along the whole trajectory (moves included), host clock."""
    rng = np.random.default_rng(8)
    trajectory = emu.Trajectory.from_dict(recorded.trajectory)
    rig = recorded.sim.rig
    t_ctrl = np.arange(START_S + 0.3, START_S + trajectory.duration_s - 0.3, 1 / 30.0)
    target2cam = []
    for t in t_ctrl:
        g2b = transform_from_pose_rotvec(trajectory.tcp2base_at(t - START_S))
        t2c = invert_transform(rig.cam2hand) @ invert_transform(g2b) @ rig.target2world
        # PnP-like noise: 0.02 deg rotation, 0.1 mm translation
        noise = transform_from_pose_rotvec(np.r_[rng.normal(scale=1e-4, size=3), rng.normal(scale=3.5e-4, size=3)])
        target2cam.append(t2c @ noise)
    target2cam = np.array(target2cam)
    host_times = t_ctrl - TRUE_OFFSET_S
    rec = read_recording(recorded.recording)
    estimate = estimate_offset_video(rec.track, host_times, target2cam)
    error_s = estimate.offset_s - TRUE_OFFSET_S
    assert abs(error_s) < rec.period_s, (error_s, estimate)
    # the reported 3 sigma range (about +-1.5 ms here) holds the truth; 4 ms of slack keeps a rare
    # unlucky recording from failing the test
    assert estimate.low_s - 0.004 <= TRUE_OFFSET_S <= estimate.high_s + 0.004
    assert estimate.confidence > 0.5
    # the same through the loader: frames in motion are left out, the still ones get the station pose
    names = [f"frame_{t:.4f}.png" for t in host_times]
    files = [Path("/nonexistent") / n for n in names]  # only the names are read
    poses, notes, skipped = load_poses_for_images(
        files, recorded.recording, None,
        PoseSourceOptions(image_time_regex=r"frame_(?P<t>[0-9.]+)\.png", time_offset="auto"),
        board_poses_fn=dict(zip(names, target2cam)),
    )
    assert any(n.startswith("clock offset estimated (video)") for n in notes)
    # frames where the model TCP moves at twice the 5 mm/s limit or more must be left out
    fast = [np.linalg.norm(trajectory.tcp_speed_at(t - START_S)[:3]) > 0.010 for t in t_ctrl]
    assert sum(fast) > 100
    for name, is_fast in zip(names, fast):
        if is_fast:
            assert name in skipped and "moved" in skipped[name]
    assert 0 < len(poses.image_names) < len(names)
    for name, g in zip(poses.image_names, poses.gripper2base):
        t = t_ctrl[names.index(name)]
        expected = transform_from_pose_rotvec(trajectory.tcp2base_at(t - START_S))
        assert transform_difference(g, expected)[0] < 2e-5


# ------------------------------------------------------------- record.py text and binary

RECORD_CONFIGURATION = [  # examples/record_configuration.xml of UR's RTDE client library
    ("timestamp", "DOUBLE"), ("target_q", "VECTOR6D"), ("target_qd", "VECTOR6D"), ("target_qdd", "VECTOR6D"),
    ("target_current", "VECTOR6D"), ("target_moment", "VECTOR6D"), ("actual_q", "VECTOR6D"),
    ("actual_qd", "VECTOR6D"), ("actual_current", "VECTOR6D"), ("joint_control_output", "VECTOR6D"),
    ("actual_TCP_pose", "VECTOR6D"), ("actual_TCP_speed", "VECTOR6D"), ("actual_TCP_force", "VECTOR6D"),
    ("target_TCP_pose", "VECTOR6D"), ("target_TCP_speed", "VECTOR6D"), ("actual_digital_input_bits", "UINT64"),
    ("joint_temperatures", "VECTOR6D"), ("actual_execution_time", "DOUBLE"), ("robot_mode", "INT32"),
    ("joint_mode", "VECTOR6INT32"), ("safety_mode", "INT32"), ("actual_tool_accelerometer", "VECTOR3D"),
    ("speed_scaling", "DOUBLE"), ("target_speed_fraction", "DOUBLE"), ("actual_momentum", "DOUBLE"),
    ("actual_main_voltage", "DOUBLE"), ("actual_robot_voltage", "DOUBLE"), ("actual_robot_current", "DOUBLE"),
    ("actual_joint_voltage", "VECTOR6D"), ("actual_digital_output_bits", "UINT64"), ("runtime_state", "UINT32"),
]
_SIZE = {"VECTOR6D": 6, "VECTOR3D": 3, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}
_SCALAR = {"VECTOR6D": "DOUBLE", "VECTOR3D": "DOUBLE", "VECTOR6INT32": "INT32", "VECTOR6UINT32": "UINT32"}
_STRUCT = {"DOUBLE": "d", "INT32": "i", "UINT32": "I", "UINT64": "Q", "UINT8": "B", "BOOL": "?"}
TARGET_SHIFT = np.array([0.001, -0.002, 0.0005, 0.0, 0.0, 0.0])  # commanded pose differs from the measured one


def _record_samples(trajectory: dict, frequency_hz: float = 125.0) -> list[dict[str, object]]:
    """Data packages as a controller sends them (RTDE types), from the emulator's trajectory model."""
    model = emu.Trajectory.from_dict(trajectory)
    samples = []
    for tau in np.arange(0.0, model.duration_s, 1.0 / frequency_hz):
        pose = list(model.tcp2base_at(tau))
        samples.append({
            "timestamp": START_S + tau,
            "actual_TCP_pose": pose,
            "actual_TCP_speed": list(model.tcp_speed_at(tau)),
            "target_TCP_pose": list(np.add(pose, TARGET_SHIFT)),
            "robot_mode": 7, "safety_mode": 1, "joint_mode": [253] * 6, "runtime_state": 2,
            "actual_digital_input_bits": 0, "actual_digital_output_bits": 0,
        })
    return samples


def _value(sample: dict, name: str, rtde_type: str):
    if name in sample:
        return sample[name]
    size = _SIZE.get(rtde_type, 1)
    zero = 0.0 if _SCALAR.get(rtde_type, rtde_type) == "DOUBLE" else 0
    return [zero] * size if size > 1 else zero


def write_record_text(path: Path, samples: list[dict]) -> None:
    """As rtde/csv_writer.py: csv.writer, delimiter ' ', vectors as name_i, Python str() values."""
    with open(path, "w") as fh:  # record.py opens the file like this: csv's \r\n line ends
        writer = csv.writer(fh, delimiter=" ")
        writer.writerow([f"{n}_{i}" if _SIZE.get(t) else n
                         for n, t in RECORD_CONFIGURATION for i in range(_SIZE.get(t, 1))])
        for sample in samples:
            row = []
            for name, rtde_type in RECORD_CONFIGURATION:
                value = _value(sample, name, rtde_type)
                row.extend(value if isinstance(value, list) else [value])
            writer.writerow(row)


def write_record_binary(path: Path, samples: list[dict], cut_last_record: bool = False) -> None:
    """As rtde/csv_binary_writer.py: names line, types line, then the raw big-endian payloads."""
    names = [f"{n}_{i}" if _SIZE.get(t) else n for n, t in RECORD_CONFIGURATION for i in range(_SIZE.get(t, 1))]
    types = [_SCALAR.get(t, t) for _, t in RECORD_CONFIGURATION for _ in range(_SIZE.get(t, 1))]
    fmt = ">" + "".join(_STRUCT[t] for t in types)
    out = bytearray((" ".join(names) + "\n").encode() + (" ".join(types) + "\n").encode())
    for sample in samples:
        values = []
        for name, rtde_type in RECORD_CONFIGURATION:
            value = _value(sample, name, rtde_type)
            values.extend(value if isinstance(value, list) else [value])
        out += struct.pack(fmt, *values)
    if cut_last_record:
        out = out[:-13]
    path.write_bytes(bytes(out))


@pytest.fixture(scope="module")
def record_trajectory() -> dict:
    return {
        "start_time_s": START_S, "move_s": 0.5,
        "stations": [{"pose": [0.4, -0.1, 0.3, 0.0, 3.1, 0.2], "dwell_s": 0.5},
                     {"pose": [0.45, 0.05, 0.35, 2.9, -1.0, 0.1], "dwell_s": 0.5}],
    }


@pytest.mark.parametrize("binary", [False, True])
def test_record_py_files_read_back_exactly(tmp_path, record_trajectory, binary):
    samples = _record_samples(record_trajectory)
    path = tmp_path / ("robot_data.bin" if binary else "robot_data.csv")
    (write_record_binary if binary else write_record_text)(path, samples)
    assert sniff_recording(path) == ("record-binary" if binary else "record")
    rec = read_recording(path)
    assert rec.format == ("record-binary" if binary else "record")
    np.testing.assert_array_equal(rec.timestamps_s, [s["timestamp"] for s in samples])  # full precision
    expected = transform_from_pose_rotvec(np.array([s["actual_TCP_pose"] for s in samples]))
    np.testing.assert_allclose(rec.gripper2base, expected, atol=1e-15)
    np.testing.assert_array_equal(rec.tcp_speed, [s["actual_TCP_speed"] for s in samples])
    target = read_recording(path, pose_field="target_TCP_pose", format="record")
    np.testing.assert_allclose(target.gripper2base[:, :3, 3] - rec.gripper2base[:, :3, 3],
                               np.tile(TARGET_SHIFT[:3], (len(samples), 1)), atol=1e-12)


def test_record_binary_cut_off_and_images_matched_by_time(tmp_path, record_trajectory):
    samples = _record_samples(record_trajectory)
    path = tmp_path / "robot_data.bin"
    write_record_binary(path, samples, cut_last_record=True)
    rec = read_recording(path, format="record")
    assert len(rec.timestamps_s) == len(samples) - 1
    assert any("last record is cut off" in n for n in rec.notes)
    # two images, one per station, by controller times in session.yaml; one while moving
    model = emu.Trajectory.from_dict(record_trajectory)
    times = {"a.png": START_S + 0.25, "b.png": START_S + 1.25, "c.png": START_S + 0.75}
    session_file = tmp_path / "session.yaml"
    write_yaml(session_file, {"images": {n: {"controller_time_s": t} for n, t in times.items()}})
    files = [tmp_path / n for n in ("a.png", "b.png", "c.png")]
    poses, _, skipped = load_poses_for_images(files, path, session_file, PoseSourceOptions(pose_format="record"))
    assert poses.image_names == ["a.png", "b.png"] and list(skipped) == ["c.png"]
    for name, g in zip(poses.image_names, poses.gripper2base):
        expected = transform_from_pose_rotvec(model.tcp2base_at(times[name] - START_S))
        dt, dr = transform_difference(g, expected)
        assert dt < 1e-12 and dr < 1e-12


# ------------------------------------------------------------------ malformed recordings

UR_HEADER = "timestamp," + ",".join(f"actual_TCP_pose_{i}" for i in range(6)) + ",robot_mode"


def _row(t: float, x: float = 0.4) -> str:
    return f"{t:.6f},{x:.6f},-0.100000,0.300000,0.000000,3.100000,0.200000,7"


@pytest.mark.parametrize(
    "lines, message",
    [
        ([UR_HEADER, _row(1.0), _row(1.008), "1.016000,0.4,abc,0.3,0,3.1,0.2,7", _row(1.024)],
         r"rec.csv:4: column 'actual_TCP_pose_1' \(field 3\): 'abc' is not a number"),
        ([UR_HEADER, _row(1.0), "1.008000,0.4,-0.1,0.3,0,3.1,7", _row(1.016)],
         r"rec.csv:3: the row has 7 fields, the header has 8"),
        ([UR_HEADER, _row(1.0), "1.008000,0.4,-0.1,nan,0,3.1,0.2,7", _row(1.016)],
         r"rec.csv:3: column 'actual_TCP_pose_2' \(field 4\) is nan"),
        ([UR_HEADER, _row(1.0), _row(1.008), _row(0.5)], r"rec.csv:4: timestamp goes back from 1.008000 s \(line 3\)"),
        ([UR_HEADER.replace("actual_TCP_pose", "target_TCP_pose"), _row(1.0), _row(1.008)],
         r"rec.csv:1: no column\(s\) actual_TCP_pose_0.*pass `pose_field='target_TCP_pose'`"),
        ([UR_HEADER + ",robot_mode", _row(1.0) + ",7"], r"rec.csv:1: column 'robot_mode' appears twice"),
        ([UR_HEADER, _row(1.0, 400.0), _row(1.008, 400.0)],
         r"rec.csv:2: column 'actual_TCP_pose_0' is 400 m: positions up to 400 m.*look like millimetres"),
        ([UR_HEADER, _row(1.0)], r"rec.csv: 1 data rows: a recording needs at least 2"),
    ],
)
def test_malformed_ur_rtde_recordings_name_file_line_and_column(tmp_path, lines, message):
    path = tmp_path / "rec.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(PoseFileError, match=message):
        read_recording(path)


def test_cut_off_last_row_is_dropped_with_a_note(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("\n".join([UR_HEADER, _row(1.0), _row(1.008), _row(1.016), "1.024000,0.4,-0.1"]))
    rec = read_recording(path)
    assert len(rec.timestamps_s) == 3
    assert any("rec.csv:5: the last row has no line end" in n for n in rec.notes)


def test_repeated_rows_keep_the_first_and_count_the_mixed_ones(tmp_path):
    path = tmp_path / "rec.csv"
    rows = [_row(1.0), _row(1.008), _row(1.008, 0.41), _row(1.016), _row(1.032, 0.42), _row(1.032, 0.42),
            _row(1.040)]
    path.write_text("\n".join([UR_HEADER, *rows]) + "\n")
    rec = read_recording(path)
    np.testing.assert_allclose(rec.timestamps_s, [1.0, 1.008, 1.016, 1.032, 1.040])
    assert rec.gripper2base[1, 0, 3] == pytest.approx(0.4)  # the first row of timestamp 1.008
    assert (rec.repeated_rows, rec.mixed_rows, rec.missing_samples) == (2, 1, 1)
    np.testing.assert_array_equal(rec.track.lines, [2, 3, 5, 6, 8])


def _binary(names: list[str], types: list[str], records: list[tuple], fmt: str) -> bytes:
    out = (" ".join(names) + "\n" + " ".join(types) + "\n").encode()
    return out + b"".join(struct.pack(fmt, *r) for r in records)


BIN_NAMES = ["timestamp", *(f"actual_TCP_pose_{i}" for i in range(6)), "robot_mode"]
BIN_TYPES = ["DOUBLE"] * 7 + ["INT32"]


@pytest.mark.parametrize(
    "data, message",
    [
        (_binary(BIN_NAMES, BIN_TYPES[:-1], [], ">7d"), r"rec.bin:2: 7 types for 8 column names"),
        (_binary(BIN_NAMES, BIN_TYPES[:-1] + ["FLOAT"], [], ">7d"),
         r"rec.bin:2: column 'robot_mode' \(field 8\) has unknown type 'FLOAT'"),
        (_binary(BIN_NAMES, BIN_TYPES, [(1.0, .4, 0, .3, 0, 3, 0, 7), (1.008, .4, 0, math.nan, 0, 3, 0, 7)], ">7di"),
         r"rec.bin: record 2 \(byte \d+\), column 'actual_TCP_pose_2' is nan"),
        (_binary(BIN_NAMES, BIN_TYPES, [], ">7di") + b"\x00" * 10, r"rec.bin: no complete records"),
    ],
)
def test_malformed_binary_recordings(tmp_path, data, message):
    path = tmp_path / "rec.bin"
    path.write_bytes(data)
    with pytest.raises(PoseFileError, match=message):
        read_recording(path, format="record-binary")


def test_not_a_recording_and_bad_pose_field(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("x,y,z,rx,ry,rz\n0.4,0,0.3,0,3,0\n")
    assert sniff_recording(path) is None
    with pytest.raises(PoseFileError, match=r"poses.csv:1: not an RTDE recording"):
        read_recording(path)
    with pytest.raises(UsageError, match="`pose_field` must be one of"):
        read_recording(path, pose_field="tcp_pose")
