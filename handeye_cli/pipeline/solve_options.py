"""How ``handeye solve`` solves: :class:`SolveOptions`, and the names of the kinematic corrections.

A module of its own, so that the command line builds the options from its flags without
loading the solver (:mod:`handeye_cli.pipeline.solve` and the refinement, model choice and
checks it loads), and so that the corrections' names have one home.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.limits import MAX_ROBOT_SIGMA_M, MAX_ROBOT_SIGMA_RAD, is_whole_number, noise_problem
from handeye_cli.core.records import record

if TYPE_CHECKING:
    from handeye_cli.core import low_dof
    from handeye_cli.core.kinematics import RobotModel
    from handeye_cli.core.refine import RefineStart

Array = NDArray[np.float64]

#: The name of no kinematic correction: ``--kinematics none``, and a result's
#: ``refinement: kinematics:`` when the model choice chose none.
NO_CORRECTION = "none"
#: The kinematic corrections the refinement can estimate (``SolveOptions.kinematics``).
KINEMATICS = ("joint-offsets", "dh")
#: ``SolveOptions.kinematics`` that lets the model choice decide whether a correction is used.
AUTO_KINEMATICS = "auto"
#: What a session may ask for (``--kinematics``): the model choice decides, no correction, or
#: a correction the refinement estimates.
KINEMATICS_CHOICES = (AUTO_KINEMATICS, NO_CORRECTION, *KINEMATICS)


@record
class SolveOptions:
    """How :func:`~handeye_cli.pipeline.solve.solve_observations` solves.

    Attributes
    ----------
    method : closed-form solver: ``daniilidis`` (ours) or an OpenCV method name
        (``tsai``, ``park``, ``horaud``, ``andreff``, ``shah``, ``li``) for comparison.
    keep_all : keep every image (no search for bad poses).
    refine : refine the closed form on the board corners through the whole chain.
    refine_intrinsics : also refine the camera intrinsics: False, ``"focal"`` (fx, fy),
        ``"pinhole"`` (fx, fy, cx, cy) or True (all, with the distortion).
    robot_sigma_mm, robot_sigma_deg : per-axis 1-sigma error of the robot's reported
        poses (the refinement's prior). None: estimated from the data, starting from
        ``DEFAULT_ROBOT_SIGMA_MM`` / ``DEFAULT_ROBOT_SIGMA_DEG`` of :mod:`handeye_cli.pipeline.solve`
        (a UR arm); given: fixed.
    check_conventions : refuse data that fit a common convention mistake far better, and images
        whose board poses fit their own points badly (:func:`~handeye_cli.pipeline.solve.check_board_fits`).
    check_focal_length : test whether the robot motions say the focal length is off
        (beyond ``FOCAL_SIGNIFICANCE`` sigmas and ``FOCAL_MIN_RELATIVE`` of
        :mod:`handeye_cli.pipeline.solve`); if so, refine fx, fy and warn. False also keeps the
        intrinsics out of the model choice.
    seed : seed of the robust search.
    choose_model : when nothing above chose the model explicitly and the intrinsics come
        from a camera file, choose it by held-out prediction
        (:mod:`handeye_cli.pipeline.model_choice`): the camera file as is, fx and fy,
        the pinhole, the lens model refined, or the closed form unrefined. The focal
        check then does not run (the choice includes refining fx, fy).
    working_point_cam_m : (3,) the point of the error budget
        (:class:`~handeye_cli.core.model.CalibrationResult` ``budget``), camera frame,
        metres, in front of the camera (z > 0); None: the board's mean position over the
        session's images (the working distance).
    fixed : a translation component given by the user (:class:`~handeye_cli.core.low_dof.FixedComponent`,
        or its text as the command line takes it: ``"z=112.5+-0.5"``, millimetres),
        needed when every robot rotation is about one axis (a SCARA): the closed form takes
        it and the refinement has it as a prior of its sigma. None: the motions must determine X.
    kinematics : None (the robot poses as given), a correction of :data:`KINEMATICS`, or
        ``"auto"``; all but None need ``robot_model`` and ``joint_angles_rad``. With
        ``"joint-offsets"`` the refinement also estimates the robot model's joint zero
        offsets (prior 1-sigma :data:`~handeye_cli.pipeline.solve.JOINT_OFFSET_PRIOR_DEG`) that the
        data can tell apart (:func:`~handeye_cli.pipeline.solve.kinematic_terms`: all but the first
        and the last joint's); a correction named is an explicit choice (no model choice runs).
        ``"auto"``: the model choice decides by held-out prediction between no correction and each of :data:`KINEMATICS`
        (:func:`handeye_cli.pipeline.model_choice.choose_kinematics`), after choosing the
        intrinsics without correction as it does without ``kinematics``.
    robot_model : the kinematic model the poses came from (``gripper2base = robot_model.tcp2base(q)``).
    joint_angles_rad : image name -> (6,) its joint angles, radians, base joint first
        (robot.csv's joint columns), for every image the solve uses.
    refine_start : where the refinement's iterations start (:class:`~handeye_cli.core.refine.RefineStart`,
        its robot corrections those of the images solved, after the bad-pose search), None: at
        the closed form. The optimum is the same (to the refinement's stopping test); the
        closed form is still what the refinement must beat. The model choice's exact folds
        start from the solve on all the images (:func:`handeye_cli.pipeline.model_choice.held_out_errors`).
    """

    method: str = "daniilidis"
    keep_all: bool = False
    refine: bool = True
    refine_intrinsics: bool | str = False
    robot_sigma_mm: float | None = None
    robot_sigma_deg: float | None = None
    check_conventions: bool = True
    check_focal_length: bool = True
    seed: int = 0
    choose_model: bool = True
    working_point_cam_m: tuple[float, float, float] | None = None
    fixed: low_dof.FixedComponent | str | None = None
    kinematics: str | None = None
    robot_model: RobotModel | None = None
    joint_angles_rad: Mapping[str, Array] | None = None
    refine_start: RefineStart | None = None

    def check_given_noise(self) -> None:
        """Refuse a given robot noise that is no robot's: not a positive number, or beyond
        :data:`~handeye_cli.core.limits.MAX_ROBOT_SIGMA_M` (100 mm) or
        :data:`~handeye_cli.core.limits.MAX_ROBOT_SIGMA_RAD` (10 degrees) per axis.

        Called where a caller's options enter (:func:`handeye_cli.pipeline.solve.solve_observations`),
        not at construction: the model choice's folds fix the noise levels a solve estimated,
        whatever the data made of them.

        Raises
        ------
        UsageError
            Naming the keyword, the value and the bound.
        """
        for name, most, unit, typical in (
            ("robot_sigma_mm", MAX_ROBOT_SIGMA_M * 1000.0, "millimetres", "0.01-5 mm"),
            ("robot_sigma_deg", math.degrees(MAX_ROBOT_SIGMA_RAD), "degrees", "0.001-0.1 degree"),
        ):
            value = getattr(self, name)
            if value is not None and noise_problem(value, most) is not None:
                raise UsageError(f"{option(name, value)} is not a robot pose noise: give a positive number of "
                                 f"{unit}, at most {most:g} (a robot's reported pose is off by {typical} per axis)")

    def __post_init__(self) -> None:
        """Refuse settings of the wrong kind where they are made (:class:`UsageError`, naming the keyword)."""
        from handeye_cli.core.low_dof import FixedComponent
        from handeye_cli.core.refine import INTRINSICS_MODES

        mode = self.refine_intrinsics
        if not isinstance(mode, bool) and not (isinstance(mode, str) and mode in INTRINSICS_MODES):
            raise UsageError(f"{option('refine_intrinsics', mode)} is not a set of intrinsics to refine: give False, "
                             f"True or one of {', '.join(map(repr, INTRINSICS_MODES))}")
        if not is_whole_number(self.seed) or self.seed < 0:
            raise UsageError(f"{option('seed', self.seed)} is not a seed: give a whole number >= 0")
        if isinstance(self.fixed, str):  # the command line's form, "z=112.5+-0.5" (mm)
            object.__setattr__(self, "fixed", FixedComponent.parse(self.fixed))
        elif self.fixed is not None and not isinstance(self.fixed, FixedComponent):
            raise UsageError(f"{option('fixed', self.fixed)} is not a fixed component: give a FixedComponent or "
                             "its text, e.g. 'z=112.5+-0.5' (mm)")
        if self.kinematics is None:
            return
        if self.kinematics not in (*KINEMATICS, AUTO_KINEMATICS):
            raise UsageError(f"unknown kinematic correction {self.kinematics!r}: one of "
                             f"{', '.join((*KINEMATICS, AUTO_KINEMATICS))}")
        if self.robot_model is None or self.joint_angles_rad is None:
            what = ("the choice of a kinematic correction" if self.kinematics == AUTO_KINEMATICS
                    else f"the {self.kinematics} correction")
            raise UsageError(f"{what} needs the robot's kinematic model and the joint "
                             "angles of every image (robot.csv's joint columns)")
