"""``handeye capture``: record a calibration session from a live UR arm and a camera.

The options both capture commands take (this one and ``handeye capture-plan``,
:mod:`handeye_cli.app.capture_plan`) and the lines they end with are defined here once.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from handeye_cli.app.common import handle_errors
from handeye_cli.core.errors import HandEyeError, RobotConnectionError, SessionError, UsageError
from handeye_cli.core.model import SETUPS

robot_option = click.option("--robot", "robot_host", required=True, metavar="HOST",
                            help="UR controller address (RTDE, port 30004).")
CAMERA_HELP = ("Device index (0), video file (played at its frame rate, looping), URL, GStreamer pipeline, "
               "basler[:SERIAL], realsense[:SERIAL or :RECORDING.db3], genicam:PRODUCER.cti[:SERIAL] "
               "(handeye cameras lists them), or sim:RIG (a simulated camera: a rig file or a handeye "
               "simulate session).")
OUT_HELP = "Session folder to write (new, or existing with --resume)."
camera_option_option = click.option(
    "--camera-option", "camera_options", multiple=True, metavar="KEY=VALUE",
    help="A setting of a basler, realsense or genicam camera (repeatable): ExposureTime=5000, Gain=3, "
         "width=1280 ... (docs/capture.md), checked against what the device reports.")
settle_option = click.option("--settle", "settle_s", type=click.FloatRange(min=0), default=1.0, show_default=True,
                             help="Seconds (controller time) the arm must be still before a sample.")
resume_option = click.option("--resume", is_flag=True, help="Append to an existing session.")
view_option = click.option("--view", "view", metavar="[HOST:]PORT",
                           help="Serve a live view (camera, samples, coverage, predicted accuracy) at "
                                "http://HOST:PORT/; host 127.0.0.1 unless given, port 0 picks a free one.")
view_allow_remote_option = click.option(
    "--view-allow-remote", is_flag=True,
    help="--view: take and undo samples from any host (default: only from 127.0.0.1; others may watch).")


@click.command()
@robot_option
@click.option("--camera", "camera_source", required=True, metavar="SOURCE", help=CAMERA_HELP)
@camera_option_option
@click.option("--out", "out_dir", required=True, metavar="SESSION_DIR", type=click.Path(path_type=Path),
              help=OUT_HELP)
@click.option("--board", type=click.Path(path_type=Path),
              help="Board file (default: ./board.yaml; with --resume the session's).")
@click.option("--setup", type=click.Choice(SETUPS), help="Default eye-in-hand; with --resume the session's.")
@click.option("--count", type=click.IntRange(min=1), default=15, show_default=True,
              help="Stop when the session holds this many samples (resumed ones count).")
@click.option("--auto", is_flag=True, help="Capture whenever the arm is still after moving, instead of on Enter.")
@settle_option
@click.option("--min-motion", "min_motion", default="5,25", show_default=True, metavar="DEG,MM",
              help="--auto: rotation (deg) or translation (mm) since the last sample before the next.")
@resume_option
@view_option
@view_allow_remote_option
@handle_errors
def capture(
    robot_host: str, camera_source: str, out_dir: Path, board: Path | None, setup: str | None, count: int,
    auto: bool, settle_s: float, min_motion: str, resume: bool, view: str | None, view_allow_remote: bool,
    camera_options: tuple[str, ...] = (),
) -> None:
    """Record a calibration session (images/, robot.csv, board.yaml, session.yaml) from a UR arm and a camera.

    Interactive (default, in a terminal): Enter captures, u undoes the last sample, q
    finishes. --auto: a sample whenever the arm has been still for --settle seconds
    after moving --min-motion since the last one, until --count samples. No sample
    while the arm moves or is in a protective or emergency stop. Every sample is
    committed atomically; a lost connection keeps all samples (rerun with --resume).
    --view serves a page showing what the camera sees (docs/capture.md).

    To move the arm through the stations of handeye plan, a sample at each, use
    handeye capture-plan PLAN.yaml (docs/plan.md).
    """
    from handeye_cli.capture.loop import CaptureSettings, parse_min_motion, run_capture
    from handeye_cli.io.session_writer import SessionSetupError

    min_rotation_deg, min_translation_mm = parse_min_motion(min_motion)
    settings = CaptureSettings(
        robot_host=robot_host, camera_source=camera_source, out_dir=out_dir, board_file=board, setup=setup,
        count=count, auto=auto, settle_s=settle_s, min_rotation_deg=min_rotation_deg,
        min_translation_mm=min_translation_mm, resume=resume, view=view_address(view, view_allow_remote),
        view_allow_remote=view_allow_remote, camera_options=camera_options,
    )
    try:
        report = run_capture(settings, echo=lambda line: click.echo(line))
    except SessionSetupError as err:
        raise UsageError(
            f"--setup {err.asked_setup} contradicts {err.session_file}, which records an {err.session_setup} "
            f"session: leave out --setup to resume it, or capture {err.asked_setup} into a new folder"
        ) from err
    held = samples_held(report.samples_total, report.samples_added)
    if report.error is not None:
        raise stop_error(report.stopped)(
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


def view_address(view: str | None, view_allow_remote: bool) -> tuple[str, int] | None:
    """The live view's (host, port) from ``--view``, None without it.

    Raises
    ------
    UsageError
        ``--view-allow-remote`` without ``--view``, or an address that is not ``[HOST:]PORT``.
    """
    from handeye_cli.capture.view import parse_view_address

    if view_allow_remote and view is None:
        raise UsageError("--view-allow-remote needs --view [HOST:]PORT")
    return parse_view_address(view) if view is not None else None


def samples_held(total: int, added: int) -> str:
    """What a session holds after a capture run: ``"5 samples (2 added this run)"``."""
    return f"{total} sample{'' if total == 1 else 's'} ({added} added this run)"


def stop_error(stopped: str) -> type[HandEyeError]:
    """The error of a capture run that stopped on a failure (``stopped``): the camera's, the disk's or the robot's."""
    from handeye_cli.capture.camera import CameraError

    return {"camera lost": CameraError, "write failed": SessionError}.get(stopped, RobotConnectionError)
