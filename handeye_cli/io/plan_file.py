"""The plan file (``plan.yaml``) and its URScript program, written by ``handeye plan``.

Every key of ``plan.yaml`` is in docs/plan.md. A pose is a UR pose ``[x, y, z, rx, ry,
rz]``: metres and a rotation vector in radians; ``tcp_pose`` is ``gripper2base``, the TCP
pose in the base frame, as the robot reports it (docs/conventions.md). The URScript
program (:func:`urscript_text`) moves to the same poses, one after the other, and holds
still at each so that ``handeye capture --auto`` takes a sample there.
"""

from __future__ import annotations

import math
import os
import reprlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.core.errors import DataError
from handeye_cli.core.geometry import pose_rotvec_from_transform, transform_from_pose_rotvec
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, destination_frame
from handeye_cli.core.plan import (
    DEFAULT_DWELL_S,
    MAX_JOINT_ANGLE_RAD,
    MAX_TCP_DISTANCE_M,
    MOVES,
    ROBOT_DOFS,
    Plan,
    StationLimits,
    pose_problem,
    score_m,
)
from handeye_cli.core.records import record
from handeye_cli.io.atomic import atomic_write_text
from handeye_cli.io.export import float_text, script_pose
from handeye_cli.io.result_file import sigma_block
from handeye_cli.io.yamlio import parse_yaml, read_text_bounded, write_yaml

Array = NDArray[np.float64]

FORMAT_NAME = "handeye-plan"
FORMAT_VERSION = 1
#: Conservative motion settings of the URScript program: (acceleration, speed) per move type,
#: m/s^2 and m/s for movel (UR's defaults: 1.2, 0.25), rad/s^2 and rad/s for movej (1.4, 1.05).
MOVE_SETTINGS = {"movel": (0.3, 0.1), "movej": (0.5, 0.3)}
#: Most stations a plan file may hold (``handeye plan`` makes at most 200); counted before
#: the file is parsed.
MAX_PLAN_STATIONS = 500
#: Largest plan file read, bytes, checked first: a plan of :data:`MAX_PLAN_STATIONS`
#: stations written by ``handeye plan`` is about 0.35 MB. Parsing the densest YAML of this
#: size (a flow list of 260 000 numbers) takes 3-4 s on 2 loaded cores.
MAX_PLAN_FILE_BYTES = 512 * 1024


def _pose(a2b: Array) -> list[float]:
    return [float(v) for v in pose_rotvec_from_transform(a2b)]


def _sigma(sigma: Array, lever_m: float) -> dict[str, Any]:
    out = sigma_block(sigma)
    out["score_mm"] = score_m(sigma, lever_m) * 1000.0
    return out


