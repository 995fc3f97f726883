"""The controlled arm of the RTDE emulator: a UR5e running ur_rtde's control script.

Standard library only (see ``rtde_emulator``). :class:`ControlledArm` is the state
machine behind the emulator's control mode: the joint positions of an emulated UR5e,
its safety state (normal or protective stop), the program state (stopped, playing,
paused) and an interpreter of the command protocol of ``rtde_control.script``, the
URScript program ``ur_rtde.RTDEControlInterface`` uploads. The network side (RTDE,
dashboard server, script server) lives in ``rtde_emulator``; this module never
touches a socket.

Time
----
Everything runs in controller time (seconds). The script advances in control cycles
(2 ms on e-Series): :meth:`ControlledArm.advance_to` runs every cycle up to a time,
processing motion events and one iteration of the script's main loop per cycle.
Whoever asks about a time first advances the arm to it (data packages, dashboard
replies, arriving inputs), and an interpreter thread of the emulator advances it every
few milliseconds, so the state is a function of controller time and of the inputs in
the order they arrived.

Command handshake (the main loop at the end of ``rtde_control.script``)
-----------------------------------------------------------------------
Each cycle the script reads the command in ``input_int_register_0`` (plus the
register offset of the uploaded script, 0 or 24): 0 makes it write 1 (ready) to
``output_int_register_0``; a non-zero command is processed once (``executing_cmd``)
and 2 (done) is written when it returns; blocking commands (synchronous moveJ/moveL,
stopJ/stopL) return when the motion has finished. The real-time command numbers of the
script (servo/speed/force and a few getters) are processed and answered with ready
(1) at once. 255 ends the program. A protective stop pauses the program: the running
command never completes. ``output_int_register_2`` is the async progress register,
written exactly as the script's ``write_async_progress_register`` does (change counter
in bits 16-23, operation id in bits 24-30, bit 15 set while an asynchronous move or
stop runs, progress 0 in the low bits).

Motion model
------------
``moveJ(q, v, a)``: a straight line in joint space, q(s) = q0 + s (q1 - q0) / L with
L the largest joint distance, so s is the angle of the leading joint; s follows a
trapezoidal profile (speed v rad/s, acceleration and deceleration a rad/s^2,
triangular when the move is too short to reach v). ``moveL(pose, v, a)``: the TCP on
the straight segment between the current and the target position (s the distance
travelled, trapezoid in m/s and m/s^2), the rotation slerped along the shorter arc in
sync (fraction s / L); a pure rotation (translation under 1 nm) uses the rotation
angle as s, with v and a in rad/s and rad/s^2. q along a moveL comes from Newton IK
seeded from the q at the nearest earlier point of the path (knots every 5 mm / 0.05
rad, checked when the move is planned: a segment that leaves the reachable workspace
or the joint range is a script runtime error, as ``movel`` fails on a controller).
Joint speeds and the TCP speed are exact derivatives (TCP speed = Jacobian times
joint speeds; for moveL the path's own twist).

``stopJ(a)`` / ``stopL(a)`` decelerate the current motion along its path with
deceleration ``a`` in the units of that motion (rad/s^2 of the leading joint after a
moveJ, m/s^2 after a moveL, whichever of the two stop commands was sent), raised when
needed so the arm never passes the move's target. A new move while an asynchronous one
runs replaces it at once: the new move starts from where the arm is, at rest. When the
program ends (command 255, dashboard ``stop``, a runtime error, a new script) a moving
arm decelerates at :data:`PROGRAM_STOP_DECELERATION`.

Command journal
---------------
Every command a client writes to the command register (``input_int_register_0``, or
24 with upper-range registers) is handed to the ``journal`` callback as it arrives,
before the script runs it, whether a program runs or not: :func:`command_entry` says
what an entry holds (the command's name and number, the controller time, whether the
control script was running, the raw package and its arguments decoded: poses, joint
angles, speeds, accelerations, decelerations). Tests assert on it what the controller
RECEIVED (``EmulatorHandle.commands()`` in ``emulator_process``).

Protective stops (safety_mode 3, runtime_state PAUSED) halt the arm where they happen:
when the TCP position (a point; the tool's extent is not modelled) would leave the
configured safety box (exact crossing point on a moveL, bisection on a moveJ's curved
TCP path), halfway through the planned duration of the motion commands listed in
``protective_stop_on_move`` (counted from 1 over the emulator's life: moveJ, moveJ_IK,
moveL, moveL_FK, in the order the controller starts them), and on command 31
(``triggerProtectiveStop``). It clears through :meth:`ControlledArm.unlock_protective_stop`
or by itself ``auto_unlock_s`` controller seconds later; the program stays paused
until a new script arrives (``reuploadScript()``). A script arriving during a
protective stop is refused (logged), as a controller refuses to start a program then.
"""

from __future__ import annotations

import bisect
import math
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

try:
    from . import ur_kinematics as kin
except ImportError:  # run as a script: tests/support is on sys.path
    import ur_kinematics as kin  # type: ignore[no-redef]

# Values as in the RTDE guide
SAFETY_MODE_NORMAL = 1
SAFETY_MODE_PROTECTIVE_STOP = 3
RUNTIME_STATE_STOPPED = 1
RUNTIME_STATE_PLAYING = 2
RUNTIME_STATE_PAUSED = 4

#: UR5e, tool pointing straight down, TCP (no offset) at about (-0.448, -0.133, 0.300) m
DEFAULT_START_Q = (0.0, -1.56, 2.06, -math.pi / 2 + 1.56 - 2.06, -math.pi / 2, 0.0)
#: deceleration of a moving arm when its program ends, rad/s^2 (moveJ) or m/s^2 (moveL)
PROGRAM_STOP_DECELERATION = 4.0
#: knot spacing of a moveL's joint path: at most this far apart in metres and radians
MOVEL_KNOT_M, MOVEL_KNOT_RAD = 0.005, 0.05
#: sampling of a moveJ's curved TCP path when searching where it leaves the safety box
MOVEJ_BOX_STEP_RAD = 0.005

