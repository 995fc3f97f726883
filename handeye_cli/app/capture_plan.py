"""``handeye capture-plan``: move a UR arm through a plan's stations, a sample at each (docs/plan.md).

The old spelling ``handeye capture --plan PLAN.yaml ...`` still runs this command, after
:data:`OLD_SPELLING_NOTE` on stderr (:func:`args_of_old_spelling`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from handeye_cli.app.advice import cli_words
from handeye_cli.app.capture import capture_io_options, samples_held, stop_error
from handeye_cli.app.common import FiniteFloat, handle_errors
from handeye_cli.app.option_groups import option_group
from handeye_cli.capture.mover import (
    DEFAULT_JOINT_ACCELERATION_DEG_S2,
    DEFAULT_JOINT_SPEED_DEG_S,
    DEFAULT_MAX_JOINT_MOVE_DEG,
    MAX_JOINT_ACCELERATION_DEG_S2,
    MAX_JOINT_SPEED_DEG_S,
)
from handeye_cli.core.errors import UsageError

if TYPE_CHECKING:
    from handeye_cli.capture.loop import CaptureIO
    from handeye_cli.capture.planned import JointMotion

#: What the old spelling ``handeye capture --plan`` prints on stderr before it runs ``capture-plan``.
OLD_SPELLING_NOTE = ("note: handeye capture --plan is now handeye capture-plan PLAN.yaml; the old spelling goes in "
                     "a later version")
#: Options of ``handeye capture`` (each with a value) that ``capture --plan`` accepted and ignored.
_IGNORED_BY_THE_OLD_SPELLING = ("--count", "--min-motion")


def _motion(joint_speed_deg_s: float, joint_acceleration_deg_s2: float, max_joint_move_deg: float) -> JointMotion:
    from handeye_cli.capture.planned import JointMotion

    return JointMotion(joint_speed_deg_s, joint_acceleration_deg_s2, max_joint_move_deg)


motion_options = option_group("motion", [
    click.option("--joint-speed-deg-s", type=FiniteFloat(), default=DEFAULT_JOINT_SPEED_DEG_S, show_default=True,
                 help=f"Joint speed of every move (at most {MAX_JOINT_SPEED_DEG_S:g})."),
    click.option("--joint-acceleration-deg-s2", type=FiniteFloat(), default=DEFAULT_JOINT_ACCELERATION_DEG_S2,
                 show_default=True, help=f"Joint acceleration of every move (at most "
                                         f"{MAX_JOINT_ACCELERATION_DEG_S2:g})."),
    click.option("--max-joint-move-deg", type=FiniteFloat(), default=DEFAULT_MAX_JOINT_MOVE_DEG, show_default=True,
                 help="Refuse a station needing a larger turn of any joint (a flip)."),
], _motion)


@click.command("capture-plan")
@click.argument("plan_file", metavar="PLAN.yaml", type=click.Path(path_type=Path))
@capture_io_options(" Needed with --execute.",
                    "Board file (default: the plan's board_file, else ./board.yaml; with --resume the session's).")
@click.option("--execute", is_flag=True, help="Move the arm (asks first, in a terminal) and capture.")
@click.option("--yes", is_flag=True, help="--execute: do not ask before the first move.")
@click.option("--skip-refused", is_flag=True, help="--execute: pass the stations the controller refuses.")
@motion_options
@handle_errors
def capture_plan(plan_file: Path, io: CaptureIO, execute: bool, yes: bool, skip_refused: bool,
                 motion: JointMotion) -> None:
    """Move a UR arm through the stations of a plan (handeye plan), a sample at each.

    By default a dry run: the controller checks every station (safety limits, inverse
    kinematics, joint moves) and the moves are printed; nothing moves. --execute moves
    the arm through them (asking first unless --yes), a sample at each; Ctrl-C stops the
    arm and keeps every sample; --resume skips the stations already captured (docs/plan.md).
    """
    from handeye_cli.capture.planned import PlannedCaptureSettings, run_planned_capture

    settings = PlannedCaptureSettings(plan_file, io, motion, execute, skip_refused)
    confirm = None
    if execute and not yes:
        if not sys.stdin.isatty():
            raise UsageError("--execute moves the arm: without a terminal to ask in, add --yes")
        confirm = _ask
    report = run_planned_capture(settings, echo=lambda line: click.echo(cli_words(line)), confirm=confirm)
    if report.stopped == "dry run":
        return
    if report.stopped == "declined":
        click.echo("declined: nothing moved" + ("" if report.session_dir is None else
                                                 f"; {report.session_dir} is as it was"))
        return
    held = samples_held(report.samples_total, report.samples_added)
    if report.error is not None:
        raise stop_error(report.stopped)(f"{report.error}: stopped; the session {report.session_dir} keeps all "
                                         f"{held}; fix the cause and rerun with --resume")
    missed = f"; no sample at station {', '.join(map(str, report.missed))}" if report.missed else ""
    click.echo(f"stopped: {report.stopped}; {held} in {report.session_dir}{missed}")
    if report.samples_total >= 3 and report.stopped == "plan done":
        click.echo(f"next: handeye solve {report.session_dir}")
    if report.stopped == "interrupted":
        click.echo("rerun with --execute --resume to capture the remaining stations")
        sys.exit(130)


def args_of_old_spelling(args: list[str]) -> list[str] | None:
    """The arguments of ``handeye capture ... --plan PLAN ...`` as those of ``handeye capture-plan``.

    Parameters
    ----------
    args : the arguments after ``handeye`` (its own options, the command name, the command's arguments).

    Returns
    -------
    ``args`` with ``capture`` made ``capture-plan``, ``--plan PLAN`` (or ``--plan=PLAN``) made
    the argument ``PLAN`` (after ``--``, so that any name is a file name), and the options
    the old spelling ignored (``--count``, ``--min-motion``) left out; None when ``args``
    are not a ``capture`` command with ``--plan``.
    """
    command = next((k for k, arg in enumerate(args) if not arg.startswith("-")), None)
    if command is None or args[command] != "capture":
        return None
    rest = args[command + 1:]
    end = rest.index("--") if "--" in rest else len(rest)
    options, positional = rest[:end], rest[end:]
    kept: list[str] = []
    plan: list[str] = []
    found = False
    k = 0
    while k < len(options):
        arg = options[k]
        name, has_value, value = arg.partition("=")
        if name == "--plan":
            found = True
            if has_value:
                plan = [value]
            elif k + 1 < len(options):
                plan = [options[k + 1]]
                k += 1
        elif name in _IGNORED_BY_THE_OLD_SPELLING:
            k += 0 if has_value else 1
        else:
            kept.append(arg)
        k += 1
    if not found:
        return None
    return [*args[:command], "capture-plan", *kept, *(positional or ["--"]), *plan]


def _ask(question: str) -> bool:
    """Ask on the terminal; only y or yes is a yes.

    Not ``click.confirm``: it hands the prompt to ``input()``, which writes it to file
    descriptor 2 when readline is not loaded, and the capture keeps descriptor 2 for
    ur_rtde's own messages while the robot is open (the prompt would never show).
    """
    click.echo(f"{question} [y/N]: ", nl=False)
    return sys.stdin.readline().strip().lower() in ("y", "yes")
