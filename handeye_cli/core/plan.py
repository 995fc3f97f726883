"""Planned capture: robot stations chosen for the most accurate hand-eye result (numpy only).

Before the arm moves, what is known is the TCP's start pose ``gripper2base_start``, a
rough hand-eye transform ``X`` (``cam2gripper`` eye-in-hand, ``cam2base`` eye-to-hand),
the board pose ``T = target2world`` (``target2base`` eye-in-hand, ``target2gripper``
eye-to-hand), the camera and the board. A station is a board pose in the camera frame,
``target2cam``; the chain of docs/conventions.md gives the TCP pose that produces it::

    hand2world   = T @ inv(X @ target2cam)
    gripper2base = hand2world (eye-in-hand), inv(hand2world) (eye-to-hand)

The plan, step by step:

1. **Candidates** (:func:`sample_target2cam`, :func:`generate_candidates`). The camera is
   placed around the board: its optical axis aims at a point near the board centre
   (offsets of 10% of the board's size, 1-sigma), from a distance ``d ~ U(distance_m)``,
   tilted from the board normal by ``t`` with ``cos t ~ U(cos t_max, 1)`` (uniform over
   the spherical cap) at a uniform azimuth. Its orientation is the start orientation
   turned by the smallest rotation that takes the start's optical axis onto the new one,
   then rolled about the optical axis by ``U(-r_max, r_max)``, ``r_max`` the largest
   rotation from the start: a rotation of the camera about the board, not a fixed pattern.
   A candidate is kept when every constraint of :class:`PlanConstraints` holds
   (:func:`station_figures`, :meth:`StationFigures.violations`).
   A 4-axis arm (``robot_dof`` 4: a SCARA) reaches x, y, z and a yaw about base z only:
   its candidates (:func:`sample_four_axis_target2cam`) are TCP poses ``Rz(yaw) R0`` with
   ``R0`` the start orientation whose tool z is put on base z (:func:`four_axis_orientation`),
   the yaw ``U(-r_max, r_max)``, the position such that the optical axis passes through a
   point near the board centre (as above) at a distance ``d ~ U(distance_m)``.
2. **Prediction** (:func:`station_information`, :func:`predicted_sigma`). Each candidate's
   corners are projected exactly (no rendering);
   :func:`handeye_cli.core.refine.image_information` gives what that image adds to the
   information on (X, T), its own robot pose correction eliminated (the Schur complement
   of the refinement's normal equations) under the stated corner noise and robot noise.
   The robot corrections are per image, so the information of a set of stations is the
   sum of theirs, and the marginal covariance of X is the X block of its inverse: the
   1-sigma ``handeye solve`` states for such data (``uncertainty.transform``). The
   intrinsics count as exact, as the solve takes a camera file's. The rotations of a
   4-axis arm are all about base z, so its stations carry no information on the z of
   X's translation (:mod:`handeye_cli.core.low_dof`: the gauge moving X along k and the
   board along w); the user gives it to the solve with a 1-sigma, and the prediction adds
   that value's information (:func:`prior_information`, the prior the refinement takes):
   the z's predicted 1-sigma is then that sigma. Without it the z is NaN
   (:func:`predicted_sigma`), never a small number out of round-off.
3. **Score** (:func:`score_m`): ``sqrt(mean(sigma_t^2) + L^2 mean(sigma_r^2))``, metres,
   with ``sigma_t`` the translation sigmas (m), ``sigma_r`` the rotation sigmas (rad) and
   ``L`` the lever arm (default: the camera-board distance at the start pose). A rotation
   error ``e`` moves a point the camera sees at distance ``L`` by ``L e``, so the score is
   the RMS per-axis error of such a point: 1 mm of translation sigma weighs as much as
   ``1 / L`` mrad (at L = 0.5 m, 0.115 deg) of rotation sigma. It is the square root of a
   weighted trace of the covariance (A-optimal design).
4. **Selection** (:func:`select_stations`). Greedy: each step adds the candidate that
   lowers the score most (a weak prior, :data:`PRIOR_RELATIVE`, makes the first two
   steps' information invertible); then exchange (Fedorov's algorithm): every chosen
   station is swapped for the candidate that lowers the score most, sweep after sweep,
   until no swap helps. Last, the chosen set is put in capture order: its best three
   stations first (every triple tried), then each next one the one that lowers the score
   most, so that an operator who stops after k stations has (close to) the best k of the
   plan; ``sigma_by_stations`` (after 3, 4, ..., N) is that sequence.
   It never rises: information only adds. Every two stations, and every station and the
   start, differ by at least :data:`MIN_MOTION_DEG` or :data:`MIN_MOTION_MM`, the
   defaults of ``handeye capture --auto --min-motion``, so that the capture takes each.
5. **Order for the arm** (when a robot checks the plan: :func:`arm_order`,
   :func:`plan_in_order`). The stations' joint angles near the start's give the order
   whose moveJ take the least time (:func:`move_times_s`: a move lasts as long as its
   leading joint's, at the moves' speed and acceleration), on an open path from the
   arm's present joints: greedy nearest neighbour in joint space, then 2-opt and Or-opt
   moves while one shortens the path, each station's joints turned by whole turns to lie
   nearest the station before (:func:`joints_near`, as the controller's inverse
   kinematics near them returns them). That keeps the arm on its configuration, puts a
   station that needs a flip at one end of the path, and keeps the moves short; the
   predicted 1-sigma after 3, 4, ..., N stations is recomputed for that order.

:func:`easy_handeye_stations` is the fixed pattern of easy_handeye's automatic movements,
the baseline the plan is measured against (benchmarks/plan.py).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import field, replace

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import Metavar, UsageError, option
from handeye_cli.core.geometry import (
    check_transform,
    invert_transform,
    rotation_angle,
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_from_pose_rotvec,
)
from handeye_cli.core.kinematics import RobotModel, dh_identifiability, dh_parameter_label, inverse_kinematics
from handeye_cli.core.limits import MAX_PIXEL_SIGMA_PX, MAX_ROBOT_SIGMA_M, MAX_ROBOT_SIGMA_RAD, noise_problem
from handeye_cli.core.low_dof import DEFAULT_FIXED_SIGMA_M, FixedComponent, fixed_prior
from handeye_cli.core.model import SETUPS
from handeye_cli.core.projection import full_distortion, project_camera_points, radial_factor
from handeye_cli.core.records import record
from handeye_cli.core.refine import RefineProblem, covariance_in_destination_frames, image_information

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Stations of a plan unless asked otherwise (easy_handeye's automatic movements make 17).
DEFAULT_STATIONS = 17
#: Largest distance of the TCP from its start position, metres.
DEFAULT_MAX_TRAVEL_M = 0.25
#: Largest rotation of the TCP from its start orientation, degrees.
DEFAULT_MAX_ROTATION_DEG = 90.0
#: Largest angle between the camera's optical axis and the board normal, degrees.
DEFAULT_MAX_TILT_DEG = 45.0
#: Smallest fraction of the image the board's corners span.
DEFAULT_MIN_FILL = 0.10
#: The board's outline stays this far inside the image edges, pixels.
DEFAULT_MARGIN_PX = 25.0
#: Stations differ from each other and from the start by at least this rotation or this
#: translation: ``handeye capture --auto``'s default ``--min-motion 5,25``.
MIN_MOTION_DEG = 5.0
MIN_MOTION_MM = 25.0
#: Noise assumed for the prediction unless told: corners per coordinate, robot per axis.
DEFAULT_PIXEL_SIGMA = 0.1
DEFAULT_ROBOT_SIGMA_MM = 0.1
DEFAULT_ROBOT_SIGMA_DEG = 0.01
#: Candidates to choose from. The score of 17 stations for the simulator's rigs (mean of 3
#: seeds) with 400 / 800 / 1600 / 3200 candidates: eye-in-hand 0.113 / 0.108 / 0.105 / 0.103 mm,
#: eye-to-hand 0.061 / 0.059 / 0.057 / 0.055 mm, in 0.4 / 0.8 / 1.8 / 4.7 s (2 cores).
DEFAULT_CANDIDATES = 800
#: Weak prior of the selection's first steps: this fraction of the candidates' mean
#: information on each parameter.
PRIOR_RELATIVE = 1e-9
#: A station whose board shows fewer corners than this in view gives no information.
MIN_CORNERS = 6
#: The capture order starts with the best three stations of the plan, found among all
#: triples when the plan has at most this many stations (9880 triples), else greedily.
MAX_ORDER_SEARCH = 40
#: The names of the constraints, in the order the checks run (see :class:`PlanConstraints`).
CONSTRAINTS = ("in_view", "distance", "tilt", "fill", "travel", "rotation", "workspace", "min_motion")
#: Physical bounds of a TCP pose (gripper2base) read from a plan or sent to an arm: its
#: position at most this far from the base origin, metres (the longest UR arms, the UR20
#: and UR30, reach 1.75 m; a tool adds some tens of centimetres)...
MAX_TCP_DISTANCE_M = 3.0
#: ...and its rotation vector no longer than this, radians (UR poses have angles in
#: [0, pi]; an equivalent one written with one more turn stays below 2 pi).
MAX_ROTVEC_NORM_RAD = 2.0 * math.pi
#: How far a station read from a plan file may exceed the plan's own travel, rotation and
#: workspace limits (:class:`StationLimits`): a plan rounded to 4 decimals (0.1 mm,
#: 0.006 deg) by hand still passes, a station edited by centimetres does not.
LIMIT_TOLERANCE_MM = 1.0
LIMIT_TOLERANCE_DEG = 0.1

#: Largest tilt of a plan's stations against the board normal, degrees: beyond it the
#: corners are too foreshortened to find.
MAX_TILT_DEG = 85.0

#: UR joints turn within +-2 pi (+-360 deg): the range of every joint angle sent or planned.
MAX_JOINT_ANGLE_RAD = 2.0 * math.pi
#: The order for the arm (:func:`arm_order`) is searched among stations up to this many
#: (17 take 0.1 s, 40 about 3 s); beyond, it is the nearest neighbour order.
MAX_ARM_ORDER_SEARCH = 40
#: Or-opt moves stretches of up to this many stations; the search takes at most this many
#: improving moves, each shortening the path by more than this, seconds.
OR_OPT_LONGEST = 3
MAX_ARM_ORDER_STEPS = 1000
ARM_ORDER_GAIN_S = 1e-6

#: How the URScript program moves: linear in tool space (movel, metres) or in joint space
#: (movej to a pose, radians of the joints).
MOVES = ("movel", "movej")
#: Seconds the program holds still at each station unless told (``handeye capture --auto``
#: waits ``--settle`` seconds, 1 by default, before it takes a sample).
DEFAULT_DWELL_S = 3.0

#: The robots a plan is for: 6 axes (any orientation), or 4 (x, y, z and a yaw about base z,
#: the tool z kept along base z: a SCARA or a 4-axis palletiser).
ROBOT_DOFS = (4, 6)
#: A 4-axis plan's start pose has its tool z within this of base z (up or down), degrees;
#: the stations keep it exactly on base z.
MAX_FOUR_AXIS_START_TILT_DEG = 1.0
#: A component whose variance has a part along a direction the information does not
#: determine (an eigenvalue below this fraction of the largest, diagonal scaled) is NaN.
NULL_EIGENVALUE_RELATIVE = 1e-12

#: A kinematic plan names the stations its correction needs: the fewest at which every
#: kinematic parameter's predicted 1-sigma is below this fraction of its prior 1-sigma (the
#: data, not the prior, then pin it down). With the solve's 0.5 deg prior on a joint offset
#: that is 0.05 deg, the smallest offset error of an uncalibrated UR (issue 30); at 0.3 the
#: first three stations of a plan already pass.
KINEMATIC_FRACTION = 0.1
#: A candidate whose joint Jacobian (TCP motion in metres and radians per radian of each
#: joint) has a singular value below this is near a singularity and dropped: a UR5e's
#: smallest is 0.2-0.4 in the middle of its reach, and 0.002-0.004 with its wrist or its
#: elbow 0.1 deg from straight.
MIN_JOINT_SINGULAR_VALUE = 0.02
#: The count of stations a kinematic correction needs is searched up to this many.
MAX_KINEMATIC_STATIONS = 200
#: The candidates' joint angles: damped least squares on all at once for at most this many
#: steps (of at most :data:`IK_MAX_STEP_RAD` per joint) to within :data:`IK_START_TOLERANCE`
#: (metres and radians), then :func:`~handeye_cli.core.kinematics.inverse_kinematics` from there.
IK_MAX_ITERATIONS = 100
IK_MAX_STEP_RAD = 0.2
IK_START_TOLERANCE = 1e-6
IK_DAMPING = 1e-4

_BATCH = 2000
_EDGE_SAMPLES = 8


def _check_limit(value: float, most: float, what: str, keyword: str, unit: str) -> None:
    """Refuse a largest ``what`` (in SI) that is not in (0, ``most``], shown in ``unit`` (mm or deg)."""
    if not (math.isfinite(value) and 0 < value <= most):
        shown = (lambda v: v * 1000.0) if unit == "mm" else math.degrees
        raise UsageError(f"the largest {what} must be more than 0 and at most {shown(most):g} {unit}, got "
                         f"{shown(value):g} {unit}: check {option(keyword)}")


def pose_problem(pose_rotvec: Array) -> str | None:
    """Why a UR pose cannot be a TCP pose of an arm (not finite, too far, over-long rotation vector), or None.

    Parameters
    ----------
    pose_rotvec : (6,) x, y, z (metres) and a rotation vector (radians), base frame.
    """
    pose = np.asarray(pose_rotvec, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        return "is not 6 finite numbers"
    distance = _length(pose[:3])
    if distance > MAX_TCP_DISTANCE_M:
        return (f"lies {distance:.3g} m from the base, more than the {MAX_TCP_DISTANCE_M:g} m any arm reaches "
                "(positions are metres)")
    angle = _length(pose[3:])
    if angle > MAX_ROTVEC_NORM_RAD + 1e-9:
        return (f"has a rotation vector of {angle:.3g} rad, more than 2 pi (a rotation vector's length is "
                "its angle in radians)")
    return None


def _length(vector: Array) -> float:
    """Euclidean length of finite numbers, without overflow (1e308 stays 1.7e308, not inf)."""
    scale = float(np.max(np.abs(vector)))
    return 0.0 if scale == 0.0 else scale * float(np.linalg.norm(vector / scale))


def _travel_and_rotation(gripper2base: Array, gripper2base_start: Array) -> tuple[Array, Array]:
    """(M,) distance (m) and rotation angle (rad) of TCP poses (M, 4, 4) from the start pose (4, 4)."""
    g = np.asarray(gripper2base, dtype=float).reshape(-1, 4, 4)
    travel = np.linalg.norm(g[:, :3, 3] - gripper2base_start[:3, 3], axis=1)
    rotation = np.asarray(rotation_angle(np.swapaxes(g[:, :3, :3], 1, 2) @ gripper2base_start[:3, :3]), dtype=float)
    return travel, rotation.reshape(len(g))


def _outside_box(positions_m: Array, workspace_m: tuple[float, ...] | None, margin_m: float = 0.0) -> BoolArray:
    """(M,) True where a position (M, 3) is outside the box (x_min, ..., z_max) grown by ``margin_m``."""
    p = np.asarray(positions_m, dtype=float).reshape(-1, 3)
    if workspace_m is None:
        return np.zeros(len(p), dtype=bool)
    box = np.asarray(workspace_m, dtype=float)
    return np.any((p < box[:3] - margin_m) | (p > box[3:] + margin_m), axis=1)


@record
class StationLimits:
    """The limits every station of a plan keeps, checkable without the camera: the constraints
    ``travel``, ``rotation`` and ``workspace`` of :class:`PlanConstraints`.

    Attributes
    ----------
    max_travel_m : largest distance of the TCP from its start position, metres.
    max_rotation_rad : largest rotation of the TCP from its start orientation, radians.
    workspace_m : ``(x_min, y_min, z_min, x_max, y_max, z_max)`` box of the base frame, metres, or None.
    """

    max_travel_m: float
    max_rotation_rad: float
    workspace_m: tuple[float, float, float, float, float, float] | None = None

    def problems(self, gripper2base_start: Array, gripper2base: Array,
                 tolerance_m: float = LIMIT_TOLERANCE_MM / 1000.0,
                 tolerance_rad: float = math.radians(LIMIT_TOLERANCE_DEG)) -> list[str | None]:
        """Per TCP pose (M, 4, 4), how it breaks the limits (beyond the tolerances), or None.

        Parameters
        ----------
        gripper2base_start : (4, 4) the start pose the travel and rotation are measured from.
        gripper2base : (M, 4, 4) the stations, TCP in the base frame.
        """
        g = np.asarray(gripper2base, dtype=float).reshape(-1, 4, 4)
        travel, rotation = _travel_and_rotation(g, gripper2base_start)
        outside = _outside_box(g[:, :3, 3], self.workspace_m, tolerance_m)
        out: list[str | None] = []
        for k in range(len(g)):
            if travel[k] > self.max_travel_m + tolerance_m:
                out.append(f"{travel[k] * 1000:.0f} mm from the start, beyond the plan's max_travel_mm "
                           f"{self.max_travel_m * 1000:g}")
            elif rotation[k] > self.max_rotation_rad + tolerance_rad:
                out.append(f"turned {math.degrees(rotation[k]):.1f} deg from the start, beyond the plan's "
                           f"max_rotation_deg {math.degrees(self.max_rotation_rad):g}")
            elif outside[k]:
                x, y, z = g[k, :3, 3]
                out.append(f"at ({x:.3f}, {y:.3f}, {z:.3f}) m, outside the plan's workspace_m box")
            else:
                out.append(None)
        return out


@record
class PlanConstraints:
    """What every station must satisfy; the names in :data:`CONSTRAINTS` refer to these.

    Attributes
    ----------
    distance_m : (min, max) distance from the camera's optical centre to the board centre,
        metres (``distance``), or None until :func:`default_distance_range` gives one from the
        camera and board (``handeye_cli.pipeline.plan.plan_capture`` does).
    max_tilt_rad : largest angle between the optical axis and the board normal (``tilt``),
        at most :data:`MAX_TILT_DEG`.
    min_fill : smallest fraction of the image the board's corners span (``fill``).
    max_travel_m : largest distance of the TCP from its start position (``travel``).
    max_rotation_rad : largest rotation of the TCP from its start orientation (``rotation``).
    workspace_m : ``(x_min, y_min, z_min, x_max, y_max, z_max)``, the box of the base frame
        the TCP stays in, metres, or None (``workspace``).
    margin_px : the board's outline stays this far inside the image edges (``in_view``).
    border_m : a border around the board's squares that must be in view too, metres.
    min_motion_rad, min_motion_m : every station at least this rotation or this
        translation away from every other and from the start (``min_motion``).
    robot_dof : the arm's axes, one of :data:`ROBOT_DOFS`: 6 (stations of any orientation)
        or 4 (x, y, z and a yaw about base z: the stations keep the tool z along base z).
    """

    distance_m: tuple[float, float] | None = None
    max_tilt_rad: float = math.radians(DEFAULT_MAX_TILT_DEG)
    min_fill: float = DEFAULT_MIN_FILL
    max_travel_m: float = DEFAULT_MAX_TRAVEL_M
    max_rotation_rad: float = math.radians(DEFAULT_MAX_ROTATION_DEG)
    workspace_m: tuple[float, float, float, float, float, float] | None = None
    margin_px: float = DEFAULT_MARGIN_PX
    border_m: float = 0.0
    min_motion_rad: float = math.radians(MIN_MOTION_DEG)
    min_motion_m: float = MIN_MOTION_MM / 1000.0
    robot_dof: int = 6

    def __post_init__(self) -> None:
        """Refuse limits no station can meet (:class:`UsageError`, naming the keyword)."""
        if isinstance(self.robot_dof, bool) or self.robot_dof not in ROBOT_DOFS:
            raise UsageError(f"the robot's axes must be 4 (x, y, z and a yaw about base z: a SCARA) or 6, got "
                             f"{self.robot_dof!r}: check {option('robot_dof')}")
        if self.distance_m is not None:
            lo, hi = (float(v) for v in self.distance_m)
            if not (math.isfinite(hi) and 0 < lo < hi):
                raise UsageError(f"the camera-board distance must be (min, max) with 0 < min < max metres, got "
                                 f"{lo:g}, {hi:g}: check {option('distance_m')}")
        _check_limit(self.max_tilt_rad, math.radians(MAX_TILT_DEG), "tilt against the board normal",
                     "max_tilt_rad", "deg")
        if not (math.isfinite(self.min_fill) and 0 <= self.min_fill <= 1):
            raise UsageError(f"the board's fill of the image must be from 0 to 1, got {self.min_fill:g}: check "
                             f"{option('min_fill')}")
        _check_limit(self.max_travel_m, 2 * MAX_TCP_DISTANCE_M, "travel from the start", "max_travel_m", "mm")
        _check_limit(self.max_rotation_rad, math.pi, "rotation from the start", "max_rotation_rad", "deg")
        if self.workspace_m is not None:
            box = np.asarray(self.workspace_m, dtype=float)
            if box.shape != (6,) or not np.all(np.isfinite(box)) or not np.all(box[:3] < box[3:]):
                raise UsageError("the workspace box must be x_min, y_min, z_min, x_max, y_max, z_max (base frame, "
                                 f"metres) with each min below its max, got {', '.join(f'{v:g}' for v in box.ravel())}"
                                 f": check {option('workspace_m')}")

    @property
    def distance_range(self) -> tuple[float, float]:
        """``distance_m``, which must be set by now (:func:`default_distance_range` gives one)."""
        if self.distance_m is None:
            raise ValueError("no camera-board distance range: give distance_m (default_distance_range gives one)")
        return float(self.distance_m[0]), float(self.distance_m[1])

    @property
    def limits(self) -> StationLimits:
        """The travel, rotation and workspace limits (what a plan file's reader checks again)."""
        return StationLimits(self.max_travel_m, self.max_rotation_rad, self.workspace_m)


@record
class PlanNoise:
    """Noise the prediction assumes.

    Attributes
    ----------
    pixel_sigma : corner noise, pixels per coordinate.
    robot_sigma_m, robot_sigma_rad : robot pose noise per axis of the TCP frame, metres and radians.
    """

    pixel_sigma: float = DEFAULT_PIXEL_SIGMA
    robot_sigma_m: float = DEFAULT_ROBOT_SIGMA_MM / 1000.0
    robot_sigma_rad: float = math.radians(DEFAULT_ROBOT_SIGMA_DEG)

    def __post_init__(self) -> None:
        """Refuse a noise that is not a positive number within the physical limits of
        :mod:`handeye_cli.core.limits` (:class:`UsageError`, naming the keyword)."""
        for name, most, unit in (("pixel_sigma", MAX_PIXEL_SIGMA_PX, "px"), ("robot_sigma_m", MAX_ROBOT_SIGMA_M, "m"),
                                 ("robot_sigma_rad", MAX_ROBOT_SIGMA_RAD, "rad")):
            value = getattr(self, name)
            problem = noise_problem(value, most)
            shown = f"{value:g}" if problem == "beyond" else repr(value)
            if problem == "not positive":
                raise UsageError(f"the noise the prediction assumes must be a positive number, got {name} {shown}: "
                                 f"check {option(name)}")
            if problem == "beyond":
                raise UsageError(f"the noise the prediction assumes is beyond any robot cell's, got {name} {shown} "
                                 f"(at most {most:.4g} {unit}): check {option(name)}")


@record
class PlanSetup:
    """The cell as it is known before the plan.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    gripper2base_start : (4, 4) the TCP pose in the base frame at the start.
    cam2hand : (4, 4) the (rough) answer, ``cam2gripper`` or ``cam2base``.
    target2world : (4, 4) the board pose, ``target2base`` or ``target2gripper``.
    board : the target.
    camera : the intrinsics; ``image_size`` must be known.
    """

    setup: str
    gripper2base_start: Array
    cam2hand: Array
    target2world: Array
    board: Board
    camera: CameraIntrinsics

    def __post_init__(self) -> None:
        if self.setup not in SETUPS:
            raise ValueError(f"Expected setup eye-in-hand or eye-to-hand, got {self.setup!r}")
        for name in ("gripper2base_start", "cam2hand", "target2world"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        if self.camera.image_size is None:
            raise ValueError("the camera's image size is needed to plan stations")

    @property
    def image_size(self) -> tuple[int, int]:
        assert self.camera.image_size is not None  # checked in __post_init__
        return self.camera.image_size

    def gripper2base(self, target2cam: Array) -> Array:
        """TCP poses (..., 4, 4) in the base frame at which the camera sees the board at ``target2cam``."""
        hand2world = self.target2world @ invert_transform(self.cam2hand @ np.asarray(target2cam, dtype=float))
        return hand2world if self.setup == "eye-in-hand" else invert_transform(hand2world)

    def target2cam(self, gripper2base: Array) -> Array:
        """Board poses (..., 4, 4) in the camera frame with the TCP at ``gripper2base``."""
        g = np.asarray(gripper2base, dtype=float)
        hand2world = g if self.setup == "eye-in-hand" else invert_transform(g)
        return invert_transform(hand2world @ self.cam2hand) @ self.target2world

    @property
    def target2cam_start(self) -> Array:
        return self.target2cam(self.gripper2base_start)

    @property
    def board_centre(self) -> Array:
        """(3,) the board centre in the target frame, metres."""
        w, h = self.board.size_m
        return np.array([w / 2.0, h / 2.0, 0.0])


@record
class StationFigures:
    """How each of M stations sees the board and how far it is from the start.

    Attributes
    ----------
    distance_m : (M,) optical centre to board centre, metres.
    tilt_rad : (M,) angle between the optical axis and the board normal.
    fill : (M,) fraction of the image the board's corners span (the area of the polygon of
        the outermost corners, as :func:`handeye_cli.core.coverage.board_fill` gives for
        the corners' convex hull).
    in_view : (M,) the board's outline (with the border) in front of the camera, facing it,
        inside the image by the margin, and where the lens model is monotonic.
    tcp_position_m : (M, 3) the TCP's position in the base frame.
    travel_m : (M,) distance of the TCP from its start position.
    rotation_rad : (M,) rotation of the TCP from its start orientation.
    """

    distance_m: Array
    tilt_rad: Array
    fill: Array
    in_view: BoolArray
    tcp_position_m: Array
    travel_m: Array
    rotation_rad: Array

    def violations(self, constraints: PlanConstraints) -> dict[str, BoolArray]:
        """Per name of :data:`CONSTRAINTS`, (M,) True where the station breaks it.

        ``min_motion`` here is the distance from the start only (stations from each other:
        :func:`too_close`).
        """
        c = constraints
        lo, hi = c.distance_range
        outside = _outside_box(self.tcp_position_m, c.workspace_m)
        return {
            "in_view": ~self.in_view,
            "distance": (self.distance_m < lo) | (self.distance_m > hi),
            "tilt": self.tilt_rad > c.max_tilt_rad,
            "fill": self.fill < c.min_fill,
            "travel": self.travel_m > c.max_travel_m,
            "rotation": self.rotation_rad > c.max_rotation_rad,
            "workspace": outside,
            "min_motion": (self.rotation_rad < c.min_motion_rad) & (self.travel_m < c.min_motion_m),
        }


@record
class Candidates:
    """Stations that meet every constraint, and what was tried to find them.

    Attributes
    ----------
    target2cam, gripper2base : (C, 4, 4) the board in the camera frame, the TCP in the base frame.
    figures : their :class:`StationFigures`.
    tried : random stations drawn.
    violated : constraint name -> how many of those tried break it.
    only_violated : constraint name -> how many break it and nothing else (relaxing it
        alone would have admitted them).
    joints_rad : (C, n) each candidate's joint angles (:func:`with_joint_angles`), or None.
    dropped : why candidates were dropped after the constraints (``"out of reach"``,
        ``"near a singularity"``) -> how many.
    """

    target2cam: Array
    gripper2base: Array
    figures: StationFigures
    tried: int
    violated: dict[str, int]
    only_violated: dict[str, int]
    joints_rad: Array | None = None
    dropped: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.target2cam)

    def subset(self, keep: BoolArray) -> Candidates:
        """The candidates where ``keep`` (C,) is True (the counts of what was tried stay)."""
        f = self.figures
        figures = StationFigures(f.distance_m[keep], f.tilt_rad[keep], f.fill[keep], f.in_view[keep],
                                 f.tcp_position_m[keep], f.travel_m[keep], f.rotation_rad[keep])
        return Candidates(self.target2cam[keep], self.gripper2base[keep], figures, self.tried, dict(self.violated),
                          dict(self.only_violated), None if self.joints_rad is None else self.joints_rad[keep],
                          dict(self.dropped))

    def most_limiting(self) -> str:
        """The constraint whose relaxing would admit the most stations (a name of :data:`CONSTRAINTS`)."""
        if any(self.only_violated.values()):
            return max(CONSTRAINTS, key=lambda k: self.only_violated[k])
        return max(CONSTRAINTS, key=lambda k: self.violated[k])


@record
class Plan:
    """N stations in capture order and the accuracy predicted for them.

    Attributes
    ----------
    plan_setup, constraints, noise : what the plan was made for.
    lever_m : lever arm of the score, metres (see :func:`score_m`).
    gripper2base : (N, 4, 4) the stations' TCP poses in the base frame.
    target2cam : (N, 4, 4) the board in the camera frame at each.
    figures : the stations' :class:`StationFigures`.
    sigma : (6,) predicted 1-sigma of the answer from all N stations: translation (m) per
        axis of its destination frame, rotation (rad) about the axes of its source frame
        (as ``uncertainty.transform`` of the result file).
    sigma_by_stations : (N - 2, 6) the same after the first 3, 4, ..., N stations.
    score_by_stations : (N - 2,) :func:`score_m` of those, metres.
    candidates, tried : candidates chosen from, random stations drawn to find them.
    violated : constraint name -> how many of the stations drawn broke it.
    fixed : the component given with a 1-sigma whose information the prediction adds
        (:func:`prior_information`; needed for a 4-axis arm), or None.
    fixed_assumed : True when ``fixed`` is not the user's but :func:`four_axis_prior`'s
        default (its sigma :data:`~handeye_cli.core.low_dof.DEFAULT_FIXED_SIGMA_M`, no value).
    kinematic : the prediction for a kinematic correction estimated with (X, T), or None.
    """

    plan_setup: PlanSetup
    constraints: PlanConstraints
    noise: PlanNoise
    lever_m: float
    gripper2base: Array
    target2cam: Array
    figures: StationFigures
    sigma: Array
    sigma_by_stations: Array
    score_by_stations: Array
    candidates: int
    tried: int
    violated: dict[str, int] = field(default_factory=dict)
    fixed: FixedComponent | None = None
    fixed_assumed: bool = False
    kinematic: KinematicPlan | None = None


def _joint_offset_jacobians(model: RobotModel, joints_rad: Array) -> Array:
    """(M, 6, n - 2): the TCP motion per radian of the zero offsets of joints 2 .. n - 1.

    The parameters ``handeye solve --kinematics joint-offsets`` estimates: the first and the
    last joint's offsets are left out, the unknowns (X, T) take them up
    (:func:`handeye_cli.pipeline.solve.kinematic_terms`).
    """
    return model.joint_offset_jacobian(np.asarray(joints_rad, dtype=float).reshape(-1, model.joint_count))[:, :, 1:-1]


def _joint_offset_names(model: RobotModel) -> list[str]:
    """``joint2_offset_rad`` ... ``joint<n-1>_offset_rad``: the joint offsets the correction estimates."""
    return [f"joint{k + 1}_offset_rad" for k in range(1, model.joint_count - 1)]


def _dh_jacobians(model: RobotModel, joints_rad: Array) -> Array:
    """(M, 6, P): the TCP motion per radian or metre of the DH parameters the correction estimates.

    The columns of :meth:`~handeye_cli.core.kinematics.RobotModel.dh_jacobian` that
    :func:`~handeye_cli.core.kinematics.dh_identifiability` finds hand-eye data can tell
    apart from the unknowns (for a UR 16 of the 24), as ``handeye solve --kinematics dh``
    estimates them (:func:`handeye_cli.pipeline.solve.kinematic_terms`).
    """
    q = np.asarray(joints_rad, dtype=float).reshape(-1, model.joint_count)
    return model.dh_jacobian(q)[:, :, list(dh_identifiability(model).estimated)]


def _dh_names(model: RobotModel) -> list[str]:
    """``dh_theta_2_rad``, ``dh_d_2_m`` ...: the estimated DH parameters (the solve's labels), SI units."""
    labels = [dh_parameter_label(k) for k in dh_identifiability(model).estimated]
    return [f"dh_{label}_{'rad' if label.startswith(('theta', 'alpha')) else 'm'}" for label in labels]


@record
class KinematicParameterSet:
    """The parameters a kinematic correction estimates, for a robot model.

    Attributes
    ----------
    jacobians : (model, joint angles (M, n) radians) -> (M, 6, P) the TCP motion in its own
        frame (metres, radians) per unit of each parameter.
    names : model -> the P parameters' names, each ending in its unit (``_rad`` an angle,
        ``_m`` a length).
    """

    jacobians: Callable[[RobotModel, Array], Array]
    names: Callable[[RobotModel], list[str]]


#: The kinematic corrections a plan can be made for: the kind -> its parameters
#: (:meth:`PlanKinematics.jacobians`, :attr:`PlanKinematics.parameter_names`).
KINEMATIC_PARAMETER_SETS: dict[str, KinematicParameterSet] = {
    "joint-offsets": KinematicParameterSet(_joint_offset_jacobians, _joint_offset_names),
    "dh": KinematicParameterSet(_dh_jacobians, _dh_names),
}
#: The units of the parameters' names (their last part): the angles and the lengths.
KINEMATIC_UNITS = ("rad", "m")


def parameter_unit(name: str) -> str:
    """The unit of a kinematic parameter named by :class:`KinematicParameterSet` (``"rad"`` or ``"m"``)."""
    unit = name.rsplit("_", 1)[-1]
    if unit not in KINEMATIC_UNITS:
        raise ValueError(f"Expected a parameter name ending in _rad or _m, got {name!r}")
    return unit


@record(eq=False)
class PlanKinematics:
    """The kinematic correction a plan is made for: its kind, the arm's model, its priors.

    Attributes
    ----------
    kind : a key of :data:`KINEMATIC_PARAMETER_SETS` (``"joint-offsets"``, ``"dh"``).
    model : the arm's kinematic model; its TCP is the plan's TCP (``tcp2base(q)`` is
        ``gripper2base``).
    start_joints_rad : (n,) the joint angles at the start pose, radians: every station's
        joint angles are found from them (:func:`with_joint_angles`).
    prior_sigma : (P,) the prior 1-sigma of each parameter the correction estimates, in its
        unit (radians for an angle, metres for a length: :attr:`parameter_units`), as the solve takes it.
    fraction : the correction needs the stations at which every parameter's predicted
        1-sigma is below ``fraction * prior_sigma`` (:data:`KINEMATIC_FRACTION`).
    """

    kind: str
    model: RobotModel
    start_joints_rad: Array
    prior_sigma: Array
    fraction: float = KINEMATIC_FRACTION

    def __post_init__(self) -> None:
        if self.kind not in KINEMATIC_PARAMETER_SETS:
            raise ValueError(f"Expected a kinematic correction of {', '.join(KINEMATIC_PARAMETER_SETS)}, got "
                             f"{self.kind!r}")
        q = np.asarray(self.start_joints_rad, dtype=float)
        if q.shape != (self.model.joint_count,) or not np.all(np.isfinite(q)):
            raise ValueError(f"Expected {self.model.joint_count} finite start joint angles, got {q.tolist()}")
        object.__setattr__(self, "start_joints_rad", q)
        p = self.jacobians(q[None]).shape[2]
        sigma = np.asarray(self.prior_sigma, dtype=float)
        if sigma.shape != (p,) or not np.all(sigma > 0):
            raise ValueError(f"Expected {p} positive prior sigmas, got {sigma.tolist()}")
        object.__setattr__(self, "prior_sigma", sigma)
        if not 0 < self.fraction < 1:
            raise ValueError(f"Expected a fraction of the prior in (0, 1), got {self.fraction}")

    def jacobians(self, joints_rad: Array) -> Array:
        """(M, 6, P) the TCP motion in its own frame per unit of each parameter, at joint angles (M, n)."""
        return KINEMATIC_PARAMETER_SETS[self.kind].jacobians(self.model, joints_rad)

    @property
    def parameter_names(self) -> list[str]:
        """The estimated parameters' names with their units (``joint2_offset_rad`` ..., ``dh_theta_2_rad``,
        ``dh_d_2_m`` ...)."""
        return KINEMATIC_PARAMETER_SETS[self.kind].names(self.model)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        """(P,) each parameter's unit: ``"rad"`` (an angle) or ``"m"`` (a length)."""
        return tuple(parameter_unit(name) for name in self.parameter_names)

    @property
    def prior_information(self) -> Array:
        """(P, P) the information of the priors: ``diag(1 / prior_sigma^2)``."""
        return np.diag(1.0 / self.prior_sigma**2)


@record(eq=False)
class KinematicPlan:
    """What a plan predicts of a kinematic correction estimated with (X, T).

    Attributes
    ----------
    kinematics : what the correction is (kind, model, priors).
    joints_rad : (N, n) the joint angles of each station, radians, in the plan's order.
    sigma : (P,) predicted 1-sigma of each parameter from all N stations, its unit.
    sigma_by_stations : (N - 2, P) the same after the first 3, 4, ..., N stations.
    stations_needed : the fewest stations (the plan's first k, or beyond N more chosen the
        same way from the candidates) at which every parameter's predicted 1-sigma is below
        ``kinematics.fraction`` of its prior; None when not even ``searched`` get there.
    searched : the most stations the count was searched up to (:data:`MAX_KINEMATIC_STATIONS`,
        or all the candidates, when not even all of them at once get there).
    dropped : why candidates were dropped (``"out of reach"``, ``"near a singularity"``) -> how many.
    """

    kinematics: PlanKinematics
    joints_rad: Array
    sigma: Array
    sigma_by_stations: Array
    stations_needed: int | None
    searched: int
    dropped: dict[str, int]


def with_joint_angles(candidates: Candidates, kinematics: PlanKinematics) -> Candidates:
    """The candidates the arm reaches away from singularities, each with its joint angles.

    Each candidate's joint angles are :func:`~handeye_cli.core.kinematics.inverse_kinematics`
    of its ``gripper2base`` from ``kinematics.start_joints_rad`` (the start's configuration
    kept, as the controller's inverse kinematics near the present joints gives them). A
    candidate is dropped when that fails or needs a joint beyond +-:data:`MAX_JOINT_ANGLE_RAD`
    (``"out of reach"``), or when its joint Jacobian has a
    singular value below :data:`MIN_JOINT_SINGULAR_VALUE` (``"near a singularity"``).

    Returns
    -------
    Candidates : those kept, with ``joints_rad`` (C', n) and ``dropped`` counting the others.
    """
    model = kinematics.model
    joints = np.zeros((len(candidates), model.joint_count))
    near = _joint_angles_near(model, candidates.gripper2base, kinematics.start_joints_rad)
    reason: list[str | None] = []
    for k, g2b in enumerate(candidates.gripper2base):
        q = None if np.any(np.isnan(near[k])) else inverse_kinematics(model, g2b, near[k])
        if q is None or np.any(np.abs(q) > MAX_JOINT_ANGLE_RAD):
            reason.append("out of reach")
            continue
        joints[k] = q
        smallest = float(np.linalg.svd(model.joint_offset_jacobian(q), compute_uv=False)[-1])
        reason.append("near a singularity" if smallest < MIN_JOINT_SINGULAR_VALUE else None)
    keep = np.array([why is None for why in reason], dtype=bool)
    dropped = dict(candidates.dropped)
    for why in reason:
        if why is not None:
            dropped[why] = dropped.get(why, 0) + 1
    return replace(candidates.subset(keep), joints_rad=joints[keep], dropped=dropped)


def _joint_angles_near(model: RobotModel, tcp2base: Array, start_joints_rad: Array) -> Array:
    """(C, n) joint angles that put the TCP near each of ``tcp2base`` (C, 4, 4), NaN where none is found.

    All candidates at once: the damped least squares steps of
    :func:`~handeye_cli.core.kinematics.inverse_kinematics` from ``start_joints_rad``,
    stopped within :data:`IK_START_TOLERANCE` (a start that function finishes in a step).
    """
    target = np.asarray(tcp2base, dtype=float).reshape(-1, 4, 4)
    q = np.tile(np.asarray(start_joints_rad, dtype=float), (len(target), 1))
    found = np.zeros(len(target), dtype=bool)
    active = np.arange(len(target))
    for _ in range(IK_MAX_ITERATIONS):
        if len(active) == 0:
            break
        relative = invert_transform(model.tcp2base(q[active])) @ target[active]
        error = np.concatenate([relative[:, :3, 3], rotvec_from_rotation(relative[:, :3, :3])], axis=1)
        close = np.all(np.abs(error) <= IK_START_TOLERANCE, axis=1)
        found[active[close]] = True
        active, error = active[~close], error[~close]
        if len(active) == 0:
            break
        jac = model.joint_offset_jacobian(q[active])  # (A, 6, n): per radian of each joint
        gram = jac @ np.swapaxes(jac, 1, 2) + IK_DAMPING**2 * np.eye(6)
        step = np.einsum("aij,ai->aj", jac, np.linalg.solve(gram, error[:, :, None])[:, :, 0])
        largest = np.max(np.abs(step), axis=1, keepdims=True)
        q[active] += step * np.minimum(1.0, IK_MAX_STEP_RAD / np.maximum(largest, 1e-300))
    q[~found] = np.nan
    return q


# ------------------------------------------------------------------ geometry of a view


def board_outline(size_m: tuple[float, float], border_m: float = 0.0, per_edge: int = _EDGE_SAMPLES) -> Array:
    """Points along the board's outer edge in the target frame, in order round it.

    Parameters
    ----------
    size_m : (width, height) of the board's squares, metres.
    border_m : grow the outline by this much on every side, metres.
    per_edge : points per edge (the corners included once).

    Returns
    -------
    (4 * per_edge, 3) metres, z = 0.
    """
    w, h = size_m
    b = border_m
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    x0, x1, y0, y1 = -b, w + b, -b, h + b
    top = np.stack([x0 + s * (x1 - x0), np.full_like(s, y0)], axis=1)
    right = np.stack([np.full_like(s, x1), y0 + s * (y1 - y0)], axis=1)
    bottom = np.stack([x1 - s * (x1 - x0), np.full_like(s, y1)], axis=1)
    left = np.stack([np.full_like(s, x0), y1 - s * (y1 - y0)], axis=1)
    xy = np.concatenate([top, right, bottom, left])
    return np.c_[xy, np.zeros(len(xy))]


def _corner_ring(board: Board) -> Array:
    """The board's outermost corners (K, 3), in order round the grid (its convex hull)."""
    pts = board.corner_points()
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    nx, ny = len(xs), len(ys)
    grid = pts[np.lexsort((pts[:, 0], pts[:, 1]))].reshape(ny, nx, 3)  # rows by y, then x
    if nx < 2 or ny < 2:
        return grid.reshape(-1, 3)
    # top row left to right, right column down, bottom row right to left, left column up
    return np.concatenate([grid[0, :-1], grid[:-1, -1], grid[-1, :0:-1], grid[:0:-1, 0]])


def _points_cam(target2cam: Array, points: Array) -> Array:
    """(M, K, 3) target-frame points (K, 3) in the camera frames of M poses."""
    return np.einsum("mij,kj->mki", target2cam[:, :3, :3], points) + target2cam[:, None, :3, 3]


def _project(pts: Array, camera: CameraIntrinsics) -> Array:
    """(M, K, 2) pixels of camera-frame points (M, K, 3) with z > 0."""
    m, k, _ = pts.shape
    return project_camera_points(pts.reshape(-1, 3), camera.camera_matrix, camera.dist_coeffs).reshape(m, k, 2)


def _monotonic(pts: Array, camera: CameraIntrinsics) -> BoolArray:
    """(M,) whether the lens model's radial part grows with the radius out to every point.

    Beyond that radius a polynomial lens model folds back: points far outside the field
    of view would land inside the image.
    """
    d14 = full_distortion(camera.dist_coeffs)
    r_max = np.sqrt(np.max((pts[..., 0] ** 2 + pts[..., 1] ** 2) / pts[..., 2] ** 2, axis=1))
    s = np.linspace(0.0, 1.0, 33)[None, :] * r_max[:, None]
    rd = s * radial_factor(s * s, d14)
    return np.all(np.diff(rd, axis=1) > 0, axis=1)


def _polygon_area(uv: Array) -> Array:
    """(M,) area of M polygons (M, K, 2) given in order round them (shoelace)."""
    x, y = uv[..., 0], uv[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - y * np.roll(x, -1, axis=1), axis=1))


