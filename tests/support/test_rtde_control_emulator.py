"""Control mode of the RTDE emulator, driven by ur_rtde 1.6.5's own RTDEControlInterface.

Every network test starts its own emulator process on its own loopback address (the
control interface always uses ports 29999, 30003 and 30004). Expected poses are
computed here with numpy and scipy from the UR5e's DH parameters, independently of the
emulator's pure-Python kinematics. Motions are checked on what an RTDEReceiveInterface
on the same emulator reports, sampled by a thread while the control call blocks (the
ur_rtde calls release the GIL). Only samples whose timestamp is the same before and
after reading all getters are kept, so every sample comes from one data package
(ur_rtde's own CSV recording mixes packages within a row).
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from tests.support import controller as ctl
from tests.support import rtde_emulator as emu
from tests.support import ur_kinematics as kin
from tests.support.emulator_process import EMULATOR_SCRIPT, free_loopback_host, running_emulator

try:
    import dashboard_client
    import rtde_control
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    dashboard_client = rtde_control = rtde_receive = None

needs_ur_rtde = pytest.mark.skipif(rtde_control is None, reason="ur_rtde is not installed")
#: every test here starts the RTDE emulator as a separate process: the slow part of the suite
pytestmark = pytest.mark.slow

TIME_SCALE = 4.0  # controller seconds per wall-clock second in the motion tests
START_Q = np.array(ctl.DEFAULT_START_Q)
# UR5e DH parameters (Universal Robots' published values), written out again here
DH_D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
DH_A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
DH_ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
RECEIVED = ["timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "actual_TCP_speed",
            "safety_mode", "runtime_state", "robot_status_bits", "safety_status_bits"]


def tcp2base_numpy(q, tcp2flange=None) -> np.ndarray:
    """(4, 4) TCP pose in the base frame by standard DH, numpy only."""
    transform = np.eye(4)
    for theta, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        transform = transform @ np.array([[ct, -st * ca, st * sa, a * ct],
                                          [st, ct * ca, -ct * sa, a * st],
                                          [0.0, sa, ca, d],
                                          [0.0, 0.0, 0.0, 1.0]])
    if tcp2flange is not None:
        offset = np.eye(4)
        offset[:3, :3] = Rotation.from_rotvec(tcp2flange[3:]).as_matrix()
        offset[:3, 3] = tcp2flange[:3]
        transform = transform @ offset
    return transform


def assert_pose_close(pose, transform, position_m=1e-9, rotation_rad=1e-9) -> None:
    """A UR pose [x, y, z, rx, ry, rz] equals a (4, 4) transform within the tolerances."""
    pose = np.asarray(pose)
    np.testing.assert_allclose(pose[:3], transform[:3, 3], atol=position_m)
    difference = Rotation.from_rotvec(pose[3:]).inv() * Rotation.from_matrix(transform[:3, :3])
    assert difference.magnitude() < rotation_rad
    assert np.linalg.norm(pose[3:]) <= math.pi + 1e-12


def wait_until(predicate, timeout_s: float = 2.0, step_s: float = 0.005) -> bool:
    """Poll ``predicate``: the receiver's packages may trail the control client's by one."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


@contextmanager
def controlled_arm(control: dict, **options):
    """An emulator in control mode, a control interface and a receiver on it."""
    host = free_loopback_host()
    with running_emulator({"control": control}, host, **options) as emulator:
        control_interface = rtde_control.RTDEControlInterface(host)
        receiver = rtde_receive.RTDEReceiveInterface(host, 500.0, RECEIVED)
        try:
            yield emulator, control_interface, receiver
        finally:
            receiver.disconnect()  # each disconnect sleeps 0.5 s
            control_interface.disconnect()


