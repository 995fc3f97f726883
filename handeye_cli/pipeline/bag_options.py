"""The options of a ROS bag's reading, and the check that a session input is a bag, without the bag reader.

:class:`BagOptions` (the topics and frames, the command line's bag options) and
:func:`check_bag_arguments` live apart from :mod:`handeye_cli.pipeline.bags`, which reads a
bag into a session folder, so that a command reading a session folder (``handeye solve
SESSION``) does not load the bag reader; :mod:`handeye_cli.pipeline.bags` re-exports both.
"""

from __future__ import annotations

import os
from dataclasses import fields
from pathlib import Path

from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.records import record
from handeye_cli.io.bag_paths import is_bag


@record
class BagOptions:
    """Which topics and frames of a bag to read (the command-line options).

    Attributes
    ----------
    image_topic : ``sensor_msgs/Image`` or ``CompressedImage`` topic (None: the bag's only one).
    camera_info_topic : ``sensor_msgs/CameraInfo`` topic (None: ``<image namespace>/camera_info``,
        else the bag's only one, else none: intrinsics from --camera or calibrated).
    base_frame, tool_frame : the tf frames whose chain is gripper2base (base <- tool).
    pose_topic : a ``geometry_msgs/PoseStamped`` topic of gripper2base instead of tf.
    joint_state_topic : a ``sensor_msgs/JointState`` topic: gripper2base from the joint
        angles through the bag's ``robot_description`` instead of tf (None: ``/joint_states``
        or the bag's only JointState topic, used when tf does not give the chain).
    """

    image_topic: str | None = None
    camera_info_topic: str | None = None
    base_frame: str | None = None
    tool_frame: str | None = None
    pose_topic: str | None = None
    joint_state_topic: str | None = None

    def given(self) -> list[str]:
        """The options set, each as :func:`~handeye_cli.core.errors.option` names it."""
        return [option(f.name) for f in fields(self) if getattr(self, f.name) is not None]


def check_bag_arguments(first: str | os.PathLike[str] | None, robot_poses: str | os.PathLike[str] | None,
                        options: BagOptions | None) -> bool:
    """True when ``first`` is a ROS bag; refuses bag options without a bag and a pose file with one.

    Raises
    ------
    UsageError
        Bag options given for something that is not a bag, or ROBOT_POSES given with a bag.
    """
    given = options.given() if options is not None else []
    if first is None or not Path(first).exists():
        if given:
            raise UsageError(f"{' '.join(given)} apply to ROS bags: {first} does not exist")
        return False
    if not is_bag(first):
        if given:
            raise UsageError(
                f"{', '.join(given)} apply to ROS bags (.bag, .db3, .mcap, or a folder with metadata.yaml); "
                f"{first} is not one"
            )
        return False
    if robot_poses is not None:
        raise UsageError(
            f"{first} is a ROS bag: its robot poses come from /tf ({option('base_frame')}, {option('tool_frame')}), "
            f"{option('pose_topic')} or its joint states; give no ROBOT_POSES ({robot_poses})"
        )
    return True
