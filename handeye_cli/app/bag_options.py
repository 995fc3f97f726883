"""ROS bag options for the commands: which topics and frames of a bag to read.

:func:`bag_source_options` adds the options below to a click command and hands the
command one ``bag_options`` argument (a :class:`BagOptions`); ``solve_files`` and
``verify_files`` extract the bag into a session folder with them (docs/bags.md)::

    --image-topic TOPIC        sensor_msgs/Image or CompressedImage (default: the bag's only one)
    --camera-info-topic TOPIC  sensor_msgs/CameraInfo (default: beside the image topic)
    --base-frame FRAME --tool-frame FRAME   gripper2base from the /tf + /tf_static chain
    --pose-topic TOPIC         gripper2base from geometry_msgs/PoseStamped instead
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import click

from handeye_cli.pipeline.bags import BagOptions

F = TypeVar("F", bound=Callable[..., Any])

_OPTION_NAMES = ("image_topic", "camera_info_topic", "base_frame", "tool_frame", "pose_topic")


def bag_source_options(func: F) -> F:
    """Click decorator: add the ROS bag options; pass ``bag_options=BagOptions(...)``.

    Put it below ``@click.command()`` and the other options, above ``@handle_errors``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = {name: kwargs.pop(name) for name in _OPTION_NAMES}
        return func(*args, bag_options=BagOptions(**values), **kwargs)

    options = [
        click.option("--image-topic", metavar="TOPIC",
                     help="ROS bag: the sensor_msgs/Image or CompressedImage topic (default: the bag's only one)."),
        click.option("--camera-info-topic", metavar="TOPIC",
                     help="ROS bag: the sensor_msgs/CameraInfo topic for the intrinsics when no --camera is given "
                          "(default: camera_info beside the image topic)."),
        click.option("--base-frame", metavar="FRAME",
                     help="ROS bag: the robot base frame of the /tf chain (e.g. base_link)."),
        click.option("--tool-frame", metavar="FRAME",
                     help="ROS bag: the tool frame of the /tf chain, the TCP (e.g. tool0)."),
        click.option("--pose-topic", metavar="TOPIC",
                     help="ROS bag: robot poses (TCP in the base frame) from a geometry_msgs/PoseStamped topic "
                          "instead of /tf."),
    ]
    decorated: Any = wrapper
    for option in reversed(options):
        decorated = option(decorated)
    return decorated
