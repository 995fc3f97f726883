"""handeye's Python API: the functions the ``handeye`` commands call, in one place.

Frames, units and file keys are those of docs/conventions.md: transforms are 4x4 numpy
arrays named ``<src>2<dst>`` (``cam2gripper`` maps camera-frame points into the gripper
frame), metres and radians, quaternions ``(w, x, y, z)``. Robot poses are the UR TCP
pose as the robot reports it (``gripper2base``), for either setup.

Calibrate a session folder::

    from handeye_cli.api import load_board, load_camera, read_robot_csv, solve_session, write_result

    board = load_board("session/board.yaml")
    camera = load_camera("session/camera.yaml")          # or None: calibrate from the images
    poses = read_robot_csv("session/robot.csv")           # gripper2base, (N, 4, 4)
    result = solve_session("session/images", poses, board, camera, setup="eye-in-hand")
    result.transform                                       # (4, 4) cam2gripper, metres
    write_result("session/handeye.yaml", result)

Use a result file::

    from handeye_cli.api import load_result, export_result

    result = load_result("session/handeye.yaml")
    result.transform, result.target                        # cam2gripper, target2base
    print(export_result(result, "ros2-static-tf").text)

Contents
--------
Pipeline (:mod:`handeye_cli.pipeline`): :class:`SessionInput` (where a session's data are:
a session folder, images and a pose file, or a ROS bag; board, camera, setup, pose and bag
options) and :func:`open_session` (-> :class:`OpenedSession`, whose ``observe`` gives the
observations); :func:`solve_files` (what ``handeye solve`` does: a session input in, the
result file out; -> :class:`SolvedSession`), :func:`solve_session` (images + poses ->
result; the poses a :class:`RobotPoses` or a pose file read with the default options),
:func:`observe_session` and :func:`solve_observations` (the two halves, to inspect or filter
observations in between; :func:`gather_observations` is the first half for poses already
matched), :class:`SolveOptions` (method, bad-pose search, refinement: what ``handeye solve``'s
options set), :func:`verify_session` (what ``handeye verify`` computes on a session input,
-> :class:`SessionVerification`), :class:`CalibrationResult`, :class:`Observations`,
:class:`ImageResidual`.

Files (:mod:`handeye_cli.io`): :func:`load_board`, :func:`load_camera`,
:func:`read_robot_csv` (-> :class:`RobotPoses`), :func:`write_result`,
:func:`load_result` (-> the :class:`CalibrationResult` solve made), :func:`load_result_mapping`
(the raw mapping).

Joint-space sessions (:mod:`handeye_cli.pipeline.joint_poses`, docs/kinematics.md):
:class:`SessionInput`'s ``robot`` (:class:`RobotModelOptions`: a robot model and the
kinematic correction) reads the robot poses as the model's forward kinematics of robot.csv's
joint angles.

ROS bags (:mod:`handeye_cli.pipeline.bags`, the ``ros`` extra; docs/bags.md):
:class:`SessionInput` takes a bag as its ``source``, read as ``bags`` says (:class:`BagOptions`:
topics and tf frames); :func:`session_from_bag` writes a bag out as a session folder.

Simulation (:mod:`handeye_cli.pipeline.simulate`): :func:`simulate_session` renders a session
folder of a virtual rig with its ``ground_truth.yaml``, as :class:`SimulateOptions` (with its
:class:`ImageQuality`) say.

Planning (:mod:`handeye_cli.pipeline.plan`, docs/plan.md): :func:`plan_capture` (what
``handeye plan`` does: a :class:`PlanRequest` in, ``plan.yaml`` out, -> :class:`PlanOutcome`;
the request's parts are :class:`PlanInputs`, :class:`PlanConstraints`, :class:`PlanNoise`,
:class:`PlanSearch` and :class:`PlanOutputs`, in metres and radians),
:func:`load_plan` (-> :class:`LoadedPlan`). Moving the arm through a plan
(:mod:`handeye_cli.capture.planned`, the ``ur`` extra): :func:`plan_on_robot` (``plan --robot
--check-on-robot``: every chosen station checked by the controller), :func:`run_planned_capture` with
:class:`PlannedCaptureSettings` (what ``handeye capture-plan`` does: a dry run, or
``execute=True``). :func:`load_rig` reads the rig a simulated camera (``sim:RIG``) renders.

Export (:mod:`handeye_cli.io.export`): :func:`export_result`, :func:`export_transform`
(-> :class:`Export`), :data:`FORMATS`, :data:`DEFAULT_FRAMES`, and the values behind
them: :func:`ros_translation_quaternion`, :func:`urdf_origin`, :func:`ur_pendant_values`.

Errors (:mod:`handeye_cli.core.errors`): everything raised on purpose derives from
:class:`HandEyeError`; :class:`DataError` (bad files or data) and :class:`UsageError`
(a wrong call).
"""