def station_figures(plan_setup: PlanSetup, constraints: PlanConstraints, target2cam: Array) -> StationFigures:
    """The figures the constraints are checked on, for M stations.

    Parameters
    ----------
    plan_setup : the cell.
    constraints : for the border and margin of ``in_view``.
    target2cam : (M, 4, 4) board poses in the camera frame.
    """
    ps = plan_setup
    t2c = np.asarray(target2cam, dtype=float).reshape(-1, 4, 4)
    m = len(t2c)
    w, h = ps.image_size
    outline = _points_cam(t2c, board_outline(ps.board.size_m, constraints.border_m))
    front = np.all(outline[..., 2] > 0.05, axis=1)
    centre = t2c[:, :3, :3] @ ps.board_centre + t2c[:, :3, 3]
    distance = np.linalg.norm(centre, axis=1)
    # the board's z (into the board), seen from its front, points away from the camera
    facing = np.einsum("mi,mi->m", t2c[:, :3, 2], centre / np.maximum(distance, 1e-12)[:, None]) >= 0.2
    in_view = front & facing
    fill = np.zeros(m)
    if np.any(in_view):
        idx = np.flatnonzero(in_view)
        ok = _monotonic(outline[idx], ps.camera)
        uv = _project(outline[idx], ps.camera)
        margin = constraints.margin_px
        inside = np.all((uv > margin) & (uv < np.array([w, h], dtype=float) - margin), axis=(1, 2))
        in_view[idx] = ok & inside
        ring = _project(_points_cam(t2c[idx], _corner_ring(ps.board)), ps.camera)
        fill[idx] = np.minimum(_polygon_area(ring) / float(w * h), 1.0)
    tilt = np.arccos(np.clip(t2c[:, 2, 2], -1.0, 1.0))
    g2b = ps.gripper2base(t2c)
    travel, rotation = _travel_and_rotation(g2b, ps.gripper2base_start)
    return StationFigures(distance, tilt, fill, in_view, g2b[:, :3, 3].copy(), travel, rotation)