@contextmanager
def sampling(receiver):
    """Collect one-package samples of the receiver in a thread; yields a dict of arrays.

    Keys: timestamp (N,), q (N, 6), qd (N, 6), pose (N, 6), speed (N, 6), safety_mode (N,);
    filled in when the block ends.
    """
    samples: list[tuple] = []
    stop = threading.Event()

    def sample() -> None:
        last = None
        while not stop.is_set():
            before = receiver.getTimestamp()
            values = (before, receiver.getActualQ(), receiver.getActualQd(), receiver.getActualTCPPose(),
                      receiver.getActualTCPSpeed(), receiver.getSafetyMode())
            if receiver.getTimestamp() == before and before != last:
                samples.append(values)
                last = before
            time.sleep(0.0005)

    thread = threading.Thread(target=sample, daemon=True)
    result: dict[str, np.ndarray] = {}
    thread.start()
    try:
        yield result
    finally:
        time.sleep(0.05)  # a few more packages at rest
        stop.set()
        thread.join()
    for index, key in enumerate(("timestamp", "q", "qd", "pose", "speed", "safety_mode")):
        result[key] = np.array([s[index] for s in samples])


# --------------------------------------------------------------------------------------
# Kinematics, time laws and configuration (no network)
# --------------------------------------------------------------------------------------


def test_forward_kinematics_and_jacobian_match_numpy():
    rng = np.random.default_rng(7)
    tcp2flange = np.array([0.01, -0.02, 0.15, 0.1, 0.2, -0.3])
    for q in rng.uniform(-math.pi, math.pi, size=(50, 6)):
        assert_pose_close(kin.forward_kinematics(q, tcp2flange), tcp2base_numpy(q, tcp2flange), 1e-12, 1e-11)
        # Jacobian against a central difference of the numpy FK (error O(h^2) ~ 1e-12)
        qd, h = rng.normal(size=6), 1e-6
        before, after = tcp2base_numpy(q - h * qd, tcp2flange), tcp2base_numpy(q + h * qd, tcp2flange)
        linear = (after[:3, 3] - before[:3, 3]) / (2 * h)
        angular = Rotation.from_matrix(after[:3, :3] @ before[:3, :3].T).as_rotvec() / (2 * h)
        np.testing.assert_allclose(kin.joint_to_tcp_speed(q, qd, tcp2flange), np.r_[linear, angular],
                                   atol=1e-8)


def test_inverse_kinematics_finds_every_branch_and_the_nearest():
    rng = np.random.default_rng(8)
    tcp2flange = [0.0, 0.0, 0.12, 0.0, 0.0, 0.4]
    counts = []
    for q in rng.uniform(-math.pi, math.pi, size=(60, 6)):
        pose = kin.forward_kinematics(q, tcp2flange)
        solutions = kin.inverse_kinematics_solutions(pose, q, tcp2flange)
        counts.append(len(solutions))
        np.testing.assert_allclose(solutions[0], q, atol=1e-9)  # the nearest comes first
        for solution in solutions:
            assert max(abs(v) for v in solution) <= 2 * math.pi
            assert_pose_close(pose, tcp2base_numpy(solution, tcp2flange), 1e-10, 1e-10)
        # from a nearby seed, the numerical tracker lands on the same branch
        tracked = kin.track_inverse_kinematics(pose, q + rng.normal(scale=0.01, size=6), tcp2flange)
        np.testing.assert_allclose(tracked, q, atol=1e-9)
    assert max(counts) == 8  # shoulder x wrist x elbow
    # singular: wrist (q5 = 0, only q4 + q6 is defined) and elbow stretched (q3 = 0)
    for q in rng.uniform(-math.pi, math.pi, size=(40, 6)) * [1, 1, 1, 1, 0, 1]:
        for joints in (q, q * [1, 1, 0, 1, 1, 1] + [0, 0, 0, 0, 0.7, 0]):
            pose = kin.forward_kinematics(joints, tcp2flange)
            solution = kin.inverse_kinematics(pose, joints, tcp2flange)
            assert_pose_close(pose, tcp2base_numpy(solution, tcp2flange), 1e-10, 1e-10)
    assert kin.inverse_kinematics([1.2, 0.0, 0.3, 0.0, math.pi, 0.0], START_Q) is None  # out of reach
    assert kin.inverse_kinematics([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], START_Q) is None  # inside the base column


