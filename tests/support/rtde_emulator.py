"""Emulate the RTDE interface of a Universal Robots controller, for tests.

Standard library only, so the script runs with any Python >= 3.10 and can be imported
by tests without numpy. It listens on ``HOST:30004`` and speaks enough of RTDE
protocol version 2 for ``ur_rtde`` 1.6.5 (``rtde_receive.RTDEReceiveInterface`` and
``rtde_io.RTDEIOInterface``) while the TCP replays a scripted trajectory. In control
mode (a ``"control"`` object in the trajectory file, see below) it also serves the
dashboard (``HOST:29999``) and the script server (``HOST:30003``), so that
``rtde_control.RTDEControlInterface`` connects, uploads its control script and drives
an emulated UR5e (``controller.py``, kinematics in ``ur_kinematics.py``).

Run it as a separate process (the ``ur_rtde`` constructors hold the GIL, so an
emulator thread inside the test process would deadlock)::

    python tests/support/rtde_emulator.py --host 127.0.0.7 --trajectory traj.json
    python -m tests.support.rtde_emulator --host 127.0.0.7 --trajectory traj.json

It prints one line ``READY host:port`` on stdout once it listens; everything else
(one line per protocol event) goes to stderr. SIGTERM or SIGINT shut it down cleanly
(exit status 0). Bad arguments or a bad trajectory file exit with status 2, a port
that cannot be bound with status 1.

Trajectory file (JSON)
----------------------
::

    {
      "start_time_s": 1234.5,          # controller time when the trajectory starts (default 1000.0)
      "move_s": 0.8,                   # default duration of every move (default 1.0)
      "profile": "cubic",              # time profile of moves: "linear", "cubic" (default), "quintic"
      "outputs": {"output_int_register_12": 42, "payload": 1.2},   # constant outputs (optional)
      "stations": [
        {"pose": [x, y, z, rx, ry, rz], "dwell_s": 1.0},
        {"pose": [...], "dwell_s": 1.0, "move_s": 0.5, "safety_mode": 3},
        ...
      ]
    }

``pose`` is the TCP pose in the base frame: position in metres and a rotation vector in radians, as in
``actual_TCP_pose``. The TCP dwells ``dwell_s`` at the first station, then for every
further station moves to it in ``move_s`` (the station's own ``move_s`` or the global
one) and dwells there. Moves are straight lines in translation and slerp (shortest
arc) in rotation, both following the time ``profile``. Optional station keys, valid
during the dwell at that station (moves always report the defaults RUNNING / NORMAL /
PLAYING): ``robot_mode`` (default 7, RUNNING), ``safety_mode`` (default 1, NORMAL; 3 is
a protective stop), ``runtime_state`` (default 2, PLAYING), ``safety_status_bits`` and
``robot_status_bits`` (derived from the modes unless given), ``q`` (6 joint angles in
radians; if one station has it, all must) and ``label`` (free text). Unknown keys are
errors, so typos do not pass silently.

Reported values
---------------
``timestamp`` is the controller time in seconds: ``start_time_s`` when the trajectory
starts, then advancing ``--time-scale`` times faster than wall-clock time, in whole
controller cycles (2 ms for major version >= 5, 8 ms for 3). ``actual_TCP_pose`` holds
the rotation vector with its angle wrapped into [0, pi]; at a station the station's
rotation vector is reported unchanged when its angle is already <= pi.
``actual_TCP_speed`` is a central finite difference (h = 0.1 ms of controller time):
linear velocity in m/s and angular velocity (base frame) in rad/s, both per second of
controller time. ``target_*`` equal the ``actual_*`` values. Other outputs are plausible
constants (zeros, 48 V, 30 degC, joint_mode 253), the ``outputs`` of the trajectory
file, or for ``input_*`` names the last value a client wrote.

The data stream of an output recipe runs at the frequency the client asked for in
wall-clock time; when the emulator falls behind it skips packages as a controller
does. After the last dwell the TCP holds the last pose (``--at-end hold``) or the
emulator closes every connection and exits (``--at-end exit``).

Clock and failure options
-------------------------
By default (``--clock-origin start``) controller time ``start_time_s`` is the first
accepted START request of any client, so the first data package of the first client
carries exactly ``start_time_s``; later clients share the same clock. With
``--clock-origin launch`` the clock starts when the emulator listens.
``--die-after SECONDS`` counts wall-clock seconds from that first accepted START; then
every connection dies as ``--die-mode`` says: ``close`` (FIN, then exit 0), ``reset``
(RST, then exit 0) or ``hang`` (no more traffic, sockets and process stay until SIGTERM;
ur_rtde notices after its 2.5 s read deadline). ``--refuse-start`` answers START with
"not accepted"; ur_rtde's receive constructor then returns after its 2.5 s deadline with
``isConnected()`` False. Setup requests are answered as a controller does: ``NOT_FOUND``
for unknown names (recipe id 0, ur_rtde raises RuntimeError) and ``IN_USE`` for input
fields another connection owns (released when it closes). Dying applies to the
dashboard and script connections of control mode too.

Control mode
------------
::

    {
      "start_time_s": 1000.0,                 # as above
      "outputs": {"payload": 1.2},            # as above, minus what the arm drives
      "control": {
        "start_q": [q1, q2, q3, q4, q5, q6],  # rad; default controller.DEFAULT_START_Q: tool
                                              # pointing down, TCP about (-0.448, -0.133, 0.300) m
        "tcp_offset": [x, y, z, rx, ry, rz],  # TCP in the flange frame (tcp2flange), UR pose;
                                              # default zeros (the flange)
        "safety_box": {"min": [x, y, z], "max": [x, y, z]},   # TCP position limits, base
                                              # frame, metres; default none. The TCP at start_q
                                              # must be inside.
        "protective_stop_on_move": [2, 5],    # 1-based numbers of the motion commands (moveJ,
                                              # moveJ_IK, moveL, moveL_FK, counted over the
                                              # emulator's life) that a protective stop halts
                                              # halfway through their planned duration
        "auto_unlock_s": 2.0                  # controller seconds after a protective stop at
                                              # which it clears by itself (default: never)
      }
    }

``stations`` must then be absent or empty, ``move_s`` and ``profile`` are errors, and
so are unknown keys. The arm is a UR5e (DH parameters in ``ur_kinematics``) that only
moves on commands from ``RTDEControlInterface``; the motion model, the command
handshake and the protective stops are described in ``controller.py``. Per server:

* Dashboard server (29999): greets with ``Connected: Universal Robots Dashboard
  Server``; one reply line per command line. ``PolyscopeVersion`` ->
  ``URSoftware <--controller-version> (Sep 05 2022)``, ``get serial number`` ->
  digits, ``is in remote control`` -> ``true``, ``stop`` -> ``Stopped`` (ends the
  program: runtime STOPPED), ``unlock protective stop`` -> ``Protective stop
  releasing`` (clears a protective stop; the program stays PAUSED), ``programState``
  -> ``PLAYING rtde_control`` / ``PAUSED ...`` / ``STOPPED <unnamed>``, ``robotmode``
  -> ``Robotmode: RUNNING``, ``safetystatus`` / ``safetymode`` -> ``Safetystatus:
  NORMAL`` or ``PROTECTIVE_STOP``, ``running`` -> ``Program running: true``,
  ``close safety popup``, ``close popup``, ``popup``, ``power on``, ``power off``,
  ``brake release``, ``get robot model`` (``UR5``), ``get loaded program``,
  ``addToLog``, ``restart safety`` -> a plausible acknowledgement; ``play`` and
  ``pause`` -> ``Failed to execute: ...`` (no program is ever loaded); ``quit`` ->
  ``Disconnected`` and the connection closes; anything else -> ``could not
  understand: '<line>'``.
* Script server (30003): never answers. A program ``def name(): ... end`` (the
  top-level ``end`` at column 0) runs once its last line has arrived and replaces a
  running or paused one. ur_rtde's control script (recognised by its ``rtde_cmd()``;
  its register offsets, 0 or 24, are read from the injected ``reg_offset_int`` and
  ``reg_offset_float``) starts at once: runtime_state PLAYING, ``output_int_register_0``
  1 (ready), the async progress register reset. Any other program, or a statement
  outside ``def``, stops the running program and ends at once; of its code only the
  ``write_output_integer_register(n, v)`` calls take effect (so that
  ``sendCustomScriptFunction``, which waits for the 2 its wrapper writes, returns).
  ``sec`` programs are logged and ignored. ``disconnect()`` of the client leaves the program running, so a
  second ``RTDEControlInterface`` takes the stop-and-re-upload path.
* Command journal: ``--journal PATH`` appends every command the control script's
  registers receive (moveJ, stopJ, inverse kinematics, safety checks, ..., with their
  poses, joint angles, speeds and accelerations as received) to PATH, one JSON object a
  line (``controller.command_entry``, plus ``index``, counting from 1).
  ``--freeze-on-command N`` makes the process stop itself (SIGSTOP) right after the N-th
  command is journaled: a controller that froze mid-conversation (sockets open, the
  kernel still accepting connections, nothing answered) until SIGCONT.
* RTDE (30004): as above; every client, the control interface's and any
  ``RTDEReceiveInterface``, sees the arm: ``actual_q``/``target_q``,
  ``actual_qd``/``target_qd``, ``actual_TCP_pose``/``target_TCP_pose`` (FK with the
  active TCP), ``actual_TCP_speed``/``target_TCP_speed`` (exact derivative, same units
  as above), ``tcp_offset``, ``robot_mode`` 7, ``safety_mode`` 1 or 3,
  ``runtime_state`` (1 STOPPED before a script runs or after it ended, 2 PLAYING, 4
  PAUSED after a protective stop), ``safety_status_bits`` and ``robot_status_bits``
  derived from them, and the registers the script writes (``output_int_register_0..2``
  and ``output_double_register_0..5``, plus the offset).

Behaviour of the ur_rtde 1.6.5 client worth knowing, reproduced here because the
control script does it: ``getForwardKinematics(q)`` without ``tcp_offset`` sends only
``q`` (input registers 0..5) but the script's command 44 reads the TCP from registers
6..11, which still hold whatever an earlier command left there (``qnear`` of the last
``getInverseKinematics``, zeros at first: then it returns the flange pose). Pass
``tcp_offset`` explicitly, or call ``getForwardKinematics()`` for the current pose.
And ``getForwardKinematics(q, tcp_offset)`` sends q and the TCP, 12 doubles, as
input recipe 6, which holds 6: the emulator ignores the package, as it does every data
package whose size does not match its recipe, so the call blocks until ur_rtde's
300 s execution timeout. ``getInverseKinematics`` without a solution is a script
runtime error on a controller:
the program stops, the call returns ``[]`` and every later command returns False until
``reuploadScript()``; ask ``getInverseKinematicsHasSolution`` first.
"""

