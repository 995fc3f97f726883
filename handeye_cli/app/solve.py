"""``handeye solve``: board images + robot poses -> hand-eye transform (YAML)."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click
import numpy as np

from handeye_cli._version import __version__
from handeye_cli.app.advice import cli_words
from handeye_cli.app.common import FiniteFloat, format_transform, handle_errors, progress_reporter
from handeye_cli.app.pose_options import add_options
from handeye_cli.app.session_options import session_options
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import rotvec_from_rotation
from handeye_cli.core.limits import MAX_ROBOT_SIGMA_M, MAX_ROBOT_SIGMA_RAD
from handeye_cli.core.model import OPENCV_METHODS, destination_frame
from handeye_cli.pipeline.figures import format_figure as _f

if TYPE_CHECKING:
    from handeye_cli.pipeline.session_input import SessionInput
    from handeye_cli.pipeline.solve_options import SolveOptions

F = TypeVar("F", bound=Callable[..., Any])


_SOLVE_OPTIONS = [
    click.option("--keep-all", is_flag=True, help="Keep every image: no search for bad poses."),
    click.option("--no-refine", is_flag=True, help="Write the closed-form result without refining it."),
    click.option(
        "--refine-intrinsics", type=click.Choice(("focal", "pinhole", "all")), is_flag=False, flag_value="all",
        default=None,
        help="Also refine the intrinsics: focal (fx, fy), pinhole (fx, fy, cx, cy) or all "
        "(with the distortion; the default when no value is given).",
    ),
    click.option(
        "--fixed-intrinsics", is_flag=True,
        help="Never change the camera file's intrinsics (by default fx, fy are refined when the robot "
        "motions say they are off by more than 3 sigma and 0.05%, with a warning).",
    ),
    click.option(
        "--robot-sigma-mm", type=FiniteFloat(1e-6, maximum=MAX_ROBOT_SIGMA_M * 1000.0, unit="mm"),
        help="Robot position error, 1-sigma per axis, for the refinement (default: estimated from the data).",
    ),
    click.option(
        "--robot-sigma-deg", type=FiniteFloat(1e-7, maximum=math.degrees(MAX_ROBOT_SIGMA_RAD), unit="deg"),
        help="Robot orientation error, 1-sigma per axis (default: estimated from the data).",
    ),
    click.option("--skip-checks", is_flag=True, help="Do not refuse data that fit a convention mistake far better."),
    click.option(
        "--fixed", metavar="AXIS=VALUE_MM[+-SIGMA_MM]",
        help="A translation component the motions leave open, in mm (1-sigma default 1 mm): z=112.5+-0.5 is the z "
        "of cam2gripper in the gripper frame (eye-in-hand) or of cam2base in the base frame (eye-to-hand); "
        "board_z=... that of the board pose (target2base, target2gripper). Needed when every robot rotation is "
        "about one axis (a SCARA or 4-axis arm).",
    ),
]


def solve_options(func: F) -> F:
    """Click decorator: add the solve options; pass ``options=SolveOptions(...)``.

    Raises
    ------
    UsageError
        ``--refine-intrinsics`` with ``--fixed-intrinsics``.
    """

    @functools.wraps(func)
    @handle_errors
    def wrapper(*args: Any, keep_all: bool, no_refine: bool, refine_intrinsics: str | None, fixed_intrinsics: bool,
                robot_sigma_mm: float | None, robot_sigma_deg: float | None, skip_checks: bool, fixed: str | None,
                **kwargs: Any) -> Any:
        if refine_intrinsics is not None and fixed_intrinsics:
            raise UsageError(
                f"--refine-intrinsics {refine_intrinsics} and --fixed-intrinsics contradict each other: "
                "give one of them"
            )
        from handeye_cli.core.low_dof import FixedComponent
        from handeye_cli.pipeline.solve_options import SolveOptions

        options = SolveOptions(
            keep_all=keep_all, refine=not no_refine, refine_intrinsics=refine_intrinsics or False,
            robot_sigma_mm=robot_sigma_mm, robot_sigma_deg=robot_sigma_deg, check_conventions=not skip_checks,
            check_focal_length=not fixed_intrinsics, fixed=None if fixed is None else FixedComponent.parse(fixed),
        )
        return func(*args, options=options, **kwargs)

    return add_options(wrapper, _SOLVE_OPTIONS)


@click.command()
@session_options(
    verify=False, camera_help="Camera intrinsics file (default: camera.yaml, else calibrate from the images)."
)
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), help="Result file (default: handeye.yaml in the session folder)."
)
@click.option(
    "--jobs", "-j", type=click.IntRange(min=0), default=0, show_default=True, help="Detection threads; 0 = all cores."
)
@click.option(
    "--method",
    type=click.Choice(("daniilidis",) + OPENCV_METHODS + ("all",)),
    default="daniilidis",
    show_default=True,
    help="Closed-form solver: ours (daniilidis) or OpenCV's, for comparison; "
    "'all' prints a table and writes the default.",
)
@click.option(
    "--at", "at_mm", metavar="X,Y,Z",
    help="The error budget's working point, in mm in the camera frame (default: the board's mean position "
    "over the images).",
)
@solve_options
@handle_errors
def solve(
    session: SessionInput, output: Path | None, jobs: int, method: str, at_mm: str | None, options: SolveOptions
) -> None:
    """Solve AX = XB from board images and robot poses; write the transform as YAML.

    Give a session folder (images/, robot.csv, board.yaml, optional camera.yaml and
    session.yaml) or an images folder and a robot pose file, or a ROS bag (.bag, .db3,
    .mcap, a ROS 2 bag folder) with --image-topic and --base-frame/--tool-frame or
    --pose-topic (docs/bags.md). Robot poses are the TCP
    pose as the robot reports it: the TCP pose in the base frame (gripper2base), metres,
    rotation vector in radians.
    """
    from handeye_cli.pipeline.calibrate import solve_files

    point = working_point_m(at_mm)
    solved = solve_files(
        session, output,
        replace(options, method="daniilidis" if method == "all" else method, working_point_cam_m=point),
        compare_all=method == "all", jobs=jobs or None, progress=progress_reporter("detecting"),
    )
    result = solved.result
    for line in summary_lines(result, solved.board.describe(), point_given=point is not None):
        click.echo(line)
    if solved.methods:
        click.echo("")
        click.echo(f"methods on the same {len(result.images_used)} images ({result.transform_name}):")
        click.echo(
            f"  {'method':<20} {'x mm':>9}  {'y mm':>9}  {'z mm':>9}  {'rotvec deg (x, y, z)':>26} "
            f"{'reproj px':>9} {'scatter mm':>10} {'scatter deg':>11} {'ms':>7}"
        )
        open_axis = None
        for row in solved.methods:
            t = row.transform[:3, 3] * 1000
            rv = np.rad2deg(rotvec_from_rotation(row.transform[:3, :3]))
            cells = [f"{v:9.3f} " for v in t]
            if row.open_axis is not None:  # its translation along the open axis is arbitrary: not shown
                open_axis = row.open_axis
                cells[int(np.argmax(np.abs(row.open_axis)))] = f"{'open':>9}*"
            click.echo(
                f"  {row.method:<20} " + " ".join(cells)
                + f" {rv[0]:9.4f}{rv[1]:9.4f}{rv[2]:9.4f} "
                f"{_f(row.reprojection_rms_px):>9} {_f(row.target_scatter_translation_mm):>10} "
                f"{_f(row.target_scatter_rotation_deg, 4):>11} {row.seconds * 1000:7.1f}"
            )
        if open_axis is not None:
            from handeye_cli.core.low_dof import axis_name

            frame = destination_frame(result.transform_name)
            click.echo(f"  * open: the robot's rotations are all about one axis ({axis_name(open_axis, frame)}), so a "
                       f"closed form puts the translation along it anywhere; {result.method} has it from --fixed")
        click.echo(f"  written: {result.method}")
    click.echo(f"wrote {solved.output}")


def working_point_m(at_mm: str | None) -> tuple[float, float, float] | None:
    """``--at X,Y,Z`` (mm, camera frame) in metres, checked (in front of the camera); None without it.

    Raises
    ------
    UsageError
        Not three finite numbers, or not in front of the camera.
    """
    if at_mm is None:
        return None
    from handeye_cli.pipeline.solve import check_working_point

    try:
        values_mm = [float(v) for v in at_mm.split(",")]
    except ValueError:
        values_mm = []
    if len(values_mm) != 3:
        raise UsageError(f"--at {at_mm!r} is not X,Y,Z: three numbers in mm in the camera frame, separated by commas")
    try:
        point = check_working_point(np.array(values_mm) / 1000.0)
    except UsageError as err:
        raise UsageError(f"--at {at_mm}: {err}") from err
    return float(point[0]), float(point[1]), float(point[2])


def budget_lines(result: Any, point_given: bool = False) -> list[str]:
    """The error budget's two lines (figures, then the advice); none when the result has no budget
    (one saying so when its point was given)."""
    budget = result.budget
    if budget is None:
        # asked for at a point, it is not silently absent
        return ["error budget: none, the answer states no 1-sigma (it was not refined)"] if point_given else []
    p_mm = budget.point_cam_m * 1000.0
    where = "the point given" if point_given else "the board's mean position"
    frame = destination_frame(result.transform_name)
    sig = budget.point_sigma_m * 1000.0
    return [
        f"error budget at {where} ({_f(p_mm[0], 1)}, {_f(p_mm[1], 1)}, {_f(p_mm[2], 1)} mm in the camera frame): "
        f"1-sigma {_f(budget.point_total_m * 1000)} mm (x y z of {frame}: {_f(sig[0])} {_f(sig[1])} {_f(sig[2])} mm); "
        f"from the robot {_f(budget.point_total_robot_m * 1000)} mm, "
        f"from the corners {_f(budget.point_total_corners_m * 1000)} mm",
        f"  {cli_words(budget.advice)}",
    ]


def summary_lines(result: Any, board_text: str, point_given: bool = False) -> list[str]:
    """The human summary printed by ``handeye solve`` (``point_given``: the budget's point was given)."""
    lines = [f"handeye {__version__}: {result.setup}, method {result.method}, board {board_text}"]
    cam = result.camera
    if cam.source == "calibrated":
        lines.append(
            f"camera: no camera file, calibrated from these images (RMS {_f(cam.calibration_rms_px)} px), "
            f"fx {cam.camera_matrix[0, 0]:.1f} fy {cam.camera_matrix[1, 1]:.1f}"
        )
    lines.append("")
    lines += format_transform(result.transform_name, result.transform)
    if result.transform_sigma is not None:
        sig = result.transform_sigma
        lines.append(
            f"  1-sigma: translation {_f(sig[0] * 1000)} {_f(sig[1] * 1000)} {_f(sig[2] * 1000)} mm "
            f"(x y z of {result.transform_name.split('2')[1]}), "
            f"rotation {_f(np.rad2deg(sig[3]), 4)} {_f(np.rad2deg(sig[4]), 4)} {_f(np.rad2deg(sig[5]), 4)} deg "
            f"(about the {result.transform_name.split('2')[0]} axes)"
        )
    if result.closed_form is not None and result.closed_form[0] is not result.transform:
        from handeye_cli.core.geometry import transform_difference

        dt, dr = transform_difference(result.closed_form[0], result.transform)
        lines.append(f"  refined from the closed form by {_f(dt * 1000)} mm, {_f(np.rad2deg(dr), 4)} deg")
    lines += budget_lines(result, point_given)
    if result.fixed:
        f = result.fixed
        lines.append(
            f"  fixed: the {f['component'][-1]} of {f['transform']} ({f['frame']} frame) "
            f"{_f(f['value_mm'])} +- {_f(f['sigma_mm'])} mm as given (result {_f(f['result_mm'])} mm): {f['how']}"
        )
    lines += format_transform(result.target_name, result.target)
    lines.append("")
    n_used, n_skip = len(result.images_used), len(result.images_skipped)
    lines.append(f"images: {n_used} used, {n_skip} skipped")
    for name, reason in result.images_skipped.items():
        lines.append(f"  skipped {name}: {cli_words(reason)}")
    if result.refinement:
        ref = result.refinement
        lines.append(
            f"noise model ({ref['noise_model']}): corners {_f(ref['pixel_sigma_px'])} px, robot "
            f"{_f(ref['robot_sigma_mm'])} mm / {_f(ref['robot_sigma_deg'], 4)} deg per axis; "
            f"reduced chi-square {_f(ref['chi2_reduced'], 2)}"
        )
        if "focal_check_sigmas" in ref and "focal refined" not in result.camera.source:
            origin = "the camera file" if cam.source.startswith("file") else (
                "the calibration on these images" if cam.source.startswith("calibrated")
                else f"the intrinsics given ({cam.source})"
            )
            lines.append(
                f"focal length: kept from {origin} (the robot motions would move fx, fy by "
                f"{_f(ref['focal_check_percent'])}%, {_f(ref['focal_check_sigmas'], 1)} sigma; refined beyond 3 sigma "
                "and 0.05%)"
            )
    fig = result.summary_figures()
    lines.append(f"motions: {result.motions_used} used, {result.motions_dropped} left out (rotation near 0 or 180 deg)")
    lines.append(
        f"residuals: reprojection RMS {_f(fig['reprojection_rms_px'])} px (max {_f(fig['reprojection_max_px'])} px); "
        f"target scatter {_f(fig['target_scatter_translation_mm'])} mm, "
        f"{_f(fig['target_scatter_rotation_deg'], 4)} deg RMS"
    )
    worst = sorted(zip(result.images_used, result.residuals), key=lambda p: -p[1].reprojection_rms_px)[:3]
    lines.append("worst images: " + ", ".join(f"{n} {_f(r.reprojection_rms_px, 2)} px" for n, r in worst))
    for note in result.notes:
        lines.append(f"note: {cli_words(note)}")
    for w in result.warnings:
        lines.append(f"warning: {cli_words(w)}")
    return lines
