"""The robot pose source options of the commands (``handeye solve``, ``handeye verify``).

:func:`pose_source_options` adds the options below to a click command and hands the
command one ``pose_options`` argument (a
:class:`~handeye_cli.pipeline.poses.PoseSourceOptions`), which
:func:`handeye_cli.pipeline.poses.load_poses_for_images` takes to give one pose per image
(its docstring says which pose belongs to which image).

Options::

    --pose-format auto|csv|ur-rtde|record   what the pose file is (auto: sniffed)
    --pose-field actual_TCP_pose|target_TCP_pose   recordings: measured or commanded pose
    --euler SEQ        plain CSV with Euler angles: xyz (lower case) = extrinsic, fixed axes
                       (ROS roll-pitch-yaw); ZYX (upper case) = intrinsic, moving axes (KUKA A,B,C)
    --pose-units m|mm  --angle-units rad|deg   plain CSV units
    --image-time-regex REGEX   image capture times from file names, named group t
                       (seconds or ISO 8601), e.g. 'frame_(?P<t>[0-9.]+)\\.png'
    --time-offset SECONDS|auto   t_robot = t_image + offset; auto estimates it
    --max-speed MM_S[,DEG_S]|none   images taken while the TCP moved faster are left out
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import click

from handeye_cli.core.errors import UsageError
from handeye_cli.core.still import SpeedLimit
from handeye_cli.io.poses import check_euler_sequence
from handeye_cli.io.recordings import POSE_FIELDS
from handeye_cli.pipeline.poses import POSE_FORMATS, PoseSourceOptions, parse_max_speed, parse_time_offset

F = TypeVar("F", bound=Callable[..., Any])


def _time_offset_callback(ctx: click.Context, param: click.Parameter, value: str | None) -> float | str | None:
    try:
        return parse_time_offset(value)
    except ValueError:
        raise click.BadParameter(f"expected seconds (e.g. -12.5) or auto, got {value!r}") from None


def _max_speed_callback(ctx: click.Context, param: click.Parameter, value: str | None) -> SpeedLimit:
    try:
        return parse_max_speed(value)
    except ValueError as err:
        raise click.BadParameter(f"expected MM_PER_S[,DEG_PER_S] (e.g. 5,1) or none, got {value!r} ({err})") from None


def _euler_callback(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is None:
        return None
    try:
        return check_euler_sequence(value)
    except UsageError as err:
        raise click.BadParameter(str(err)) from None


_OPTION_NAMES = (
    "pose_format", "pose_field", "euler", "pose_units", "angle_units", "image_time_regex", "time_offset", "max_speed"
)


def pose_source_options(func: F) -> F:
    """Click decorator: add the pose-source options; pass ``pose_options=PoseSourceOptions(...)``.

    Put it below ``@click.command()`` and the other options, above ``@handle_errors``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = {name: kwargs.pop(name) for name in _OPTION_NAMES}
        return func(*args, pose_options=PoseSourceOptions(**values), **kwargs)

    options = [
        click.option("--pose-format", type=click.Choice(POSE_FORMATS), default="auto", show_default=True,
                     help="Robot pose file: per-image or time-stamped CSV, ur_rtde recording "
                          "(startFileRecording), or UR record.py output (text or --binary)."),
        click.option("--pose-field", type=click.Choice(POSE_FIELDS), default=None,
                     help="Recordings: the measured (actual_TCP_pose, default) or commanded TCP pose."),
        click.option("--euler", metavar="SEQ", callback=_euler_callback,
                     help="CSV rotation as Euler angles: lower case = extrinsic/fixed axes (xyz = ROS roll-pitch-yaw), "
                          "upper case = intrinsic/moving axes (ZYX = KUKA A,B,C)."),
        click.option("--pose-units", type=click.Choice(("m", "mm")), default="m", show_default=True,
                     help="Unit of x, y, z in a CSV pose file."),
        click.option("--angle-units", type=click.Choice(("rad", "deg")), default="rad", show_default=True,
                     help="Unit of rotation vectors and Euler angles in a CSV pose file."),
        click.option("--image-time-regex", metavar="REGEX",
                     help="Image capture times from file names: a regex with a named group t holding seconds or "
                          "ISO 8601, e.g. 'frame_(?P<t>[0-9.]+)\\.png'."),
        click.option("--time-offset", metavar="SECONDS|auto", callback=_time_offset_callback,
                     help="Clock offset, t_robot = t_image + SECONDS; auto estimates it from the board and robot "
                          "motions. Default: from session.yaml, else 0."),
        click.option("--max-speed", metavar="MM_S[,DEG_S]", callback=_max_speed_callback,
                     help="Leave out images taken while the TCP moved faster (default 5,1 = 5 mm/s, 1 deg/s; "
                          "none = keep all)."),
    ]
    return add_options(wrapper, options)


def add_options(func: F, options: list[Callable[[Any], Any]]) -> F:
    """``func`` with click ``options`` (arguments too), listed in this order in ``--help``."""
    decorated: Any = func
    for option in reversed(options):
        decorated = option(decorated)
    return decorated  # type: ignore[no-any-return]