def default_distance_range(
    board: Board, camera: CameraIntrinsics, min_fill: float = DEFAULT_MIN_FILL, margin_px: float = DEFAULT_MARGIN_PX,
    border_m: float = 0.0,
) -> tuple[float, float]:
    """A camera-board distance range from the field of view and the board's size, metres.

    Looking straight at it, the board (with its border) just fits in the image, inside the
    margin, at the near end, and its corners span ``min_fill`` of the image at the far end
    (pinhole, mean focal length). A tilted board fits only further away; the constraints
    check every station exactly.

    Raises
    ------
    ValueError
        The camera's image size is unknown, or the board would span less than ``min_fill``
        of the image even where it just fits.
    """
    if camera.image_size is None:
        raise ValueError("the camera's image size is needed for a distance range")
    w, h = camera.image_size
    fx, fy = camera.camera_matrix[0, 0], camera.camera_matrix[1, 1]
    bw, bh = board.size_m
    near = max(fx * (bw + 2 * border_m) / max(w - 2 * margin_px, 1.0),
               fy * (bh + 2 * border_m) / max(h - 2 * margin_px, 1.0))
    ring = _corner_ring(board)
    span = (np.ptp(ring[:, 0]) * np.ptp(ring[:, 1])) if len(ring) > 2 else 0.0
    far = math.sqrt(fx * fy * span / (min_fill * w * h)) if min_fill > 0 else 4.0 * near
    if far <= near:
        raise ValueError(
            f"the board's corners span {span * fx * fy / near**2 / (w * h):.0%} of the image where the board just "
            f"fits, less than the minimum fill {min_fill:.0%}"
        )
    return float(near), float(far)


