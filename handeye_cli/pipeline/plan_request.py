"""What ``handeye plan`` is asked: :class:`PlanRequest` and its parts, each checked when it is made.

:func:`handeye_cli.pipeline.plan.plan_capture` takes a :class:`PlanRequest`; the command
line builds each part from one group of options (:mod:`handeye_cli.app.plan`). Lengths
are metres and angles radians; the command line converts its mm and degrees. No OpenCV
here, so that ``handeye plan --help`` starts fast.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import plan as core_plan
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.kinematics import RobotModel
from handeye_cli.core.low_dof import FixedComponent
from handeye_cli.core.model import MIN_POSES, SETUPS, TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.core.plan import DEFAULT_DWELL_S, MOVES, PlanConstraints, PlanNoise
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Most stations a plan makes.
MAX_STATIONS = 200


def _pose_or_none(pose: Array | None, name: str) -> Array | None:
    if pose is None:
        return None
    v = np.asarray(pose, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise UsageError(f"{option(name)} must be 6 finite numbers x, y, z, rx, ry, rz (metres, rotation vector in "
                         f"radians), got {np.asarray(pose).ravel().tolist()}")
    return v


@record
class PlanInputs:
    """What is known of the cell before the plan: the setup, the board, the camera, and two of
    the rough answer, the board pose and an image taken at the start pose (the third follows).

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    board_file, camera_file : the board and the camera (the camera file must give the image size).
    cam2gripper, cam2base : (6,) the rough answer of eye-in-hand / eye-to-hand (x, y, z metres,
        rotation vector radians), or None; only the setup's own may be given.
    target2base, target2gripper : (6,) the board pose of eye-in-hand / eye-to-hand, or None.
    image : an image taken at the start pose, or None.
    fixed : a translation component the user knows, with its 1-sigma (the z of the rough
        answer or of the board pose, measured), or None. The prediction adds its information;
        a 4-axis arm's motions leave the z open, so its plan takes a default sigma without
        one (:func:`handeye_cli.core.plan.four_axis_prior`).

    Raises
    ------
    UsageError
        An unknown setup, the other setup's pose, a pose that is not 6 finite numbers, or
        not exactly two of the rough answer, the board pose and the image.
    """

    setup: str
    board_file: Path
    camera_file: Path
    cam2gripper: Array | None = None
    cam2base: Array | None = None
    target2base: Array | None = None
    target2gripper: Array | None = None
    image: Path | None = None
    fixed: FixedComponent | None = None

    def __post_init__(self) -> None:
        if self.setup not in SETUPS:
            raise UsageError(f"{option('setup')} must be eye-in-hand or eye-to-hand, got {self.setup!r}")
        for name in ("cam2gripper", "cam2base", "target2base", "target2gripper"):
            object.__setattr__(self, name, _pose_or_none(getattr(self, name), name))
        for kind, names in (("answer", TRANSFORM_NAMES), ("board pose", TARGET_NAMES)):
            mine = names[self.setup]
            for other_setup, other in names.items():
                if other_setup != self.setup and getattr(self, other) is not None:
                    raise UsageError(f"{self.setup}: the {kind} is {mine}: give {option(mine)} ({option(other)} is "
                                     f"for {other_setup})")
        given = sum(v is not None for v in (self.cam2hand_pose, self.target2world_pose, self.image))
        if given != 2:
            raise UsageError(
                f"{self.setup}: give two of {option(TRANSFORM_NAMES[self.setup])} (the rough answer), "
                f"{option(TARGET_NAMES[self.setup])} (the board pose) and {option('image')} (taken at the start "
                f"pose): the third follows from them ({given} given)"
            )

    @property
    def cam2hand_pose(self) -> Array | None:
        """(6,) the rough answer of this setup (``cam2gripper`` or ``cam2base``), or None."""
        return self.cam2gripper if self.setup == "eye-in-hand" else self.cam2base

    @property
    def target2world_pose(self) -> Array | None:
        """(6,) the board pose of this setup (``target2base`` or ``target2gripper``), or None."""
        return self.target2base if self.setup == "eye-in-hand" else self.target2gripper


@record
class PlanSearch:
    """How the stations are chosen.

    Attributes
    ----------
    stations : how many to plan, from :data:`~handeye_cli.pipeline.solve.MIN_POSES` to :data:`MAX_STATIONS`.
    lever_m : the score's lever arm, metres, or None for the camera-board distance at the start.
    seed : seed of the candidate draw (the same seed, the same plan).
    """

    stations: int = core_plan.DEFAULT_STATIONS
    lever_m: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not MIN_POSES <= self.stations <= MAX_STATIONS:
            raise UsageError(f"{option('stations')} must be from {MIN_POSES} to {MAX_STATIONS}, got {self.stations}")
        if self.lever_m is not None and not (math.isfinite(self.lever_m) and self.lever_m > 0):
            raise UsageError(f"{option('lever_m')} must be a positive number of metres, got {self.lever_m:g}")
        if self.seed < 0:
            raise UsageError(f"{option('seed')} must be 0 or more, got {self.seed}")


@record
class PlanOutputs:
    """The files a plan writes.

    Attributes
    ----------
    out : where to write plan.yaml.
    urscript : where to write the URScript program, or None; ``move`` (``movel`` or
        ``movej``) and ``dwell_s`` (seconds still at each station) its moves.
    preview_dir : where to render each station's view (``<k>.png``), or None.
    """

    out: Path = Path("plan.yaml")
    urscript: Path | None = None
    move: str = "movel"
    dwell_s: float = DEFAULT_DWELL_S
    preview_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.move not in MOVES:
            raise UsageError(f"{option('move')} must be one of {', '.join(MOVES)}, got {self.move!r}")
        if not (math.isfinite(self.dwell_s) and self.dwell_s > 0):
            raise UsageError(f"{option('dwell_s')} must be a positive number of seconds, got {self.dwell_s:g}")


@record(eq=False)
class PlanKinematicsRequest:
    """A kinematic correction the plan is for (``handeye plan --kinematics``).

    Attributes
    ----------
    kind : the correction the solve will estimate: a key of
        :data:`handeye_cli.core.plan.KINEMATIC_PARAMETER_SETS` (``"joint-offsets"``, ``"dh"``).
    robot_model : the arm's kinematic model (its TCP is the plan's TCP).
    start_joints_rad : (n,) joint angles near the start's configuration (radians), or None
        for :data:`handeye_cli.pipeline.plan.REFERENCE_JOINTS_RAD`: the start pose's joint
        angles are found from them, and every station's from the start's.

    Raises
    ------
    UsageError
        A kind the planner has no parameters for, the DH correction for a model without DH
        parameters (a URDF, as the solve refuses it), or start joints that are not the
        model's count of finite numbers.
    """

    kind: str
    robot_model: RobotModel
    start_joints_rad: Array | None = None

    def __post_init__(self) -> None:
        if self.kind not in core_plan.KINEMATIC_PARAMETER_SETS:
            raise UsageError(f"the plan knows the parameters of the {', '.join(core_plan.KINEMATIC_PARAMETER_SETS)} "
                             f"correction, not of {self.kind!r}: check {option('kinematics')}")
        if self.kind == "dh" and self.robot_model.dh is None:
            raise UsageError(f"the robot model {self.robot_model.name} has no DH parameters (a URDF chain): the dh "
                             "correction needs a DH model (a preset or a UR calibration file); a URDF's is the "
                             "joint-offsets one")
        if self.start_joints_rad is not None:
            q = np.asarray(self.start_joints_rad, dtype=float)
            if q.shape != (self.robot_model.joint_count,) or not np.all(np.isfinite(q)):
                raise UsageError(f"the start joint angles must be {self.robot_model.joint_count} finite numbers "
                                 f"(radians), got {q.ravel().tolist()}: check {option('start_joints_rad')}")
            object.__setattr__(self, "start_joints_rad", q)


@record
class PlanRequest:
    """What ``handeye plan`` was asked, in SI units, each part checked when it is made.

    Attributes
    ----------
    start_tcp_pose : (6,) the TCP pose at the start (gripper2base: metres, rotation vector
        radians), or None until :func:`handeye_cli.capture.planned.plan_on_robot` reads it.
    inputs : the setup, board, camera and what is known of the cell.
    constraints : what every station must satisfy; ``distance_m`` None for a range from the
        camera and the board; its ``border_m`` is set to the printed board's margin
        (:data:`handeye_cli.pipeline.simulate.PRINT_MARGIN_M`).
    noise : the noise the prediction assumes.
    search : how many stations, the score's lever arm, the seed.
    outputs : the files to write.
    station_chain : the robot's own check of the chosen stations as it would move through
        them, ``gripper2base`` (N, 4, 4) -> :class:`StationChain` (``handeye plan
        --check-on-robot``: the order of the moves, then the controller's safety limits,
        inverse kinematics and joint moves of each from the one before, as ``handeye
        capture-plan`` checks them); the plan takes that order, and refused stations are replaced.
    kinematics : the kinematic correction the stations are chosen for too, or None.

    Raises
    ------
    UsageError
        A start pose that is not 6 finite numbers, or outside the workspace box.
    """

    start_tcp_pose: Array | None
    inputs: PlanInputs
    constraints: PlanConstraints = field(default_factory=PlanConstraints)
    noise: PlanNoise = field(default_factory=PlanNoise)
    search: PlanSearch = field(default_factory=PlanSearch)
    outputs: PlanOutputs = field(default_factory=PlanOutputs)
    station_chain: Callable[[Array], StationChain] | None = None
    kinematics: PlanKinematicsRequest | None = None

    def __post_init__(self) -> None:
        if self.kinematics is not None and self.constraints.robot_dof != 6:
            raise UsageError(f"the kinematic plan is for a 6-axis arm's model: plan it with "
                             f"{option('robot_dof', 6)}")
        start = _pose_or_none(self.start_tcp_pose, "start_tcp_pose")
        object.__setattr__(self, "start_tcp_pose", start)
        box = self.constraints.workspace_m
        if start is not None and box is not None and (np.any(start[:3] < box[:3]) or np.any(start[:3] > box[3:])):
            raise UsageError(f"the start pose's position is outside {option('workspace_m')}: check the box (base "
                             "frame, metres)")


@record
class StationChain:
    """A robot's verdict on a plan's stations as it would move through them.

    Attributes
    ----------
    order : (N,) the order to move through them: indices into the stations it was given.
    refused : (N,) per station in that order, the kind of refusal (``"a configuration
        flip"``, ``"out of reach"``, ...), or None when it passed.
    """

    order: list[int]
    refused: list[str | None]