def plan_to_mapping(plan: Plan, sources: dict[str, str] | None = None) -> dict[str, Any]:
    """The mapping written as ``plan.yaml`` (keys in docs/plan.md).

    Parameters
    ----------
    sources : file names the plan was made from (``board_file``, ``camera_file``,
        ``image_file``), as the user gave them.
    """
    ps, c, f = plan.plan_setup, plan.constraints, plan.figures
    x_name, t_name = TRANSFORM_NAMES[ps.setup], TARGET_NAMES[ps.setup]
    stations = [
        {"station": k + 1, "tcp_pose": _pose(g2b), "target2cam_pose": _pose(t2c),
         "camera_board_distance_m": float(f.distance_m[k]), "tilt_deg": math.degrees(float(f.tilt_rad[k])),
         "board_fill": float(f.fill[k]), "travel_mm": float(f.travel_m[k]) * 1000.0,
         "rotation_from_start_deg": math.degrees(float(f.rotation_rad[k]))}
        for k, (g2b, t2c) in enumerate(zip(plan.gripper2base, plan.target2cam))
    ]
    if plan.kinematic is not None:
        for station, q in zip(stations, plan.kinematic.joints_rad, strict=True):
            station["joints_rad"] = [float(v) for v in q]
    first = len(plan.gripper2base) - len(plan.sigma_by_stations) + 1
    by_stations = [{"stations": first + k, **_sigma(sigma, plan.lever_m)}
                   for k, sigma in enumerate(plan.sigma_by_stations)]
    sigma_all = {"name": x_name, **_sigma(plan.sigma, plan.lever_m)}
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "handeye_version": __version__,
        "setup": ps.setup,
        "robot_dof": c.robot_dof,
        **dict(sources or {}),
        "start": {
            "tcp_pose": _pose(ps.gripper2base_start),
            f"{x_name}_pose": _pose(ps.cam2hand),
            f"{t_name}_pose": _pose(ps.target2world),
        },
        "stations": stations,
        "sigma": sigma_all,
        "sigma_by_stations": by_stations,
        "score": {
            "lever_m": plan.lever_m,
            "definition": "sqrt(mean(translation_mm^2) + (1000 * lever_m)^2 * mean(rotation_rad^2)), mm",
        },
        "constraints": {
            "camera_board_distance_m": list(c.distance_range),
            "max_tilt_deg": math.degrees(c.max_tilt_rad),
            "min_board_fill": c.min_fill,
            "max_travel_mm": c.max_travel_m * 1000.0,
            "max_rotation_deg": math.degrees(c.max_rotation_rad),
            "workspace_m": None if c.workspace_m is None else [float(v) for v in c.workspace_m],
            "image_margin_px": c.margin_px,
            "board_border_m": c.border_m,
            "min_motion": {"rotation_deg": math.degrees(c.min_motion_rad), "translation_mm": c.min_motion_m * 1000.0},
        },
        "noise": {
            "pixel_sigma_px": plan.noise.pixel_sigma,
            "robot_sigma_mm": plan.noise.robot_sigma_m * 1000.0,
            "robot_sigma_deg": math.degrees(plan.noise.robot_sigma_rad),
        },
        "candidates": {"tried": plan.tried, "kept": plan.candidates, "violated": dict(plan.violated)},
        **({} if plan.fixed is None else {"fixed": _fixed_block(plan)}),
        **({} if plan.kinematic is None else {"kinematics": _kinematics_block(plan)}),
    }


def _kinematics_block(plan: Plan) -> dict[str, Any]:
    """The plan's ``kinematics`` block: the correction planned for and its prediction (docs/kinematics.md)."""
    kin = plan.kinematic
    assert kin is not None
    k = kin.kinematics
    first = len(plan.gripper2base) - len(kin.sigma_by_stations) + 1
    return {
        "kind": k.kind,
        "robot_model": k.model.name,
        "start_joints_rad": [float(v) for v in k.start_joints_rad],
        "parameters": list(k.parameter_names),
        "prior_sigma": [float(v) for v in k.prior_sigma],
        "sigma": [float(v) for v in kin.sigma],
        "sigma_by_stations": [{"stations": first + j, "sigma": [float(v) for v in row]}
                              for j, row in enumerate(kin.sigma_by_stations)],
        "fraction_of_prior": k.fraction,
        "stations_needed": kin.stations_needed,
        "stations_searched": kin.searched,
        "candidates_dropped": dict(kin.dropped),
    }


def _fixed_block(plan: Plan) -> dict[str, Any]:
    """The plan's ``fixed`` block: the component the prediction took as given, and how (docs/plan.md)."""
    f, setup = plan.fixed, plan.plan_setup.setup
    assert f is not None
    name = (TARGET_NAMES if f.on_board else TRANSFORM_NAMES)[setup]
    open_z = plan.constraints.robot_dof == 4
    return {
        "component": f.key,
        "transform": name,
        "frame": destination_frame(name),
        "value_mm": None if plan.fixed_assumed else f.value_m * 1000.0,
        "sigma_mm": f.sigma_m * 1000.0,
        "source": "assumed" if plan.fixed_assumed else "given",
        "how": ("a 4-axis arm's motions leave this component undetermined: its 1-sigma in sigma is sigma_mm, "
                "and the solve needs its value as a fixed component" if open_z else
                "given with sigma_mm: the prediction takes it as the refinement's prior, as the solve fixing it "
                "does"),
    }