# ------------------------------------------------------------------------- candidates


def _aim_points(plan_setup: PlanSetup, rng: np.random.Generator, count: int) -> Array:
    """(count, 3) points the optical axis aims at, target frame: the board centre offset by 10% of its size."""
    w, h = plan_setup.board.size_m
    return plan_setup.board_centre + np.stack([rng.normal(scale=0.1 * w, size=count),
                                               rng.normal(scale=0.1 * h, size=count), np.zeros(count)], axis=1)


def sample_target2cam(
    plan_setup: PlanSetup, constraints: PlanConstraints, rng: np.random.Generator, count: int
) -> Array:
    """``count`` random board poses in the camera frame (see step 1 of the module docstring).

    Returns
    -------
    (count, 4, 4) ``target2cam``; they still need the constraints checked.
    """
    ps, c = plan_setup, constraints
    w, h = ps.board.size_m
    cam2target0 = invert_transform(ps.target2cam_start)
    r0 = cam2target0[:3, :3]
    z0 = r0[:, 2]
    dist = rng.uniform(*c.distance_range, count)
    cos_t = rng.uniform(math.cos(min(c.max_tilt_rad, math.pi / 2)), 1.0, count)
    sin_t = np.sqrt(1.0 - cos_t**2)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, count)
    # from the aim point to the camera, on the board's front side (its -z)
    direction = np.stack([sin_t * np.cos(azimuth), sin_t * np.sin(azimuth), -cos_t], axis=1)
    eye = _aim_points(ps, rng, count) + dist[:, None] * direction
    z_new = -direction
    axis = np.cross(z0, z_new)
    s = np.linalg.norm(axis, axis=1)
    cos_a = z_new @ z0
    angle = np.arctan2(s, cos_a)
    unit = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], r0[:, 0])  # antiparallel: about x
    r_align = rotation_from_rotvec(unit * angle[:, None])
    roll = rng.uniform(-c.max_rotation_rad, c.max_rotation_rad, count)
    r_roll = rotation_from_rotvec(np.stack([np.zeros(count), np.zeros(count), roll], axis=1))
    cam2target = np.zeros((count, 4, 4))
    cam2target[:, :3, :3] = r_align @ r0 @ r_roll
    cam2target[:, :3, 3] = eye
    cam2target[:, 3, 3] = 1.0
    return invert_transform(cam2target)


