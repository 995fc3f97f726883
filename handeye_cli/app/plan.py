"""``handeye plan``: choose the capture's robot stations for accuracy, before moving (docs/plan.md)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
import numpy as np

from handeye_cli.app.advice import cli_words
from handeye_cli.app.common import FiniteFloat, handle_errors, robot_model_argument
from handeye_cli.app.option_groups import option_group
from handeye_cli.core import plan as core_plan
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import pose_rotvec_from_transform
from handeye_cli.core.low_dof import FixedComponent
from handeye_cli.core.model import SETUPS, TRANSFORM_NAMES
from handeye_cli.core.plan import DEFAULT_DWELL_S, MOVES, PlanConstraints, PlanNoise
from handeye_cli.core.records import record
from handeye_cli.pipeline.plan_request import PlanInputs, PlanKinematicsRequest, PlanOutputs, PlanSearch

_BRACKETS = re.compile(r"^\s*p?\s*\[(.*)\]\s*$", re.DOTALL)


def parse_numbers(text: str, count: int, what: str) -> tuple[float, ...]:
    """``count`` finite numbers from ``"a,b,c"`` (also ``[a, b, c]`` and URScript's ``p[a, b, c]``).

    Raises
    ------
    click.BadParameter
        Not ``count`` finite numbers (exit status 2, one line saying what was expected).
    """
    inner = _BRACKETS.match(text)
    body = inner.group(1) if inner else text
    parts = [p for p in re.split(r"[,\s]+", body.strip()) if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise click.BadParameter(f"expected {what}, got {text!r}")
    return values


def _pose(ctx: click.Context, param: click.Parameter, value: str | None) -> np.ndarray | None:
    if value is None:
        return None
    return np.array(parse_numbers(value, 6, "6 numbers x,y,z,rx,ry,rz (metres, rotation vector in radians)"))


def _range(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[float, float] | None:
    return None if value is None else parse_numbers(value, 2, "MIN,MAX in metres")  # type: ignore[return-value]


def _fixed(ctx: click.Context, param: click.Parameter, value: str | None) -> FixedComponent | None:
    if value is None:
        return None
    try:
        return FixedComponent.parse(value)
    except UsageError as err:
        raise click.BadParameter(str(err)) from err


def _box(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[float, ...] | None:
    if value is None:
        return None
    return parse_numbers(value, 6, "6 numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (base frame, metres)")


def _joints(ctx: click.Context, param: click.Parameter, value: str | None) -> np.ndarray | None:
    if value is None:
        return None
    return np.array(parse_numbers(value, 6, "6 joint angles Q1,...,Q6 in radians, base first"))


POSE = "X,Y,Z,RX,RY,RZ"
NUMBER = FiniteFloat()


@record
class StartOptions:
    """Where the plan starts: a TCP pose given, or read from the robot (which may check the plan)."""

    pose: np.ndarray | None
    robot_host: str | None
    check_on_robot: bool
    max_joint_move_deg: float

    def __post_init__(self) -> None:
        if (self.pose is None) == (self.robot_host is None):
            raise UsageError("give the TCP's start pose: --start-pose X,Y,Z,RX,RY,RZ or --robot HOST (not both)")
        if self.check_on_robot and self.robot_host is None:
            raise UsageError("--check-on-robot asks the robot: give --robot HOST")


start_options = option_group("start", [
    click.option("--start-pose", "pose", metavar=POSE, callback=_pose,
                 help="The TCP pose now (gripper2base, as the UR reports it): metres, rotation vector in radians."),
    click.option("--robot", "robot_host", metavar="HOST",
                 help="Read the start pose from the UR controller at HOST (RTDE) instead of --start-pose."),
    click.option("--check-on-robot", is_flag=True,
                 help="--robot: the chosen stations are put in an order for the arm and the controller checks them "
                      "as capture-plan will, each from the one before (safety limits, inverse kinematics, flips); "
                      "refused ones are replaced. Needs remote control; nothing moves."),
    click.option("--max-joint-move-deg", type=FiniteFloat(0.0, False, 360.0), default=120.0, show_default=True,
                 help="--check-on-robot: refuse a station needing a larger turn of any joint from the one before."),
], StartOptions)

input_options = option_group("inputs", [
    click.option("--setup", type=click.Choice(SETUPS), default="eye-in-hand", show_default=True),
    click.option("--board", "board_file", required=True, type=click.Path(path_type=Path), help="Board file."),
    click.option("--camera", "camera_file", required=True, type=click.Path(path_type=Path),
                 help="Camera file (with the image size)."),
    click.option("--cam2gripper", metavar=POSE, callback=_pose,
                 help="eye-in-hand: the rough answer (camera on the TCP)."),
    click.option("--cam2base", metavar=POSE, callback=_pose,
                 help="eye-to-hand: the rough answer (camera in the base)."),
    click.option("--target2base", metavar=POSE, callback=_pose, help="eye-in-hand: the board pose in the base frame."),
    click.option("--target2gripper", metavar=POSE, callback=_pose, help="eye-to-hand: the board pose on the TCP."),
    click.option("--image", type=click.Path(path_type=Path),
                 help="An image taken at the start pose: with the rough answer it gives the board pose, or the other "
                      "way."),
    click.option("--fixed", metavar="AXIS=VALUE_MM[+-SIGMA_MM]", callback=_fixed,
                 help="A translation component you will give handeye solve --fixed, in mm (1-sigma default 1 mm): "
                      "the prediction takes its sigma. --robot-dof 4: the z its motions leave open (z=... of "
                      "cam2gripper / cam2base, or board_z=...); without it 1 mm is assumed."),
], PlanInputs)


def _constraints_in_si(max_travel_mm: float, max_rotation_deg: float, workspace_m: tuple[float, ...] | None,
                       max_tilt_deg: float, distance_m: tuple[float, float] | None, min_fill: float,
                       robot_dof: int) -> PlanConstraints:
    return PlanConstraints(distance_m=distance_m, max_tilt_rad=math.radians(max_tilt_deg), min_fill=min_fill,
                           max_travel_m=max_travel_mm / 1000.0, max_rotation_rad=math.radians(max_rotation_deg),
                           workspace_m=workspace_m, robot_dof=robot_dof)  # type: ignore[arg-type]


constraint_options = option_group("constraints", [
    click.option("--robot-dof", type=int, default=6, show_default=True,
                 help="The arm's axes: 6, or 4 (x, y, z and a yaw about base z, the tool z kept along base z: a "
                      "SCARA); --max-rotation-deg is then the yaw range."),
    click.option("--max-travel-mm", type=NUMBER, default=core_plan.DEFAULT_MAX_TRAVEL_M * 1000, show_default=True,
                 help="Largest distance of the TCP from its start position."),
    click.option("--max-rotation-deg", type=NUMBER, default=core_plan.DEFAULT_MAX_ROTATION_DEG, show_default=True,
                 help="Largest rotation of the TCP from its start orientation."),
    click.option("--workspace-m", metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX", callback=_box,
                 help="A box in the base frame the TCP stays in (default: none)."),
    click.option("--max-tilt-deg", type=NUMBER, default=core_plan.DEFAULT_MAX_TILT_DEG, show_default=True,
                 help=f"Largest angle between the optical axis and the board normal (at most "
                      f"{core_plan.MAX_TILT_DEG:g})."),
    click.option("--distance-m", metavar="MIN,MAX", callback=_range,
                 help="Camera-board distance (default: from the field of view and the board size)."),
    click.option("--min-fill", type=NUMBER, default=core_plan.DEFAULT_MIN_FILL, show_default=True,
                 help="Smallest fraction of the image the board's corners span."),
], _constraints_in_si)


def _noise_in_si(pixel_sigma: float, robot_sigma_mm: float, robot_sigma_deg: float) -> PlanNoise:
    return PlanNoise(pixel_sigma, robot_sigma_mm / 1000.0, math.radians(robot_sigma_deg))


noise_options = option_group("noise", [
    click.option("--pixel-sigma", type=NUMBER, default=core_plan.DEFAULT_PIXEL_SIGMA, show_default=True,
                 help="Corner noise assumed, pixels per coordinate."),
    click.option("--robot-sigma-mm", type=NUMBER, default=core_plan.DEFAULT_ROBOT_SIGMA_MM, show_default=True,
                 help="Robot position noise assumed, per axis."),
    click.option("--robot-sigma-deg", type=NUMBER, default=core_plan.DEFAULT_ROBOT_SIGMA_DEG, show_default=True,
                 help="Robot rotation noise assumed, per axis."),
], _noise_in_si)

@record
class KinematicsOptions:
    """``--kinematics``, ``--robot-model``, ``--start-joints-rad`` as given (the model not yet read)."""

    kind: str | None
    robot_model: str | None
    start_joints_rad: np.ndarray | None

    def __post_init__(self) -> None:
        if self.kind is not None and self.robot_model is None:
            raise UsageError("--kinematics plans for the robot's kinematic model: give --robot-model (a preset such "
                             "as ur5e, a URDF or PRESET:calibration.conf)")
        if self.kind is None and (self.robot_model is not None or self.start_joints_rad is not None):
            raise UsageError("--robot-model and --start-joints-rad are for a kinematic plan: give --kinematics "
                             "joint-offsets")

    def request(self) -> PlanKinematicsRequest | None:
        """The kinematics part of the request, the robot model read (None without ``--kinematics``)."""
        if self.kind is None:
            return None
        from handeye_cli.io.robot_model import load_robot_model

        assert self.robot_model is not None  # checked in __post_init__
        return PlanKinematicsRequest(self.kind, load_robot_model(self.robot_model), self.start_joints_rad)


kinematics_options = option_group("kinematics", [
    click.option("--kinematics", "kind", type=click.Choice(("joint-offsets", "dh")),
                 help="Also choose the stations for this kinematic correction of the solve (joint-offsets: the zero "
                      "offsets of joints 2-5; dh: the DH parameters the solve estimates, 16 of a UR's 24, not for a "
                      "URDF): they spread the joints, and the plan says how many stations the correction needs. "
                      "Needs --robot-model."),
    click.option("--robot-model", metavar="ur5e|PATH.urdf|PATH.yaml|PRESET:PATH.conf", callback=robot_model_argument,
                 help="The arm's kinematic model (as solve's): a preset (ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e), a "
                      "URDF, ur_calibration's kinematics YAML, or a UR calibration file on a preset. Its TCP is the "
                      "flange."),
    click.option("--start-joints-rad", metavar="Q1,...,Q6", callback=_joints,
                 help="--kinematics: joint angles near the start's configuration, radians (default: shoulder -90, "
                      "elbow 90, wrists -90 and -90 degrees); the stations keep that configuration."),
], KinematicsOptions)

search_options = option_group("search", [
    click.option("--stations", type=int, default=core_plan.DEFAULT_STATIONS, show_default=True,
                 help="Stations to plan."),
    click.option("--lever-m", type=NUMBER, help="Lever arm of the score (default: the camera-board distance at the "
                                                "start)."),
    click.option("--seed", type=int, default=0, show_default=True, help="Seed of the candidate draw."),
], PlanSearch)

output_options = option_group("outputs", [
    click.option("-o", "--out", type=click.Path(path_type=Path), default=Path("plan.yaml"), show_default=True,
                 help="Plan file to write."),
    click.option("--preview", "preview_dir", type=click.Path(path_type=Path),
                 help="Render what the camera sees at each station into DIR/<k>.png."),
    click.option("--urscript", type=click.Path(path_type=Path),
                 help="Also write the stations as a URScript program (for the pendant)."),
    click.option("--urscript-move", "move", type=click.Choice(MOVES), default="movel", show_default=True,
                 help="How the program moves: straight lines of the TCP, or in joint space."),
    click.option("--dwell", "dwell_s", type=NUMBER, default=DEFAULT_DWELL_S, show_default=True,
                 help="Seconds the program holds still at each station (more than capture's --settle)."),
], PlanOutputs)


@click.command()
@start_options
@input_options
@search_options
@output_options
@constraint_options
@noise_options
@kinematics_options
@handle_errors
def plan(start: StartOptions, inputs: PlanInputs, search: PlanSearch, outputs: PlanOutputs,
         constraints: PlanConstraints, noise: PlanNoise, kinematics: KinematicsOptions) -> None:
    """Plan the robot stations of a calibration for the lowest predicted error, before moving.

    From the TCP's start pose (--start-pose, or read from the robot with --robot) and two
    of: the rough answer (--cam2gripper or --cam2base), the board pose (--target2base or
    --target2gripper) and an image taken at the start pose (--image), draws stations
    that meet the constraints, picks the N whose predicted 1-sigma of the answer is
    lowest, and writes them to plan.yaml with that prediction.
    Poses are X,Y,Z,RX,RY,RZ: metres and a rotation vector in radians (UR's format;
    p[...] is accepted too).

    \b
    eye-in-hand: the camera on the TCP, the board fixed in the cell.
    eye-to-hand: the board on the TCP, the camera fixed in the cell.
    """
    from handeye_cli.pipeline.plan import plan_capture
    from handeye_cli.pipeline.plan_request import PlanRequest

    pose = start.pose
    if start.robot_host is not None and not start.check_on_robot:
        from handeye_cli.capture.robot import read_tcp_pose

        pose = read_tcp_pose(start.robot_host)
        click.echo(f"start pose read from {start.robot_host}: " + ",".join(f"{v:.6f}" for v in pose))
    # --check-on-robot: the start pose is read from the robot
    request = PlanRequest(pose, inputs, constraints, noise, search, outputs, kinematics=kinematics.request())
    if start.check_on_robot:
        from handeye_cli.capture.planned import plan_on_robot

        assert start.robot_host is not None
        outcome = plan_on_robot(request, start.robot_host, start.max_joint_move_deg)
    else:
        outcome = plan_capture(request)
    for line in summary_lines(outcome):
        click.echo(cli_words(line))


def summary_lines(outcome: Any) -> list[str]:
    """What ``handeye plan`` prints: the stations, the predicted 1-sigma, the files."""
    p = outcome.plan
    ps, f = p.plan_setup, p.figures
    n = len(p.gripper2base)
    lines = [f"note: {note}" for note in outcome.notes]
    lines.append("robot: 4 axes (x, y, z and a yaw about base z; the tool z kept along base z)"
                 if p.constraints.robot_dof == 4 else "robot: 6 axes")
    lines.append(f"{n} stations ({ps.setup}), chosen from {p.candidates} candidates ({p.tried} drawn):")
    lines.append("   #   x [mm]   y [mm]   z [mm]   rx [rad]  ry [rad]  rz [rad]  distance [m]  tilt [deg]  fill")
    for k, g2b in enumerate(p.gripper2base):
        v = pose_rotvec_from_transform(g2b)
        lines.append(
            f"  {k + 1:2d} {v[0] * 1000:8.1f} {v[1] * 1000:8.1f} {v[2] * 1000:8.1f}  {v[3]:8.4f}  {v[4]:8.4f}  "
            f"{v[5]:8.4f}  {f.distance_m[k]:12.3f}  {math.degrees(f.tilt_rad[k]):10.1f}  {f.fill[k]:4.2f}"
        )
    noise = p.noise
    t_mm = p.sigma[:3] * 1000.0
    r_deg = np.rad2deg(p.sigma[3:])
    lines.append(
        f"predicted 1-sigma of {TRANSFORM_NAMES[ps.setup]} (corners {noise.pixel_sigma:g} px, robot "
        f"{noise.robot_sigma_m * 1000:g} mm / {math.degrees(noise.robot_sigma_rad):g} deg per axis):"
    )
    lines.append(f"  translation [mm]  {t_mm[0]:.4f} {t_mm[1]:.4f} {t_mm[2]:.4f}   "
                 f"rotation [deg]  {r_deg[0]:.5f} {r_deg[1]:.5f} {r_deg[2]:.5f}")
    lines += _fixed_lines(p)
    lines += kinematic_lines(p)
    first = n - len(p.score_by_stations) + 1
    scores = " ".join(f"{s * 1000:.3f}" for s in p.score_by_stations)
    lines.append(f"  score [mm, lever {p.lever_m:.2f} m] after {first}..{n} stations: {scores}")
    files = [str(w) for w in outcome.written if w.suffix != ".png"]
    previews = [w for w in outcome.written if w.suffix == ".png"]
    if previews:
        files.append(f"{len(previews)} previews in {previews[0].parent}")
    lines.append("wrote " + ", ".join(files))
    return lines


def kinematic_lines(p: Any) -> list[str]:
    """The printout's lines on a kinematic plan: the predicted 1-sigma of each parameter, the stations needed."""
    kin = p.kinematic
    if kin is None:
        return []
    k = kin.kinematics
    shown = [_shown_parameter(name, unit) for name, unit in zip(k.parameter_names, k.parameter_units, strict=True)]
    groups, priors = [], []
    for unit in dict.fromkeys(u for _, u, _ in shown):  # deg, then mm, as the parameters come
        rows = [(name, scale, v, prior) for (name, u, scale), v, prior in zip(shown, kin.sigma, k.prior_sigma,
                                                                              strict=True) if u == unit]
        groups.append(f"[{unit}] " + " ".join(f"{name} {scale(v):.4f}" for name, scale, v, _ in rows))
        priors += [f"{value} {unit}" for value in dict.fromkeys(f"{scale(prior):g}" for _, scale, _, prior in rows)]
    lines = [f"kinematic correction {k.kind} ({k.model.name}): predicted 1-sigma {'; '.join(groups)} "
             f"(prior {', '.join(priors)})"]
    rule = f"every parameter's predicted 1-sigma under {k.fraction:g} of its prior"
    n = len(p.gripper2base)
    if kin.stations_needed is None:
        lines.append(f"  the correction needs more than {kin.searched} stations ({rule}): the candidates do not get "
                     "there; widen the motions (travel, rotation)")
    elif kin.stations_needed <= n:
        lines.append(f"  the correction needs {kin.stations_needed} stations ({rule}): the plan's first "
                     f"{kin.stations_needed}")
    else:
        lines.append(f"  the correction needs {kin.stations_needed} stations ({rule}): plan them with "
                     f"--stations {kin.stations_needed}")
    return lines


def _shown_parameter(name: str, unit: str) -> tuple[str, str, Callable[[float], float]]:
    """(its name without ``dh_``, ``_offset`` and the unit; the unit shown, deg or mm; SI -> that unit)."""
    short = name.removesuffix(f"_{unit}").removesuffix("_offset").removeprefix("dh_")
    if unit == "rad":
        return short, "deg", math.degrees
    return short, "mm", lambda v: v * 1000.0


def _fixed_lines(p: Any) -> list[str]:
    """The printout's lines on the component the prediction takes from the user, and what solve will need."""
    f = p.fixed
    if f is None:
        return []
    what = f.describe(p.plan_setup.setup)
    sigma = f"{f.sigma_m * 1000:g} mm"
    source = "assumed (none given with --fixed)" if p.fixed_assumed else "given with --fixed"
    lines = [f"  {what}: from you, not from the motions: its 1-sigma is the {sigma} {source}"]
    if p.constraints.robot_dof == 4:
        value = "VALUE_MM" if p.fixed_assumed else f"{f.value_m * 1000:g}"
        lines.append(f"  a 4-axis arm's motions cannot determine it: solve will need --fixed {f.key}={value}+-"
                     f"{f.sigma_m * 1000:g} (the value measured, in mm)")
    return lines