def write_plan(path: str | os.PathLike[str], plan: Plan, sources: dict[str, str] | None = None) -> None:
    """Write ``plan.yaml`` atomically (temporary name, then rename)."""
    header = ("# handeye plan. tcp_pose = gripper2base, the TCP pose in the base frame: x, y, z metres,\n"
              "# rx, ry, rz rotation vector radians (as the UR reports it). Keys: docs/plan.md\n")
    write_yaml(path, plan_to_mapping(plan, sources), header=header)


@record
class LoadedPlan:
    """``plan.yaml`` as read back by :func:`load_plan`, every pose within physical bounds.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    robot_dof : the arm's axes the plan is for, 4 or 6 (a plan without the key: 6).
    start_tcp_pose : (6,) the start pose (gripper2base, metres, rotation vector radians).
    tcp_poses : (N, 6) the stations' TCP poses, same units, in capture order.
    data : the whole mapping.
    limits : the plan's own travel, rotation and workspace limits (its ``constraints``).
    outside_limits : (N,) per station, how it breaks ``limits`` (beyond
        :data:`handeye_cli.core.plan.LIMIT_TOLERANCE_MM` / ``LIMIT_TOLERANCE_DEG``), or None:
        such a station is never sent to the robot.
    joints_rad : (N, n) the stations' joint angles a kinematic plan found (radians, in the
        plan's robot model; ``stations[k].joints_rad``), or None. Only a record: the arm is
        moved to the TCP poses.
    """

    setup: str
    start_tcp_pose: Array
    tcp_poses: Array
    data: dict[str, Any]
    limits: StationLimits
    outside_limits: tuple[str | None, ...]
    robot_dof: int = 6
    joints_rad: Array | None = None


def _is_number(value: Any) -> bool:
    """An int or a float; not a bool (YAML's true and false), a string or None."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _ur_pose(value: Any, where: str) -> Array:
    """A UR pose of a plan file, within :func:`handeye_cli.core.plan.pose_problem`'s physical bounds."""
    expected = f"{where} must be 6 numbers [x, y, z, rx, ry, rz] (metres, rotation vector radians)"
    if not isinstance(value, list) or len(value) != 6 or not all(_is_number(v) for v in value):
        raise DataError(f"{expected}, got {reprlib.repr(value)}")
    try:
        pose = np.array(value, dtype=float)
    except OverflowError:  # an integer beyond any float
        raise DataError(f"{expected}, got {reprlib.repr(value)}") from None
    problem = pose_problem(pose)
    if problem is not None:
        raise DataError(f"{where} {problem}: {reprlib.repr(value)}; plan again with handeye plan")
    return pose


def _positive(value: Any, where: str, high: float) -> float:
    if not _is_number(value) or not (math.isfinite(value) and 0 < value <= high):
        raise DataError(f"{where} must be a number in (0, {high:g}], got {reprlib.repr(value)}")
    return float(value)


def _station_limits(constraints: Any, p: Path) -> StationLimits:
    """The travel, rotation and workspace limits of a plan file's ``constraints``."""
    if not isinstance(constraints, dict):
        raise DataError(f"{p}: no 'constraints' mapping (max_travel_mm, max_rotation_deg, workspace_m), which the "
                        "stations are checked against: plan again with handeye plan")
    travel_mm = _positive(constraints.get("max_travel_mm"), f"{p}: constraints.max_travel_mm",
                          2000.0 * MAX_TCP_DISTANCE_M)
    rotation_deg = _positive(constraints.get("max_rotation_deg"), f"{p}: constraints.max_rotation_deg", 180.0)
    box = constraints.get("workspace_m")
    workspace = None
    if box is not None:
        if not isinstance(box, list) or len(box) != 6 or not all(_is_number(v) and math.isfinite(v) for v in box) \
                or not all(box[i] < box[i + 3] for i in range(3)):
            raise DataError(f"{p}: constraints.workspace_m must be null or 6 numbers [x_min, y_min, z_min, x_max, "
                            f"y_max, z_max] (metres, each min below its max), got {reprlib.repr(box)}")
        workspace = tuple(float(v) for v in box)
    return StationLimits(travel_mm / 1000.0, math.radians(rotation_deg), workspace)  # type: ignore[arg-type]