def four_axis_orientation(gripper2base_start: Array) -> Array:
    """(3, 3) the start orientation (gripper2base) with its tool z turned exactly onto base z (up or down).

    A 4-axis arm keeps its tool z along base z; its orientations are ``Rz(yaw)`` times this.

    Raises
    ------
    UsageError
        The start's tool z is more than :data:`MAX_FOUR_AXIS_START_TILT_DEG` from base z.
    """
    r0 = check_transform(gripper2base_start, "gripper2base_start")[:3, :3]
    tool_z = r0[:, 2]
    sign = 1.0 if tool_z[2] >= 0 else -1.0
    tilt_rad = math.acos(min(abs(float(tool_z[2])), 1.0))
    if math.degrees(tilt_rad) > MAX_FOUR_AXIS_START_TILT_DEG:
        raise UsageError(
            f"a 4-axis arm keeps its tool z along the base z, but the start pose's is {math.degrees(tilt_rad):.2f} deg "
            f"from it (at most {MAX_FOUR_AXIS_START_TILT_DEG:g}): start with the tool pointing straight down or up, "
            f"or plan for 6 axes ({option('robot_dof', 6)})"
        )
    axis = np.cross(tool_z, [0.0, 0.0, sign])
    s = float(np.linalg.norm(axis))
    align = np.eye(3) if s < 1e-15 else rotation_from_rotvec(axis / s * math.atan2(s, sign * float(tool_z[2])))
    return np.asarray(align @ r0)


def sample_four_axis_target2cam(
    plan_setup: PlanSetup, constraints: PlanConstraints, rng: np.random.Generator, count: int
) -> Array:
    """``count`` random board poses in the camera frame at TCP poses a 4-axis arm reaches (step 1).

    The TCP orientation is ``Rz(yaw) @ R0`` (:func:`four_axis_orientation`, the yaw about
    base z within +-``max_rotation_rad``); its position puts the camera ``d ~ U(distance_m)``
    from a point near the board centre (offsets of 10% of the board's size, 1-sigma) along
    the optical axis. Eye-in-hand the camera moves with the TCP; eye-to-hand the board does.

    Returns
    -------
    (count, 4, 4) ``target2cam``; they still need the constraints checked.
    """
    ps, c = plan_setup, constraints
    r0 = four_axis_orientation(ps.gripper2base_start)
    yaw = rng.uniform(-c.max_rotation_rad, c.max_rotation_rad, count)
    rot = rotation_from_rotvec(np.stack([np.zeros(count), np.zeros(count), yaw], axis=1)) @ r0  # (count, 3, 3)
    dist = rng.uniform(*c.distance_range, count)
    x, t = ps.cam2hand, ps.target2world
    # t: target2base eye-in-hand, target2gripper eye-to-hand
    aim_world = _aim_points(ps, rng, count) @ t[:3, :3].T + t[:3, 3]
    g2b = np.zeros((count, 4, 4))
    g2b[:, :3, :3] = rot
    g2b[:, 3, 3] = 1.0
    if ps.setup == "eye-in-hand":  # the camera at the TCP: its optical centre d back along its axis from the aim
        eye = aim_world - dist[:, None] * (rot @ x[:3, 2])
        g2b[:, :3, 3] = eye - rot @ x[:3, 3]
    else:  # the board on the TCP: its aim point d along the fixed camera's optical axis
        aim_base = x[:3, 3] + dist[:, None] * x[:3, 2]
        g2b[:, :3, 3] = aim_base - np.einsum("mij,mj->mi", rot, aim_world)
    return ps.target2cam(g2b)