from __future__ import annotations

from handeye_cli.capture.planned import PlannedCaptureReport, PlannedCaptureSettings, plan_on_robot, run_planned_capture
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, HandEyeError, UsageError
from handeye_cli.core.model import CalibrationResult, ImageResidual, Observations
from handeye_cli.core.plan import PlanConstraints, PlanNoise
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.export import (
    DEFAULT_FRAMES,
    FORMATS,
    Export,
    export_result,
    export_transform,
    ros_translation_quaternion,
    ur_pendant_values,
    urdf_origin,
)
from handeye_cli.io.plan_file import LoadedPlan, load_plan
from handeye_cli.io.poses import RobotPoses, read_robot_csv
from handeye_cli.io.result_file import load_result, load_result_mapping, write_result
from handeye_cli.io.rig_file import Rig, load_rig
from handeye_cli.io.session import SessionPaths
from handeye_cli.pipeline.bags import BagOptions, session_from_bag
from handeye_cli.pipeline.calibrate import SolvedSession, solve_files
from handeye_cli.pipeline.joint_poses import RobotModelOptions
from handeye_cli.pipeline.observe import DetectionPass, gather_observations, observe_session
from handeye_cli.pipeline.plan import PlanOutcome, plan_capture
from handeye_cli.pipeline.plan_request import PlanInputs, PlanOutputs, PlanRequest, PlanSearch
from handeye_cli.pipeline.poses import PoseSourceOptions
from handeye_cli.pipeline.session_input import OpenedSession, SessionInput, open_session
from handeye_cli.pipeline.simulate import ImageQuality, SimulatedSession, SimulateOptions, simulate_session
from handeye_cli.pipeline.solve import SolveOptions, solve_observations, solve_session
from handeye_cli.pipeline.verify import SessionVerification, verify_session
from handeye_cli.vision.targets import CharucoBoard, Chessboard

__all__ = [
    "BagOptions", "CalibrationResult", "CameraIntrinsics", "CharucoBoard", "Chessboard", "DataError", "DEFAULT_FRAMES",
    "Export", "export_result", "export_transform", "FORMATS", "DetectionPass", "gather_observations", "HandEyeError",
    "ImageQuality", "ImageResidual", "load_board", "load_camera", "load_result", "load_result_mapping", "LoadedPlan",
    "load_plan", "load_rig", "Observations", "observe_session", "OpenedSession", "open_session", "PlanConstraints",
    "PlanInputs", "PlanNoise", "PlanOutcome", "PlanOutputs", "PlanRequest", "PlanSearch", "PlannedCaptureReport",
    "PlannedCaptureSettings", "plan_capture", "plan_on_robot", "PoseSourceOptions", "read_robot_csv", "Rig",
    "RobotModelOptions", "RobotPoses", "run_planned_capture", "ros_translation_quaternion", "session_from_bag",
    "SessionInput",
    "SessionPaths", "SessionVerification", "simulate_session", "SimulatedSession", "SimulateOptions", "solve_files",
    "solve_observations", "solve_session", "SolvedSession", "SolveOptions", "ur_pendant_values", "urdf_origin",
    "UsageError", "verify_session", "write_result",
]