def load_plan(path: str | os.PathLike[str]) -> LoadedPlan:
    """Read ``plan.yaml`` back: the setup, the start pose, the stations' TCP poses and the plan's limits.

    Bounded before it is parsed: at most :data:`MAX_PLAN_FILE_BYTES`, and at most
    :data:`MAX_PLAN_STATIONS` stations (``tcp_pose`` keys counted in the text, then the
    stations parsed). Every pose must be 6 numbers (not booleans or strings) within
    :func:`handeye_cli.core.plan.pose_problem`'s physical bounds; each station is then
    checked against the plan's own ``constraints`` (:attr:`LoadedPlan.outside_limits`).

    Raises
    ------
    DataError
        Not a plan file, another format version, too large, a malformed or impossible pose
        or constraint, a start outside the plan's workspace (naming the file and key).
    """
    p = Path(path)
    text = read_text_bounded(p, "plan", DataError, MAX_PLAN_FILE_BYTES)
    written = text.count("tcp_pose") - 1  # the start's, and one per station
    if written > MAX_PLAN_STATIONS:
        raise DataError(f"{p}: about {written} stations, more than the {MAX_PLAN_STATIONS} a plan may hold: "
                        "plan fewer stations")
    data = parse_yaml(text, str(p), DataError)
    if not isinstance(data, dict):
        raise DataError(f"{p}: expected a YAML mapping of keys for a plan file, got {type(data).__name__}")
    if data.get("format") != FORMAT_NAME:
        raise DataError(f"{p}: not a handeye plan file (no 'format: {FORMAT_NAME}'); write one with handeye plan")
    version = data.get("format_version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise DataError(f"{p}: format_version {str(version)[:20]!r} is not the version {FORMAT_VERSION} this "
                        f"handeye {__version__} reads: plan again")
    setup = data.get("setup")
    if not isinstance(setup, str) or setup not in TRANSFORM_NAMES:
        raise DataError(f"{p}: 'setup' must be eye-in-hand or eye-to-hand, got {reprlib.repr(setup)}")
    robot_dof = data.get("robot_dof", 6)
    if isinstance(robot_dof, bool) or robot_dof not in ROBOT_DOFS:
        raise DataError(f"{p}: 'robot_dof' must be 4 or 6 (the arm's axes), got {reprlib.repr(robot_dof)}")
    start = data.get("start")
    stations = data.get("stations")
    if not isinstance(start, dict) or not isinstance(stations, list) or not stations:
        raise DataError(f"{p}: expected a 'start' mapping and a list of 'stations'")
    if len(stations) > MAX_PLAN_STATIONS:
        raise DataError(f"{p}: {len(stations)} stations, more than the {MAX_PLAN_STATIONS} a plan may hold: "
                        "plan fewer stations")
    start_pose = _ur_pose(start.get("tcp_pose"), f"{p}: start.tcp_pose")
    limits = _station_limits(data.get("constraints"), p)
    poses = []
    for k, station in enumerate(stations):
        if not isinstance(station, dict):
            raise DataError(f"{p}: stations[{k}] must be a mapping with a tcp_pose")
        poses.append(_ur_pose(station.get("tcp_pose"), f"{p}: stations[{k}].tcp_pose"))
    start_g2b = transform_from_pose_rotvec(start_pose)
    if limits.problems(start_g2b, start_g2b[None])[0] is not None:
        raise DataError(f"{p}: start.tcp_pose is outside the plan's constraints.workspace_m box: plan again")
    tcp_poses = np.array(poses)
    outside = limits.problems(start_g2b, transform_from_pose_rotvec(tcp_poses))
    return LoadedPlan(setup, start_pose, tcp_poses, data, limits, tuple(outside), int(robot_dof),
                      _station_joints(stations, p))


