"""Tests of the RTDE emulator, driven by the real ur_rtde 1.6.5 client.

Every network test starts its own emulator process on its own loopback address
(ur_rtde always uses port 30004). Expected poses and speeds are computed here with
scipy, independently of the emulator's pure-Python quaternion code.
"""

from __future__ import annotations

import csv
import math
import random
import re
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from tests.support import rtde_emulator as emu
from tests.support.emulator_process import (
    EMULATOR_SCRIPT,
    EmulatorStartError,
    free_loopback_host,
    running_emulator,
)

try:
    import rtde_io
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_io = rtde_receive = None

needs_ur_rtde = pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")
#: every test here starts the RTDE emulator as a separate process: the slow part of the suite
pytestmark = pytest.mark.slow

START_S = 1234.5
# Station A is rotated by ~3.11 rad (close to pi), so the move to B wraps the
# rotation vector; B is a protective stop.
POSE_A = [0.40, -0.10, 0.30, 0.0, 3.1, 0.2]
POSE_B = [0.45, 0.05, 0.35, 2.9, -1.0, 0.1]
DWELL_A_S, MOVE_S, DWELL_B_S = 1.5, 0.8, 1.2
TWO_STATIONS = {
    "start_time_s": START_S,
    "move_s": MOVE_S,
    "stations": [
        {"pose": POSE_A, "dwell_s": DWELL_A_S, "label": "A"},
        {"pose": POSE_B, "dwell_s": DWELL_B_S, "safety_mode": 3, "label": "B"},
    ],
}
MARGIN_S = 0.05  # keep samples this far from segment boundaries


def cubic(u: float) -> tuple[float, float]:
    """The emulator's default time profile and its derivative."""
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


@contextmanager
def connected_receiver(host: str, frequency_hz: float = -1.0, variables: list[str] | None = None):
    """An RTDEReceiveInterface that is always disconnected (disconnect sleeps 0.5 s)."""
    receiver = rtde_receive.RTDEReceiveInterface(host, frequency_hz, variables or [])
    try:
        yield receiver
    finally:
        receiver.disconnect()


def consistent_sample(receiver) -> dict:
    """Read several getters from one data package (same timestamp before and after)."""
    for _ in range(100):
        before = receiver.getTimestamp()
        sample = {
            "timestamp": before,
            "pose": receiver.getActualTCPPose(),
            "speed": receiver.getActualTCPSpeed(),
            "robot_mode": receiver.getRobotMode(),
            "safety_mode": receiver.getSafetyMode(),
            "safety_status_bits": receiver.getSafetyStatusBits(),
        }
        if receiver.getTimestamp() == before:
            return sample
    raise AssertionError("no consistent sample in 100 tries: packages arrive too fast?")


def wait_until(predicate, timeout_s: float, step_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def assert_multiples(timestamps: list[float], step_s: float) -> np.ndarray:
    """Distinct timestamps differ by whole multiples of step_s; return the multiples."""
    distinct = np.unique(np.asarray(timestamps))
    ratios = np.diff(distinct) / step_s
    assert distinct.size >= 3
    np.testing.assert_allclose(ratios, np.round(ratios), atol=1e-6)
    return np.round(ratios).astype(int)


# --------------------------------------------------------------------------------------
# Trajectory math (no network)
# --------------------------------------------------------------------------------------


def test_rotvec_quaternion_round_trip_matches_scipy():
    rng = np.random.default_rng(12)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, math.pi - 1e-6, size=200)
    angles[:5] = [0.0, 1e-13, 1e-7, math.pi - 1e-9, math.pi - 1e-6]
    for rotvec in axes * angles[:, None]:
        quaternion = emu.quaternion_from_rotvec(rotvec)
        x, y, z, w = Rotation.from_rotvec(rotvec).as_quat()
        assert min(np.abs(np.subtract(quaternion, (w, x, y, z))).max(),
                   np.abs(np.add(quaternion, (w, x, y, z))).max()) < 1e-12
        np.testing.assert_allclose(emu.rotvec_from_quaternion(quaternion), rotvec, atol=1e-9)


def test_canonical_rotvec_wraps_angles_above_pi():
    rng = np.random.default_rng(3)
    for _ in range(100):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(math.pi + 1e-6, 6.0 * math.pi)
        wrapped = np.asarray(emu.canonical_rotvec(axis * angle))
        assert np.linalg.norm(wrapped) <= math.pi + 1e-12
        difference = Rotation.from_rotvec(wrapped).inv() * Rotation.from_rotvec(axis * angle)
        assert difference.magnitude() < 1e-9
    unchanged = [0.0, 0.0, -math.pi]  # angle exactly pi: both signs are valid, keep it
    assert emu.canonical_rotvec(unchanged) == tuple(unchanged)