# ur_rtde command numbers (include/ur_rtde/rtde.h, RTDE::RobotCommand::Type)
CMD_NO_CMD = 0
CMD_MOVEJ = 1
CMD_MOVEJ_IK = 2
CMD_MOVEL = 3
CMD_MOVEL_FK = 4
CMD_GET_STEPTIME = 26
CMD_GET_ACTUAL_JOINT_POSITIONS_HISTORY = 27
CMD_SET_TCP = 29
CMD_GET_INVERSE_KINEMATICS_ARGS = 30
CMD_PROTECTIVE_STOP = 31
CMD_STOPL = 33
CMD_STOPJ = 34
CMD_IS_POSE_WITHIN_SAFETY_LIMITS = 36
CMD_IS_JOINTS_WITHIN_SAFETY_LIMITS = 37
CMD_GET_JOINT_TORQUES = 38
CMD_GET_TCP_OFFSET = 40
CMD_GET_FORWARD_KINEMATICS_DEFAULT = 43
CMD_GET_FORWARD_KINEMATICS_ARGS = 44
CMD_GET_INVERSE_KINEMATICS_DEFAULT = 46
CMD_IS_STEADY = 47
CMD_GET_ACTUAL_TOOL_FLANGE_POSE = 58
CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_DEFAULT = 60
CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_ARGS = 61
CMD_STOP_SCRIPT = 255
#: commands the script's main loop answers with "ready" at once (the 1.6.5 script's list)
REALTIME_COMMANDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
MOTION_COMMANDS = frozenset({CMD_MOVEJ, CMD_MOVEJ_IK, CMD_MOVEL, CMD_MOVEL_FK})
COMMAND_NAMES = {
    1: "moveJ", 2: "moveJ_IK", 3: "moveL", 4: "moveL_FK", 26: "getStepTime",
    27: "getActualJointPositionsHistory", 29: "setTcp", 30: "getInverseKinematics(args)",
    31: "triggerProtectiveStop", 33: "stopL", 34: "stopJ", 36: "isPoseWithinSafetyLimits",
    37: "isJointsWithinSafetyLimits", 38: "getJointTorques", 40: "getTCPOffset",
    43: "getForwardKinematics()", 44: "getForwardKinematics(args)",
    46: "getInverseKinematics(default)", 47: "isSteady", 58: "getActualToolFlangePose",
    60: "getInverseKinematicsHasSolution(default)", 61: "getInverseKinematicsHasSolution(args)",
    255: "stopScript",
}


class ControlConfigError(ValueError):
    """The ``control`` object of a trajectory file is invalid; the message says where."""


# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SafetyBox:
    """Limits of the TCP position, base frame, metres (inclusive)."""

    minimum: tuple[float, float, float]
    maximum: tuple[float, float, float]

    def contains(self, position: Sequence[float]) -> bool:
        return all(lo <= p <= hi for lo, p, hi in zip(self.minimum, position, self.maximum))


@dataclass(frozen=True)
class ControlConfig:
    """The ``control`` object of a trajectory file.

    Attributes
    ----------
    start_q : tuple of 6 floats
        Joint angles at launch, radians.
    tcp_offset : tuple of 6 floats
        Active TCP at launch: tcp2flange, UR pose (metres, rotation vector).
    safety_box : SafetyBox or None
        TCP position limits, base frame.
    protective_stop_on_move : frozenset of int
        1-based numbers of the motion commands during which a protective stop happens
        halfway.
    auto_unlock_s : float or None
        Controller seconds after a protective stop at which it clears by itself.
    """

    start_q: tuple[float, ...] = DEFAULT_START_Q
    tcp_offset: tuple[float, ...] = (0.0,) * 6
    safety_box: SafetyBox | None = None
    protective_stop_on_move: frozenset[int] = frozenset()
    auto_unlock_s: float | None = None

    KEYS = ("start_q", "tcp_offset", "safety_box", "protective_stop_on_move", "auto_unlock_s")

    @classmethod
    def from_dict(cls, data: object, where: str = "control") -> ControlConfig:
        """Validate a decoded ``control`` object.

        Raises
        ------
        ControlConfigError
            With the offending key and what was expected.
        """
        if not isinstance(data, Mapping):
            raise ControlConfigError(f"{where}: expected an object, got {data!r}")
        unknown = set(data) - set(cls.KEYS)
        if unknown:
            raise ControlConfigError(
                f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(cls.KEYS)}")
        start_q = _vector(data.get("start_q", DEFAULT_START_Q), 6, f"{where}.start_q")
        if any(abs(v) > kin.JOINT_LIMIT for v in start_q):
            raise ControlConfigError(
                f"{where}.start_q: expected joint angles within +-2 pi rad, got {list(start_q)}")
        tcp_offset = _vector(data.get("tcp_offset", (0.0,) * 6), 6, f"{where}.tcp_offset")
        box = None
        if "safety_box" in data:
            box_data = data["safety_box"]
            if not isinstance(box_data, Mapping) or set(box_data) != {"min", "max"}:
                raise ControlConfigError(
                    f"{where}.safety_box: expected {{\"min\": [x, y, z], \"max\": [x, y, z]}}, "
                    f"got {box_data!r}")
            low = _vector(box_data["min"], 3, f"{where}.safety_box.min")
            high = _vector(box_data["max"], 3, f"{where}.safety_box.max")
            if any(lo >= hi for lo, hi in zip(low, high)):
                raise ControlConfigError(
                    f"{where}.safety_box: expected min < max on every axis, got min {list(low)}, "
                    f"max {list(high)}")
            box = SafetyBox(low, high)  # type: ignore[arg-type]
            start = kin.forward_kinematics(start_q, tcp_offset)[:3]
            if not box.contains(start):
                raise ControlConfigError(
                    f"{where}.safety_box: the TCP at start_q, {[round(v, 4) for v in start]} m, is "
                    f"outside the box; move the box or start_q")
        moves = data.get("protective_stop_on_move", [])
        if not isinstance(moves, list) or not all(
                isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in moves):
            raise ControlConfigError(
                f"{where}.protective_stop_on_move: expected a list of motion numbers >= 1, got {moves!r}")
        auto_unlock = data.get("auto_unlock_s")
        if auto_unlock is not None and (isinstance(auto_unlock, bool) or not isinstance(auto_unlock, (int, float))
                                        or not math.isfinite(auto_unlock) or auto_unlock < 0):
            raise ControlConfigError(
                f"{where}.auto_unlock_s: expected a number of seconds >= 0 or null, got {auto_unlock!r}")
        return cls(start_q, tcp_offset, box, frozenset(moves),
                   None if auto_unlock is None else float(auto_unlock))