def _station_joints(stations: list[Any], p: Path) -> Array | None:
    """(N, n) the stations' ``joints_rad`` (every station has them, or none), or None."""
    given = ["joints_rad" in station for station in stations]
    if not any(given):
        return None
    if not all(given):
        raise DataError(f"{p}: stations[{given.index(False)}] has no joints_rad, others have: every station has its "
                        "joint angles or none; plan again with handeye plan")
    rows = []
    for k, station in enumerate(stations):
        q = station["joints_rad"]
        where = f"{p}: stations[{k}].joints_rad"
        if (not isinstance(q, list) or not q or len(q) != len(stations[0]["joints_rad"] or [])
                or not all(_is_number(v) and abs(v) <= MAX_JOINT_ANGLE_RAD for v in q)):
            raise DataError(f"{where} must be a list of joint angles in radians, each within "
                            f"+-{MAX_JOINT_ANGLE_RAD:.4g}, as many as the other stations', got {reprlib.repr(q)}")
        rows.append([float(v) for v in q])
    return np.array(rows)


def urscript_text(setup: str, start_tcp_pose: Array, tcp_poses: Array, move: str = "movel",
                  dwell_s: float = DEFAULT_DWELL_S, source: str | None = None) -> str:
    """A URScript program that visits the stations and returns to the start.

    Parameters
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"`` (for the header).
    start_tcp_pose : (6,) the start pose (gripper2base).
    tcp_poses : (N, 6) the stations' TCP poses (gripper2base), in order.
    move : ``movel`` or ``movej`` (see :data:`MOVES`, :data:`MOVE_SETTINGS`).
    dwell_s : seconds to hold still at each station.
    source : the plan file named in the header, or None.

    Raises
    ------
    ValueError
        An unknown ``move`` or a ``dwell_s`` that is not a positive number.
    """
    if move not in MOVES:
        raise ValueError(f"Expected move in {MOVES}, got {move!r}")
    if not (math.isfinite(dwell_s) and dwell_s > 0):
        raise ValueError(f"Expected a positive dwell time in seconds, got {dwell_s!r}")
    poses = np.asarray(tcp_poses, dtype=float).reshape(-1, 6)
    acc, speed = MOVE_SETTINGS[move]
    units = "m/s^2, m/s" if move == "movel" else "rad/s^2, rad/s (joints)"
    motion = f"a={float_text(acc)}, v={float_text(speed)}"
    n = len(poses)
    lines = [
        f"# handeye plan: {n} stations for an {setup} calibration"
        + (f" (from {source})" if source else "") + f", written by handeye {__version__}.",
        "# Each p[x, y, z, rx, ry, rz] is a TCP pose in the base frame (gripper2base): metres and a",
        "# rotation vector in radians, for the TCP that was active when the start pose was read.",
        f"# Moves: {move} at {motion} ({units}); {float_text(dwell_s)} s still at each station;",
        "# back to the start pose at the end. Check the path with the robot at low speed first.",
        "# Load it in a Script node (Program > Advanced > Script > File). Start first:",
        f"#   handeye capture --robot HOST --camera SOURCE --out SESSION --auto --count {n + 1}",
        "# (the capture also takes the start pose while the arm is still there: N + 1 samples).",
        "def handeye_plan():",
    ]
    for k, pose in enumerate(poses, start=1):
        lines += [
            f'  textmsg("handeye plan: station {k} of {n}")',
            f"  {move}({script_pose(pose)}, {motion})",
            f"  sleep({float_text(dwell_s)})",
        ]
    lines += [
        '  textmsg("handeye plan: back to the start pose")',
        f"  {move}({script_pose(np.asarray(start_tcp_pose, dtype=float))}, {motion})",
        "end",
        "handeye_plan()",
    ]
    return "\n".join(lines) + "\n"


def write_urscript(path: str | os.PathLike[str], plan: Plan, move: str = "movel", dwell_s: float = DEFAULT_DWELL_S,
                   source: str | None = None) -> None:
    """Write the plan's URScript program (:func:`urscript_text`) atomically."""
    text = urscript_text(plan.plan_setup.setup, pose_rotvec_from_transform(plan.plan_setup.gripper2base_start),
                         pose_rotvec_from_transform(plan.gripper2base), move, dwell_s, source)
    atomic_write_text(path, text)