def test_slerp_matches_scipy_along_the_short_arc():
    rotations = Rotation.from_rotvec([POSE_A[3:], POSE_B[3:]])
    reference = Slerp([0.0, 1.0], rotations)
    q0 = emu.quaternion_from_rotvec(POSE_A[3:])
    q1 = emu.quaternion_from_rotvec(POSE_B[3:])
    for fraction in np.linspace(0.0, 1.0, 21):
        ours = Rotation.from_rotvec(emu.rotvec_from_quaternion(emu.slerp(q0, q1, fraction)))
        assert (reference([fraction])[0].inv() * ours).magnitude() < 1e-9


def test_angular_speed_is_smooth_where_the_rotation_vector_flips():
    # about z from +3.0 rad to -3.0 rad: the short way passes through pi, where the
    # reported rotation vector jumps from (0, 0, +pi) to (0, 0, -pi)
    trajectory = emu.Trajectory.from_dict({
        "profile": "linear", "move_s": 1.0,
        "stations": [{"pose": [0, 0, 0, 0, 0, 3.0]}, {"pose": [0, 0, 0, 0, 0, -3.0]}],
    })
    rz = [trajectory.tcp2base_at(tau)[5] for tau in np.linspace(0.01, 0.99, 99)]
    assert max(rz) > 3.1 and min(rz) < -3.1  # the flip happened
    assert all(abs(v) <= math.pi for v in rz)
    expected = 2.0 * math.pi - 6.0  # rad/s, constant for the linear profile
    for tau in np.linspace(0.01, 0.99, 99):
        np.testing.assert_allclose(trajectory.tcp_speed_at(tau), [0, 0, 0, 0, 0, expected],
                                   atol=1e-6)


def test_trajectory_states_and_validation():
    trajectory = emu.Trajectory.from_dict(TWO_STATIONS)
    assert trajectory.duration_s == pytest.approx(DWELL_A_S + MOVE_S + DWELL_B_S)
    assert trajectory.state_at(0.0).station == 0
    assert trajectory.state_at(DWELL_A_S + MOVE_S / 2).station is None
    final = trajectory.state_at(100.0)  # holds the last station
    assert (final.station, final.safety_mode, final.robot_mode) == (1, 3, 7)
    assert final.safety_status_bits == (1 << 2) | (1 << 10)
    assert final.tcp2base == tuple(POSE_B)

    with pytest.raises(emu.TrajectoryError, match=r"stations\[0\]\.pose: expected a list of 6"):
        emu.Trajectory.from_dict({"stations": [{"pose": [0, 0, 0, 0, 0]}]})
    with pytest.raises(emu.TrajectoryError, match=r"unknown keys \['dwell'\]"):
        emu.Trajectory.from_dict({"stations": [{"pose": POSE_A, "dwell": 1}]})
    with pytest.raises(emu.TrajectoryError, match="driven by the stations"):
        emu.Trajectory.from_dict({"stations": [{"pose": POSE_A}], "outputs": {"robot_mode": 3}})
    with pytest.raises(emu.TrajectoryError, match=r"UINT32 in \[0, 4294967295\], got -1"):
        emu.Trajectory.from_dict({"stations": [{"pose": POSE_A}],
                                  "outputs": {"script_control_line": -1}})