def generate_candidates(
    plan_setup: PlanSetup,
    constraints: PlanConstraints,
    rng: np.random.Generator,
    count: int = DEFAULT_CANDIDATES,
    max_tries: int | None = None,
) -> Candidates:
    """Draw stations until ``count`` meet every constraint.

    :func:`sample_target2cam` draws them, or :func:`sample_four_axis_target2cam` for a
    4-axis arm (``constraints.robot_dof`` 4).

    Parameters
    ----------
    max_tries : stop after drawing this many (default ``50 * count``) even with fewer.

    Returns
    -------
    Candidates : those found (possibly fewer than ``count``, or none), with how many of
        those tried broke each constraint.
    """
    limit = max_tries if max_tries is not None else 50 * count
    sample = sample_four_axis_target2cam if constraints.robot_dof == 4 else sample_target2cam
    kept: list[Array] = []
    n_kept = tried = 0
    violated = dict.fromkeys(CONSTRAINTS, 0)
    only = dict.fromkeys(CONSTRAINTS, 0)
    while n_kept < count and tried < limit:
        batch = min(_BATCH, limit - tried)
        t2c = sample(plan_setup, constraints, rng, batch)
        bad = station_figures(plan_setup, constraints, t2c).violations(constraints)
        table = np.array([bad[k] for k in CONSTRAINTS])  # (constraints, batch)
        n_bad = table.sum(axis=0)
        for row, name in enumerate(CONSTRAINTS):
            violated[name] += int(table[row].sum())
            only[name] += int((table[row] & (n_bad == 1)).sum())
        good = t2c[n_bad == 0][: count - n_kept]
        kept.append(good)
        n_kept += len(good)
        tried += batch
    t2c_all = np.concatenate(kept) if kept else np.zeros((0, 4, 4))
    return Candidates(t2c_all, plan_setup.gripper2base(t2c_all), station_figures(plan_setup, constraints, t2c_all),
                      tried, violated, only)


def too_close(gripper2base: Array, min_motion_rad: float, min_motion_m: float) -> BoolArray:
    """(M, M) True where two TCP poses (M, 4, 4) differ by less than both minimum motions (diagonal True)."""
    g = np.asarray(gripper2base, dtype=float)
    t = g[:, :3, 3]
    sq = np.sum(t * t, axis=1)
    dt2 = sq[:, None] + sq[None, :] - 2.0 * t @ t.T
    r = g[:, :3, :3].reshape(len(g), 9)
    # trace(R_a^T R_b) = 1 + 2 cos(angle): below the minimum angle the trace is above this
    trace = r @ r.T
    return (dt2 < min_motion_m**2) & (trace > 1.0 + 2.0 * math.cos(min_motion_rad))


# ------------------------------------------------------------------------- prediction


def station_information(plan_setup: PlanSetup, noise: PlanNoise, target2cam: Array,
                        kinematic_jacobians: Array | None = None) -> Array:
    """What each station adds to the information on (X, T): (M, 12, 12).

    The board's corners are projected exactly through ``target2cam``; corners behind the
    camera or outside the image are left out, and a station with fewer than
    :data:`MIN_CORNERS` in view adds nothing (the board is not found). See
    :func:`handeye_cli.core.refine.image_information`; parameters (dX, dT) are right
    perturbations of ``plan_setup.cam2hand`` and ``plan_setup.target2world``.
    With ``kinematic_jacobians`` (M, 6, P) (:meth:`PlanKinematics.jacobians` at the
    stations' joint angles) the information is on (X, T, p), (M, 12 + P, 12 + P): the
    kinematic parameters p move each station's TCP by ``J_i p`` as in the refinement, their
    prior not included (:meth:`PlanKinematics.prior_information`, added once).
    """
    ps = plan_setup
    t2c = np.asarray(target2cam, dtype=float).reshape(-1, 4, 4)
    pts = ps.board.corner_points()
    w, h = ps.image_size
    cam_pts = _points_cam(t2c, pts)
    objs, uvs, keep = [], [], []
    for i in range(len(t2c)):
        front = cam_pts[i, :, 2] > 0.05
        uv = np.full((len(pts), 2), -1.0)
        if np.any(front):
            uv[front] = project_camera_points(cam_pts[i, front], ps.camera.camera_matrix, ps.camera.dist_coeffs)
        seen = front & np.all((uv >= 0) & (uv <= np.array([w - 1, h - 1], dtype=float)), axis=1)
        if seen.sum() >= MIN_CORNERS:
            objs.append(pts[seen])
            uvs.append(uv[seen])
            keep.append(i)
    kin = None if kinematic_jacobians is None else np.asarray(kinematic_jacobians, dtype=float).reshape(len(t2c), 6, -1)
    size = 12 if kin is None else 12 + kin.shape[2]
    out = np.zeros((len(t2c), size, size))
    if keep:
        problem = RefineProblem(ps.setup, ps.gripper2base(t2c[keep]), objs, uvs, ps.camera.camera_matrix,
                                ps.camera.dist_coeffs, kinematic_jacobians=None if kin is None else kin[keep])
        out[keep] = image_information(problem, ps.cam2hand, ps.target2world, noise.pixel_sigma,
                                      noise.robot_sigma_m, noise.robot_sigma_rad)
    return out


def predicted_sigma(plan_setup: PlanSetup, information: Array) -> Array:
    """(6,) predicted 1-sigma of X from the summed information (12, 12) of a set of stations.

    See :func:`predicted_sigmas`, of which these are the first six.
    """
    return predicted_sigmas(plan_setup, information)[:6]


def predicted_sigmas(plan_setup: PlanSetup, information: Array) -> Array:
    """(G,) predicted 1-sigma of every parameter from the summed information (G, G), G = 12 + P.

    (X (6), T (6), the kinematic parameters (P)); X and T as below, the kinematic
    parameters in their units.

    Translation (m) per axis of X's destination frame, rotation (rad) about the axes of
    its source frame, as ``RefineResult.x_sigma``; NaN where the stations do not determine
    a component: its variance has a part along a direction of (X, T) the information
    leaves open (an eigenvalue of the diagonal-scaled information below
    :data:`NULL_EIGENVALUE_RELATIVE` of the largest), such as the z of a 4-axis arm's X
    without a prior (:func:`prior_information`). The covariance of the rest is the
    inverse on the determined directions.
    """
    info = np.asarray(information, dtype=float)
    if info.ndim != 2 or info.shape[0] != info.shape[1] or info.shape[0] < 12 or not np.all(np.isfinite(info)):
        return np.full(max(12, info.shape[0] if info.ndim else 0), np.nan)
    info = 0.5 * (info + info.T)
    diag = np.diag(info)
    scale = np.where(diag > 0, np.sqrt(np.maximum(diag, 0.0)), 1.0)
    eigval, eigvec = np.linalg.eigh(info / np.outer(scale, scale))
    null = eigval <= NULL_EIGENVALUE_RELATIVE * max(float(eigval[-1]), 1e-300)
    kept = eigvec[:, ~null]
    cov = (kept / eigval[~null]) @ kept.T / np.outer(scale, scale)
    cov = covariance_in_destination_frames(cov, plan_setup.cam2hand, plan_setup.target2world)
    var = np.diag(cov).copy()
    # the components as rows over the scaled parameters: one along an open direction is undetermined
    to_dest = np.eye(len(info)) / scale
    to_dest[:3, :3] = plan_setup.cam2hand[:3, :3] / scale[:3]
    to_dest[6:9, 6:9] = plan_setup.target2world[:3, :3] / scale[6:9]
    along_null = np.linalg.norm(to_dest @ eigvec[:, null], axis=1)
    var[along_null > 1e-6 * np.linalg.norm(to_dest, axis=1)] = np.nan
    var[~(var > 0)] = np.nan
    return np.sqrt(var)


def prior_information(plan_setup: PlanSetup, fixed: FixedComponent | None) -> Array:
    """(12, 12) the information a component given with a 1-sigma adds on (dX, dT), zero without one.

    The refinement's prior on it (:func:`handeye_cli.core.low_dof.fixed_prior`) at the plan's
    (X, T): ``J^T J`` of its whitened Jacobian (1, 12), right perturbations.
    """
    prior = fixed_prior(fixed)
    if prior is None:
        return np.zeros((12, 12))
    _, jac = prior(plan_setup.cam2hand, plan_setup.target2world)
    return np.asarray(jac.T @ jac)


def four_axis_prior(plan_setup: PlanSetup, fixed: FixedComponent | None) -> tuple[FixedComponent, bool]:
    """The component a 4-axis arm's motions leave open, as the prediction takes it, and whether it is assumed.

    A 4-axis arm turns about base z only: the z of X's translation (cam2gripper in the
    gripper frame, cam2base in the base frame) or of the board pose's is what the user
    gives the solve (:mod:`handeye_cli.core.low_dof`). Without one given, the z of X with
    the sigma :data:`~handeye_cli.core.low_dof.DEFAULT_FIXED_SIGMA_M` (a measurement by
    hand), its value the rough answer's (the prediction does not use it).

    Returns
    -------
    fixed : the component with its sigma.
    assumed : True when ``fixed`` was None.

    Raises
    ------
    UsageError
        ``fixed`` is an x or y: a 4-axis arm's motions determine those, not its z.
    """
    if fixed is None:
        return FixedComponent("z", float(plan_setup.cam2hand[2, 3]), DEFAULT_FIXED_SIGMA_M), True
    if fixed.key[-1] != "z":
        raise UsageError(
            f"a 4-axis arm's motions leave the z of the translation open, not its {fixed.key[-1]}: fix z or board_z "
            f"({option('fixed', Metavar('z=VALUE_MM+-SIGMA_MM'))})"
        )
    return fixed, False


def score_m(sigma: Array, lever_m: float) -> float:
    """The plan's score of a 1-sigma (6,) of X: ``sqrt(mean(sigma_t^2) + lever^2 mean(sigma_r^2))``, metres."""
    s = np.asarray(sigma, dtype=float)
    return float(math.sqrt(np.mean(s[:3] ** 2) + lever_m**2 * np.mean(s[3:6] ** 2)))


def _weighted_traces(base: Array, information: Array, weights: Array) -> Array:
    """(E,) ``sum_j weights_j inv(base + information_e)_jj`` over the parameters (G,) weighted."""
    try:
        cov = np.linalg.inv(base[None] + information)
    except np.linalg.LinAlgError:  # one singular sum among them: one at a time
        cov = np.array([np.linalg.pinv(base + s) for s in information])
    return np.einsum("eii,i->e", cov, weights)


def score_weights(lever_m: float, kinematic_units: Sequence[str] = ()) -> Array:
    """(12 + P,) the weights of the parameters' variances in the score (:func:`score_m`).

    X's translations 1, its rotations ``lever_m^2``, T's 0; each kinematic parameter by its
    unit (``kinematic_units``, :attr:`PlanKinematics.parameter_units`): an angle (``"rad"``:
    a joint offset, a DH theta or alpha) ``lever_m^2``, as a rotation of X (its error turns
    what the camera sees at the lever arm as much); a length (``"m"``: a DH d or a) 1, as a
    translation of X (its error moves it as much).
    """
    if not set(kinematic_units) <= set(KINEMATIC_UNITS):
        raise ValueError(f"Expected units of {', '.join(KINEMATIC_UNITS)}, got {list(kinematic_units)}")
    kinematic = [lever_m**2 if unit == "rad" else 1.0 for unit in kinematic_units]
    return np.r_[np.ones(3), np.full(3, lever_m**2), np.zeros(6), np.array(kinematic, dtype=float)]


def _greedy_order(information: Array, pool: list[int], n: int, prior: Array, weights: Array,
                  close: BoolArray | None, first: list[int] | None = None) -> list[int]:
    """Up to ``n`` of ``pool``, each the one that lowers the weighted trace most, after ``first``."""
    chosen: list[int] = list(first or [])
    total = prior + information[chosen].sum(axis=0)
    free = np.zeros(len(information), dtype=bool)
    free[pool] = True
    free[chosen] = False
    for _ in range(n - len(chosen)):
        idx = np.flatnonzero(free)
        if len(idx) == 0:
            break
        best = int(idx[np.argmin(_weighted_traces(total, information[idx], weights))])
        chosen.append(best)
        total = total + information[best]
        free[best] = False
        if close is not None:
            free &= ~close[best]
    return chosen