from __future__ import annotations

import argparse
import json
import math
import select
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

try:
    from . import controller as ctl
except ImportError:  # run as a script: tests/support is on sys.path
    import controller as ctl  # type: ignore[no-redef]

# --------------------------------------------------------------------------------------
# Protocol constants
# --------------------------------------------------------------------------------------

RTDE_REQUEST_PROTOCOL_VERSION = 86  # 'V'
RTDE_GET_URCONTROL_VERSION = 118  # 'v'
RTDE_TEXT_MESSAGE = 77  # 'M'
RTDE_DATA_PACKAGE = 85  # 'U'
RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS = 79  # 'O'
RTDE_CONTROL_PACKAGE_SETUP_INPUTS = 73  # 'I'
RTDE_CONTROL_PACKAGE_START = 83  # 'S'
RTDE_CONTROL_PACKAGE_PAUSE = 80  # 'P'

SUPPORTED_PROTOCOL_VERSION = 2
HEADER = struct.Struct(">HB")  # package size (header included), package type
DEFAULT_PORT = 30004
DASHBOARD_PORT = 29999  # control mode: the dashboard server
SCRIPT_PORT = 30003  # control mode: the script server (secondary client interface)
DEFAULT_CONTROLLER_VERSION = "5.11.6.0"
SERIAL_NUMBER = "20235500001"  # dashboard "get serial number"
INTERPRETER_INTERVAL_S = 0.004  # wall-clock interval at which control mode advances the arm

# struct format of every RTDE field type (all big-endian)
TYPE_FORMATS = {
    "BOOL": "?",
    "UINT8": "B",
    "UINT32": "I",
    "UINT64": "Q",
    "INT32": "i",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}
TYPE_LENGTHS = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}


def _output_types() -> dict[str, str]:
    """Field names a client may subscribe to as outputs, with their RTDE types."""
    types: dict[str, str] = {}
    for name in (
        "target_q", "target_qd", "target_qdd", "target_current", "target_moment",
        "actual_q", "actual_qd", "actual_qdd", "actual_current", "actual_current_window",
        "actual_current_as_torque", "actual_moment", "joint_control_output",
        "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose",
        "target_TCP_speed", "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench",
        "payload_inertia", "tcp_offset",
    ):
        types[name] = "VECTOR6D"
    for name in ("actual_tool_accelerometer", "elbow_position", "elbow_velocity", "payload_cog"):
        types[name] = "VECTOR3D"
    for name in (
        "timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction",
        "actual_momentum", "actual_main_voltage", "actual_robot_voltage",
        "actual_robot_current", "standard_analog_input0", "standard_analog_input1",
        "standard_analog_output0", "standard_analog_output1", "io_current",
        "euromap67_24V_voltage", "euromap67_24V_current", "tool_analog_input0",
        "tool_analog_input1", "tool_output_current", "tool_temperature",
        "tcp_force_scalar", "payload", "joint_position_deviation_ratio",
        "collision_detection_ratio",
    ):
        types[name] = "DOUBLE"
    for name in ("robot_mode", "safety_mode", "safety_status", "tool_output_voltage",
                 "time_scale_source"):
        types[name] = "INT32"
    for name in (
        "runtime_state", "robot_status_bits", "safety_status_bits", "analog_io_types",
        "euromap67_input_bits", "euromap67_output_bits", "tool_mode",
        "tool_analog_input_types", "output_bit_registers0_to_31",
        "output_bit_registers32_to_63", "input_bit_registers0_to_31",
        "input_bit_registers32_to_63", "script_control_line",
    ):
        types[name] = "UINT32"
    for name in ("actual_digital_input_bits", "actual_digital_output_bits"):
        types[name] = "UINT64"
    for name in ("tool_output_mode", "tool_digital_output0_mode", "tool_digital_output1_mode"):
        types[name] = "UINT8"
    types["joint_mode"] = "VECTOR6INT32"
    for i in range(48):
        types[f"output_int_register_{i}"] = "INT32"
        types[f"output_double_register_{i}"] = "DOUBLE"
        types[f"input_int_register_{i}"] = "INT32"
        types[f"input_double_register_{i}"] = "DOUBLE"
    for i in range(64, 128):
        types[f"output_bit_register_{i}"] = "BOOL"
        types[f"input_bit_register_{i}"] = "BOOL"
    return types


def _input_types() -> dict[str, str]:
    """Field names a client may write as inputs, with their RTDE types."""
    types = {
        "speed_slider_mask": "UINT32",
        "speed_slider_fraction": "DOUBLE",
        "standard_digital_output_mask": "UINT8",
        "standard_digital_output": "UINT8",
        "configurable_digital_output_mask": "UINT8",
        "configurable_digital_output": "UINT8",
        "tool_digital_output_mask": "UINT8",
        "tool_digital_output": "UINT8",
        "standard_analog_output_mask": "UINT8",
        "standard_analog_output_type": "UINT8",
        "standard_analog_output_0": "DOUBLE",
        "standard_analog_output_1": "DOUBLE",
        "input_bit_registers0_to_31": "UINT32",
        "input_bit_registers32_to_63": "UINT32",
        "external_force_torque": "VECTOR6D",
        "ft_rtde_input_enable": "BOOL",
    }
    for i in range(48):
        types[f"input_int_register_{i}"] = "INT32"
        types[f"input_double_register_{i}"] = "DOUBLE"
    for i in range(64, 128):
        types[f"input_bit_register_{i}"] = "BOOL"
    return types


OUTPUT_TYPES = _output_types()
INPUT_TYPES = _input_types()

# Modes (values as in the RTDE guide)
ROBOT_MODE_RUNNING = 7
SAFETY_MODE_NORMAL = 1
RUNTIME_STATE_PLAYING = 2
JOINT_MODE_RUNNING = 253
HOME_Q = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

# safety_status_bits for each safety_mode; bit numbers as ur_rtde's SafetyStatus enum:
# 0 normal, 1 reduced, 2 protective stopped, 3 recovery, 4 safeguard stopped,
# 5 system e-stop, 6 robot e-stop, 7 e-stopped, 8 violation, 9 fault, 10 stopped by safety
_SAFETY_BITS = {
    1: 1 << 0,
    2: 1 << 1,
    3: (1 << 2) | (1 << 10),
    4: 1 << 3,
    5: (1 << 4) | (1 << 10),
    6: (1 << 5) | (1 << 7) | (1 << 10),
    7: (1 << 6) | (1 << 7) | (1 << 10),
    8: (1 << 8) | (1 << 10),
    9: (1 << 9) | (1 << 10),
    12: (1 << 4) | (1 << 10),
    13: (1 << 4) | (1 << 10),
}

# Outputs driven by the trajectory; the "outputs" constants may not override them.
_TRAJECTORY_OUTPUTS = frozenset({
    "timestamp", "actual_TCP_pose", "target_TCP_pose", "actual_TCP_speed",
    "target_TCP_speed", "actual_q", "target_q", "actual_qd", "target_qd", "robot_mode",
    "safety_mode", "safety_status", "safety_status_bits", "robot_status_bits",
    "runtime_state",
})

FINITE_DIFFERENCE_S = 1e-4  # half-step of the central difference, controller seconds


def safety_status_bits_from_mode(safety_mode: int) -> int:
    """Return the ``safety_status_bits`` a controller reports in ``safety_mode``."""
    return _SAFETY_BITS.get(safety_mode, 0)


def robot_status_bits_from_modes(robot_mode: int, runtime_state: int) -> int:
    """Return ``robot_status_bits``: bit 0 power on, bit 1 program running."""
    power_on = robot_mode in (4, 5, 6, 7)
    running = runtime_state == RUNTIME_STATE_PLAYING
    return (1 if power_on else 0) | (2 if running else 0)


# --------------------------------------------------------------------------------------
# Quaternion and rotation-vector math (quaternions are (w, x, y, z), Hamilton)
# --------------------------------------------------------------------------------------