def test_bad_trajectory_file_exits_with_status_2(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"stations": [{"pose": [1, 2, 3]}]}', encoding="utf-8")
    result = subprocess.run(
        [sys.executable, str(EMULATOR_SCRIPT), "--host", "127.0.0.1", "--trajectory", str(path)],
        capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "stations[0].pose: expected a list of 6 numbers, got 3 values" in result.stderr
    assert "READY" not in result.stdout
    with pytest.raises(EmulatorStartError, match="exit status 2"):
        with running_emulator({"stations": []}, free_loopback_host()):
            pass  # pragma: no cover


def test_free_loopback_host_skips_an_address_in_use():
    port = 39_999  # not 30004, so parallel emulator tests cannot interfere
    probe = socket.socket()
    probe.bind(("127.0.0.250", port))
    probe.listen()
    try:
        for seed in range(4):  # whichever of the two it tries first
            host = free_loopback_host(port=port, first=250, last=251, rng=random.Random(seed))
            assert host == "127.0.0.251"
    finally:
        probe.close()


# --------------------------------------------------------------------------------------
# With the real ur_rtde client
# --------------------------------------------------------------------------------------


@needs_ur_rtde
def test_receive_interface_follows_the_scripted_trajectory():
    host = free_loopback_host()
    variables = ["timestamp", "actual_TCP_pose", "actual_TCP_speed", "robot_mode",
                 "safety_mode", "safety_status_bits"]
    rotation_a, rotation_b = Rotation.from_rotvec([POSE_A[3:], POSE_B[3:]])
    relative = (rotation_b * rotation_a.inv()).as_rotvec()  # base frame
    slerp_ab = Slerp([0.0, 1.0], Rotation.from_rotvec([POSE_A[3:], POSE_B[3:]]))
    position_a, position_b = np.array(POSE_A[:3]), np.array(POSE_B[:3])
    counts = {"dwell_a": 0, "move": 0, "dwell_b": 0}
    timestamps = []
    with running_emulator(TWO_STATIONS, host), \
            connected_receiver(host, 125.0, variables) as receiver:
        assert receiver.isConnected()
        first = receiver.getTimestamp()
        assert START_S <= first < START_S + 0.5  # clock starts at the START request
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            sample = consistent_sample(receiver)
            tau = sample["timestamp"] - START_S
            timestamps.append(sample["timestamp"])
            pose, speed = np.array(sample["pose"]), np.array(sample["speed"])
            if tau < DWELL_A_S - MARGIN_S:
                counts["dwell_a"] += 1
                np.testing.assert_allclose(pose, POSE_A, atol=1e-6)
                np.testing.assert_allclose(speed, 0.0, atol=1e-9)
                assert (sample["robot_mode"], sample["safety_mode"]) == (7, 1)
                assert sample["safety_status_bits"] == 1
            elif DWELL_A_S + MARGIN_S < tau < DWELL_A_S + MOVE_S - MARGIN_S:
                counts["move"] += 1
                fraction, rate = cubic((tau - DWELL_A_S) / MOVE_S)
                np.testing.assert_allclose(
                    pose[:3], position_a + fraction * (position_b - position_a), atol=1e-9)
                assert np.linalg.norm(pose[3:]) <= math.pi
                error = slerp_ab([fraction])[0].inv() * Rotation.from_rotvec(pose[3:])
                assert error.magnitude() < 1e-9
                assert np.linalg.norm(speed[:3]) > 1e-3
                np.testing.assert_allclose(speed[:3], rate / MOVE_S * (position_b - position_a),
                                           atol=1e-6)
                np.testing.assert_allclose(speed[3:], rate / MOVE_S * relative, atol=1e-6)
                assert (sample["robot_mode"], sample["safety_mode"]) == (7, 1)
            elif tau > DWELL_A_S + MOVE_S + MARGIN_S:
                counts["dwell_b"] += 1
                np.testing.assert_allclose(pose, POSE_B, atol=1e-6)
                np.testing.assert_allclose(speed, 0.0, atol=1e-9)
                assert sample["safety_mode"] == 3  # protective stop
                assert sample["safety_status_bits"] & (1 << 2)
                if tau > DWELL_A_S + MOVE_S + 0.3:
                    break
            time.sleep(0.01)
    assert min(counts.values()) >= 5, counts
    # 125 Hz from a 500 Hz controller: every package is 4 control cycles later
    steps = assert_multiples(timestamps, 0.008)
    assert steps.min() == 1


@needs_ur_rtde
def test_default_variable_list_is_served_with_real_types():
    host = free_loopback_host()
    trajectory = {
        "start_time_s": START_S,
        "stations": [{"pose": POSE_A, "dwell_s": 30.0}],
        # registers come after payload/payload_cog/payload_inertia in the default
        # recipe: wrong field sizes anywhere before them would garble these values
        "outputs": {"output_int_register_12": 42, "output_int_register_19": -7,
                    "output_double_register_19": 2.5, "payload": 1.25,
                    "payload_cog": [0.01, 0.02, 0.03]},
    }
    with running_emulator(trajectory, host) as emulator, connected_receiver(host) as receiver:
        assert receiver.isConnected()
        np.testing.assert_allclose(receiver.getActualTCPPose(), POSE_A, atol=1e-6)
        assert receiver.getOutputIntRegister(12) == 42
        assert receiver.getOutputIntRegister(19) == -7
        assert receiver.getOutputDoubleRegister(12) == 0.0
        assert receiver.getOutputDoubleRegister(19) == 2.5
        assert receiver.getPayload() == 1.25
        assert receiver.getPayloadCog() == [0.01, 0.02, 0.03]
        assert receiver.getPayloadInertia() == [0.0] * 6
        assert receiver.getFtRawWrench() == [0.0] * 6
        assert receiver.getActualToolAccelerometer() == [0.0, 0.0, 9.81]
        assert receiver.getJointMode() == [253] * 6
        np.testing.assert_allclose(receiver.getActualQ(), emu.HOME_Q)
        assert receiver.getRobotMode() == 7
        assert receiver.getRuntimeState() == 2  # PLAYING
        assert receiver.getRobotStatus() == 3  # power on, program running
        assert receiver.getSafetyStatusBits() == 1
        assert not receiver.isProtectiveStopped()
        timestamps = [receiver.getTimestamp()]
        while len(set(timestamps)) < 20:
            time.sleep(0.001)
            timestamps.append(receiver.getTimestamp())
        assert_multiples(timestamps, 0.002)  # default frequency on e-Series: 500 Hz
        log = emulator.log_text()
    setup = re.search(r"setup outputs: recipe 1, (\d+) variables at (\S+) Hz: (\S+)", log)
    assert setup is not None, log
    names = setup.group(3).split(",")
    assert (int(setup.group(1)), setup.group(2)) == (len(names), "500")
    assert names[:2] == ["timestamp", "target_q"]
    assert names[-1] == "output_double_register_19"
    for name in ("actual_TCP_pose", "actual_TCP_speed", "robot_mode", "safety_mode",
                 "runtime_state", "robot_status_bits", "safety_status_bits", "ft_raw_wrench",
                 "payload", "payload_cog", "payload_inertia", "output_int_register_2"):
        assert name in names


@needs_ur_rtde
def test_unknown_variable_raises_runtime_error():
    host = free_loopback_host()
    with running_emulator(TWO_STATIONS, host) as emulator:
        with pytest.raises(RuntimeError, match=r"not found by the controller: \[not_a_variable\]"):
            rtde_receive.RTDEReceiveInterface(host, 125.0, ["timestamp", "not_a_variable"])
        assert emulator.wait_for_log("NOT_FOUND: not_a_variable")


@needs_ur_rtde
def test_refused_start_leaves_client_disconnected():
    host = free_loopback_host()
    with running_emulator(TWO_STATIONS, host, refuse_start=True) as emulator, \
            connected_receiver(host, 125.0, ["timestamp"]) as receiver:
        # the constructor gives up after ur_rtde's 2.5 s read deadline
        assert not receiver.isConnected()
        assert "start: refused" in emulator.log_text()


@needs_ur_rtde
@pytest.mark.parametrize("die_mode", ["close", "reset", "hang"])
def test_dying_controller_is_noticed(die_mode):
    host = free_loopback_host()
    trajectory = {"stations": [{"pose": POSE_A, "dwell_s": 60.0}]}
    with running_emulator(trajectory, host, die_after=0.5, die_mode=die_mode) as emulator, \
            connected_receiver(host, 125.0, ["timestamp"]) as receiver:
        assert receiver.isConnected()
        # close/reset are seen at once, hang after ur_rtde's 2.5 s read deadline
        assert wait_until(lambda: not receiver.isConnected(), timeout_s=10.0)
        if die_mode == "hang":
            assert emulator.process.poll() is None  # still running, just silent
        else:
            assert emulator.wait(5.0) == 0
        last = receiver.getTimestamp()
        assert 1000.4 <= last <= 1000.0 + 0.5 + 1.0  # default start_time_s 1000


@needs_ur_rtde
def test_file_recording_csv_format(tmp_path):
    host = free_loopback_host()
    trajectory = {
        "start_time_s": START_S, "move_s": 0.4,
        "stations": [{"pose": POSE_A, "dwell_s": 0.3}, {"pose": POSE_B, "dwell_s": 5.0}],
    }
    path = tmp_path / "recording.csv"
    recorded = ["timestamp", "actual_TCP_pose", "robot_mode", "joint_mode"]
    with running_emulator(trajectory, host), \
            connected_receiver(host, 125.0, recorded + ["actual_TCP_speed"]) as receiver:
        assert receiver.startFileRecording(str(path), recorded)
        wait_until(lambda: receiver.getTimestamp() > START_S + 0.9, timeout_s=10.0, step_s=0.01)
        assert receiver.stopFileRecording()
    lines = path.read_text(encoding="ascii").splitlines()
    assert lines[0] == ("timestamp,"
                        + ",".join(f"actual_TCP_pose_{i}" for i in range(6))
                        + ",robot_mode,"
                        + ",".join(f"joint_mode_{i}" for i in range(6)))
    rows = list(csv.reader(lines[1:]))
    assert len(rows) >= 50
    fixed6 = re.compile(r"^-?\d+\.\d{6}$")
    for row in rows:
        assert len(row) == 14
        assert all(fixed6.match(value) for value in row[:7]), row  # doubles: %.6f
        assert row[7] == "7" and row[8:] == ["253"] * 6  # integers: plain
    timestamps = [float(row[0]) for row in rows]
    assert timestamps == sorted(timestamps)
    assert_multiples(timestamps, 0.008)
    at_b = [row for row in rows if float(row[0]) > START_S + 0.3 + 0.4 + 0.02]
    assert at_b and all(row[1:7] == [f"{v:.6f}" for v in POSE_B] for row in at_b)


@needs_ur_rtde
def test_io_interface_inputs_reach_the_emulator():
    host = free_loopback_host()
    with running_emulator(TWO_STATIONS, host) as emulator:
        io = rtde_io.RTDEIOInterface(host)
        try:
            assert io.isConnected()
            assert io.setInputIntRegister(18, 1234)
            assert io.setInputDoubleRegister(19, 0.25)
            assert emulator.wait_for_log("input_int_register_18=1234")
            assert emulator.wait_for_log("input_double_register_19=0.25")
            # a second client may not claim the same input registers
            with pytest.raises(RuntimeError, match="already in use"):
                rtde_io.RTDEIOInterface(host)
        finally:
            io.disconnect()  # sends PAUSE and blocks on the reply: only while the emulator runs
        assert emulator.wait_for_log("pause: accepted")
        assert emulator.wait_for_log("IN_USE")
        log = emulator.log_text()
    # rtde_io sets up 16 input recipes, all sharing input_int_register_23
    assert len(re.findall(r"setup inputs: recipe ([1-9]\d*):", log)) >= 16


@needs_ur_rtde
def test_sigterm_shuts_down_cleanly():
    host = free_loopback_host()
    with running_emulator(TWO_STATIONS, host) as emulator, \
            connected_receiver(host, 125.0, ["timestamp"]) as receiver:
        assert receiver.isConnected()
        emulator.process.send_signal(signal.SIGTERM)
        assert emulator.wait(5.0) == 0
        assert wait_until(lambda: not receiver.isConnected(), timeout_s=5.0)
        assert "exiting with status 0" in emulator.log_text()


@needs_ur_rtde
def test_time_scale_and_exit_at_end():
    host = free_loopback_host()
    trajectory = {"start_time_s": START_S, "move_s": 0.5,
                  "stations": [{"pose": POSE_A, "dwell_s": 1.0}, {"pose": POSE_B, "dwell_s": 1.0}]}
    timestamps = []
    with running_emulator(trajectory, host, time_scale=5, at_end="exit") as emulator, \
            connected_receiver(host, 125.0, ["timestamp", "actual_TCP_pose"]) as receiver:
        while receiver.isConnected() and len(timestamps) < 2000:
            timestamps.append(receiver.getTimestamp())
            time.sleep(0.002)
        assert emulator.wait(5.0) == 0
        assert not receiver.isConnected()
        np.testing.assert_allclose(receiver.getActualTCPPose(), POSE_B, atol=1e-6)
    assert_multiples(timestamps, 5 * 0.008)  # 125 Hz wall clock, 5x controller time
    assert max(timestamps) >= START_S + 2.5 - 0.1


@needs_ur_rtde
def test_clock_origin_launch_counts_from_readiness():
    host = free_loopback_host()
    with running_emulator(TWO_STATIONS, host, clock_origin="launch"):
        time.sleep(0.3)
        with connected_receiver(host, 125.0, ["timestamp"]) as receiver:
            assert receiver.getTimestamp() >= START_S + 0.3
            timestamps = [receiver.getTimestamp()]
            while len(set(timestamps)) < 10:
                time.sleep(0.002)
                timestamps.append(receiver.getTimestamp())
    # this client's send times are offset from the clock origin by an arbitrary
    # amount, yet its timestamps are whole 2 ms controller cycles since start_time_s
    cycles = (np.asarray(timestamps) - START_S) / 0.002
    np.testing.assert_allclose(cycles, np.round(cycles), atol=1e-6)