def _weak_prior(information: Array, prior: Array | None) -> Array:
    """``prior`` plus :data:`PRIOR_RELATIVE` of the candidates' (C, G, G) mean information on each parameter."""
    scale = np.maximum(np.mean(np.diagonal(information, axis1=1, axis2=2), axis=0), 1e-300)
    return np.diag(PRIOR_RELATIVE * scale) + (0.0 if prior is None else np.asarray(prior, dtype=float))


def select_stations(
    information: Array, n: int, lever_m: float, close: BoolArray | None = None, sweeps: int = 10,
    prior: Array | None = None, kinematic_units: Sequence[str] = (),
) -> NDArray[np.int64]:
    """Choose ``n`` of C stations that minimise the score, in the order to capture them.

    Greedy, then exchange, then the capture order: the best three, then greedy (step 4
    of the module docstring).

    Parameters
    ----------
    information : (C, G, G) per station, from :func:`station_information` (G = 12, or 12 + P
        with kinematic parameters, whose variances the score then weighs too: :func:`score_weights`).
    n : stations to choose.
    lever_m : lever arm of the score (:func:`score_m`).
    close : (C, C) True for pairs too close to both be chosen (:func:`too_close`), or None.
    sweeps : most exchange sweeps.
    prior : (G, G) information known besides the stations' (:func:`prior_information`), or None.
    kinematic_units : (P,) the unit of each kinematic parameter (``"rad"``, ``"m"``:
        :attr:`PlanKinematics.parameter_units`), which sets its weight in the score.

    Returns
    -------
    (k,) indices into the candidates, k = n unless the separation leaves fewer.

    Raises
    ------
    ValueError
        Fewer than ``n`` candidates; not one unit per kinematic parameter.
    """
    info = np.asarray(information, dtype=float)
    if len(info) < n:
        raise ValueError(f"Expected at least {n} candidate stations, got {len(info)}")
    size = info.shape[1] if info.ndim == 3 else 12
    if len(kinematic_units) != size - 12:
        raise ValueError(f"Expected the units of {size - 12} kinematic parameters, got {list(kinematic_units)}")
    weights = score_weights(lever_m, kinematic_units)
    prior = _weak_prior(info, prior)
    chosen = _greedy_order(info, list(range(len(info))), n, prior, weights, close)
    total = prior + info[chosen].sum(axis=0)
    current = float(_weighted_traces(total, np.zeros((1, size, size)), weights)[0])
    for _ in range(sweeps):
        swapped = False
        for j in range(len(chosen)):
            others = chosen[:j] + chosen[j + 1:]
            base = total - info[chosen[j]]
            free = np.ones(len(info), dtype=bool)
            free[others] = False
            if close is not None and others:
                free &= ~np.any(close[others], axis=0)
            idx = np.flatnonzero(free)
            traces = _weighted_traces(base, info[idx], weights)
            best = int(np.argmin(traces))
            if traces[best] < current * (1.0 - 1e-9) and idx[best] != chosen[j]:
                chosen[j] = int(idx[best])
                total = base + info[chosen[j]]
                current = float(traces[best])
                swapped = True
        if not swapped:
            break
    # the capture order: the best three of the set first (every triple tried when there are
    # few), then each next station the one that lowers the score most
    first = None
    if 3 <= len(chosen) <= MAX_ORDER_SEARCH:
        triples = np.array(list(itertools.combinations(chosen, 3)))
        first = [int(i) for i in triples[np.argmin(_weighted_traces(prior, info[triples].sum(axis=1), weights))]]
    return np.array(_greedy_order(info, chosen, len(chosen), prior, weights, None, first), dtype=np.int64)


def sigma_by_stations(plan_setup: PlanSetup, information: Array, first: int = 3, prior: Array | None = None
                      ) -> Array:
    """(N - first + 1, 6) predicted 1-sigma of X after the first k = first, ..., N stations (in order).

    ``prior`` : (12, 12) information added to every sum (:func:`prior_information`), or None.
    """
    return sigmas_by_stations(plan_setup, information, first, prior)[:, :6]


def sigmas_by_stations(plan_setup: PlanSetup, information: Array, first: int = 3, prior: Array | None = None
                       ) -> Array:
    """(N - first + 1, G) :func:`predicted_sigmas` after the first k = first, ..., N stations (G, G each)."""
    cumulative = np.cumsum(np.asarray(information, dtype=float), axis=0)
    if prior is not None:
        cumulative = cumulative + prior
    return np.array([predicted_sigmas(plan_setup, cumulative[k - 1]) for k in range(first, len(information) + 1)]
                    ).reshape(-1, np.shape(information)[1] if np.ndim(information) == 3 else 12)


def plan_stations(
    plan_setup: PlanSetup,
    constraints: PlanConstraints,
    noise: PlanNoise,
    candidates: Candidates,
    n: int,
    lever_m: float | None = None,
    fixed: FixedComponent | None = None,
    fixed_assumed: bool = False,
    kinematics: PlanKinematics | None = None,
) -> Plan:
    """Choose ``n`` stations among ``candidates`` for the lowest predicted error (steps 2-4).

    Parameters
    ----------
    lever_m : the score's lever arm; None: the camera-board distance at the start pose.
    fixed : a component the solve will be given with its 1-sigma (:func:`prior_information`;
        a 4-axis arm's z, :func:`four_axis_prior`), or None; ``fixed_assumed`` as in :class:`Plan`.
    kinematics : a kinematic correction the solve will estimate with (X, T), or None. The
        candidates must then have their joint angles (:func:`with_joint_angles`); each
        station's information includes the correction's parameters (their Jacobians at its
        joint angles, their priors added once), the score weighs their variances too
        (:func:`score_weights`), so the stations spread the joints; the plan's
        ``kinematic`` holds the prediction and the stations the correction needs.

    Raises
    ------
    ValueError
        Fewer than ``n`` candidates, or fewer than ``n`` of them far enough apart
        (``min_motion``); ``kinematics`` with candidates without joint angles.
    """
    ps = plan_setup
    if lever_m is None:
        lever_m = float(np.linalg.norm(ps.target2cam_start[:3, :3] @ ps.board_centre + ps.target2cam_start[:3, 3]))
    kin_jac = None
    if kinematics is not None:
        if candidates.joints_rad is None:
            raise ValueError("the candidates have no joint angles: with_joint_angles gives them")
        kin_jac = kinematics.jacobians(candidates.joints_rad)
    info = station_information(ps, noise, candidates.target2cam, kin_jac)
    prior = _full_prior(ps, fixed, kinematics)
    close = too_close(candidates.gripper2base, constraints.min_motion_rad, constraints.min_motion_m)
    units = () if kinematics is None else kinematics.parameter_units
    order = select_stations(info, n, lever_m, close, prior=prior, kinematic_units=units)
    if len(order) < n:
        raise ValueError(
            f"only {len(order)} candidate stations differ by at least {math.degrees(constraints.min_motion_rad):g} deg "
            f"or {constraints.min_motion_m * 1000:g} mm, {n} are needed"
        )
    t2c = candidates.target2cam[order]
    by_all, scores = _predictions(ps, info[order], lever_m, prior)
    by_k = by_all[:, :6]
    kinematic = None
    if kinematics is not None:
        assert candidates.joints_rad is not None  # checked above
        needed, searched = _stations_needed(kinematics, by_all[:, 12:])
        if needed is None:
            needed, searched = _stations_needed_beyond(ps, kinematics, info, [int(k) for k in order], close, prior,
                                                       score_weights(lever_m, units))
        kinematic = KinematicPlan(kinematics, candidates.joints_rad[order], by_all[-1, 12:], by_all[:, 12:], needed,
                                  searched, dict(candidates.dropped))
    return Plan(
        plan_setup=ps,
        constraints=constraints,
        noise=noise,
        lever_m=float(lever_m),
        gripper2base=candidates.gripper2base[order],
        target2cam=t2c,
        figures=station_figures(ps, constraints, t2c),
        sigma=by_k[-1],
        sigma_by_stations=by_k,
        score_by_stations=scores,
        candidates=len(candidates),
        tried=candidates.tried,
        violated=dict(candidates.violated),
        fixed=fixed,
        fixed_assumed=fixed_assumed,
        kinematic=kinematic,
    )


def _full_prior(plan_setup: PlanSetup, fixed: FixedComponent | None, kinematics: PlanKinematics | None) -> Array:
    """(G, G) the information known besides the stations': the fixed component's, the kinematic priors."""
    fixed_info = prior_information(plan_setup, fixed)
    if kinematics is None:
        return fixed_info
    p = len(kinematics.prior_sigma)
    out = np.zeros((12 + p, 12 + p))
    out[:12, :12] = fixed_info
    out[12:, 12:] = kinematics.prior_information
    return out


def _stations_needed_beyond(plan_setup: PlanSetup, kinematics: PlanKinematics, information: Array, order: list[int],
                            close: BoolArray, prior: Array, weights: Array) -> tuple[int | None, int]:
    """:func:`_stations_needed` beyond a plan's stations ``order``: more candidates added greedily to them.

    When even every candidate the plan's stations allow, all at once, leaves a parameter's
    1-sigma at or above the fraction of its prior, no set of them gets there (information
    only adds): (None, the most searched) at once. Else the greedy sequence grows, doubling
    (the same sequence as grown to the most at once), until a count gets there or it holds
    :data:`MAX_KINEMATIC_STATIONS` (or every candidate).
    """
    most = min(MAX_KINEMATIC_STATIONS, len(information))
    far = np.flatnonzero(~np.any(close[order], axis=0))  # the candidates the plan's stations allow
    every = prior + information[order].sum(axis=0) + information[far].sum(axis=0)
    if not np.all(predicted_sigmas(plan_setup, every)[12:] < kinematics.fraction * kinematics.prior_sigma):
        return None, most
    weak = _weak_prior(information, prior)
    more = list(order)
    while True:
        size = min(most, 2 * len(more))
        more = _greedy_order(information, far.tolist(), size, weak, weights, close, more)
        needed, searched = _stations_needed(kinematics, sigmas_by_stations(plan_setup, information[more],
                                                                           prior=prior)[:, 12:])
        if needed is not None or len(more) < size or size == most:
            return needed, searched


def _stations_needed(kinematics: PlanKinematics, sigma_by_k: Array, first: int = 3) -> tuple[int | None, int]:
    """(the fewest k whose kinematic sigmas (rows of ``sigma_by_k``, k = first, ...) are all below the
    fraction of their priors, or None; the largest k looked at)."""
    ok = np.all(np.asarray(sigma_by_k) < kinematics.fraction * kinematics.prior_sigma, axis=1)  # NaN: not below
    return (first + int(np.argmax(ok)) if ok.any() else None), first + len(ok) - 1