Quaternion = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]


def quaternion_from_rotvec(rotvec: Sequence[float]) -> Quaternion:
    """Unit quaternion of a rotation vector.

    Parameters
    ----------
    rotvec : sequence of 3 floats
        Rotation vector (axis times angle), radians.

    Returns
    -------
    tuple of 4 floats
        (w, x, y, z).
    """
    rx, ry, rz = (float(v) for v in rotvec)
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        w, x, y, z = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        return (w / norm, x / norm, y / norm, z / norm)
    scale = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * scale, ry * scale, rz * scale)


def rotvec_from_quaternion(quaternion: Sequence[float]) -> Vector3:
    """Rotation vector of a quaternion, angle in [0, pi].

    Parameters
    ----------
    quaternion : sequence of 4 floats
        (w, x, y, z); need not be normalised. q and -q give the same result.

    Returns
    -------
    tuple of 3 floats
        Rotation vector (axis times angle), radians, with angle in [0, pi].
    """
    w, x, y, z = (float(v) for v in quaternion)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm == 0.0:
        raise ValueError("Expected a non-zero quaternion, got (0, 0, 0, 0)")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    sin_half = math.sqrt(x * x + y * y + z * z)
    if sin_half < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(sin_half, w)
    scale = angle / sin_half
    return (x * scale, y * scale, z * scale)


def canonical_rotvec(rotvec: Sequence[float]) -> Vector3:
    """Wrap a rotation vector's angle into [0, pi], keeping it unchanged if it already is.

    An angle a > pi about axis n is the same rotation as 2*pi - a about -n.
    """
    rx, ry, rz = (float(v) for v in rotvec)
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle <= math.pi:
        return (rx, ry, rz)
    wrapped = math.fmod(angle, 2.0 * math.pi)
    if wrapped > math.pi:
        wrapped -= 2.0 * math.pi
    scale = wrapped / angle
    return (rx * scale, ry * scale, rz * scale)


