"""``handeye capture``: record a calibration session from a live UR arm and a camera."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from handeye_cli.app.common import FiniteFloat, handle_errors
from handeye_cli.capture.mover import (
    DEFAULT_JOINT_ACCELERATION_DEG_S2,
    DEFAULT_JOINT_SPEED_DEG_S,
    DEFAULT_MAX_JOINT_MOVE_DEG,
    MAX_JOINT_ACCELERATION_DEG_S2,
    MAX_JOINT_SPEED_DEG_S,
)
from handeye_cli.core.errors import RobotConnectionError, SessionError, UsageError
from handeye_cli.core.model import SETUPS


@click.command()
@click.option("--robot", "robot_host", required=True, metavar="HOST",
              help="UR controller address (RTDE, port 30004).")
@click.option("--camera", "camera_source", metavar="SOURCE",
              help="Device index (0), video file (played at its frame rate, looping), URL, GStreamer pipeline, "
                   "or sim:RIG (a simulated camera: a rig file or a handeye simulate session).")
@click.option("--out", "out_dir", metavar="SESSION_DIR", type=click.Path(path_type=Path),
              help="Session folder to write (new, or existing with --resume).")
@click.option("--board", type=click.Path(path_type=Path),
              help="Board file (default: ./board.yaml; with --resume the session's).")
@click.option("--setup", type=click.Choice(SETUPS), help="Default eye-in-hand; with --resume the session's.")
@click.option("--count", type=click.IntRange(min=1), default=15, show_default=True,
              help="Stop when the session holds this many samples (resumed ones count).")
@click.option("--auto", is_flag=True, help="Capture whenever the arm is still after moving, instead of on Enter.")
@click.option("--settle", "settle_s", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Seconds (controller time) the arm must be still before a sample.")
@click.option("--min-motion", "min_motion", default="5,25", show_default=True, metavar="DEG,MM",
              help="--auto: rotation (deg) or translation (mm) since the last sample before the next.")
@click.option("--resume", is_flag=True, help="Append to an existing session.")
@click.option("--view", "view", metavar="[HOST:]PORT",
              help="Serve a live view (camera, samples, coverage, predicted accuracy) at http://HOST:PORT/; "
                   "host 127.0.0.1 unless given, port 0 picks a free one.")
@click.option("--view-allow-remote", is_flag=True,
              help="--view: take and undo samples from any host (default: only from 127.0.0.1; others may watch).")
@click.option("--plan", "plan_file", type=click.Path(path_type=Path),
              help="Move the arm through this plan's stations (handeye plan): a dry run unless --execute.")
@click.option("--execute", is_flag=True, help="--plan: move the arm (asks first, in a terminal) and capture.")
@click.option("--yes", is_flag=True, help="--execute: do not ask before the first move.")
@click.option("--skip-refused", is_flag=True, help="--execute: pass the stations the controller refuses.")
@click.option("--joint-speed-deg-s", type=FiniteFloat(0.0, False, MAX_JOINT_SPEED_DEG_S),
              default=DEFAULT_JOINT_SPEED_DEG_S, show_default=True, help="--plan: joint speed of every move.")
@click.option("--joint-acceleration-deg-s2", type=FiniteFloat(0.0, False, MAX_JOINT_ACCELERATION_DEG_S2),
              default=DEFAULT_JOINT_ACCELERATION_DEG_S2, show_default=True,
              help="--plan: joint acceleration of every move.")
@click.option("--max-joint-move-deg", type=FiniteFloat(0.0, False, 360.0), default=DEFAULT_MAX_JOINT_MOVE_DEG,
              show_default=True, help="--plan: refuse a station needing a larger turn of any joint (a flip).")
@handle_errors
def capture(
    robot_host: str, camera_source: str | None, out_dir: Path | None, board: Path | None, setup: str | None,
    count: int, auto: bool, settle_s: float, min_motion: str, resume: bool, view: str | None,
    view_allow_remote: bool, plan_file: Path | None, execute: bool, yes: bool, skip_refused: bool,
    joint_speed_deg_s: float, joint_acceleration_deg_s2: float, max_joint_move_deg: float,
) -> None:
    """Record a calibration session (images/, robot.csv, board.yaml, session.yaml) from a UR arm and a camera.

    Interactive (default, in a terminal): Enter captures, u undoes the last sample, q
    finishes. --auto: a sample whenever the arm has been still for --settle seconds
    after moving --min-motion since the last one, until --count samples. No sample
    while the arm moves or is in a protective or emergency stop. Every sample is
    committed atomically; a lost connection keeps all samples (rerun with --resume).
    --view serves a page showing what the camera sees (docs/capture.md).

    --plan plan.yaml: the controller checks every station (safety limits, inverse
    kinematics, joint moves) and the moves are printed; nothing moves. --execute moves
    the arm through them (asking first unless --yes), a sample at each; Ctrl-C stops the
    arm and keeps every sample; --resume skips the stations already captured (docs/plan.md).
    """
    if plan_file is not None:
        _capture_plan(robot_host, plan_file, camera_source, out_dir, board, setup, resume, settle_s, execute, yes,
                      skip_refused, joint_speed_deg_s, joint_acceleration_deg_s2, max_joint_move_deg, auto, view,
                      view_allow_remote)
        return
    for flag, given in (("--execute", execute), ("--yes", yes), ("--skip-refused", skip_refused)):
        if given:
            raise UsageError(f"{flag} is for a planned capture: add --plan plan.yaml")
    if camera_source is None or out_dir is None:
        raise UsageError("capture needs --camera SOURCE and --out SESSION_DIR")
    from handeye_cli.capture.camera import CameraError
    from handeye_cli.capture.loop import CaptureSettings, parse_min_motion, run_capture
    from handeye_cli.capture.view import parse_view_address
    from handeye_cli.io.session_writer import SessionSetupError

    min_rotation_deg, min_translation_mm = parse_min_motion(min_motion)
    if view_allow_remote and view is None:
        raise UsageError("--view-allow-remote needs --view [HOST:]PORT")
    view_address = parse_view_address(view) if view is not None else None
    settings = CaptureSettings(
        robot_host=robot_host, camera_source=camera_source, out_dir=out_dir, board_file=board, setup=setup,
        count=count, auto=auto, settle_s=settle_s, min_rotation_deg=min_rotation_deg,
        min_translation_mm=min_translation_mm, resume=resume, view=view_address, view_allow_remote=view_allow_remote,
    )
    try:
        report = run_capture(settings, echo=lambda line: click.echo(line))
    except SessionSetupError as err:
        raise UsageError(
            f"--setup {err.asked_setup} contradicts {err.session_file}, which records an {err.session_setup} "
            f"session: leave out --setup to resume it, or capture {err.asked_setup} into a new folder"
        ) from err
    held = f"{_plural(report.samples_total, 'sample')} ({report.samples_added} added this run)"
    if report.error is not None:
        lost = {"camera lost": CameraError, "write failed": SessionError}.get(report.stopped, RobotConnectionError)
        raise lost(
            f"{report.error}: stopped, without reconnecting; the session {report.session_dir} keeps all {held} "
            "and is readable; fix the cause and rerun with --resume"
        )
    click.echo(f"stopped: {report.stopped}; {held} in {report.session_dir}")
    if report.samples_total >= 3:
        intrinsics = "" if (report.session_dir / "camera.yaml").is_file() else (
            " (add camera.yaml with the camera's intrinsics, or solve calibrates them from these images)")
        click.echo(f"next: handeye solve {report.session_dir}{intrinsics}")
    if report.stopped == "interrupted":
        sys.exit(130)


def _capture_plan(robot_host: str, plan_file: Path, camera_source: str | None, out_dir: Path | None,
                  board: Path | None, setup: str | None, resume: bool, settle_s: float, execute: bool, yes: bool,
                  skip_refused: bool, joint_speed_deg_s: float, joint_acceleration_deg_s2: float,
                  max_joint_move_deg: float, auto: bool, view: str | None, view_allow_remote: bool) -> None:
    from handeye_cli.capture.camera import CameraError
    from handeye_cli.capture.planned import PlannedCaptureSettings, run_planned_capture
    from handeye_cli.capture.view import parse_view_address

    if auto or setup is not None:
        raise UsageError("--plan moves through the plan's stations for its setup: leave out --auto and --setup")
    if view_allow_remote and view is None:
        raise UsageError("--view-allow-remote needs --view [HOST:]PORT")
    confirm = None
    if execute and not yes:
        if not sys.stdin.isatty():
            raise UsageError("--execute moves the arm: without a terminal to ask in, add --yes")
        confirm = _ask
    settings = PlannedCaptureSettings(
        robot_host=robot_host, plan_file=plan_file, camera_source=camera_source, out_dir=out_dir, board_file=board,
        execute=execute, resume=resume, joint_speed_deg_s=joint_speed_deg_s,
        joint_acceleration_deg_s2=joint_acceleration_deg_s2, settle_s=settle_s,
        max_joint_move_deg=max_joint_move_deg, skip_refused=skip_refused,
        view=parse_view_address(view) if view is not None else None, view_allow_remote=view_allow_remote,
    )
    report = run_planned_capture(settings, echo=lambda line: click.echo(line), confirm=confirm)
    if report.stopped == "dry run":
        return
    if report.stopped == "declined":
        click.echo("declined: nothing moved" + ("" if report.session_dir is None else
                                                 f"; {report.session_dir} is as it was"))
        return
    held = f"{_plural(report.samples_total, 'sample')} ({report.samples_added} added this run)"
    if report.error is not None:
        lost = {"camera lost": CameraError, "write failed": SessionError}.get(report.stopped, RobotConnectionError)
        raise lost(f"{report.error}: stopped; the session {report.session_dir} keeps all {held}; fix the cause "
                   "and rerun with --resume")
    missed = f"; no sample at station {', '.join(map(str, report.missed))}" if report.missed else ""
    click.echo(f"stopped: {report.stopped}; {held} in {report.session_dir}{missed}")
    if report.samples_total >= 3 and report.stopped == "plan done":
        click.echo(f"next: handeye solve {report.session_dir}")
    if report.stopped == "interrupted":
        click.echo("rerun with --execute --resume to capture the remaining stations")
        sys.exit(130)


def _ask(question: str) -> bool:
    """Ask on the terminal; only y or yes is a yes.

    Not ``click.confirm``: it hands the prompt to ``input()``, which writes it to file
    descriptor 2 when readline is not loaded, and the capture keeps descriptor 2 for
    ur_rtde's own messages while the robot is open (the prompt would never show).
    """
    click.echo(f"{question} [y/N]: ", nl=False)
    return sys.stdin.readline().strip().lower() in ("y", "yes")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"