def _predictions(plan_setup: PlanSetup, information: Array, lever_m: float, prior: Array) -> tuple[Array, Array]:
    """(sigmas_by_stations (N - 2, G), score_by_stations (N - 2,)) of stations' information (N, G, G) in order."""
    by_all = sigmas_by_stations(plan_setup, information, prior=prior)
    return by_all, np.array([score_m(s, lever_m) for s in by_all])


def plan_in_order(plan: Plan, order: NDArray[np.int64] | list[int]) -> Plan:
    """The plan's stations in another capture order, with the predictions recomputed for it.

    Parameters
    ----------
    plan : the plan.
    order : (N,) a permutation of 0..N-1: the new k-th station is the old ``order[k]``.

    Returns
    -------
    Plan : the same stations; ``sigma_by_stations`` and ``score_by_stations`` after the first
    3, 4, ..., N stations of the new order (``sigma``, of all N, is the same set's).

    Raises
    ------
    ValueError
        ``order`` is not a permutation of the stations.
    """
    idx = np.asarray(order, dtype=np.int64)
    n = len(plan.gripper2base)
    if idx.shape != (n,) or sorted(idx.tolist()) != list(range(n)):
        raise ValueError(f"Expected a permutation of the {n} stations, got {idx.tolist()}")
    ps = plan.plan_setup
    t2c = plan.target2cam[idx]
    kin = plan.kinematic
    kinematics = None if kin is None else kin.kinematics
    jac = None if kin is None else kin.kinematics.jacobians(kin.joints_rad[idx])
    by_all, scores = _predictions(ps, station_information(ps, plan.noise, t2c, jac), plan.lever_m,
                                  _full_prior(ps, plan.fixed, kinematics))
    by_k = by_all[:, :6]
    if kin is not None:
        needed, searched = _stations_needed(kin.kinematics, by_all[:, 12:])
        if needed is None:  # not within the plan: the count beyond it stays
            needed, searched = kin.stations_needed, kin.searched
        kin = replace(kin, joints_rad=kin.joints_rad[idx], sigma=by_all[-1, 12:], sigma_by_stations=by_all[:, 12:],
                      stations_needed=needed, searched=searched)
    return replace(plan, gripper2base=plan.gripper2base[idx], target2cam=t2c,
                   figures=station_figures(ps, plan.constraints, t2c), sigma=by_k[-1], sigma_by_stations=by_k,
                   score_by_stations=scores, kinematic=kin)


def move_times_s(joint_move_rad: Array, speed_rad_s: float, acceleration_rad_s2: float) -> Array:
    """Durations of moves whose leading joint turns ``joint_move_rad`` (any shape), seconds.

    A moveJ lasts as long as its leading joint's move: a trapezoidal speed profile at
    ``acceleration_rad_s2`` up to ``speed_rad_s`` (a triangle when the move is too short to
    reach that speed). The same holds for a moveL's distance in metres, m/s and m/s^2.
    """
    d = np.abs(np.asarray(joint_move_rad, dtype=float))
    triangle = 2.0 * np.sqrt(d / acceleration_rad_s2)
    trapezoid = d / speed_rad_s + speed_rad_s / acceleration_rad_s2
    return np.where(d <= speed_rad_s**2 / acceleration_rad_s2, triangle, trapezoid)


def joints_near(joints_rad: Array, near_rad: Array) -> Array:
    """Joint angles turned by whole turns to lie nearest others, within the joint range.

    A UR joint reaches the same angle every full turn within +-:data:`MAX_JOINT_ANGLE_RAD`;
    the controller's inverse kinematics near ``near_rad`` returns, for a configuration, the
    representative of each angle nearest the one given (ties to the lower turn).

    Parameters
    ----------
    joints_rad : (..., 6) joint angles, radians.
    near_rad : (..., 6) joint angles to be near (broadcast against ``joints_rad``), radians.

    Returns
    -------
    (..., 6) ``joints_rad + 2 pi k`` per joint, |value| <= :data:`MAX_JOINT_ANGLE_RAD`, nearest ``near_rad``.
    """
    q, near = np.broadcast_arrays(np.asarray(joints_rad, dtype=float), np.asarray(near_rad, dtype=float))
    turns = q[..., None] + 2.0 * math.pi * np.arange(-2, 3)
    gap = np.where(np.abs(turns) <= MAX_JOINT_ANGLE_RAD + 1e-12, np.abs(turns - near[..., None]), np.inf)
    return np.take_along_axis(turns, np.argmin(gap, axis=-1)[..., None], axis=-1)[..., 0]


def chain_moves_rad(start_joints_rad: Array, joints_rad: Array, orders: NDArray[np.int64]) -> Array:
    """The largest joint move of each step when the arm goes through stations in given orders.

    Each station is reached at its joint angles turned by whole turns to lie nearest the
    station before (:func:`joints_near`, as the controller's inverse kinematics near the
    previous station's joints returns them), from the start joints for the first.

    Parameters
    ----------
    start_joints_rad : (6,) the arm's joint angles at the start, radians.
    joints_rad : (M, 6) each station's joint angles in its configuration, radians.
    orders : (B, N) orders to try, indices into ``joints_rad``.

    Returns
    -------
    (B, N) radians: the largest joint move of each step of each order.
    """
    q = np.asarray(joints_rad, dtype=float).reshape(-1, 6)
    idx = np.asarray(orders, dtype=np.int64)
    present = np.broadcast_to(np.asarray(start_joints_rad, dtype=float), (len(idx), 6))
    moves = np.zeros(idx.shape)
    for k in range(idx.shape[1]):
        reached = joints_near(q[idx[:, k]], present)
        moves[:, k] = np.max(np.abs(reached - present), axis=1)
        present = reached
    return moves


def nearest_neighbour_order(start_joints_rad: Array, joints_rad: Array) -> list[int]:
    """A capture order of stations by their joint angles: greedy nearest neighbour from the start.

    Each next station is the unvisited one whose largest joint difference from the present
    one is smallest (a moveJ lasts as long as its leading joint's move); ties go to the
    lower index.

    Parameters
    ----------
    start_joints_rad : (6,) the arm's joint angles at the start, radians.
    joints_rad : (M, 6) each station's joint angles, radians.

    Returns
    -------
    list of M indices into ``joints_rad``, in the order to visit them.
    """
    q = np.asarray(joints_rad, dtype=float).reshape(-1, 6)
    present = np.asarray(start_joints_rad, dtype=float)
    free = np.ones(len(q), dtype=bool)
    order: list[int] = []
    for _ in range(len(q)):
        moves = np.where(free, np.max(np.abs(q - present), axis=1), np.inf)
        best = int(np.argmin(moves))
        order.append(best)
        free[best] = False
        present = q[best]
    return order


def _neighbour_orders(order: NDArray[np.int64]) -> NDArray[np.int64]:
    """(B, N) every order one 2-opt or Or-opt move away from ``order`` (N,), in a fixed sequence.

    2-opt: a stretch ``order[i..j]`` visited backwards. Or-opt: a stretch of 1 to
    :data:`OR_OPT_LONGEST` stations taken out and put back elsewhere, forwards or backwards.
    The path is open (no return to the start), so the last stretch may be turned too.
    """
    n = len(order)
    out = []
    for i in range(n - 1):
        for j in range(i + 1, n):
            out.append(np.r_[order[:i], order[i:j + 1][::-1], order[j + 1:]])
    for length in range(1, min(OR_OPT_LONGEST, n - 1) + 1):
        for i in range(n - length + 1):
            stretch, rest = order[i:i + length], np.r_[order[:i], order[i + length:]]
            for at in range(len(rest) + 1):
                if at == i:
                    continue
                for piece in (stretch, stretch[::-1]) if length > 1 else (stretch,):
                    out.append(np.r_[rest[:at], piece, rest[at:]])
    return np.array(out, dtype=np.int64).reshape(-1, n)


def arm_order(start_joints_rad: Array, joints_rad: Array, speed_rad_s: float, acceleration_rad_s2: float
              ) -> list[int]:
    """The order of stations whose moves take the arm the least time, from its present joints.

    The time of a path is the sum of its moveJ times (:func:`move_times_s` of each step's
    largest joint move, the steps as :func:`chain_moves_rad` turns the joints), the path
    open (it ends at its last station). The search starts from the greedy nearest
    neighbour order (:func:`nearest_neighbour_order`), then takes the best 2-opt or Or-opt
    move (:func:`_neighbour_orders`) while one shortens the path, the first such move
    on ties: deterministic. A path of more than :data:`MAX_ARM_ORDER_SEARCH` stations
    keeps the nearest neighbour order (the search grows as N^3 a step).

    Parameters
    ----------
    start_joints_rad : (6,) the arm's joint angles at the start, radians.
    joints_rad : (M, 6) each station's joint angles in its configuration, radians.
    speed_rad_s, acceleration_rad_s2 : of every moveJ.

    Returns
    -------
    list of M indices into ``joints_rad``, in the order to visit them.
    """
    q = np.asarray(joints_rad, dtype=float).reshape(-1, 6)
    order = np.array(nearest_neighbour_order(start_joints_rad, q), dtype=np.int64)
    if not 2 <= len(q) <= MAX_ARM_ORDER_SEARCH:
        return order.tolist()

    def times(orders: NDArray[np.int64]) -> Array:
        moves = chain_moves_rad(start_joints_rad, q, orders)
        return np.asarray(move_times_s(moves, speed_rad_s, acceleration_rad_s2).sum(axis=1))

    best = float(times(order[None])[0])
    for _ in range(MAX_ARM_ORDER_STEPS):
        tries = _neighbour_orders(order)
        seconds = times(tries)
        k = int(np.argmin(seconds))
        if not seconds[k] < best - ARM_ORDER_GAIN_S:
            break
        order, best = tries[k], float(seconds[k])
    return order.tolist()


# ------------------------------------------------------------------------- a baseline


def easy_handeye_stations(
    gripper2base_start: Array, rotation_deg: float = 25.0, translation_m: float = 0.1
) -> Array:
    """The 17 TCP poses of easy_handeye's automatic movements around a start pose.

    easy_handeye (``CalibrationMovements._compute_poses_around_state``, defaults
    ``rotation_delta_degrees: 25``, ``translation_delta_meters: 0.1``) makes:

    * 12 rotations of the TCP about its own x, y and z axes (the orientation multiplied on
      the right), position unchanged: +-25 deg about each axis, then +-12.5 deg about each;
    * 5 translations at the start orientation, along the base frame's axes: x +-5 cm,
      y +-10 cm, z +3.3 cm (half, all and a third of the translation delta).

    Parameters
    ----------
    gripper2base_start : (4, 4) the start pose.

    Returns
    -------
    (17, 4, 4) TCP poses in the base frame, in easy_handeye's order.
    """
    start = check_transform(gripper2base_start, "gripper2base_start")
    a = math.radians(rotation_deg)
    out = []
    for angle in (a, a / 2):
        for axis in np.eye(3):
            for sign in (1.0, -1.0):
                out.append(start @ transform_from_pose_rotvec(np.r_[0.0, 0.0, 0.0, sign * angle * axis]))
    d = translation_m
    for offset in ([d / 2, 0, 0], [-d / 2, 0, 0], [0, d, 0], [0, -d, 0], [0, 0, d / 3]):
        moved = start.copy()
        moved[:3, 3] += offset
        out.append(moved)
    return np.array(out)