def quaternion_multiply(a: Sequence[float], b: Sequence[float]) -> Quaternion:
    """Hamilton product a * b of two (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quaternion_conjugate(q: Sequence[float]) -> Quaternion:
    """Conjugate (the inverse, for a unit quaternion) of a (w, x, y, z) quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def slerp(q0: Sequence[float], q1: Sequence[float], fraction: float) -> Quaternion:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    q0, q1 : sequence of 4 floats
        Unit quaternions (w, x, y, z) at fraction 0 and 1.
    fraction : float
        Interpolation parameter in [0, 1].

    Returns
    -------
    tuple of 4 floats
        Unit quaternion (w, x, y, z).
    """
    dot = sum(a * b for a, b in zip(q0, q1))
    if dot < 0.0:
        q1 = tuple(-v for v in q1)
        dot = -dot
    if dot > 0.9995:
        mixed = [a + fraction * (b - a) for a, b in zip(q0, q1)]
    else:
        theta = math.acos(min(dot, 1.0))
        sin_theta = math.sin(theta)
        weight0 = math.sin((1.0 - fraction) * theta) / sin_theta
        weight1 = math.sin(fraction * theta) / sin_theta
        mixed = [weight0 * a + weight1 * b for a, b in zip(q0, q1)]
    norm = math.sqrt(sum(v * v for v in mixed))
    return (mixed[0] / norm, mixed[1] / norm, mixed[2] / norm, mixed[3] / norm)


PROFILES = {
    "linear": lambda u: u,
    "cubic": lambda u: u * u * (3.0 - 2.0 * u),
    "quintic": lambda u: u * u * u * (10.0 + u * (-15.0 + 6.0 * u)),
}


# --------------------------------------------------------------------------------------
# Trajectory
# --------------------------------------------------------------------------------------


class TrajectoryError(ValueError):
    """The trajectory description is invalid; the message says where and why."""


@dataclass(frozen=True)
class Station:
    """One place where the TCP dwells.

    Attributes
    ----------
    tcp2base : tuple of 6 floats
        Pose of the TCP in the base frame (x, y, z in metres, rotation vector in
        radians with angle wrapped into [0, pi]).
    dwell_s : float
        Time spent at the station, controller seconds.
    move_s : float
        Duration of the move that ends at this station (unused for the first one).
    q : tuple of 6 floats or None
        Joint angles, radians.
    robot_mode, safety_mode, runtime_state : int
        Modes reported during the dwell.
    safety_status_bits, robot_status_bits : int
        Status bits reported during the dwell.
    """

    tcp2base: tuple[float, ...]
    dwell_s: float
    move_s: float
    q: tuple[float, ...] | None
    robot_mode: int
    safety_mode: int
    runtime_state: int
    safety_status_bits: int
    robot_status_bits: int


@dataclass(frozen=True)
class MotionState:
    """State of the scripted robot at one instant.

    Attributes
    ----------
    tcp2base : tuple of 6 floats
        Pose of the TCP in the base frame (metres, rotation vector in radians).
    q : tuple of 6 floats
        Joint angles, radians.
    robot_mode, safety_mode, runtime_state, safety_status_bits, robot_status_bits : int
        Reported modes and bits.
    station : int or None
        Index of the station the TCP dwells at, None while moving.
    """

    tcp2base: tuple[float, ...]
    q: tuple[float, ...]
    robot_mode: int
    safety_mode: int
    runtime_state: int
    safety_status_bits: int
    robot_status_bits: int
    station: int | None


_TOP_KEYS = {"stations", "move_s", "start_time_s", "profile", "outputs", "control"}
_CONTROL_TOP_KEYS = {"stations", "start_time_s", "outputs", "control"}
_STATION_KEYS = {"pose", "dwell_s", "move_s", "q", "robot_mode", "safety_mode",
                 "runtime_state", "safety_status_bits", "robot_status_bits", "label"}


def _check_number(value: object, where: str, *, minimum: float | None = None,
                  positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TrajectoryError(f"{where}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise TrajectoryError(f"{where}: expected a number > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise TrajectoryError(f"{where}: expected a number >= {minimum}, got {value!r}")
    return float(value)


def _check_int(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TrajectoryError(f"{where}: expected an integer, got {value!r}")
    return value


def _check_vector(value: object, length: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        got = f"{len(value)} values" if isinstance(value, (list, tuple)) else repr(value)
        raise TrajectoryError(f"{where}: expected a list of {length} numbers, got {got}")
    return tuple(_check_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _check_output_value(name: str, value: object, where: str) -> object:
    field_type = OUTPUT_TYPES[name]
    if field_type in TYPE_LENGTHS:
        if field_type.endswith("INT32"):
            if not isinstance(value, (list, tuple)) or len(value) != TYPE_LENGTHS[field_type]:
                raise TrajectoryError(
                    f"{where}: expected a list of {TYPE_LENGTHS[field_type]} integers, got {value!r}")
            return tuple(_check_int(v, f"{where}[{i}]") for i, v in enumerate(value))
        return _check_vector(value, TYPE_LENGTHS[field_type], where)
    if field_type == "DOUBLE":
        return _check_number(value, where)
    if field_type == "BOOL":
        if not isinstance(value, bool):
            raise TrajectoryError(f"{where}: expected true or false, got {value!r}")
        return value
    low, high = _INT_RANGES[field_type]
    number = _check_int(value, where)
    if not low <= number <= high:
        raise TrajectoryError(f"{where}: expected a {field_type} in [{low}, {high}], got {number}")
    return number


_INT_RANGES = {"UINT8": (0, 2**8 - 1), "UINT32": (0, 2**32 - 1), "UINT64": (0, 2**64 - 1),
               "INT32": (-(2**31), 2**31 - 1)}


def _check_outputs(outputs_data: object, driven: frozenset[str], driven_by: str) -> dict[str, object]:
    """Validate the ``outputs`` constants; names in ``driven`` are refused."""
    if not isinstance(outputs_data, Mapping):
        raise TrajectoryError(f"outputs: expected an object, got {outputs_data!r}")
    outputs: dict[str, object] = {}
    for name, value in outputs_data.items():
        if name not in OUTPUT_TYPES:
            raise TrajectoryError(f"outputs: {name!r} is not an RTDE output field")
        if name in driven:
            raise TrajectoryError(f"outputs: {name!r} is {driven_by}")
        outputs[name] = _check_output_value(name, value, f"outputs.{name}")
    return outputs


class Trajectory:
    """A scripted TCP trajectory: dwell at stations, move between them.

    Build it with :meth:`from_dict`; query it with :meth:`state_at`,
    :meth:`tcp2base_at` and :meth:`tcp_speed_at`. Times are trajectory times
    ``tau = timestamp - start_time_s`` in controller seconds.
    """

    def __init__(self, stations: Sequence[Station], start_time_s: float, profile: str,
                 outputs: Mapping[str, object]) -> None:
        if not stations:
            raise TrajectoryError("stations: expected at least one station, got none")
        if profile not in PROFILES:
            raise TrajectoryError(
                f"profile: expected one of {sorted(PROFILES)}, got {profile!r}")
        self.stations = tuple(stations)
        self.start_time_s = float(start_time_s)
        self.profile = profile
        self.outputs = dict(outputs)
        self._quaternions = [quaternion_from_rotvec(s.tcp2base[3:]) for s in self.stations]
        # segments: (begin, end, kind, station index); a move ends at its station
        segments: list[tuple[float, float, str, int]] = []
        t = 0.0
        for index, station in enumerate(self.stations):
            if index > 0:
                segments.append((t, t + station.move_s, "move", index))
                t += station.move_s
            segments.append((t, t + station.dwell_s, "dwell", index))
            t += station.dwell_s
        self._segments = segments
        self.duration_s = t

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> Trajectory:
        """Validate a decoded trajectory file and build the trajectory.

        Raises
        ------
        TrajectoryError
            With the offending key and what was expected.
        """
        if not isinstance(data, Mapping):
            raise TrajectoryError(f"trajectory: expected a JSON object, got {type(data).__name__}")
        unknown = set(data) - _TOP_KEYS
        if unknown:
            raise TrajectoryError(
                f"trajectory: unknown keys {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
        if "control" in data:
            raise TrajectoryError(
                "control: a commanded arm is not a scripted trajectory; load it with "
                "scenario_from_dict() or load_trajectory()")
        stations_data = data.get("stations")
        if not isinstance(stations_data, list) or not stations_data:
            raise TrajectoryError(
                f"stations: expected a non-empty list of stations, got {stations_data!r}")
        move_s = _check_number(data.get("move_s", 1.0), "move_s", positive=True)
        start_time_s = _check_number(data.get("start_time_s", 1000.0), "start_time_s", minimum=0.0)
        profile = data.get("profile", "cubic")
        outputs = _check_outputs(data.get("outputs", {}), _TRAJECTORY_OUTPUTS,
                                 "driven by the stations; set it per station instead")
        with_q = sum(1 for s in stations_data if isinstance(s, Mapping) and "q" in s)
        if with_q not in (0, len(stations_data)):
            raise TrajectoryError(
                f"stations: {with_q} of {len(stations_data)} stations give 'q'; give it for all or none")
        stations = []
        for index, item in enumerate(stations_data):
            where = f"stations[{index}]"
            if not isinstance(item, Mapping):
                raise TrajectoryError(f"{where}: expected an object, got {item!r}")
            unknown = set(item) - _STATION_KEYS
            if unknown:
                raise TrajectoryError(
                    f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(_STATION_KEYS)}")
            if "pose" not in item:
                raise TrajectoryError(f"{where}: missing 'pose' [x, y, z, rx, ry, rz]")
            pose = _check_vector(item["pose"], 6, f"{where}.pose")
            tcp2base = pose[:3] + canonical_rotvec(pose[3:])
            dwell_s = _check_number(item.get("dwell_s", 0.0), f"{where}.dwell_s", minimum=0.0)
            station_move_s = _check_number(item.get("move_s", move_s), f"{where}.move_s",
                                           positive=True)
            q = _check_vector(item["q"], 6, f"{where}.q") if "q" in item else None
            robot_mode = _check_int(item.get("robot_mode", ROBOT_MODE_RUNNING), f"{where}.robot_mode")
            safety_mode = _check_int(item.get("safety_mode", SAFETY_MODE_NORMAL), f"{where}.safety_mode")
            runtime_state = _check_int(item.get("runtime_state", RUNTIME_STATE_PLAYING),
                                       f"{where}.runtime_state")
            safety_bits = _check_int(item.get("safety_status_bits",
                                              safety_status_bits_from_mode(safety_mode)),
                                     f"{where}.safety_status_bits")
            robot_bits = _check_int(item.get("robot_status_bits",
                                             robot_status_bits_from_modes(robot_mode, runtime_state)),
                                    f"{where}.robot_status_bits")
            stations.append(Station(tcp2base, dwell_s, station_move_s, q, robot_mode,
                                    safety_mode, runtime_state, safety_bits, robot_bits))
        if not isinstance(profile, str):
            raise TrajectoryError(f"profile: expected a string, got {profile!r}")
        return cls(stations, start_time_s, profile, outputs)

    def _segment_at(self, tau: float) -> tuple[float, float, str, int]:
        for segment in self._segments:
            if tau < segment[1]:
                return segment
        return self._segments[-1]

    def tcp2base_at(self, tau: float) -> tuple[float, ...]:
        """Pose of the TCP in the base frame at trajectory time ``tau``.

        Returns
        -------
        tuple of 6 floats
            (x, y, z) in metres and a rotation vector in radians (angle in [0, pi]).
        """
        begin, end, kind, index = self._segment_at(max(tau, 0.0))
        if kind == "dwell" or tau >= self.duration_s:
            return self.stations[index].tcp2base
        fraction = PROFILES[self.profile](min(max((tau - begin) / (end - begin), 0.0), 1.0))
        p0 = self.stations[index - 1].tcp2base
        p1 = self.stations[index].tcp2base
        position = tuple(a + fraction * (b - a) for a, b in zip(p0[:3], p1[:3]))
        rotation = slerp(self._quaternions[index - 1], self._quaternions[index], fraction)
        return position + rotvec_from_quaternion(rotation)

    def _q_at(self, tau: float) -> tuple[float, ...]:
        begin, end, kind, index = self._segment_at(max(tau, 0.0))
        q1 = self.stations[index].q
        if q1 is None:
            return HOME_Q
        if kind == "dwell" or tau >= self.duration_s:
            return q1
        q0 = self.stations[index - 1].q or HOME_Q
        fraction = PROFILES[self.profile](min(max((tau - begin) / (end - begin), 0.0), 1.0))
        return tuple(a + fraction * (b - a) for a, b in zip(q0, q1))

    def state_at(self, tau: float) -> MotionState:
        """Pose, joints, modes and status bits at trajectory time ``tau``."""
        _, _, kind, index = self._segment_at(max(tau, 0.0))
        tcp2base = self.tcp2base_at(tau)
        q = self._q_at(tau)
        if kind == "dwell" or tau >= self.duration_s:
            s = self.stations[index]
            return MotionState(tcp2base, q, s.robot_mode, s.safety_mode, s.runtime_state,
                               s.safety_status_bits, s.robot_status_bits, index)
        return MotionState(
            tcp2base, q, ROBOT_MODE_RUNNING, SAFETY_MODE_NORMAL, RUNTIME_STATE_PLAYING,
            safety_status_bits_from_mode(SAFETY_MODE_NORMAL),
            robot_status_bits_from_modes(ROBOT_MODE_RUNNING, RUNTIME_STATE_PLAYING), None)

    def tcp_speed_at(self, tau: float) -> tuple[float, ...]:
        """TCP speed at ``tau`` by central finite difference.

        Returns
        -------
        tuple of 6 floats
            Linear velocity (m/s) and angular velocity in the base frame (rad/s),
            per second of controller time.
        """
        h = FINITE_DIFFERENCE_S
        before = self.tcp2base_at(tau - h)
        after = self.tcp2base_at(tau + h)
        linear = tuple((b - a) / (2.0 * h) for a, b in zip(before[:3], after[:3]))
        q_before = quaternion_from_rotvec(before[3:])
        q_after = quaternion_from_rotvec(after[3:])
        delta = rotvec_from_quaternion(quaternion_multiply(q_after, quaternion_conjugate(q_before)))
        return linear + tuple(v / (2.0 * h) for v in delta)

    def joint_speed_at(self, tau: float) -> tuple[float, ...]:
        """Joint velocities (rad/s) at ``tau`` by central finite difference."""
        h = FINITE_DIFFERENCE_S
        before = self._q_at(tau - h)
        after = self._q_at(tau + h)
        return tuple((b - a) / (2.0 * h) for a, b in zip(before, after))


# Outputs the controlled arm and its control script drive (registers with offset 0 or 24)
_CONTROL_OUTPUTS = _TRAJECTORY_OUTPUTS | {"tcp_offset"} | frozenset(
    [f"output_int_register_{offset + i}" for offset in (0, 24) for i in range(3)]
    + [f"output_double_register_{offset + i}" for offset in (0, 24) for i in range(6)])


@dataclass(frozen=True)
class ControlScenario:
    """A trajectory file with a ``control`` object: the arm moves on ur_rtde commands.

    Attributes
    ----------
    config : controller.ControlConfig
        Start joints, TCP, safety box, planned protective stops.
    start_time_s : float
        Controller time when the clock starts.
    outputs : dict
        Constant outputs (fields the arm does not drive).
    """

    config: ctl.ControlConfig
    start_time_s: float
    outputs: Mapping[str, object]

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> ControlScenario:
        """Validate a decoded trajectory file that holds a ``control`` object.

        Raises
        ------
        TrajectoryError
            With the offending key and what was expected.
        """
        unknown = set(data) - _CONTROL_TOP_KEYS
        if unknown:
            station_only = sorted(unknown & {"move_s", "profile"})
            if station_only:
                raise TrajectoryError(
                    f"{station_only[0]}: only for stations; with 'control' the moves come from "
                    "RTDEControlInterface commands")
            raise TrajectoryError(
                f"trajectory: unknown keys {sorted(unknown)}; allowed with 'control': "
                f"{sorted(_CONTROL_TOP_KEYS)}")
        if data.get("stations", []) != []:
            raise TrajectoryError(
                "stations: expected none (absent or []) with 'control': the arm moves on commands")
        try:
            config = ctl.ControlConfig.from_dict(data["control"])
        except ctl.ControlConfigError as err:
            raise TrajectoryError(str(err)) from err
        start_time_s = _check_number(data.get("start_time_s", 1000.0), "start_time_s", minimum=0.0)
        outputs = _check_outputs(data.get("outputs", {}), _CONTROL_OUTPUTS,
                                 "driven by the controlled arm or its control script")
        return cls(config, start_time_s, outputs)


def scenario_from_dict(data: object) -> Trajectory | ControlScenario:
    """A :class:`ControlScenario` if ``data`` holds ``control``, else a :class:`Trajectory`."""
    if isinstance(data, Mapping) and "control" in data:
        return ControlScenario.from_dict(data)
    return Trajectory.from_dict(data)  # type: ignore[arg-type]


def load_trajectory(path: str) -> Trajectory | ControlScenario:
    """Read and validate a trajectory JSON file (stations or control mode).

    Raises
    ------
    TrajectoryError
        If the file cannot be read or parsed, or does not describe a valid trajectory.
    """
    try:
        with open(path, encoding="utf-8") as stream:
            data = json.load(stream)
    except OSError as err:
        raise TrajectoryError(f"{path}: cannot read trajectory file: {err}") from err
    except json.JSONDecodeError as err:
        raise TrajectoryError(f"{path}:{err.lineno}: not valid JSON: {err.msg}") from err
    try:
        return scenario_from_dict(data)
    except TrajectoryError as err:
        raise TrajectoryError(f"{path}: {err}") from err


# --------------------------------------------------------------------------------------
# Output values
# --------------------------------------------------------------------------------------


def zero_value(field_type: str) -> object:
    """Zero of an RTDE field type (a tuple for vector types)."""
    if field_type in TYPE_LENGTHS:
        zero = 0.0 if field_type.endswith("D") else 0
        return (zero,) * TYPE_LENGTHS[field_type]
    if field_type == "DOUBLE":
        return 0.0
    if field_type == "BOOL":
        return False
    return 0


_CONSTANT_OUTPUTS: dict[str, object] = {
    "joint_temperatures": (30.0,) * 6,
    "actual_joint_voltage": (48.0,) * 6,
    "actual_main_voltage": 48.0,
    "actual_robot_voltage": 48.0,
    "actual_robot_current": 0.6,
    "actual_execution_time": 0.3,
    "speed_scaling": 1.0,
    "target_speed_fraction": 1.0,
    "actual_tool_accelerometer": (0.0, 0.0, 9.81),
    "joint_mode": (JOINT_MODE_RUNNING,) * 6,
    "elbow_position": (0.0, 0.0, 0.4),
    "tool_temperature": 30.0,
}

# control mode: outputs from the arm's kinematics, and the attribute that holds each
_KINEMATIC_OUTPUTS = {
    "actual_q": "q", "target_q": "q", "actual_qd": "qd", "target_qd": "qd",
    "actual_TCP_pose": "tcp2base", "target_TCP_pose": "tcp2base",
    "actual_TCP_speed": "tcp_speed", "target_TCP_speed": "tcp_speed",
}
_KINEMATIC_NAMES = frozenset(_KINEMATIC_OUTPUTS)
_OUTPUT_REGISTERS = {
    **{f"output_int_register_{i}": ("int", i) for i in range(48)},
    **{f"output_double_register_{i}": ("double", i) for i in range(48)},
}


@dataclass(frozen=True)
class ControllerSettings:
    """What the emulated controller reports about itself."""

    version: tuple[int, int, int, int]
    period_s: float
    max_frequency_hz: float


def controller_settings(version: str) -> ControllerSettings:
    """Parse ``major.minor.bugfix.build`` and derive the controller period and maximum rate."""
    parts = version.split(".")
    if len(parts) != 4 or not all(p.isdigit() for p in parts):
        raise ValueError(f"controller version: expected major.minor.bugfix.build, got {version!r}")
    numbers = tuple(int(p) for p in parts)
    if numbers[0] >= 5:
        return ControllerSettings(numbers, 0.002, 500.0)  # e-Series: 500 Hz control loop
    return ControllerSettings(numbers, 0.008, 125.0)  # CB3: 125 Hz


# --------------------------------------------------------------------------------------
# Server
# --------------------------------------------------------------------------------------


_LOG_EPOCH = time.monotonic()


def _log(message: str) -> None:
    sys.stderr.write(f"rtde_emulator {time.monotonic() - _LOG_EPOCH:9.3f}s: {message}\n")
    sys.stderr.flush()


@dataclass
class _OutputRecipe:
    recipe_id: int
    names: list[str]
    types: list[str]
    frequency_hz: float
    packer: struct.Struct
    first_slot_wall: float = 0.0
    next_slot: int = 0


@dataclass
class _InputRecipe:
    recipe_id: int
    names: list[str]
    types: list[str]
    unpacker: struct.Struct


class Emulator:
    """The emulated controller: listening sockets and one thread per client.

    Parameters
    ----------
    host, port : str, int
        Address to listen on (RTDE). In control mode the dashboard and script
        servers listen on the same host, ports 29999 and 30003.
    trajectory : Trajectory or ControlScenario
        What the TCP does: a scripted trajectory, or an arm driven by commands.
    settings : ControllerSettings
        Reported version, control period and maximum output frequency.
    time_scale : float
        Controller seconds per wall-clock second.
    clock_origin : {"start", "launch"}
        Whether controller time ``start_time_s`` is the first accepted START request
        or the moment the emulator listens.
    at_end : {"hold", "exit"}
        What happens after the last dwell.
    die_after_s : float or None
        Wall-clock seconds after the first accepted START at which the connections die.
    die_mode : {"close", "reset", "hang"}
        How they die: FIN, RST, or silence with sockets left open.
    refuse_start : bool
        Answer every START request with "not accepted".
    verbose : bool
        Log more protocol events.
    journal_path : str or None
        Control mode: append every command the arm receives to this file, one JSON
        object a line (``controller.command_entry``).
    freeze_on_command : int or None
        Control mode: on the arrival of this command (1-based, counted over the
        emulator's life), once it is in the journal, the process stops itself with
        SIGSTOP, as a controller that froze; SIGCONT resumes it.
    """

    def __init__(self, host: str, port: int, trajectory: Trajectory | ControlScenario,
                 settings: ControllerSettings,
                 *, time_scale: float = 1.0, clock_origin: str = "start", at_end: str = "hold",
                 die_after_s: float | None = None, die_mode: str = "close",
                 refuse_start: bool = False, verbose: bool = False,
                 journal_path: str | None = None, freeze_on_command: int | None = None) -> None:
        self.host = host
        self.port = port
        self.trajectory = trajectory
        self.settings = settings
        self.time_scale = time_scale
        self.clock_origin = clock_origin
        self.at_end = at_end
        self.die_after_s = die_after_s
        self.die_mode = die_mode
        self.refuse_start = refuse_start
        self.verbose = verbose
        self.stop_event = threading.Event()
        self.dead = False  # set when die_after_s has passed: sessions stop all I/O
        self._lock = threading.Lock()
        self._origin_wall: float | None = None
        self._first_start_wall: float | None = None
        self._input_owners: dict[str, int] = {}
        self._input_values: dict[str, object] = {}
        self._sessions: list[_Connection] = []
        self._next_session_id = 1
        self.journal_path = journal_path
        self.freeze_on_command = freeze_on_command
        self.commands_received = 0
        self.arm: ctl.ControlledArm | None = None
        if isinstance(trajectory, ControlScenario):
            self.arm = ctl.ControlledArm(trajectory.config, trajectory.start_time_s,
                                         settings.period_s, lambda message: _log(f"[arm] {message}"),
                                         self._journal_command)

    # -- shared state ------------------------------------------------------------------

    def _journal_command(self, entry: dict[str, object]) -> None:
        """A command arrived (called under the arm's lock): journal it; freeze if it is the one."""
        self.commands_received += 1
        entry = {"index": self.commands_received, **entry}
        if self.journal_path is not None:
            with open(self.journal_path, "a", encoding="utf-8") as journal:
                journal.write(json.dumps(entry) + "\n")
        if self.freeze_on_command == self.commands_received:
            _log(f"command {self.commands_received} ({entry['command']}) arrived: freezing (SIGSTOP)")
            # to this very thread: a process-directed SIGSTOP is taken by whichever thread the
            # kernel wakes, and under load this one ran on, answering the command, before the
            # process stopped (seen once in 25 runs)
            signal.pthread_kill(threading.get_ident(), signal.SIGSTOP)
            _log("resumed (SIGCONT)")

    def note_start(self, wall: float) -> None:
        """Record an accepted START request (starts the clock on the first one)."""
        with self._lock:
            if self._first_start_wall is None:
                self._first_start_wall = wall
            if self._origin_wall is None:
                self._origin_wall = wall

    def controller_time(self, wall: float) -> float:
        """Controller time (seconds) at a wall-clock instant, in whole control cycles."""
        with self._lock:
            origin = self._origin_wall
        if origin is None:
            return self.trajectory.start_time_s
        cycles = round((wall - origin) * self.time_scale / self.settings.period_s)
        return self.trajectory.start_time_s + max(cycles, 0) * self.settings.period_s

    def claim_inputs(self, session_id: int, names: Sequence[str]) -> list[str]:
        """Types for an input recipe: IN_USE for names another client owns."""
        types = []
        with self._lock:
            for name in names:
                if name not in INPUT_TYPES:
                    types.append("NOT_FOUND")
                elif self._input_owners.get(name, session_id) != session_id:
                    types.append("IN_USE")
                else:
                    types.append(INPUT_TYPES[name])
            if all(t in TYPE_FORMATS for t in types):
                for name in names:
                    self._input_owners[name] = session_id
        return types

    def release_inputs(self, session_id: int) -> None:
        """Free the input fields a closed client owned."""
        with self._lock:
            for name in [n for n, owner in self._input_owners.items() if owner == session_id]:
                del self._input_owners[name]

    def store_inputs(self, values: Mapping[str, object]) -> None:
        """Remember input values; outputs with the same name report them.

        In control mode the arm's script sees them from the next control cycle on.
        """
        with self._lock:
            self._input_values.update(values)
        if self.arm is not None:
            self.arm.write_inputs(values, self.controller_time(time.monotonic()))

    def now(self) -> float:
        """Controller time now."""
        return self.controller_time(time.monotonic())

    def outputs_at(self, controller_time: float, names: Sequence[str]) -> list[object]:
        """Values of output fields at a controller time, in the order of ``names``."""
        if self.arm is not None:
            return self._control_outputs_at(controller_time, names)
        assert isinstance(self.trajectory, Trajectory)
        tau = controller_time - self.trajectory.start_time_s
        state = self.trajectory.state_at(tau)
        speed = None
        values: list[object] = []
        for name in names:
            if name == "timestamp":
                value: object = controller_time
            elif name in ("actual_TCP_pose", "target_TCP_pose"):
                value = state.tcp2base
            elif name in ("actual_TCP_speed", "target_TCP_speed"):
                if speed is None:
                    speed = self.trajectory.tcp_speed_at(tau)
                value = speed
            elif name in ("actual_q", "target_q"):
                value = state.q
            elif name in ("actual_qd", "target_qd"):
                value = self.trajectory.joint_speed_at(tau)
            elif name == "robot_mode":
                value = state.robot_mode
            elif name in ("safety_mode", "safety_status"):
                value = state.safety_mode
            elif name == "safety_status_bits":
                value = state.safety_status_bits
            elif name == "robot_status_bits":
                value = state.robot_status_bits
            elif name == "runtime_state":
                value = state.runtime_state
            elif name in self.trajectory.outputs:
                value = self.trajectory.outputs[name]
            elif name.startswith("input_"):
                with self._lock:
                    value = self._input_values.get(name, zero_value(OUTPUT_TYPES[name]))
            else:
                value = _CONSTANT_OUTPUTS.get(name, zero_value(OUTPUT_TYPES[name]))
            values.append(value)
        return values

    def _control_outputs_at(self, controller_time: float, names: Sequence[str]) -> list[object]:
        arm = self.arm
        assert arm is not None
        status = arm.status_at(controller_time)
        kinematics = None if _KINEMATIC_NAMES.isdisjoint(names) else arm.kinematics_at(controller_time)
        constants = self.trajectory.outputs
        values: list[object] = []
        for name in names:
            register = _OUTPUT_REGISTERS.get(name)
            if register is not None:
                kind, index = register
                written = status.output_int if kind == "int" else status.output_double
                if index in written:
                    value: object = written[index]
                else:
                    value = constants.get(name, zero_value(OUTPUT_TYPES[name]))
            elif name == "timestamp":
                value = controller_time
            elif kinematics is not None and name in _KINEMATIC_NAMES:
                value = getattr(kinematics, _KINEMATIC_OUTPUTS[name])
            elif name == "robot_mode":
                value = ROBOT_MODE_RUNNING
            elif name in ("safety_mode", "safety_status"):
                value = status.safety_mode
            elif name == "safety_status_bits":
                value = safety_status_bits_from_mode(status.safety_mode)
            elif name == "robot_status_bits":
                value = robot_status_bits_from_modes(ROBOT_MODE_RUNNING, status.runtime_state)
            elif name == "runtime_state":
                value = status.runtime_state
            elif name == "tcp_offset":
                value = status.tcp_offset
            elif name in constants:
                value = constants[name]
            elif name.startswith("input_"):
                with self._lock:
                    value = self._input_values.get(name, zero_value(OUTPUT_TYPES[name]))
            else:
                value = _CONSTANT_OUTPUTS.get(name, zero_value(OUTPUT_TYPES[name]))
            values.append(value)
        return values

    # -- main loop ---------------------------------------------------------------------

    def _listen(self, port: int) -> socket.socket | None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, port))
        except OSError as err:
            _log(f"cannot listen on {self.host}:{port}: {err}")
            listener.close()
            return None
        listener.listen(8)
        return listener

    def serve(self) -> int:
        """Listen, print READY, accept clients until stopped; return the exit status."""
        wanted = [("rtde", self.port)]
        if self.arm is not None:
            wanted += [("dashboard", DASHBOARD_PORT), ("script", SCRIPT_PORT)]
        listeners: dict[socket.socket, str] = {}
        for kind, port in wanted:
            listener = self._listen(port)
            if listener is None:
                for opened in listeners:
                    opened.close()
                return 1
            listeners[listener] = kind
            if kind == "rtde":
                self.port = listener.getsockname()[1]
        if self.clock_origin == "launch":
            with self._lock:
                self._origin_wall = time.monotonic()
        interpreter = None
        if self.arm is not None:
            interpreter = threading.Thread(target=self._interpret, name="rtde-interpreter", daemon=True)
            interpreter.start()
        sys.stdout.write(f"READY {self.host}:{self.port}\n")
        sys.stdout.flush()
        servers = "" if self.arm is None else \
            f" (dashboard {DASHBOARD_PORT}, script {SCRIPT_PORT}: control mode)"
        _log(f"listening on {self.host}:{self.port}{servers}, controller version "
             f"{'.'.join(map(str, self.settings.version))}, time scale {self.time_scale}")
        try:
            while not self.stop_event.is_set():
                if listeners:
                    readable, _, _ = select.select(list(listeners), [], [], 0.05)
                else:
                    readable = []
                    self.stop_event.wait(0.05)
                for listener in readable:
                    try:
                        connection, address = listener.accept()
                    except OSError as err:
                        _log(f"accept failed: {err}")
                    else:
                        self._start_session(listeners[listener], connection, address)
                if self._check_die():
                    if self.die_mode == "hang":
                        for listener in listeners:
                            listener.close()
                        listeners = {}
                        continue
                    break
                if self._trajectory_finished():
                    _log("trajectory finished (--at-end exit): closing connections")
                    break
        finally:
            for listener in listeners:
                listener.close()
            self.stop_event.set()
            self._stop_sessions()
            if interpreter is not None:
                interpreter.join(timeout=2.0)
        return 0

    def _interpret(self) -> None:
        """Advance the controlled arm every few milliseconds (commands run without readers too)."""
        assert self.arm is not None
        while not self.stop_event.is_set() and not self.dead:
            self.arm.advance_to(self.now())
            self.stop_event.wait(INTERPRETER_INTERVAL_S)

    def _check_die(self) -> bool:
        if self.die_after_s is None or self.dead:
            return self.dead
        with self._lock:
            first_start = self._first_start_wall
        if first_start is None or time.monotonic() < first_start + self.die_after_s:
            return False
        _log(f"--die-after {self.die_after_s} s reached: connections die ({self.die_mode})")
        self.dead = True
        return True

    def _trajectory_finished(self) -> bool:
        if self.at_end != "exit" or not isinstance(self.trajectory, Trajectory):
            return False
        with self._lock:
            started = self._origin_wall is not None
        if not started:
            return False
        tau = self.controller_time(time.monotonic()) - self.trajectory.start_time_s
        return tau >= self.trajectory.duration_s

    def _start_session(self, kind: str, connection: socket.socket, address: tuple[str, int]) -> None:
        with self._lock:
            session_id = self._next_session_id
            self._next_session_id += 1
        session_class = {"rtde": _Session, "dashboard": _DashboardSession, "script": _ScriptSession}[kind]
        session = session_class(self, session_id, connection, address)
        self._sessions = [s for s in self._sessions if s.is_alive()]
        self._sessions.append(session)
        session.start()

    def _stop_sessions(self) -> None:
        for session in self._sessions:
            session.closing = True
        for session in self._sessions:
            session.join(timeout=2.0)


