"""The session input of ``handeye solve`` and ``handeye verify``: one click decorator.

:func:`session_options` adds the arguments and options below to a command and hands it
one ``session`` argument, a :class:`~handeye_cli.pipeline.session_input.SessionInput`::

    SESSION_DIR | IMAGES_DIR ROBOT_POSES | BAG    where the data are
    --board FILE  --camera FILE  [--setup]         board, intrinsics, setup (solve)
    the pose options of :func:`handeye_cli.app.pose_options.pose_source_options`
    --robot-model ur5e|PATH.urdf|PATH.yaml|PRESET:PATH.conf   the robot poses are the model's forward
                               kinematics of robot.csv's joint angles
    --kinematics auto|none|joint-offsets|dh   (solve) the correction of the model the solve estimates
    --image-topic TOPIC        ROS bag: sensor_msgs/Image or CompressedImage (default: the only one)
    --camera-info-topic TOPIC  ROS bag: sensor_msgs/CameraInfo (default: beside the image topic)
    --base-frame FRAME --tool-frame FRAME   ROS bag: gripper2base from the /tf + /tf_static chain;
                               with a URDF --robot-model: the links of its chain
    --pose-topic TOPIC         ROS bag: gripper2base from geometry_msgs/PoseStamped instead
    --joint-state-topic TOPIC  ROS bag: gripper2base from sensor_msgs/JointState and the robot_description
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from handeye_cli.app.common import handle_errors, robot_model_argument
from handeye_cli.app.pose_options import add_options, pose_source_options
from handeye_cli.core.model import SETUPS
from handeye_cli.pipeline.joint_poses import KINEMATICS_CHOICES, RobotModelOptions

if TYPE_CHECKING:
    from handeye_cli.pipeline.poses import PoseSourceOptions

F = TypeVar("F", bound=Callable[..., Any])

_FRAME_NAMES = ("base_frame", "tool_frame")

_ROBOT_MODEL_OPTION = click.option(
    "--robot-model", metavar="ur5e|PATH.urdf|PATH.yaml|PRESET:PATH.conf", callback=robot_model_argument,
    help="The robot poses are this kinematic model's forward kinematics of robot.csv's joint angles (q_base_rad ... "
         "q_wrist3_rad): a preset (ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e), a URDF (the chain from --base-frame to "
         "--tool-frame), ur_calibration's kinematics YAML, or a UR controller's calibration file after the arm's "
         "type (ur5e:calibration.conf). "
         "Needed when robot.csv has joint angles and no poses (docs/kinematics.md).")
_KINEMATICS_OPTION = click.option(
    "--kinematics", type=click.Choice(KINEMATICS_CHOICES), default="auto", show_default=True,
    help="With --robot-model: none = its poses as they are; joint-offsets = also estimate the joint zero offsets; "
         "dh = the DH deltas; auto = the model choice decides (docs/kinematics.md).")


def robot_model_options(robot_model: str | None, base_frame: str | None, tool_frame: str | None,
                        kinematics: str = "auto") -> RobotModelOptions:
    """The model options of the flags: the frames belong to a URDF ``--robot-model`` when one is given.

    Raises
    ------
    UsageError
        ``--kinematics joint-offsets`` or ``dh`` without ``--robot-model``
        (:class:`~handeye_cli.pipeline.joint_poses.RobotModelOptions`).
    """
    if robot_model is None:
        return RobotModelOptions(kinematics=kinematics)
    return RobotModelOptions(robot_model, kinematics, base_frame, tool_frame)


_BAG_OPTIONS = [
    click.option("--image-topic", metavar="TOPIC",
                 help="ROS bag: the sensor_msgs/Image or CompressedImage topic (default: the bag's only one)."),
    click.option("--camera-info-topic", metavar="TOPIC",
                 help="ROS bag: the sensor_msgs/CameraInfo topic for the intrinsics when no --camera is given "
                      "(default: camera_info beside the image topic)."),
    click.option("--base-frame", metavar="FRAME",
                 help="ROS bag: the robot base frame of the /tf chain (e.g. base_link). With a URDF --robot-model: "
                      "the link its chain starts from (default base_link)."),
    click.option("--tool-frame", metavar="FRAME",
                 help="ROS bag: the tool frame of the /tf chain, the TCP (e.g. tool0). With a URDF --robot-model: "
                      "the link its chain ends at (default tool0, else flange)."),
    click.option("--pose-topic", metavar="TOPIC",
                 help="ROS bag: robot poses (TCP in the base frame) from a geometry_msgs/PoseStamped topic "
                      "instead of /tf."),
    click.option("--joint-state-topic", metavar="TOPIC",
                 help="ROS bag: robot poses from the sensor_msgs/JointState topic through the bag's "
                      "/robot_description URDF instead of /tf (default: /joint_states when tf lacks the chain)."),
]
_BAG_NAMES = ("image_topic", "camera_info_topic", "base_frame", "tool_frame", "pose_topic", "joint_state_topic")


def session_options(*, verify: bool, camera_help: str) -> Callable[[F], F]:
    """Click decorator: add the session arguments and options; pass ``session=SessionInput(...)``.

    Parameters
    ----------
    verify : ``handeye verify``'s form: the session is optional (the result's folder) and
        there is no ``--setup`` (the result's); else ``handeye solve``'s.
    camera_help : the help of ``--camera`` (what is used without it).

    Put it right below ``@click.command()`` (and any argument before the session).
    """

    def decorate(func: F) -> F:
        @functools.wraps(func)
        def wrapper(*args: Any, pose_options: PoseSourceOptions, **kwargs: Any) -> Any:
            from handeye_cli.pipeline.bag_options import BagOptions  # not at import: "solve --help" needs no bag module
            from handeye_cli.pipeline.session_input import SessionInput  # not at import: it loads OpenCV

            values = {name: kwargs.pop(name) for name in ("first", "robot_poses", "board", "camera")}
            bag = {name: kwargs.pop(name) for name in _BAG_NAMES}
            robot = handle_errors(robot_model_options)(kwargs.pop("robot_model"), bag["base_frame"], bag["tool_frame"],
                                        kwargs.pop("kinematics", "auto"))
            if robot.spec is not None:  # the frames are the URDF's
                bag.update(dict.fromkeys(_FRAME_NAMES))
            session = handle_errors(SessionInput)(  # it refuses a correction without a model (but for a bag)
                values["first"], values["robot_poses"], values["board"], values["camera"], kwargs.pop("setup", None),
                pose_options, BagOptions(**bag), robot,
            )
            return func(*args, session=session, **kwargs)

        first = "[SESSION_DIR | IMAGES_DIR | BAG" if verify else "SESSION_DIR | IMAGES_DIR | BAG"
        options = [
            click.argument("first", metavar=first, required=not verify, type=click.Path(path_type=Path)),
            click.argument("robot_poses", metavar="ROBOT_POSES]" if verify else "[ROBOT_POSES]", required=False,
                           type=click.Path(path_type=Path)),
            click.option("--board", type=click.Path(path_type=Path),
                         help="Board file (default: board.yaml in the session)."),
            click.option("--camera", type=click.Path(path_type=Path), help=camera_help),
        ]
        if not verify:
            options.append(click.option("--setup", type=click.Choice(SETUPS),
                                        help="Default: what session.yaml says, else eye-in-hand."))
        robot = [_ROBOT_MODEL_OPTION] if verify else [_ROBOT_MODEL_OPTION, _KINEMATICS_OPTION]
        return add_options(pose_source_options(add_options(wrapper, [*_BAG_OPTIONS, *robot])), options)

    return decorate