def test_trapezoid_and_stop_time_laws():
    law = ctl.TimeLaw.trapezoid(10.0, length=1.0, speed=0.5, acceleration=2.0)
    assert law.end_time == pytest.approx(10.0 + 2 * 0.25 + (1.0 - 2 * 0.0625) / 0.5)
    times = np.linspace(9.9, law.end_time + 0.1, 2001)
    s, v = np.array([law.at(t) for t in times]).T
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0) and v.max() == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0.0)
    assert np.abs(np.diff(v) / np.diff(times)).max() <= 2.0 + 1e-6
    assert law.time_at(0.5) == pytest.approx(10.0 + 0.25 + (0.5 - 0.0625) / 0.5)
    triangle = ctl.TimeLaw.trapezoid(0.0, length=0.01, speed=1.0, acceleration=1.0)
    assert triangle.at(triangle.end_time / 2)[1] == pytest.approx(0.1)  # sqrt(a L)
    stopped = law.stopped(10.5, 1.0)  # cruising at 0.5: 0.25 s and 0.125 further
    assert stopped.end_time == pytest.approx(11.0) and stopped.end_s == pytest.approx(law.at(10.5)[0] + 0.125)
    hard = law.stopped(law.end_time - 0.05, 0.01)  # too gentle to stop before the target
    assert hard.end_s == pytest.approx(1.0)