class _ProtocolError(Exception):
    """The client sent something the emulator cannot parse."""


class _Connection(threading.Thread):
    """One accepted connection, served by its own thread; knows how to close and to die."""

    label = "client"

    def __init__(self, emulator: Emulator, session_id: int, connection: socket.socket,
                 address: tuple[str, int]) -> None:
        super().__init__(name=f"rtde-{self.label}-{session_id}", daemon=True)
        self.emulator = emulator
        self.session_id = session_id
        self.sock = connection
        self.address = address
        self.closing = False  # set by the server: close gracefully
        self._closed = False

    def log(self, message: str) -> None:
        _log(f"[{self.label} {self.session_id} {self.address[0]}:{self.address[1]}] {message}")

    def _close_quietly(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()

    def _die(self) -> None:
        mode = self.emulator.die_mode
        self.log(f"dying ({mode})")
        if mode == "reset":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            self._closed = True
            self.sock.close()
        elif mode == "close":
            self._close_quietly()
        else:  # hang: keep the socket open, never read or write again
            while not self.closing:
                time.sleep(0.05)


class _Session(_Connection):
    """One RTDE client connection: answers requests and streams data packages."""

    def __init__(self, emulator: Emulator, session_id: int, connection: socket.socket,
                 address: tuple[str, int]) -> None:
        super().__init__(emulator, session_id, connection, address)
        self.protocol_version: int | None = None
        self.started = False
        self.outputs: list[_OutputRecipe] = []
        self.inputs: dict[int, _InputRecipe] = {}
        self._buffer = b""

    def run(self) -> None:
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(2.0)  # bounds sendall when a client stops reading
        self.log("connected")
        reason = "client closed the connection"
        try:
            while True:
                if self.emulator.dead:  # checked first: dying is not a graceful close
                    self._die()
                    reason = f"died ({self.emulator.die_mode})"
                    break
                if self.closing:
                    reason = "emulator shutting down"
                    break
                timeout = self._time_to_next_package()
                readable, _, _ = select.select([self.sock], [], [], timeout)
                if readable:
                    data = self.sock.recv(65536)
                    if not data:
                        break
                    self._buffer += data
                    self._process_buffer()
                if self.started and not self.emulator.dead and not self.closing:
                    self._send_due_packages()
        except (OSError, _ProtocolError) as err:
            reason = f"connection error: {err}"
        finally:
            self._close_quietly()
            self.emulator.release_inputs(self.session_id)
        self.log(f"disconnected ({reason})")

    # -- streaming ---------------------------------------------------------------------

    def _time_to_next_package(self) -> float:
        if not self.started or not self.outputs:
            return 0.05
        now = time.monotonic()
        due = min(r.first_slot_wall + r.next_slot / r.frequency_hz for r in self.outputs)
        return min(max(due - now, 0.0), 0.05)

    def _send_due_packages(self) -> None:
        now = time.monotonic()
        for recipe in self.outputs:
            slot_wall = recipe.first_slot_wall + recipe.next_slot / recipe.frequency_hz
            if now < slot_wall:
                continue
            # as a controller does when it falls behind: skip to the latest slot
            slot = max(recipe.next_slot, int((now - recipe.first_slot_wall) * recipe.frequency_hz))
            slot_wall = recipe.first_slot_wall + slot / recipe.frequency_hz
            recipe.next_slot = slot + 1
            controller_time = self.emulator.controller_time(slot_wall)
            values = self.emulator.outputs_at(controller_time, recipe.names)
            flat: list[object] = [recipe.recipe_id]
            for value in values:
                if isinstance(value, tuple):
                    flat.extend(value)
                else:
                    flat.append(value)
            self._send(RTDE_DATA_PACKAGE, recipe.packer.pack(*flat))

    def _send(self, command: int, payload: bytes) -> None:
        self.sock.sendall(HEADER.pack(HEADER.size + len(payload), command) + payload)

    # -- requests ----------------------------------------------------------------------

    def _process_buffer(self) -> None:
        while len(self._buffer) >= HEADER.size:
            size, command = HEADER.unpack_from(self._buffer)
            if size < HEADER.size:
                raise _ProtocolError(f"package size {size} is smaller than the header")
            if len(self._buffer) < size:
                return
            payload = self._buffer[HEADER.size:size]
            self._buffer = self._buffer[size:]
            self._handle(command, payload)

    def _handle(self, command: int, payload: bytes) -> None:
        if command == RTDE_REQUEST_PROTOCOL_VERSION:
            self._handle_protocol_version(payload)
        elif command == RTDE_GET_URCONTROL_VERSION:
            self._send(RTDE_GET_URCONTROL_VERSION, struct.pack(">IIII", *self.emulator.settings.version))
            if self.emulator.verbose:
                self.log("get URControl version")
        elif command == RTDE_TEXT_MESSAGE:
            self._handle_text_message(payload)
        elif command == RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS:
            self._handle_setup_outputs(payload)
        elif command == RTDE_CONTROL_PACKAGE_SETUP_INPUTS:
            self._handle_setup_inputs(payload)
        elif command == RTDE_CONTROL_PACKAGE_START:
            self._handle_start()
        elif command == RTDE_CONTROL_PACKAGE_PAUSE:
            self.started = False
            self.log("pause: accepted")
            self._send(RTDE_CONTROL_PACKAGE_PAUSE, b"\x01")
        elif command == RTDE_DATA_PACKAGE:
            self._handle_data_package(payload)
        else:
            self.log(f"ignoring unknown package type {command}")

    def _handle_protocol_version(self, payload: bytes) -> None:
        if len(payload) < 2:
            raise _ProtocolError(f"protocol version request with {len(payload)} bytes, expected 2")
        (version,) = struct.unpack_from(">H", payload)
        accepted = version == SUPPORTED_PROTOCOL_VERSION
        if accepted:
            self.protocol_version = version
        self.log(f"protocol version {version}: {'accepted' if accepted else 'refused'}")
        self._send(RTDE_REQUEST_PROTOCOL_VERSION, b"\x01" if accepted else b"\x00")

    def _handle_text_message(self, payload: bytes) -> None:
        try:
            length = payload[0]
            message = payload[1:1 + length].decode("utf-8", "replace")
            source_length = payload[1 + length]
            source = payload[2 + length:2 + length + source_length].decode("utf-8", "replace")
            level = payload[2 + length + source_length]
            self.log(f"text message from {source!r} (level {level}): {message}")
        except IndexError:
            self.log(f"text message (unparsed): {payload!r}")

    @staticmethod
    def _split_names(text: bytes) -> list[str]:
        # ur_rtde ends the list with a comma; empty names are ignored
        return [n.strip() for n in text.decode("ascii", "replace").split(",") if n.strip()]

    def _handle_setup_outputs(self, payload: bytes) -> None:
        if len(payload) < 8:
            raise _ProtocolError(f"output setup with {len(payload)} bytes, expected a frequency first")
        (frequency,) = struct.unpack_from(">d", payload)
        names = self._split_names(payload[8:])
        types = [OUTPUT_TYPES.get(name, "NOT_FOUND") for name in names]
        maximum = self.emulator.settings.max_frequency_hz
        if not (math.isfinite(frequency) and 0.0 < frequency <= maximum):
            self.log(f"output frequency {frequency} Hz outside (0, {maximum}]: using {maximum}")
            frequency = maximum
        if not names or "NOT_FOUND" in types:
            recipe_id = 0
        else:
            recipe_id = len(self.outputs) + 1
            packer = struct.Struct(">B" + "".join(TYPE_FORMATS[t] for t in types))
            recipe = _OutputRecipe(recipe_id, names, types, frequency, packer)
            if self.started:
                recipe.first_slot_wall = time.monotonic()
            self.outputs.append(recipe)
        missing = [n for n, t in zip(names, types) if t == "NOT_FOUND"]
        self.log(f"setup outputs: recipe {recipe_id}, {len(names)} variables at {frequency:g} Hz"
                 + (f", NOT_FOUND: {','.join(missing)}" if missing else "")
                 + f": {','.join(names)}")
        self._send(RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS,
                   bytes([recipe_id]) + ",".join(types).encode("ascii"))

    def _handle_setup_inputs(self, payload: bytes) -> None:
        names = self._split_names(payload)
        types = self.emulator.claim_inputs(self.session_id, names)
        if not names or any(t not in TYPE_FORMATS for t in types):
            recipe_id = 0
        else:
            recipe_id = len(self.inputs) + 1
            unpacker = struct.Struct(">B" + "".join(TYPE_FORMATS[t] for t in types))
            self.inputs[recipe_id] = _InputRecipe(recipe_id, names, types, unpacker)
        self.log(f"setup inputs: recipe {recipe_id}: "
                 + ",".join(f"{n}:{t}" for n, t in zip(names, types)))
        self._send(RTDE_CONTROL_PACKAGE_SETUP_INPUTS,
                   bytes([recipe_id]) + ",".join(types).encode("ascii"))

    def _handle_start(self) -> None:
        if self.emulator.refuse_start:
            self.log("start: refused (--refuse-start)")
            self._send(RTDE_CONTROL_PACKAGE_START, b"\x00")
            return
        now = time.monotonic()
        self.emulator.note_start(now)
        for recipe in self.outputs:
            recipe.first_slot_wall = now
            recipe.next_slot = 0
        self.started = True
        self.log(f"start: accepted, streaming {len(self.outputs)} output recipe(s)")
        self._send(RTDE_CONTROL_PACKAGE_START, b"\x01")

    def _handle_data_package(self, payload: bytes) -> None:
        if not payload:
            raise _ProtocolError("empty data package")
        recipe = self.inputs.get(payload[0])
        if recipe is None:
            self.log(f"data package for unknown input recipe {payload[0]}: ignored")
            return
        if len(payload) != recipe.unpacker.size:
            self.log(f"data package for input recipe {recipe.recipe_id} has {len(payload)} bytes,"
                     f" expected {recipe.unpacker.size}: ignored")
            return
        flat = list(recipe.unpacker.unpack(payload))[1:]
        values: dict[str, object] = {}
        for name, field_type in zip(recipe.names, recipe.types):
            count = TYPE_LENGTHS.get(field_type, 1)
            chunk, flat = flat[:count], flat[count:]
            values[name] = tuple(chunk) if field_type in TYPE_LENGTHS else chunk[0]
        self.emulator.store_inputs(values)
        self.log(f"inputs (recipe {recipe.recipe_id}): "
                 + ",".join(f"{n}={v!r}" for n, v in values.items()))


class _TextSession(_Connection):
    """A connection that receives text: the dashboard and script servers of control mode."""

    def greeting(self) -> bytes:
        return b""

    def feed(self, data: bytes) -> None:
        raise NotImplementedError

    def run(self) -> None:
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(2.0)
        self.log("connected")
        reason = "client closed the connection"
        try:
            if self.greeting():
                self.sock.sendall(self.greeting())
            while True:
                if self.emulator.dead:
                    self._die()
                    reason = f"died ({self.emulator.die_mode})"
                    break
                if self.closing:
                    reason = "emulator shutting down"
                    break
                readable, _, _ = select.select([self.sock], [], [], 0.05)
                if readable:
                    data = self.sock.recv(65536)
                    if not data:
                        break
                    self.feed(data)
                    if self._closed:
                        reason = "closed after quit"
                        break
        except OSError as err:
            reason = f"connection error: {err}"
        finally:
            self._close_quietly()
        self.log(f"disconnected ({reason})")


_RUNTIME_WORDS = {ctl.RUNTIME_STATE_STOPPED: "STOPPED", ctl.RUNTIME_STATE_PLAYING: "PLAYING",
                  ctl.RUNTIME_STATE_PAUSED: "PAUSED"}
_SAFETY_WORDS = {ctl.SAFETY_MODE_NORMAL: "NORMAL", ctl.SAFETY_MODE_PROTECTIVE_STOP: "PROTECTIVE_STOP"}
# dashboard commands answered with a fixed line (lower case, as matched)
_DASHBOARD_FIXED = {
    "is in remote control": "true",
    "get serial number": SERIAL_NUMBER,
    "robotmode": "Robotmode: RUNNING",
    "close safety popup": "closing safety popup",
    "close popup": "closing popup",
    "power on": "Powering on",
    "power off": "Powering off",
    "brake release": "Brake releasing",
    "get robot model": "UR5",
    "get loaded program": "No program loaded",
    "restart safety": "Restarting safety",
    "play": "Failed to execute: play",
    "pause": "Failed to execute: pause",
}


class _DashboardSession(_TextSession):
    """Dashboard server (port 29999): one reply line per command line."""

    label = "dashboard"

    def __init__(self, *args: object) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self._pending = b""

    def greeting(self) -> bytes:
        return b"Connected: Universal Robots Dashboard Server\n"

    def feed(self, data: bytes) -> None:
        self._pending += data
        while b"\n" in self._pending and not self._closed:
            raw, self._pending = self._pending.split(b"\n", 1)
            line = raw.decode("utf-8", "replace").strip()
            reply = self.reply(line)
            self.log(f"{line!r} -> {reply!r}")
            self.sock.sendall(reply.encode("utf-8") + b"\n")
            if line.lower() == "quit":
                self._close_quietly()

    def reply(self, line: str) -> str:
        """The dashboard server's answer to one command line (without the newline)."""
        arm = self.emulator.arm
        assert arm is not None
        command = line.lower()
        now = self.emulator.now()
        if command == "polyscopeversion":
            version = ".".join(map(str, self.emulator.settings.version))
            return f"URSoftware {version} (Sep 05 2022)"
        if command in _DASHBOARD_FIXED:
            return _DASHBOARD_FIXED[command]
        if command == "stop":
            arm.stop_program(now, "dashboard 'stop'")
            return "Stopped"
        if command == "unlock protective stop":
            arm.unlock_protective_stop(now, "dashboard 'unlock protective stop'")
            return "Protective stop releasing"
        if command == "quit":
            return "Disconnected"
        if command in ("programstate", "running", "safetystatus", "safetymode"):
            status = arm.status_at(now)
            if command == "programstate":
                name = status.program or "<unnamed>"
                return f"{_RUNTIME_WORDS.get(status.runtime_state, 'STOPPED')} {name}"
            if command == "running":
                return f"Program running: {'true' if status.runtime_state == ctl.RUNTIME_STATE_PLAYING else 'false'}"
            word = _SAFETY_WORDS.get(status.safety_mode, "NORMAL")
            return f"Safetystatus: {word}" if command == "safetystatus" else f"Safetymode: {word}"
        if command.startswith("popup "):
            return "showing popup"
        if command.startswith("addtolog "):
            return "Added log message"
        return f"could not understand: '{line}'"


class _ScriptSession(_TextSession):
    """Script server (port 30003): programs ``def name(): ... end`` run once complete."""

    label = "script"

    def __init__(self, *args: object) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self._pending = ""
        self._program: list[str] | None = None
        self._program_kind = ""
        self._program_name = ""

    def feed(self, data: bytes) -> None:
        self._pending += data.decode("utf-8", "replace")
        while "\n" in self._pending:
            line, self._pending = self._pending.split("\n", 1)
            self._line(line.rstrip("\r"))

    def _line(self, line: str) -> None:
        arm = self.emulator.arm
        assert arm is not None
        if self._program is None:
            if not line.strip() or line.lstrip().startswith("#"):
                return
            head = line.split("(", 1)[0].split()
            if len(head) == 2 and head[0] in ("def", "sec") and line.rstrip().endswith(":") \
                    and not line[0].isspace():
                self._program, self._program_kind, self._program_name = [line], head[0], head[1]
                return
            self.log(f"statement outside a program: {line.strip()!r}")
            arm.run_script("<statement>", line, self.emulator.now())
            return
        self._program.append(line)
        if line.rstrip() != "end":  # the program ends at a top-level "end" (column 0)
            return
        text = "\n".join(self._program) + "\n"
        name, kind = self._program_name, self._program_kind
        self._program = None
        self.log(f"received {kind} {name}() ({text.count(chr(10))} lines, {len(text)} bytes)")
        if self.emulator.verbose:
            self.log("script text:\n" + text)
        if kind == "sec":
            self.log(f"secondary program {name}() ignored (no effect on the arm)")
            return
        arm.run_script(name, text, self.emulator.now())


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser of the emulator."""
    parser = argparse.ArgumentParser(
        prog="rtde_emulator",
        description="Emulate a UR controller's RTDE interface replaying a scripted TCP trajectory.",
    )
    parser.add_argument("--host", required=True, help="address to listen on, e.g. 127.0.0.7")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help="TCP port (default 30004, the port ur_rtde always uses)")
    parser.add_argument("--trajectory", required=True,
                        help="trajectory JSON file (stations, or a 'control' object)")
    parser.add_argument("--time-scale", type=_positive_float, default=1.0,
                        help="controller seconds per wall-clock second (default 1)")
    parser.add_argument("--clock-origin", choices=("start", "launch"), default="start",
                        help="controller time start_time_s is the first accepted START "
                             "request (default) or the moment the emulator listens")
    parser.add_argument("--at-end", choices=("hold", "exit"), default="hold",
                        help="after the last dwell: hold the last pose (default) or close "
                             "every connection and exit")
    parser.add_argument("--die-after", type=_positive_float, metavar="SECONDS",
                        help="wall-clock seconds after the first accepted START at which "
                             "every connection dies (see --die-mode)")
    parser.add_argument("--die-mode", choices=("close", "reset", "hang"), default="close",
                        help="close: FIN then exit; reset: RST then exit; hang: stop all "
                             "traffic, keep sockets open until SIGTERM (default close)")
    parser.add_argument("--refuse-start", action="store_true",
                        help="answer every START request with 'not accepted'")
    parser.add_argument("--controller-version", default=DEFAULT_CONTROLLER_VERSION,
                        help=f"major.minor.bugfix.build (default {DEFAULT_CONTROLLER_VERSION})")
    parser.add_argument("--verbose", action="store_true", help="log more protocol events")
    parser.add_argument("--journal", metavar="PATH",
                        help="control mode: append every command the arm receives to PATH, one JSON "
                             "object a line")
    parser.add_argument("--freeze-on-command", type=int, metavar="N",
                        help="control mode: stop this process (SIGSTOP) when the N-th command arrives, "
                             "after journaling it: a frozen controller")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the emulator; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = controller_settings(args.controller_version)
    except ValueError as err:
        parser.error(str(err))
    try:
        trajectory = load_trajectory(args.trajectory)
    except TrajectoryError as err:
        parser.error(str(err))
    if not 0 < args.port < 65536:
        parser.error(f"--port: expected 1..65535, got {args.port}")
    if args.at_end == "exit" and isinstance(trajectory, ControlScenario):
        parser.error("--at-end exit: needs stations; a commanded arm never finishes")
    if (args.journal is not None or args.freeze_on_command is not None) and \
            not isinstance(trajectory, ControlScenario):
        parser.error("--journal and --freeze-on-command are for control mode (a 'control' object)")
    if args.freeze_on_command is not None and args.freeze_on_command < 1:
        parser.error(f"--freeze-on-command: expected a command number >= 1, got {args.freeze_on_command}")
    emulator = Emulator(
        args.host, args.port, trajectory, settings, time_scale=args.time_scale,
        clock_origin=args.clock_origin, at_end=args.at_end, die_after_s=args.die_after,
        die_mode=args.die_mode, refuse_start=args.refuse_start, verbose=args.verbose,
        journal_path=args.journal, freeze_on_command=args.freeze_on_command,
    )

    def request_stop(signum: int, frame: object) -> None:
        emulator.stop_event.set()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    status = emulator.serve()
    _log(f"exiting with status {status}")
    return status


if __name__ == "__main__":
    sys.exit(main())