def _vector(value: object, length: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        got = f"{len(value)} values" if isinstance(value, (list, tuple)) else repr(value)
        raise ControlConfigError(f"{where}: expected a list of {length} numbers, got {got}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ControlConfigError(f"{where}[{i}]: expected a finite number, got {v!r}")
    return tuple(float(v) for v in value)


# --------------------------------------------------------------------------------------
# Time laws and paths
# --------------------------------------------------------------------------------------


class TimeLaw:
    """Path parameter s(t) >= 0, piecewise constant acceleration, at rest after ``end_time``.

    Parameters
    ----------
    start_time : float
        Controller time at which s = 0.
    pieces : list of (t_begin, s_begin, v_begin, acceleration)
        Each piece holds until the next begins or ``end_time``.
    end_time, end_s : float
        When and where the motion comes to rest.
    """

    def __init__(self, start_time: float, pieces: list[tuple[float, float, float, float]],
                 end_time: float, end_s: float) -> None:
        self.start_time = start_time
        self.pieces = pieces
        self.end_time = end_time
        self.end_s = end_s

    @classmethod
    def trapezoid(cls, start_time: float, length: float, speed: float, acceleration: float) -> TimeLaw:
        """Accelerate at ``acceleration`` to ``speed``, cruise, decelerate to rest at ``length``."""
        if length <= 0.0:
            return cls(start_time, [], start_time, 0.0)
        ramp_s = speed * speed / (2.0 * acceleration)
        if 2.0 * ramp_s >= length:  # triangular: never reaches the speed
            peak = math.sqrt(acceleration * length)
            ramp_t = peak / acceleration
            pieces = [(start_time, 0.0, 0.0, acceleration),
                      (start_time + ramp_t, 0.5 * length, peak, -acceleration)]
            return cls(start_time, pieces, start_time + 2.0 * ramp_t, length)
        ramp_t = speed / acceleration
        cruise_t = (length - 2.0 * ramp_s) / speed
        pieces = [(start_time, 0.0, 0.0, acceleration),
                  (start_time + ramp_t, ramp_s, speed, 0.0),
                  (start_time + ramp_t + cruise_t, length - ramp_s, speed, -acceleration)]
        return cls(start_time, pieces, start_time + 2.0 * ramp_t + cruise_t, length)

    def at(self, t: float) -> tuple[float, float]:
        """(s, ds/dt) at controller time ``t``."""
        if t >= self.end_time or not self.pieces:
            return (self.end_s, 0.0) if t >= self.start_time else (0.0, 0.0)
        if t <= self.start_time:
            return (0.0, 0.0)
        piece = self.pieces[0]
        for candidate in self.pieces:
            if candidate[0] <= t:
                piece = candidate
            else:
                break
        t0, s0, v0, acc = piece
        tau = t - t0
        return (min(s0 + v0 * tau + 0.5 * acc * tau * tau, self.end_s), max(v0 + acc * tau, 0.0))

    def moving_at(self, t: float) -> bool:
        return self.start_time <= t < self.end_time and bool(self.pieces)

    def time_at(self, s: float) -> float | None:
        """First controller time at which the path parameter reaches ``s`` (None if never)."""
        if s <= 0.0:
            return self.start_time
        if s > self.end_s:
            return None
        bounds = [p[0] for p in self.pieces[1:]] + [self.end_time]
        for (t0, s0, v0, acc), t1 in zip(self.pieces, bounds):
            tau1 = t1 - t0
            s1 = s0 + v0 * tau1 + 0.5 * acc * tau1 * tau1
            if s <= s1 + 1e-15:
                delta = s - s0
                root = math.sqrt(max(v0 * v0 + 2.0 * acc * delta, 0.0))
                denominator = v0 + root
                tau = 2.0 * delta / denominator if denominator > 0.0 else 0.0
                return t0 + min(max(tau, 0.0), tau1)
        return self.end_time

    def _truncated(self, t: float) -> list[tuple[float, float, float, float]]:
        return [p for p in self.pieces if p[0] < t]

    def halted(self, t: float) -> TimeLaw:
        """The same law, but at rest from ``t`` on."""
        if not self.moving_at(t):
            return self
        s, _ = self.at(t)
        return TimeLaw(self.start_time, self._truncated(t), t, s)

    def stopped(self, t: float, deceleration: float) -> TimeLaw:
        """The same law until ``t``, then decelerating to rest, never beyond ``end_s``."""
        if not self.moving_at(t):
            return self
        s, v = self.at(t)
        remaining = self.end_s - s
        if v <= 0.0 or remaining <= 0.0:
            return self.halted(t)
        deceleration = max(deceleration, v * v / (2.0 * remaining))
        pieces = self._truncated(t) + [(t, s, v, -deceleration)]
        return TimeLaw(self.start_time, pieces, t + v / deceleration,
                       min(s + v * v / (2.0 * deceleration), self.end_s))


class JointPath:
    """moveJ: straight line in joint space, s = angle travelled by the leading joint."""

    kind = "moveJ"

    def __init__(self, q0: Sequence[float], q1: Sequence[float]) -> None:
        self.q0 = tuple(q0)
        self.q1 = tuple(q1)
        self.length = max(abs(b - a) for a, b in zip(q0, q1))
        self.unit = tuple((b - a) / self.length for a, b in zip(q0, q1)) if self.length > 0 else (0.0,) * 6

    def q_at(self, s: float) -> tuple[float, ...]:
        if s >= self.length:
            return self.q1
        return tuple(a + s * u for a, u in zip(self.q0, self.unit))

    def qd_at(self, s: float, sd: float) -> tuple[float, ...]:
        return tuple(sd * u for u in self.unit)


class LinePath:
    """moveL: the TCP on a straight segment, rotation slerped in sync.

    ``s`` is the distance travelled (metres), or the rotation angle (radians) for a pure
    rotation. q(s) is tracked by Newton IK from knots computed when the move is planned.
    """

    kind = "moveL"

    def __init__(self, q0: Sequence[float], tcp2base_start: Sequence[float],
                 tcp2base_target: Sequence[float], tcp_offset: Sequence[float]) -> None:
        self.tcp_offset = tuple(tcp_offset)
        self.p0 = tuple(tcp2base_start[:3])
        self.delta = tuple(b - a for a, b in zip(tcp2base_start[:3], tcp2base_target[:3]))
        self.r0 = kin.matrix_from_rotvec(tcp2base_start[3:])
        r1 = kin.matrix_from_rotvec(tcp2base_target[3:])
        # rotation still to go, base frame, angle in [0, pi]: the shorter arc
        self.rho = kin.rotvec_from_matrix(
            [[sum(r1[i][k] * self.r0[j][k] for k in range(3)) for j in range(3)] for i in range(3)])
        translation = math.sqrt(sum(v * v for v in self.delta))
        angle = math.sqrt(sum(v * v for v in self.rho))
        self.pure_rotation = translation < 1e-9
        self.length = angle if self.pure_rotation else translation
        self.target = tuple(tcp2base_target)
        self._knot_s: list[float] = [0.0]
        self._knot_q: list[tuple[float, ...]] = [tuple(q0)]
        self.feasible = self._plan_knots(translation, angle)

    def fraction(self, s: float) -> float:
        return 1.0 if self.length <= 0.0 else min(max(s / self.length, 0.0), 1.0)

    def matrix_at(self, s: float) -> kin.Matrix34:
        """TCP pose (3x4, base frame) at path parameter ``s``."""
        f = self.fraction(s)
        rotation = kin.matrix_from_rotvec([f * v for v in self.rho])
        r = [[sum(rotation[i][k] * self.r0[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        p = [a + f * d for a, d in zip(self.p0, self.delta)]
        return ((r[0][0], r[0][1], r[0][2], p[0]), (r[1][0], r[1][1], r[1][2], p[1]),
                (r[2][0], r[2][1], r[2][2], p[2]))

    def position_at(self, s: float) -> tuple[float, float, float]:
        f = self.fraction(s)
        return (self.p0[0] + f * self.delta[0], self.p0[1] + f * self.delta[1],
                self.p0[2] + f * self.delta[2])

    def twist_at(self, s: float, sd: float) -> tuple[float, ...]:
        """TCP speed (m/s, rad/s, base frame) at ``s`` moving at ``sd``."""
        rate = 0.0 if self.length <= 0.0 or s >= self.length else sd / self.length
        return tuple(rate * v for v in self.delta) + tuple(rate * v for v in self.rho)

    def _plan_knots(self, translation: float, angle: float) -> bool:
        if self.length <= 0.0:
            return True
        count = max(1, math.ceil(max(translation / MOVEL_KNOT_M, angle / MOVEL_KNOT_RAD)))
        q = self._knot_q[0]
        for i in range(1, count + 1):
            s = self.length * i / count
            q_next = kin.track_inverse_kinematics(self.matrix_at(s), q, self.tcp_offset)
            if q_next is None or max(abs(a - b) for a, b in zip(q_next, q)) > 0.5:
                return False  # unreachable, outside the joint range, or a jump through a singularity
            q = q_next
            self._knot_s.append(s)
            self._knot_q.append(q)
        return True

    def q_at(self, s: float) -> tuple[float, ...]:
        if s >= self.length:
            return self._knot_q[-1]
        if s <= 0.0:
            return self._knot_q[0]
        index = bisect.bisect_right(self._knot_s, s) - 1
        if self._knot_s[index] == s:
            return self._knot_q[index]
        q = kin.track_inverse_kinematics(self.matrix_at(s), self._knot_q[index], self.tcp_offset)
        if q is None:  # between two reachable knots: hold the knot rather than fail
            return self._knot_q[index]
        if len(self._knot_s) < 20000:
            self._knot_s.insert(index + 1, s)
            self._knot_q.insert(index + 1, q)
        return q


@dataclass
class Motion:
    """One move: a path, its time law and what may interrupt it."""

    number: int
    path: JointPath | LinePath
    law: TimeLaw
    asynchronous: bool
    halfway_stop_time: float | None  # protective stop planned by protective_stop_on_move
    box_exit_s: float | None  # path parameter where the TCP leaves the safety box

    def next_event(self) -> tuple[float, str] | None:
        """Earliest (time, reason) of a protective stop still ahead on this motion."""
        events = []
        if self.halfway_stop_time is not None and self.law.moving_at(self.halfway_stop_time):
            events.append((self.halfway_stop_time, f"protective stop halfway through motion {self.number} "
                                                    "(protective_stop_on_move)"))
        if self.box_exit_s is not None:
            t = self.law.time_at(self.box_exit_s)
            if t is not None and (self.law.moving_at(t) or t == self.law.start_time):
                events.append((t, f"TCP leaves the safety box during motion {self.number}"))
        return min(events) if events else None


@dataclass(frozen=True)
class ArmKinematics:
    """Joint and TCP state at one instant.

    Attributes
    ----------
    q, qd : tuple of 6 floats
        Joint angles (rad) and speeds (rad/s).
    tcp2base : tuple of 6 floats
        TCP pose in the base frame (metres, rotation vector with angle in [0, pi]).
    tcp_speed : tuple of 6 floats
        TCP linear (m/s) and angular (rad/s) velocity in the base frame.
    """

    q: tuple[float, ...]
    qd: tuple[float, ...]
    tcp2base: tuple[float, ...]
    tcp_speed: tuple[float, ...]


@dataclass(frozen=True)
class ArmStatus:
    """Modes and registers at one instant."""

    safety_mode: int
    runtime_state: int
    output_int: Mapping[int, int]
    output_double: Mapping[int, float]
    tcp_offset: tuple[float, ...]
    program: str | None


class _Program:
    """The state of one running copy of rtde_control.script."""

    def __init__(self, name: str, int_offset: int, float_offset: int) -> None:
        self.name = name
        self.int_offset = int_offset
        self.float_offset = float_offset
        self.executing_cmd = False
        self.blocked: Motion | None = None  # synchronous move or stop the main loop waits for
        self.blocked_command = 0
        self.move_thread: Motion | None = None  # asynchronous move
        self.stop_thread: Motion | None = None  # asynchronous stop (the motion it stops)
        self.async_wr_count = 0
        self.async_op_id = 0


# --------------------------------------------------------------------------------------
# The arm
# --------------------------------------------------------------------------------------


class ControlledArm:
    """A UR5e driven by ur_rtde's control script, advanced in control cycles.

    Parameters
    ----------
    config : ControlConfig
        Start joints, TCP, safety box and planned protective stops.
    start_time_s : float
        Controller time of cycle 0.
    period_s : float
        Control cycle, seconds (0.002 on e-Series, 0.008 on CB3).
    log : callable
        Receives one line per event.
    journal : callable or None
        Receives every command written to the command register (:func:`command_entry`).

    All public methods take the lock; they may be called from any thread.
    """

    def __init__(self, config: ControlConfig, start_time_s: float, period_s: float,
                 log: Callable[[str], None],
                 journal: Callable[[dict[str, object]], None] | None = None) -> None:
        self.config = config
        self.journal = journal
        self.start_time_s = start_time_s
        self.period_s = period_s
        self.log = log
        self.lock = threading.RLock()
        self._cycle = 0
        self.time = start_time_s
        self.tcp_offset = tuple(config.tcp_offset)
        self.safety_mode = SAFETY_MODE_NORMAL
        self.runtime_state = RUNTIME_STATE_STOPPED
        self.program: _Program | None = None
        self.protective_stop_time: float | None = None
        #: (safety mode, runtime state) just before the protective stop, for a sample of a time before it
        self._before_stop: tuple[int, int] | None = None
        self.output_int: dict[int, int] = {}
        self.output_double: dict[int, float] = {}
        self.inputs: dict[str, object] = {}
        self.motion_count = 0
        # (begin time, motion or None, q at rest when motion is None), newest last
        self._segments: list[tuple[float, Motion | None, tuple[float, ...]]] = [
            (start_time_s, None, tuple(config.start_q))]
        self._kinematics_cache: dict[float, ArmKinematics] = {}
        self._rest_sample: tuple[tuple, ArmKinematics] | None = None
        self._unsupported_logged: set[int] = set()

    # -- public API -------------------------------------------------------------------

    def advance_to(self, t: float) -> None:
        """Run every control cycle up to controller time ``t``."""
        with self.lock:
            target = round((t - self.start_time_s) / self.period_s)
            while self._cycle < target:
                self._cycle += 1
                self.time = self.start_time_s + self._cycle * self.period_s
                self._run_cycle(self.time)

    def write_inputs(self, values: Mapping[str, object], t: float) -> None:
        """Input registers a client wrote at controller time ``t`` (seen from the next cycle).

        A package that writes a command (a non-zero command register) goes to the journal.
        """
        with self.lock:
            self.advance_to(t)
            self.inputs.update(values)
            if self.journal is not None:
                for offset in (0, 24):
                    command = values.get(f"input_int_register_{offset}")
                    if isinstance(command, int) and command != 0:
                        self.journal(command_entry(command, values, self.inputs, offset, self.time,
                                                   self.program is not None))

    def status_at(self, t: float) -> ArmStatus:
        """Modes and registers at controller time ``t``.

        Another thread (a client's input, the script server) may have run the arm past ``t``
        already: a protective stop after ``t`` is not in a sample of ``t``, whose pose
        (:meth:`kinematics_at`) is that of the arm still moving.
        """
        with self.lock:
            self.advance_to(t)
            safety_mode, runtime_state = self.safety_mode, self.runtime_state
            stopped_at = self.protective_stop_time
            if self._before_stop is not None and stopped_at is not None and t < stopped_at:
                safety_mode, runtime_state = self._before_stop
            return ArmStatus(safety_mode, runtime_state, dict(self.output_int),
                             dict(self.output_double), self.tcp_offset,
                             self.program.name if self.program else None)

    def kinematics_at(self, t: float) -> ArmKinematics:
        """Joints and TCP at controller time ``t`` (a time already passed is fine)."""
        with self.lock:
            self.advance_to(t)
            cached = self._kinematics_cache.get(t)
            if cached is not None:
                return cached
            motion, rest_q = self._segment_at(t)
            at_rest = motion is None or t >= motion.law.end_time
            rest_key = (id(motion), motion.law.end_time if motion else None, self.tcp_offset)
            if at_rest and self._rest_sample is not None and self._rest_sample[0] == rest_key:
                return self._rest_sample[1]
            if motion is None:
                q, qd = rest_q, (0.0,) * 6
                tcp2base = kin.forward_kinematics(q, self.tcp_offset)
                tcp_speed = (0.0,) * 6
            elif isinstance(motion.path, JointPath):
                s, sd = motion.law.at(t)
                q, qd = motion.path.q_at(s), motion.path.qd_at(s, sd)
                tcp2base = kin.forward_kinematics(q, self.tcp_offset)
                tcp_speed = kin.joint_to_tcp_speed(q, qd, self.tcp_offset) if sd > 0 else (0.0,) * 6
            else:
                s, sd = motion.law.at(t)
                q = motion.path.q_at(s)
                tcp2base = kin.forward_kinematics(q, self.tcp_offset)
                if sd > 0:
                    tcp_speed = motion.path.twist_at(s, sd)
                    step = kin.damped_least_squares(kin.jacobian(q, motion.path.tcp_offset), tcp_speed, 0.0)
                    qd = tuple(step) if step is not None else (0.0,) * 6
                else:
                    tcp_speed, qd = (0.0,) * 6, (0.0,) * 6
            sample = ArmKinematics(tuple(q), tuple(qd), tuple(tcp2base), tuple(tcp_speed))
            if at_rest:  # the same until the next motion: FK once
                self._rest_sample = (rest_key, sample)
                return sample
            if len(self._kinematics_cache) > 16:
                self._kinematics_cache.clear()
            self._kinematics_cache[t] = sample
            return sample

    def run_script(self, name: str, text: str, t: float) -> None:
        """A complete program ``def name(): ... end`` arrived on the script server."""
        with self.lock:
            self.advance_to(t)
            if self.safety_mode == SAFETY_MODE_PROTECTIVE_STOP:
                self.log(f"script {name!r} refused: the robot is in a protective stop "
                         "(unlock it first, e.g. dashboard 'unlock protective stop')")
                return
            if self.program is not None or self.runtime_state == RUNTIME_STATE_PAUSED:
                self._end_program(self.time, f"replaced by a new script {name!r}")
            offsets = _script_register_offsets(text)
            if offsets is None:
                writes = _integer_register_writes(text)
                for index, value in writes:
                    self.output_int[index] = value
                self.log(f"script {name!r} ({text.count(chr(10))} lines) is not ur_rtde's control "
                         f"script: it runs and ends at once ({len(writes)} integer register writes done, "
                         "nothing else)")
                return
            self.program = _Program(name, *offsets)
            self.runtime_state = RUNTIME_STATE_PLAYING
            self._write_async_progress(-1)  # reset_async_progress()
            self._write_int(0, 1)  # signal_ready()
            self.log(f"program {name!r} started ({text.count(chr(10))} lines, register offsets "
                     f"int {offsets[0]} float {offsets[1]}): runtime PLAYING")

    def stop_program(self, t: float, reason: str) -> bool:
        """Stop the program (dashboard ``stop``); return whether one was running or paused."""
        with self.lock:
            self.advance_to(t)
            if self.program is None and self.runtime_state == RUNTIME_STATE_STOPPED:
                return False
            self._end_program(self.time, reason)
            return True

    def unlock_protective_stop(self, t: float, reason: str) -> bool:
        """Clear a protective stop; return whether there was one. The program stays paused."""
        with self.lock:
            self.advance_to(t)
            if self.safety_mode != SAFETY_MODE_PROTECTIVE_STOP:
                return False
            self._clear_protective_stop(reason)
            return True

    # -- cycles -----------------------------------------------------------------------

    def _segment_at(self, t: float) -> tuple[Motion | None, tuple[float, ...]]:
        for begin, motion, rest_q in reversed(self._segments):
            if begin <= t:
                return motion, rest_q
        return self._segments[0][1], self._segments[0][2]

    @property
    def _motion(self) -> Motion | None:
        return self._segments[-1][1]

    def _moving(self, t: float) -> bool:
        motion = self._motion
        return motion is not None and motion.law.moving_at(t)

    def _current_q(self, t: float) -> tuple[float, ...]:
        motion, rest_q = self._segments[-1][1], self._segments[-1][2]
        if motion is None:
            return rest_q
        s, _ = motion.law.at(t)
        return motion.path.q_at(s)

    def _run_cycle(self, t: float) -> None:
        self._process_events(t)
        program = self.program
        if program is None or self.runtime_state != RUNTIME_STATE_PLAYING:
            return
        if program.blocked is not None:
            if program.blocked.law.end_time > t:
                return  # the main loop waits in movej / movel / stopj
            self._finish_blocking(program)
        cmd = self._read_int(0)
        if cmd in REALTIME_COMMANDS:
            self._process_cmd(cmd, t)
            if self.program is program:
                self._write_int(0, 1)
        elif cmd == CMD_NO_CMD:
            program.executing_cmd = False
            self._write_int(0, 1)
        elif not program.executing_cmd:
            program.executing_cmd = True
            self._process_cmd(cmd, t)

    def _finish_blocking(self, program: _Program) -> None:
        self.log(f"{COMMAND_NAMES.get(program.blocked_command, program.blocked_command)} done")
        program.blocked = None
        self._write_int(0, 2)  # signal_done_with_cmd()

    def _process_events(self, t: float) -> None:
        motion = self._motion
        if motion is not None:
            event = motion.next_event()
            if event is not None and event[0] <= t:
                self._protective_stop(event[0], event[1])
        program = self.program
        if program is not None and self.runtime_state == RUNTIME_STATE_PLAYING:
            if program.move_thread is not None and program.move_thread.law.end_time <= t:
                program.move_thread = None
                self._write_async_progress(-1)  # move_thread: signal_async_operation_finished()
                self.log("asynchronous move finished")
            if program.stop_thread is not None and program.stop_thread.law.end_time <= t:
                program.stop_thread = None
                self._write_async_progress(-1)
                self.log("asynchronous stop finished")
        if (self.safety_mode == SAFETY_MODE_PROTECTIVE_STOP and self.config.auto_unlock_s is not None
                and self.protective_stop_time is not None
                and t >= self.protective_stop_time + self.config.auto_unlock_s):
            self._clear_protective_stop(f"auto_unlock_s {self.config.auto_unlock_s:g} s passed")

    # -- safety and program state -----------------------------------------------------

    def _protective_stop(self, t: float, reason: str) -> None:
        motion = self._motion
        if motion is not None:
            motion.law = motion.law.halted(t)
            motion.halfway_stop_time = motion.box_exit_s = None  # each fires once
        self._before_stop = (self.safety_mode, self.runtime_state)
        self.safety_mode = SAFETY_MODE_PROTECTIVE_STOP
        self.protective_stop_time = t
        self._kinematics_cache.clear()
        if self.program is not None and self.runtime_state == RUNTIME_STATE_PLAYING:
            self.runtime_state = RUNTIME_STATE_PAUSED
        q = self._current_q(t)
        position = kin.forward_kinematics(q, self.tcp_offset)[:3]
        self.log(f"PROTECTIVE STOP at t={t:.4f}: {reason}; arm halted with TCP at "
                 f"[{position[0]:.6f}, {position[1]:.6f}, {position[2]:.6f}] m; runtime "
                 f"{_RUNTIME_NAMES[self.runtime_state]}")

    def _clear_protective_stop(self, reason: str) -> None:
        self.safety_mode = SAFETY_MODE_NORMAL
        self.protective_stop_time = None
        self.log(f"protective stop cleared ({reason}); runtime stays "
                 f"{_RUNTIME_NAMES[self.runtime_state]} until a script is uploaded")

    def _end_program(self, t: float, reason: str) -> None:
        if self._moving(t):
            motion = self._motion
            assert motion is not None
            motion.law = motion.law.stopped(t, PROGRAM_STOP_DECELERATION)
            self._kinematics_cache.clear()
        name = self.program.name if self.program else "(paused program)"
        self.program = None
        self.runtime_state = RUNTIME_STATE_STOPPED
        self.log(f"program {name!r} ended: {reason}; runtime STOPPED")

    def _runtime_error(self, t: float, message: str) -> None:
        self.log(f"script runtime error: {message}")
        self._end_program(t, "runtime error")

    # -- registers --------------------------------------------------------------------

    def _read_int(self, index: int) -> int:
        offset = self.program.int_offset if self.program else 0
        value = self.inputs.get(f"input_int_register_{index + offset}", 0)
        return int(value)  # type: ignore[call-overload]

    def _read_float(self, index: int) -> float:
        offset = self.program.float_offset if self.program else 0
        value = self.inputs.get(f"input_double_register_{index + offset}", 0.0)
        return float(value)  # type: ignore[arg-type]

    def _read_floats(self, first: int, count: int = 6) -> tuple[float, ...]:
        return tuple(self._read_float(first + i) for i in range(count))

    def _write_int(self, index: int, value: int) -> None:
        offset = self.program.int_offset if self.program else 0
        self.output_int[index + offset] = value

    def _write_floats(self, values: Sequence[float]) -> None:
        offset = self.program.float_offset if self.program else 0
        for i, value in enumerate(values):
            self.output_double[i + offset] = float(value)

    def _write_async_progress(self, value: int) -> None:
        """``write_async_progress_register`` of rtde_control.script."""
        program = self.program
        if program is None:
            return
        program.async_wr_count = program.async_wr_count + 1 if program.async_wr_count < 127 else 0
        if value == 0:
            program.async_op_id = program.async_op_id + 1 if program.async_op_id < 127 else 0
        register = program.async_wr_count * 65536 + program.async_op_id * 16777216
        if value >= 0:
            register += min(value, 32767) + 32768
        self._write_int(2, register)

    # -- commands ---------------------------------------------------------------------

    def _process_cmd(self, cmd: int, t: float) -> None:
        """``process_cmd`` of rtde_control.script for one command."""
        program = self.program
        assert program is not None
        name = COMMAND_NAMES.get(cmd, f"command {cmd}")
        if cmd in MOTION_COMMANDS:
            self._command_move(cmd, t)
        elif cmd in (CMD_STOPJ, CMD_STOPL):
            self._command_stop(cmd, t)
        elif cmd == CMD_PROTECTIVE_STOP:
            self.log("triggerProtectiveStop")
            self._protective_stop(t, "protective_stop() called by the script (command 31)")
            return  # the program is paused: no "done"
        elif cmd == CMD_STOP_SCRIPT:
            self._end_program(t, "stop script command (255)")
            return
        elif cmd == CMD_SET_TCP:
            self.tcp_offset = self._read_floats(0)
            self._kinematics_cache.clear()
            self.log(f"setTcp {list(self.tcp_offset)}")
        elif cmd == CMD_GET_TCP_OFFSET:
            self._write_floats(self.tcp_offset)
        elif cmd == CMD_GET_FORWARD_KINEMATICS_DEFAULT:
            self._write_floats(kin.forward_kinematics(self._current_q(t), self.tcp_offset))
        elif cmd == CMD_GET_FORWARD_KINEMATICS_ARGS:
            # get_forward_kin(q, tcp_offset) with the TCP from input registers 6..11, whatever
            # they hold: getForwardKinematics(q) without tcp_offset sends only 0..5
            q, tcp = self._read_floats(0), self._read_floats(6)
            self._write_floats(kin.forward_kinematics(q, tcp))
        elif cmd in (CMD_GET_INVERSE_KINEMATICS_ARGS, CMD_GET_INVERSE_KINEMATICS_DEFAULT,
                     CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_ARGS,
                     CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_DEFAULT):
            q = self._inverse_kinematics_command(cmd, t)
            if cmd in (CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_ARGS,
                       CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_DEFAULT):
                self._write_int(1, 0 if q is None else 1)
            elif q is None:
                self._runtime_error(t, f"get_inverse_kin(): no solution ({name})")
                return
            else:
                self._write_floats(q)
        elif cmd == CMD_IS_POSE_WITHIN_SAFETY_LIMITS:
            pose = self._read_floats(0)
            inside = self._inside_box(pose[:3]) and \
                kin.inverse_kinematics(pose, self._current_q(t), self.tcp_offset) is not None
            self._write_int(1, 1 if inside else 0)
        elif cmd == CMD_IS_JOINTS_WITHIN_SAFETY_LIMITS:
            q = self._read_floats(0)
            inside = all(abs(v) <= kin.JOINT_LIMIT for v in q) and \
                self._inside_box(kin.forward_kinematics(q, self.tcp_offset)[:3])
            self._write_int(1, 1 if inside else 0)
        elif cmd == CMD_IS_STEADY:
            self._write_int(1, 0 if self._moving(t) else 1)
        elif cmd == CMD_GET_STEPTIME:
            self._write_floats([self.period_s])
        elif cmd == CMD_GET_JOINT_TORQUES:
            self._write_floats([0.0] * 6)
        elif cmd == CMD_GET_ACTUAL_TOOL_FLANGE_POSE:
            self._write_floats(kin.forward_kinematics(self._current_q(t)))
        elif cmd == CMD_GET_ACTUAL_JOINT_POSITIONS_HISTORY:
            self._write_floats(self._current_q(t))
        elif cmd not in self._unsupported_logged:
            self._unsupported_logged.add(cmd)
            self.log(f"command {cmd} is not emulated: answered without effect")
        if cmd not in REALTIME_COMMANDS:
            if cmd not in MOTION_COMMANDS and cmd not in (CMD_STOPJ, CMD_STOPL):
                self.log(f"{name} done")
            if self.program is program and program.blocked is None:
                self._write_int(0, 2)  # signal_done_with_cmd()

    def _inverse_kinematics_command(self, cmd: int, t: float) -> tuple[float, ...] | None:
        pose = self._read_floats(0)
        if cmd in (CMD_GET_INVERSE_KINEMATICS_ARGS, CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_ARGS):
            qnear = self._read_floats(6)
            position_error = max(self._read_float(12), 1e-13)
            orientation_error = max(self._read_float(13), 1e-13)
        else:
            qnear = self._current_q(t)
            position_error = orientation_error = kin.DEFAULT_POSITION_ERROR
        return kin.inverse_kinematics(pose, qnear, self.tcp_offset, position_error, orientation_error)

    def _inside_box(self, position: Sequence[float]) -> bool:
        return self.config.safety_box is None or self.config.safety_box.contains(position)

    def _stop_async_move(self, t: float, halt: bool) -> None:
        """``stop_async_move()``: end the asynchronous move thread, if any."""
        program = self.program
        assert program is not None
        if program.move_thread is not None:
            if halt and program.move_thread.law.moving_at(t):
                program.move_thread.law = program.move_thread.law.halted(t)
                self._kinematics_cache.clear()
            program.move_thread = None
            self._write_async_progress(-1)
            self.log("asynchronous move killed")

    def _command_move(self, cmd: int, t: float) -> None:
        program = self.program
        assert program is not None
        values = self._read_floats(0, 8)
        target, speed, acceleration = values[:6], values[6], values[7]
        asynchronous = self._read_int(1) == 1
        name = COMMAND_NAMES[cmd]
        self.log(f"{name}{' (async)' if asynchronous else ''} to {[round(v, 6) for v in target]}, "
                 f"speed {speed:g}, acceleration {acceleration:g}")
        q_start = self._current_q(t)
        if cmd == CMD_MOVEJ_IK:
            q_target = kin.inverse_kinematics(target, q_start, self.tcp_offset)
            if q_target is None:
                self._runtime_error(t, "get_inverse_kin(): no solution (moveJ_IK)")
                return
            target = q_target
        elif cmd == CMD_MOVEL_FK:
            target = kin.forward_kinematics(target, self.tcp_offset)
        self._stop_async_move(t, halt=True)
        if not (speed > 0.0 and acceleration > 0.0):
            self._runtime_error(t, f"{name}: speed and acceleration must be > 0, got {speed:g}, "
                                   f"{acceleration:g}")
            return
        q_start = self._current_q(t)
        path: JointPath | LinePath
        if cmd in (CMD_MOVEJ, CMD_MOVEJ_IK):
            if any(abs(v) > kin.JOINT_LIMIT for v in target):
                self._runtime_error(t, f"{name}: target joint angles beyond +-2 pi: {list(target)}")
                return
            path = JointPath(q_start, target)
        else:
            start_pose = kin.forward_kinematics(q_start, self.tcp_offset)
            path = LinePath(q_start, start_pose, target, self.tcp_offset)
            if not path.feasible:
                self._runtime_error(t, f"{name}: no inverse kinematics solution along the line to "
                                       f"{[round(v, 6) for v in target]}")
                return
        motion_moving = self._motion
        if motion_moving is not None and motion_moving.law.moving_at(t):
            motion_moving.law = motion_moving.law.halted(t)  # a running move is replaced at once
        self.motion_count += 1
        law = TimeLaw.trapezoid(t, path.length, speed, acceleration)
        halfway = t + 0.5 * (law.end_time - t) if self.motion_count in self.config.protective_stop_on_move else None
        motion = Motion(self.motion_count, path, law, asynchronous, halfway, self._box_exit(path))
        self._segments = self._segments[-7:] + [(t, motion, q_start)]
        self._kinematics_cache.clear()
        self.log(f"motion {motion.number} ({path.kind}): {path.length:.6f} "
                 f"{'rad' if isinstance(path, JointPath) or path.pure_rotation else 'm'} in "
                 f"{law.end_time - t:.4f} s")
        if asynchronous:
            program.move_thread = motion
            self._write_async_progress(0)  # move_thread: signal_async_operation_started()
        else:
            program.blocked = motion
            program.blocked_command = cmd
        self._process_events(t)  # a protective stop right at the start (leaving the box at once)

    def _command_stop(self, cmd: int, t: float) -> None:
        """``exec_stopl_stopj``: stop the current motion with deceleration a."""
        program = self.program
        assert program is not None
        deceleration = self._read_float(0)
        asynchronous = self._read_int(1) == 1
        name = COMMAND_NAMES[cmd]
        self.log(f"{name}{' (async)' if asynchronous else ''}, deceleration {deceleration:g}")
        if not deceleration > 0.0:
            self._runtime_error(t, f"{name}: deceleration must be > 0, got {deceleration:g}")
            return
        stop_move = True
        if program.stop_thread is not None:
            stop_move = False  # an asynchronous stop is already under way: restart it
            program.stop_thread = None
            self._write_async_progress(-1)
        if stop_move:
            self._stop_async_move(t, halt=False)
        motion = self._motion
        if motion is not None and motion.law.moving_at(t):
            motion.law = motion.law.stopped(t, deceleration)
            self._kinematics_cache.clear()
        else:
            motion = None
        if asynchronous:
            self._write_async_progress(0)  # stop_thread: signal_async_operation_started()
            if motion is None:
                self._write_async_progress(-1)
            else:
                program.stop_thread = motion
            self.log(f"{name} done (stopping asynchronously)")
        elif motion is None:
            self.log(f"{name} done (arm at rest)")
        else:
            program.blocked = motion
            program.blocked_command = cmd

    def _box_exit(self, path: JointPath | LinePath) -> float | None:
        """Path parameter where the TCP first leaves the safety box (None if it never does)."""
        box = self.config.safety_box
        if box is None or path.length <= 0.0:
            return None
        if isinstance(path, LinePath):
            exit_fraction = None
            for p0, d, lo, hi in zip(path.p0, path.delta, box.minimum, box.maximum):
                if d > 0.0:
                    f = max((hi - p0) / d, 0.0)
                elif d < 0.0:
                    f = max((lo - p0) / d, 0.0)
                else:
                    f = 0.0 if not lo - 1e-12 <= p0 <= hi + 1e-12 else None
                if f is not None and f < 1.0 and (exit_fraction is None or f < exit_fraction):
                    exit_fraction = f
            return None if exit_fraction is None else exit_fraction * path.length
        tcp = self.tcp_offset

        def inside(s: float) -> bool:
            return box.contains(kin.forward_kinematics(path.q_at(s), tcp)[:3])

        steps = max(16, math.ceil(path.length / MOVEJ_BOX_STEP_RAD))
        previous = 0.0
        for i in range(1, steps + 1):
            s = path.length * i / steps
            if not inside(s):
                low, high = previous, s
                for _ in range(60):
                    middle = 0.5 * (low + high)
                    if inside(middle):
                        low = middle
                    else:
                        high = middle
                return low
            previous = s
        return None


_RUNTIME_NAMES = {RUNTIME_STATE_STOPPED: "STOPPED", RUNTIME_STATE_PLAYING: "PLAYING",
                  RUNTIME_STATE_PAUSED: "PAUSED"}


_INTEGER_WRITE = re.compile(r"write_output_integer_register\(\s*([0-9+ ]+?)\s*,\s*(-?[0-9]+)\s*\)")


def _integer_register_writes(text: str) -> list[tuple[int, int]]:
    """(register, value) of every ``write_output_integer_register(a + b, v)`` in a program.

    ur_rtde's ``sendCustomScriptFunction`` wraps the user's code in writes of 1 and 2 to
    ``output_int_register_0`` (plus the offset) and waits for the 2.
    """
    writes = []
    for match in _INTEGER_WRITE.finditer(text):
        terms = [t.strip() for t in match.group(1).split("+")]
        if all(t.isdigit() for t in terms):
            writes.append((sum(int(t) for t in terms), int(match.group(2))))
    return writes


def _script_register_offsets(text: str) -> tuple[int, int] | None:
    """(int, float) register offsets of ur_rtde's control script, None for another program.

    The script reads ``global reg_offset_float = # float register offset`` and the
    client inserts the value (0, or 24 with FLAG_UPPER_RANGE_REGISTERS) right after that
    search string, newline included: at the start of the next line, where URScript
    still takes it as the right-hand side of the assignment.
    """
    if "def rtde_cmd():" not in text or "process_cmd" not in text:
        return None
    offsets = []
    for key in ("reg_offset_int", "reg_offset_float"):
        marker = f"global {key} ="
        index = text.find(marker)
        if index < 0:
            return None
        line, _, rest = text[index + len(marker):].partition("\n")
        value = line.split("#", 1)[0].strip()
        if not value:  # the injected value opens the next line
            digits = rest.lstrip(" \t")
            value = digits[:len(digits) - len(digits.lstrip("0123456789"))]
        offsets.append(int(value) if value.isdigit() else 0)
    return offsets[0], offsets[1]


#: The arguments of each command in its input registers, relative to the register offset:
#: (name, first double register, count) per argument; every motion command also has
#: speed (double 6), acceleration (double 7) and the asynchronous flag (int 1).
_COMMAND_ARGUMENTS: dict[int, tuple[tuple[str, int, int], ...]] = {
    CMD_MOVEJ: (("q", 0, 6), ("speed", 6, 1), ("acceleration", 7, 1)),
    CMD_MOVEJ_IK: (("pose", 0, 6), ("speed", 6, 1), ("acceleration", 7, 1)),
    CMD_MOVEL: (("pose", 0, 6), ("speed", 6, 1), ("acceleration", 7, 1)),
    CMD_MOVEL_FK: (("q", 0, 6), ("speed", 6, 1), ("acceleration", 7, 1)),
    CMD_STOPJ: (("deceleration", 0, 1),),
    CMD_STOPL: (("deceleration", 0, 1),),
    CMD_SET_TCP: (("pose", 0, 6),),
    CMD_IS_POSE_WITHIN_SAFETY_LIMITS: (("pose", 0, 6),),
    CMD_IS_JOINTS_WITHIN_SAFETY_LIMITS: (("q", 0, 6),),
    CMD_GET_FORWARD_KINEMATICS_ARGS: (("q", 0, 6), ("tcp_offset", 6, 6)),
    CMD_GET_INVERSE_KINEMATICS_ARGS: (("pose", 0, 6), ("qnear", 6, 6), ("max_position_error", 12, 1),
                                      ("max_orientation_error", 13, 1)),
    CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_ARGS: (("pose", 0, 6), ("qnear", 6, 6),
                                                   ("max_position_error", 12, 1),
                                                   ("max_orientation_error", 13, 1)),
    CMD_GET_INVERSE_KINEMATICS_DEFAULT: (("pose", 0, 6),),
    CMD_GET_INVERSE_KINEMATICS_HAS_SOLUTION_DEFAULT: (("pose", 0, 6),),
}
_ASYNCHRONOUS_COMMANDS = MOTION_COMMANDS | {CMD_STOPJ, CMD_STOPL}


def command_entry(command: int, package: Mapping[str, object], inputs: Mapping[str, object], offset: int,
                  t: float, program_running: bool) -> dict[str, object]:
    """One journal entry: a command as the controller received it.

    Parameters
    ----------
    command : the value written to the command register.
    package : the data package that wrote it (field name -> value, as received).
    inputs : every input register after the package (what the script reads).
    offset : the register offset of the command register (0, or 24 with upper-range registers).
    t : controller time, seconds.
    program_running : whether ur_rtde's control script was running (else nothing runs it).

    Returns
    -------
    ``{"t", "number", "command" (its name, e.g. "moveJ"), "program_running", "package"}``
    plus the arguments decoded from the registers the script reads: ``q`` / ``pose`` /
    ``qnear`` / ``tcp_offset`` (lists of 6: radians, or metres and a rotation vector),
    ``speed``, ``acceleration``, ``deceleration``, ``max_position_error``,
    ``max_orientation_error`` (floats) and ``asynchronous`` (bool), as the command has them.
    """
    def double(index: int) -> float:
        return float(inputs.get(f"input_double_register_{index + offset}", 0.0))  # type: ignore[arg-type]

    entry: dict[str, object] = {
        "t": t, "number": command, "command": COMMAND_NAMES.get(command, f"command {command}"),
        "program_running": program_running,
        "package": {name: list(value) if isinstance(value, tuple) else value for name, value in package.items()},
    }
    for name, first, count in _COMMAND_ARGUMENTS.get(command, ()):
        values = [double(first + i) for i in range(count)]
        entry[name] = values if count > 1 else values[0]
    if command in _ASYNCHRONOUS_COMMANDS:
        entry["asynchronous"] = inputs.get(f"input_int_register_{1 + offset}", 0) == 1
    return entry