def test_control_configuration_is_validated():
    scenario = emu.scenario_from_dict({"control": {}, "stations": []})
    assert isinstance(scenario, emu.ControlScenario)
    assert scenario.config.start_q == ctl.DEFAULT_START_Q
    start = kin.forward_kinematics(ctl.DEFAULT_START_Q)
    np.testing.assert_allclose(start[:3], [-0.4485, -0.1333, 0.2998], atol=1e-3)  # 0.47 m out
    np.testing.assert_allclose(tcp2base_numpy(START_Q)[:3, 2], [0, 0, -1], atol=1e-12)  # tool down
    bad = [
        ({"control": {"start_q": [0, 0, 0]}}, r"control\.start_q: expected a list of 6 numbers, got 3"),
        ({"control": {"speed": 1}}, r"control: unknown keys \['speed'\]"),
        ({"control": {}, "stations": [{"pose": [0, 0, 0, 0, 0, 0]}]}, "stations: expected none"),
        ({"control": {}, "move_s": 1.0}, "move_s: only for stations"),
        ({"control": {"safety_box": {"min": [0, 0, 0], "max": [1, 1]}}}, r"safety_box\.max: expected a list of 3"),
        ({"control": {"safety_box": {"min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0]}}},
         "the TCP at start_q, .* is outside the box"),
        ({"control": {"protective_stop_on_move": [0]}}, "expected a list of motion numbers >= 1"),
        ({"control": {"auto_unlock_s": -1}}, r"auto_unlock_s: expected a number of seconds >= 0"),
        ({"control": {}, "outputs": {"output_int_register_0": 5}}, "driven by the controlled arm or its control"),
        ({"control": {}, "outputs": {"actual_q": [0] * 6}}, "driven by the controlled arm"),
    ]
    for data, message in bad:
        with pytest.raises(emu.TrajectoryError, match=message):
            emu.scenario_from_dict(data)
    with pytest.raises(emu.TrajectoryError, match="load it with scenario_from_dict"):
        emu.Trajectory.from_dict({"control": {}})


def test_bad_control_config_exits_with_status_2(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"control": {"tcp_offset": [0, 0, 0.1]}}', encoding="utf-8")
    result = subprocess.run(
        [sys.executable, str(EMULATOR_SCRIPT), "--host", "127.0.0.1", "--trajectory", str(path)],
        capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "control.tcp_offset: expected a list of 6 numbers, got 3 values" in result.stderr
    assert "READY" not in result.stdout
    path.write_text('{"control": {}}', encoding="utf-8")
    result = subprocess.run(
        [sys.executable, str(EMULATOR_SCRIPT), "--host", "127.0.0.1", "--trajectory", str(path),
         "--at-end", "exit"], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "--at-end exit: needs stations" in result.stderr


# --------------------------------------------------------------------------------------
# With the real ur_rtde control client
# --------------------------------------------------------------------------------------


@needs_ur_rtde
def test_control_interface_connects_and_computes_kinematics():
    tcp2flange = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]
    box = {"min": [-0.8, -0.6, 0.05], "max": [0.2, 0.4, 0.8]}
    with controlled_arm({"tcp_offset": tcp2flange, "safety_box": box}) as (emulator, control, receiver):
        assert control.isConnected() and control.isProgramRunning()
        assert receiver.getRuntimeState() == 2 and receiver.getRobotStatus() == 3
        assert receiver.getSafetyMode() == 1 and not receiver.isProtectiveStopped()
        np.testing.assert_allclose(receiver.getActualQ(), START_Q, atol=1e-12)
        assert_pose_close(receiver.getActualTCPPose(), tcp2base_numpy(START_Q, tcp2flange))
        np.testing.assert_allclose(control.getTCPOffset(), tcp2flange, atol=1e-12)
        assert_pose_close(control.getForwardKinematics(), tcp2base_numpy(START_Q, tcp2flange))

        # IK of a reachable pose, checked against the numpy FK: the TCP lands on it
        target = [-0.35, -0.25, 0.35, 2.0, 2.3, 0.1]
        qnear = START_Q.tolist()
        assert control.getInverseKinematicsHasSolution(target, qnear)
        q = np.array(control.getInverseKinematics(target, qnear))
        assert_pose_close(target, tcp2base_numpy(q, tcp2flange), 1e-9, 1e-9)
        # getForwardKinematics(q) sends q only, but the script's command 44 reads the TCP
        # from input registers 6..11, which still hold qnear from the IK call (a trap of
        # ur_rtde 1.6.5 the emulator keeps: see its docstring); the current pose is exact
        np.testing.assert_allclose(control.getForwardKinematics(q.tolist()),
                                   kin.forward_kinematics(q, qnear), atol=1e-12)
        assert control.moveJ(q.tolist(), 1.0, 4.0)
        assert_pose_close(control.getForwardKinematics(), tcp2base_numpy(q, tcp2flange), 1e-9, 1e-9)
        assert wait_until(lambda: np.allclose(receiver.getActualQ(), q, rtol=0, atol=1e-12))
        assert_pose_close(receiver.getActualTCPPose(), tcp2base_numpy(q, tcp2flange), 1e-9, 1e-9)

        far = [1.5, 0.0, 0.3, 0.0, math.pi, 0.0]
        assert not control.getInverseKinematicsHasSolution(far)
        assert not control.getInverseKinematicsHasSolution(far, qnear)
        assert control.isPoseWithinSafetyLimits(target)
        assert not control.isPoseWithinSafetyLimits([-0.35, -0.25, 0.02, 2.0, 2.3, 0.1])  # below the box
        assert not control.isPoseWithinSafetyLimits(far)  # out of the box and of reach
        # inside the box, but the wrist would have to sit on the base axis: out of reach
        assert not control.isPoseWithinSafetyLimits([0.0, 0.0, 0.3, 2.2214415, 2.2214415, 0.0])
        assert control.isJointsWithinSafetyLimits(q.tolist())
        assert not control.isJointsWithinSafetyLimits([7.0, 0, 0, 0, 0, 0])
        assert control.isSteady()

        # IK without a solution is a script runtime error, as on a controller
        assert control.getInverseKinematics(far, qnear) == []
        assert wait_until(lambda: receiver.getRuntimeState() == 1, 2.0)
        assert not control.isProgramRunning()
        assert not control.moveJ(START_Q.tolist())
        assert control.reuploadScript()
        # the upload is asked for once more when the program is not running 10 s later: in the
        # full suite (not alone, cause not found) the first upload after the runtime error was
        # sometimes not followed by a running program; the second one must be
        if not wait_until(control.isProgramRunning, 10.0):
            print("first reupload not followed by a running program; emulator log:\n" + emulator.log_text()[-2000:])
            assert control.reuploadScript()
            assert wait_until(control.isProgramRunning, 10.0)
        assert control.moveJ(START_Q.tolist(), 1.0, 4.0)
        log = emulator.log_text()
        journal = emulator.commands()
    assert "'is in remote control' -> 'true'" in log
    assert "script runtime error: get_inverse_kin(): no solution" in log
    # the journal: every command as the controller received it, with its arguments, in order
    assert [e["index"] for e in journal] == list(range(1, len(journal) + 1))
    assert all(e["t"] <= f["t"] for e, f in zip(journal, journal[1:]))
    ik = [e for e in journal if e["command"] == "getInverseKinematics(args)"]
    assert [e["pose"] for e in ik] == [target, far]
    assert all(e["qnear"] == qnear for e in ik) and ik[0]["max_position_error"] == 1e-10
    checked = [e["pose"] for e in journal if e["command"] == "isPoseWithinSafetyLimits"]
    assert checked == [target, [-0.35, -0.25, 0.02, 2.0, 2.3, 0.1], far, [0.0, 0.0, 0.3, 2.2214415, 2.2214415, 0.0]]
    assert [e["q"] for e in journal if e["command"] == "isJointsWithinSafetyLimits"] == [q.tolist(),
                                                                                     [7.0, 0, 0, 0, 0, 0]]
    moves = [e for e in journal if e["command"] == "moveJ"]
    # the moveJ while the script was stopped never left the client (ur_rtde checks first)
    assert [e["q"] for e in moves] == [q.tolist(), START_Q.tolist()]
    assert all(e["speed"] == 1.0 and e["acceleration"] == 4.0 and e["asynchronous"] is False
               and e["program_running"] for e in moves)
    assert moves[0]["package"]["input_int_register_0"] == 1  # the raw package is kept too


@needs_ur_rtde
def test_move_j_and_move_l_follow_their_paths():
    speed_j, acceleration_j = 0.8, 3.0
    speed_l, acceleration_l = 0.15, 1.0
    with controlled_arm({}, time_scale=TIME_SCALE) as (_, control, receiver):
        target_q = START_Q + [0.5, -0.3, 0.4, 0.2, -0.6, 1.0]
        with sampling(receiver) as movej:
            assert control.moveJ(target_q.tolist(), speed_j, acceleration_j)
        assert wait_until(lambda: np.allclose(receiver.getActualQ(), target_q, rtol=0, atol=1e-12))
        start_pose = np.array(control.getForwardKinematics())
        target_pose = start_pose + [0.10, -0.05, -0.08, 0.0, 0.0, 0.0]
        target_pose[3:] = (Rotation.from_rotvec([0.0, 0.0, 0.4]) * Rotation.from_rotvec(start_pose[3:])).as_rotvec()
        with sampling(receiver) as movel:
            assert control.moveL(target_pose.tolist(), speed_l, acceleration_l)
        assert wait_until(lambda: receiver.getActualQd() == [0.0] * 6)
        assert_pose_close(target_pose, tcp2base_numpy(receiver.getActualQ()), 1e-9, 1e-9)

    q, qd = movej["q"], movej["qd"]
    assert (np.abs(qd).max(axis=1) > 0).sum() >= 20  # samples while moving
    # the leading joint (joint 5, 1 rad) keeps to the commanded speed; all joints in sync
    assert np.abs(qd).max() <= speed_j + 1e-12
    assert np.abs(qd).max() > 0.99 * speed_j
    fractions = (q - START_Q) / (target_q - START_Q)
    np.testing.assert_allclose(fractions, fractions[:, [0]] * np.ones((1, 6)), atol=1e-12)
    for pose, joints, speed, joint_speed in zip(movej["pose"], q, movej["speed"], qd):
        assert_pose_close(pose, tcp2base_numpy(joints))
        h = 1e-6  # TCP speed = d/dt FK(q(t)), checked by a central difference along qd
        before, after = tcp2base_numpy(joints - h * joint_speed), tcp2base_numpy(joints + h * joint_speed)
        np.testing.assert_allclose(speed[:3], (after[:3, 3] - before[:3, 3]) / (2 * h), atol=1e-8)
    assert np.all(movej["safety_mode"] == 1)

    positions = movel["pose"][:, :3]
    direction = target_pose[:3] - start_pose[:3]
    fraction = (positions - start_pose[:3]) @ direction / (direction @ direction)
    assert fraction.min() > -1e-12 and fraction.max() < 1 + 1e-12
    off_line = positions - start_pose[:3] - fraction[:, None] * direction
    assert np.abs(off_line).max() < 1e-9  # on the segment
    assert ((fraction > 0.1) & (fraction < 0.9)).sum() >= 20
    slerp = Slerp([0.0, 1.0], Rotation.from_rotvec([start_pose[3:], target_pose[3:]]))
    rotations = Rotation.from_rotvec(movel["pose"][:, 3:])
    assert (slerp(np.clip(fraction, 0, 1)).inv() * rotations).magnitude().max() < 1e-9  # in sync
    for pose, joints in zip(movel["pose"], movel["q"]):
        assert_pose_close(pose, tcp2base_numpy(joints))
    tool_speeds = np.linalg.norm(movel["speed"][:, :3], axis=1)
    assert tool_speeds.max() <= speed_l + 1e-12 and tool_speeds.max() > 0.99 * speed_l


@needs_ur_rtde
def test_async_move_j_stopped_by_stop_j():
    with controlled_arm({}, time_scale=TIME_SCALE) as (emulator, control, receiver):
        target_q = START_Q + [1.5, 0, 0, 0, 0, 0]
        assert control.getAsyncOperationProgress() < 0
        assert control.moveJ(target_q.tolist(), 0.5, 1.0, True)  # returns at once
        assert control.getAsyncOperationProgress() >= 0
        assert control.getAsyncOperationProgressEx().isAsyncOperationRunning()
        assert wait_until(lambda: receiver.getActualQ()[0] > 0.4, 10.0)
        assert not control.isSteady()
        with sampling(receiver) as stop:
            control.stopJ(2.0)  # synchronous: returns once the arm is at rest
        assert control.getAsyncOperationProgress() < 0
        assert control.isSteady()
        assert wait_until(lambda: receiver.getActualQd() == [0.0] * 6)
        stopped_at = receiver.getActualQ()[0]
        assert 0.4 < stopped_at < target_q[0] - 0.5
        np.testing.assert_allclose(receiver.getActualQ()[1:], START_Q[1:], atol=1e-12)
        # an asynchronous stop runs in the script's stop thread: progress >= 0 until at rest
        assert control.moveJ(START_Q.tolist(), 0.5, 1.0, True)
        assert wait_until(lambda: receiver.getActualQd()[0] < -0.3, 10.0)
        control.stopJ(0.5, True)
        assert control.getAsyncOperationProgress() >= 0
        assert wait_until(lambda: control.getAsyncOperationProgress() < 0, 10.0)
        assert wait_until(lambda: receiver.getActualQd() == [0.0] * 6)
        journal = emulator.commands()
    motions = [(e["command"], e.get("q"), e.get("speed"), e.get("acceleration"), e.get("deceleration"),
                e["asynchronous"]) for e in journal if e["command"] in ("moveJ", "stopJ")]
    assert motions == [("moveJ", target_q.tolist(), 0.5, 1.0, None, True), ("stopJ", None, None, None, 2.0, False),
                       ("moveJ", START_Q.tolist(), 0.5, 1.0, None, True), ("stopJ", None, None, None, 0.5, True)]
    speeds, times = stop["qd"][:, 0], stop["timestamp"]
    assert speeds[0] > 0.4 and speeds[-1] == 0.0
    decelerations = -np.diff(speeds) / np.diff(times)
    assert decelerations.max() == pytest.approx(2.0)  # the commanded deceleration
    assert decelerations.min() >= -1e-9  # never speeds up again


@needs_ur_rtde
def test_protective_stop_on_a_move_then_dashboard_unlock():
    with controlled_arm({"protective_stop_on_move": [2]}) as (emulator, control, receiver):
        first = START_Q + [0.2, 0, 0, 0, 0, 0]
        assert control.moveJ(first.tolist(), 1.0, 4.0)
        assert not control.moveJ(START_Q.tolist(), 1.0, 4.0)  # halted halfway
        assert wait_until(receiver.isProtectiveStopped)
        assert receiver.getSafetyMode() == 3 and receiver.getRuntimeState() == 4
        assert not control.isProgramRunning()
        np.testing.assert_allclose(receiver.getActualQ()[0], START_Q[0] + 0.1, atol=1e-9)  # symmetric profile
        assert receiver.getActualQd() == [0.0] * 6
        assert not control.moveJ(START_Q.tolist(), 1.0, 4.0)  # the program is paused
        control.reuploadScript()  # refused while protectively stopped
        assert emulator.wait_for_log("refused: the robot is in a protective stop")

        dashboard = dashboard_client.DashboardClient(emulator.host)
        dashboard.connect()
        try:
            assert dashboard.safetystatus() == "Safetystatus: PROTECTIVE_STOP"
            assert dashboard.programState() == "PAUSED rtde_control"
            dashboard.unlockProtectiveStop()
            assert dashboard.safetystatus() == "Safetystatus: NORMAL"
            dashboard.send("no such command\n")
            assert dashboard.receive() == "could not understand: 'no such command'"
        finally:
            dashboard.disconnect()
        assert wait_until(lambda: not receiver.isProtectiveStopped(), 2.0)
        assert receiver.getRuntimeState() == 4  # still paused until a script arrives
        assert control.reuploadScript()
        # the upload is asked for once more when the program is not running 10 s later: in the
        # full suite (not alone, cause not found) the first upload after the runtime error was
        # sometimes not followed by a running program; the second one must be
        if not wait_until(control.isProgramRunning, 10.0):
            print("first reupload not followed by a running program; emulator log:\n" + emulator.log_text()[-2000:])
            assert control.reuploadScript()
            assert wait_until(control.isProgramRunning, 10.0)
        assert control.moveJ(START_Q.tolist(), 1.0, 4.0)  # motion 3: no stop planned
        assert wait_until(lambda: np.allclose(receiver.getActualQ(), START_Q, atol=1e-12), 2.0)
        assert "PROTECTIVE STOP at" in emulator.log_text()


@needs_ur_rtde
def test_triggered_protective_stop_clears_after_auto_unlock():
    with controlled_arm({"auto_unlock_s": 1.0}, time_scale=TIME_SCALE) as (emulator, control, receiver):
        assert not control.triggerProtectiveStop()  # the command never completes
        assert wait_until(receiver.isProtectiveStopped) and receiver.getRuntimeState() == 4
        assert wait_until(lambda: not receiver.isProtectiveStopped(), 3.0)  # 1 s controller time
        assert control.reuploadScript()
        # the upload is asked for once more when the program is not running 10 s later: in the
        # full suite (not alone, cause not found) the first upload after the runtime error was
        # sometimes not followed by a running program; the second one must be
        if not wait_until(control.isProgramRunning, 10.0):
            print("first reupload not followed by a running program; emulator log:\n" + emulator.log_text()[-2000:])
            assert control.reuploadScript()
            assert wait_until(control.isProgramRunning, 10.0)
        assert control.moveJ((START_Q + 0.1).tolist(), 1.0, 4.0)
        assert "protective stop cleared (auto_unlock_s 1 s passed)" in emulator.log_text()


@needs_ur_rtde
def test_moves_leaving_the_safety_box_stop_at_its_face():
    box_min, box_max = np.array([-0.7, -0.5, 0.2]), np.array([0.0, 0.3, 0.6])
    control_config = {"safety_box": {"min": box_min.tolist(), "max": box_max.tolist()}}
    with controlled_arm(control_config, time_scale=TIME_SCALE) as (emulator, control, receiver):
        start = np.array(receiver.getActualTCPPose())
        below = start + [0.05, 0.0, -0.2, 0.0, 0.0, 0.0]  # z 0.10, under the floor at 0.2
        assert control.getInverseKinematicsHasSolution(below.tolist())
        assert not control.isPoseWithinSafetyLimits(below.tolist())
        assert not control.moveL(below.tolist(), 0.2, 1.0)
        assert wait_until(receiver.isProtectiveStopped) and receiver.getRuntimeState() == 4
        pose = np.array(receiver.getActualTCPPose())
        # halted where the straight line meets the floor z = 0.2
        fraction = (box_min[2] - start[2]) / (below[2] - start[2])
        np.testing.assert_allclose(pose[:3], start[:3] + fraction * (below[:3] - start[:3]), atol=1e-9)
        assert receiver.getActualTCPSpeed() == [0.0] * 6

        dashboard = dashboard_client.DashboardClient(emulator.host)
        dashboard.connect()
        dashboard.unlockProtectiveStop()
        dashboard.disconnect()
        assert wait_until(lambda: not receiver.isProtectiveStopped(), 2.0)
        assert control.reuploadScript() and wait_until(control.isProgramRunning, 2.0)
        # back up, then turn the base: the TCP swings on a circle through the wall y = 0.3
        assert control.moveL(start.tolist(), 0.2, 1.0)
        assert not control.moveJ((START_Q + [-1.2, 0, 0, 0, 0, 0]).tolist(), 1.0, 4.0)
        assert wait_until(receiver.isProtectiveStopped)
        assert receiver.getActualQd() == [0.0] * 6
        position = np.array(receiver.getActualTCPPose()[:3])
        assert position[1] == pytest.approx(box_max[1], abs=1e-9)
        radius = np.hypot(*start[:2])  # joint 1 turns the TCP about the base z axis
        np.testing.assert_allclose([np.hypot(*position[:2]), position[2]], [radius, start[2]], atol=1e-9)
        assert box_min[0] < position[0] < box_max[0]


@needs_ur_rtde
def test_second_control_interface_restarts_the_running_program():
    host = free_loopback_host()
    with running_emulator({"control": {}}, host, time_scale=TIME_SCALE) as emulator:
        first = rtde_control.RTDEControlInterface(host)
        assert first.moveJ((START_Q + 0.05).tolist(), 1.0, 4.0)
        first.disconnect()
        receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, ["runtime_state", "actual_q"])
        try:
            assert receiver.getRuntimeState() == 2  # disconnect() leaves the program running
            second = rtde_control.RTDEControlInterface(host)
            try:
                assert second.isProgramRunning()
                assert second.moveJ(START_Q.tolist(), 1.0, 4.0)
                # the receiver's packages come 8 ms apart: wait for the one after the move
                assert wait_until(lambda: np.allclose(receiver.getActualQ(), START_Q, atol=1e-12), 2.0)
            finally:
                second.disconnect()
        finally:
            receiver.disconnect()
        log = emulator.log_text()
    assert log.count("program 'rtde_control' started") == 2
    assert "stop script command (255)" in log  # the second client stops the first's program...
    assert "'stop' -> 'Stopped'" in log  # ...and asks the dashboard to stop it too


@needs_ur_rtde
def test_freeze_on_command_stops_the_emulator_after_journaling_that_command():
    """A controller that freezes mid-conversation: the N-th command is journaled, then nothing
    answers (the process is stopped) until it is thawed; the client's call then completes."""
    host = free_loopback_host()
    with running_emulator({"control": {}}, host, freeze_on_command=2) as emulator:
        control = rtde_control.RTDEControlInterface(host)
        pose = control.getForwardKinematics()  # command 1
        answers: list[bool] = []
        thread = threading.Thread(target=lambda: answers.append(control.isPoseWithinSafetyLimits(pose)),
                                  daemon=True)
        thread.start()  # command 2: the emulator freezes once it has journaled it
        assert wait_until(lambda: len(emulator.commands()) == 2, 10.0)
        assert wait_until(lambda: _process_state(emulator.process.pid) == "T", 5.0)  # stopped
        thread.join(0.5)
        assert thread.is_alive() and answers == []
        emulator.thaw()
        thread.join(10.0)
        control.disconnect()
        journal = emulator.commands()
    assert answers == [True]
    assert [e["command"] for e in journal[:2]] == ["getForwardKinematics()", "isPoseWithinSafetyLimits"]
    assert journal[1]["pose"] == pose


def _process_state(pid: int) -> str:
    """The state letter of a process (R running, S sleeping, T stopped...), from /proc."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
        return stat.read().rsplit(")", 1)[1].split()[0]
