"""The solve: observations -> checks -> closed form -> bad poses -> refinement -> result.

Eye-in-hand: the camera rides on the gripper. Unknowns ``cam2gripper`` (the answer)
and ``target2base`` (the board, fixed in the cell). For every image i,
``target2base = gripper2base_i @ cam2gripper @ target2cam_i``.

Eye-to-hand: the camera is fixed in the cell, the board rides on the gripper.
Unknowns ``cam2base`` (the answer) and ``target2gripper``. For every image i,
``target2gripper = base2gripper_i @ cam2base @ target2cam_i`` with
``base2gripper_i = inv(gripper2base_i)``: the tool inverts the robot poses itself.

Both are ``hand2world_i @ X @ target2cam_i = target2world``, solved by
:mod:`handeye_cli.core.daniilidis`. The steps of the solve are functions of their own
(:func:`solve_observations` lists them); :mod:`handeye_cli.pipeline.observe` makes the
observations and :mod:`handeye_cli.pipeline.calibrate` runs the whole command.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import daniilidis, diagnostics, low_dof
from handeye_cli.core.board import Board
from handeye_cli.core.budget import ErrorBudget, error_budget, mean_board_point_cam
from handeye_cli.core.camera import CameraIntrinsics, check_intrinsics_bounds
from handeye_cli.core.errors import DataError, Metavar, SolveError, UsageError, option
from handeye_cli.core.geometry import invert_transform, rotation_from_rotvec, transform_difference
from handeye_cli.core.limits import check_cell_transform, check_translation
from handeye_cli.core.model import (
    GRID_ORDER,
    MIN_POSES,
    TARGET_NAMES,
    TRANSFORM_NAMES,
    CalibrationResult,
    Observations,
)
from handeye_cli.core.numeric import median
from handeye_cli.core.records import record
from handeye_cli.core.refine import (
    RefineProblem,
    RefineResult,
    RefineSettings,
    image_noise_from_pnp,
    refine_chain,
)
from handeye_cli.io.poses import RobotPoses
from handeye_cli.io.session import SessionPaths
from handeye_cli.pipeline import model_choice
from handeye_cli.pipeline.closed_form import closed_form
from handeye_cli.pipeline.figures import format_figure
from handeye_cli.pipeline.observe import (
    DetectionPass,
    board_outer_corners,
    gather_observations,
    observe_session,
    replace_camera,
    residuals_for,
    subset_observations,
)
from handeye_cli.pipeline.solve_options import AUTO_KINEMATICS, KINEMATICS, SolveOptions

if TYPE_CHECKING:
    from handeye_cli.core import kinematics
    from handeye_cli.core.kinematics import RobotModel

Array = NDArray[np.float64]

#: A focal length this many sigmas away from the camera file's is refined (and warned about).
#: Measured on 160 rendered sessions (benchmarks/accuracy.py, 20 seeds): with the true
#: focal length the largest z was 2.1; with fx, fy 0.1% off, z was 5.7-10.5 on images with
#: 0.04 px corner noise and 2.5-5.6 on real-like ones (0.085 px). Under Gaussian noise a
#: false alarm at 3 sigma (either of fx, fy) has a chance of about 0.5%.
FOCAL_SIGNIFICANCE = 3.0
#: ... and only when it is also this far off (relative). Corner detectors have biases of
#: this order: on 13 rendered 1280x960 sessions with the true focal length the robot
#: motions put it 0.003-0.038% low (z up to 3.4, the sample session in calib_data/),
#: and refining it there made the answer worse (0.13 -> 0.37 mm). A 0.05% focal error
#: moves the camera-to-board distance by 0.3 mm at 0.6 m.
FOCAL_MIN_RELATIVE = 5e-4
#: Starting values of the robot pose noise (per axis, 1-sigma): a UR arm's pose error.
DEFAULT_ROBOT_SIGMA_MM = 0.1
DEFAULT_ROBOT_SIGMA_DEG = 0.01
#: A median board disagreement beyond this (mm) is no calibration but a format mistake.
GROSS_ERROR_MM = 50.0
#: Prior 1-sigma of each joint zero offset the correction estimates, degrees: an
#: uncalibrated arm's encoder offsets are 0.05-0.1 degree (issue 30), well inside it.
JOINT_OFFSET_PRIOR_DEG = 0.5
#: Prior 1-sigma of each DH angle (theta, alpha) the DH correction estimates, degrees ...
DH_ANGLE_PRIOR_DEG = 0.5
#: ... and of each DH length (d, a), millimetres: a machined arm's link errors are 0.2-0.5 mm
#: (issue 30), well inside it.
DH_LENGTH_PRIOR_MM = 1.0
#: A kinematic parameter is "pinned down" by the session when its posterior 1-sigma is at most
#: this fraction of its prior's: the data then hold about (1 / 0.3)^2 - 1 = 10 times the
#: prior's information on it. Above, the answer is mostly the prior (it is "left at its prior").
PINNED_SIGMA_RATIO = 0.3


@record(frozen=False)
class Refinement:
    """What :func:`refine_step` made of the closed form.

    Attributes
    ----------
    transform, target : (4, 4) the answer and the board pose (refined, or the closed form
        when the refinement did not lower the cost).
    transform_sigma, target_sigma : (6,) 1-sigma (see :class:`CalibrationResult`), or None.
    camera : the intrinsics in the end (refined where asked or where the focal check fired).
    info : the figures written under ``refinement:`` in the result file.
    warnings : what the user should know.
    x_covariance_parts : (6, 6) each, X's covariance from the robot's pose error and from
        the image corners (frames as ``transform_sigma``; they add up to its square), or
        None when no 1-sigma is stated.
    robot_corrections : (N, 6) the refinement's robot pose corrections (m, rad, TCP frame),
        None when the closed form was kept (the model choice starts from them).
    kinematic_params : (P,) the estimated kinematic parameters with ``kinematics``
        (:func:`kinematic_terms`: the zero offsets of joints 2 .. n - 1, or the DH parameters of
        :func:`~handeye_cli.core.kinematics.dh_identifiability`'s ``estimated``; radians and
        metres), and ``kinematic_sigma`` their 1-sigma; None without.
    """

    transform: Array
    target: Array
    transform_sigma: Array | None
    target_sigma: Array | None
    camera: CameraIntrinsics
    info: dict[str, float | bool | str]
    warnings: list[str]
    x_covariance_parts: tuple[Array, Array] | None = None
    robot_corrections: Array | None = None
    kinematic_params: Array | None = None
    kinematic_sigma: Array | None = None


def kinematic_terms(obs: Observations, opts: SolveOptions) -> tuple[Array | None, Array | None]:
    """The refinement's kinematic Jacobians (N, 6, P) and prior sigmas (P,), or (None, None).

    With ``opts.kinematics == "joint-offsets"``: image i's column k is the small motion of
    its TCP pose in its own frame per radian of the zero offset of joint k + 2 (of n), at
    its joint angles (:meth:`~handeye_cli.core.kinematics.RobotModel.joint_offset_jacobian`).
    The first and the last joint's offsets are left out: no hand-eye data can tell them
    apart from the unknowns. The first joint turns about an axis fixed in the base, so
    its offset is a turn of the base frame, which the world-side unknown takes up
    (``target2base`` eye-in-hand, ``cam2base`` eye-to-hand); the last one's is a turn of
    the flange about its own axis, which the hand-side unknown takes up (``cam2gripper``,
    ``target2gripper``). The answer is then in the flange frame the controller's joint
    angles define (for a UR, ``cam2gripper`` is the true one turned by the last
    joint's offset about the flange's z axis).

    With ``"dh"``: the columns of :meth:`~handeye_cli.core.kinematics.RobotModel.dh_jacobian`
    that :func:`~handeye_cli.core.kinematics.dh_identifiability` finds the data can tell
    apart from the unknowns (for a UR 16 of the 24: link 1's theta and d ride on the world
    side, link 6's four on the hand side, d_3 and d_4 are seen only in their sum with d_2),
    priors :data:`DH_ANGLE_PRIOR_DEG` and :data:`DH_LENGTH_PRIOR_MM`
    (:func:`kinematic_parameters` names them).

    Raises
    ------
    DataError
        An image without joint angles, or with angles not of the model's joint count; the
        DH correction with a model without DH parameters (a URDF).
    """
    if opts.kinematics is None:
        return None, None
    assert opts.robot_model is not None and opts.joint_angles_rad is not None  # SolveOptions checks them
    model, joints = opts.robot_model, opts.joint_angles_rad
    missing = [name for name in obs.images if name not in joints]
    if missing:
        raise DataError(f"{len(missing)} image(s) have no joint angles ({', '.join(missing[:3])}): the "
                        f"{opts.kinematics} correction needs the joint angles of every image")
    q = np.array([np.asarray(joints[name], dtype=float).ravel() for name in obs.images])
    if q.shape[1] != model.joint_count:
        raise DataError(f"the images have {q.shape[1]} joint angles each, the robot model {model.name} has "
                        f"{model.joint_count} joints")
    if opts.kinematics == "dh":
        estimated = list(_dh_identifiability(model).estimated)
        return model.dh_jacobian(q)[:, :, estimated], np.array([p.prior_sigma for p in kinematic_parameters(opts)])
    return (model.joint_offset_jacobian(q)[:, :, 1:-1],
            np.full(model.joint_count - 2, np.deg2rad(JOINT_OFFSET_PRIOR_DEG)))



def corrected_robot_poses(obs: Observations, opts: SolveOptions, params: Array) -> Array:
    """(N, 4, 4) ``obs``'s robot poses corrected by kinematic parameters, as the refinement corrects them.

    Image i's ``gripper2base @ [R(w) | v]`` with ``(v, w) = J_i @ params`` (:func:`kinematic_terms`'
    Jacobians, TCP frame): to predict images a correction was not estimated on (held out) with the
    parameters estimated on the others. Metres, base frame.

    Parameters
    ----------
    obs : the images (their joint angles in ``opts.joint_angles_rad``).
    opts : the correction (``kinematics``, ``robot_model``, ``joint_angles_rad``).
    params : (P,) the parameters (:func:`kinematic_params_of` a result), radians and metres.
    """
    jacobians, _ = kinematic_terms(obs, opts)
    if jacobians is None:
        return np.array(obs.gripper2base, dtype=float)
    twist = jacobians @ np.asarray(params, dtype=float)  # (N, 6): v, w
    motion = np.tile(np.eye(4), (len(twist), 1, 1))
    motion[:, :3, :3] = rotation_from_rotvec(twist[:, 3:]).reshape(-1, 3, 3)
    motion[:, :3, 3] = twist[:, :3]
    return np.asarray(obs.gripper2base, dtype=float) @ motion


def kinematic_params_of(opts: SolveOptions, refinement: Mapping[str, object]) -> Array:
    """(P,) the kinematic parameters a result's ``refinement:`` block holds (radians, metres), in
    :func:`kinematic_terms`' order: the inverse of :func:`kinematic_info`'s units."""
    return np.array([float(refinement[p.key]) / p.scale for p in kinematic_parameters(opts)])  # type: ignore[arg-type]

@record
class KinematicParameter:
    """One parameter a kinematic correction estimates, as the result file names it.

    Attributes
    ----------
    key : the result file's name with its unit (``joint_offset_2_deg``, ``dh_d_2_mm``).
    label : the parameter (``joint_offset_2``, ``d_2``).
    scale : the factor from the refinement's unit (radians, metres) to the key's.
    prior_sigma : its prior 1-sigma, in the refinement's unit.
    """

    key: str
    label: str
    scale: float
    prior_sigma: float


def _dh_identifiability(model: RobotModel) -> kinematics.DHIdentifiability:
    """:func:`~handeye_cli.core.kinematics.dh_identifiability`, as a ``DataError`` for a URDF model."""
    from handeye_cli.core import kinematics  # not at import: only with a robot model

    if model.dh is None:
        raise DataError(f"the robot model {model.name} has no DH parameters (a URDF chain): the dh correction "
                        "needs a DH model (a preset or a UR calibration file); a URDF's is the joint-offsets one")
    return kinematics.dh_identifiability(model)


def kinematic_parameters(opts: SolveOptions) -> list[KinematicParameter]:
    """The parameters ``opts.kinematics`` estimates, in the order of :func:`kinematic_terms`' columns."""
    if opts.kinematics is None:
        return []
    assert opts.robot_model is not None
    model = opts.robot_model
    if opts.kinematics == "joint-offsets":
        return [KinematicParameter(f"joint_offset_{k}_deg", f"joint_offset_{k}", 180.0 / math.pi,
                                   math.radians(JOINT_OFFSET_PRIOR_DEG)) for k in range(2, model.joint_count)]
    from handeye_cli.core.kinematics import dh_parameter_label

    out = []
    for index in _dh_identifiability(model).estimated:
        label = dh_parameter_label(index)
        angle = label.startswith(("theta", "alpha"))
        out.append(KinematicParameter(f"dh_{label}_{'deg' if angle else 'mm'}", label,
                                      180.0 / math.pi if angle else 1000.0,
                                      math.radians(DH_ANGLE_PRIOR_DEG) if angle else DH_LENGTH_PRIOR_MM * 1e-3))
    return out


def kinematic_info(opts: SolveOptions, setup: str, params: Array, sigma: Array) -> dict[str, float | bool | str]:
    """The ``refinement:`` block's figures of a kinematic correction.

    Each estimated parameter's value and 1-sigma in the key's unit; with the DH correction
    also whether the session pinned it down (``<key>_pinned``: posterior 1-sigma at most
    :data:`PINNED_SIGMA_RATIO` of the prior's; else it stayed near its prior) and
    ``dh_left_out``: the parameters no hand-eye data can tell apart from the unknowns and
    what takes them up.
    """
    info: dict[str, float | bool | str] = {"kinematics": str(opts.kinematics)}
    for p, value, s in zip(kinematic_parameters(opts), params, sigma):
        info[p.key] = float(value * p.scale)
        info[p.key.replace(p.label, p.label + "_sigma")] = float(s * p.scale)
        if opts.kinematics == "dh":
            info[f"dh_{p.label}_pinned"] = bool(s <= PINNED_SIGMA_RATIO * p.prior_sigma)
    if opts.kinematics == "dh":
        assert opts.robot_model is not None
        ident = _dh_identifiability(opts.robot_model)
        world, hand = ("target2base", "cam2gripper") if setup == "eye-in-hand" else ("cam2base", "target2gripper")
        from handeye_cli.core.kinematics import dh_parameter_label as label

        parts = [f"{', '.join(label(k) for k in ident.world_side)}: taken up by {world}",
                 f"{', '.join(label(k) for k in ident.hand_side)}: taken up by {hand}"]
        parts += [f"{label(left)}: only its sum with {label(kept)} is seen (estimated as {label(kept)})"
                  for left, kept in ident.merged.items()]
        info["dh_left_out"] = "; ".join(parts)
    return info


def check_enough_images(obs: Observations) -> None:
    """Refuse fewer than :data:`MIN_POSES` usable images; the message gives the commonest reason of the others."""
    n = len(obs.images)
    if n < MIN_POSES:
        reasons = Counter(obs.skipped.values()).most_common(1)
        why = f" ({reasons[0][1]} of the {len(obs.skipped)} left out: {reasons[0][0]})" if reasons else ""
        raise SolveError(
            f"only {n} usable images (board found and pose estimated), at least {MIN_POSES} are needed: "
            f"capture more poses with the whole board in view{why}"
        )


#: A median board-pose fit RMS (px) over the images beyond which no board file and camera file
#: describe the images: the shared real sessions' medians are 0.10-0.68 px (largest fit 1.29 px),
#: an AprilGrid file with tagCols and tagRows swapped gives 81 px.
MAX_MEDIAN_BOARD_FIT_PX = 20.0


def check_board_fits(obs: Observations) -> None:
    """Refuse images whose board poses fit their own points badly in the median (beyond
    :data:`MAX_MEDIAN_BOARD_FIT_PX`): the board file lays the points out otherwise than the print,
    or the camera file is another camera's. The chain would not fit either, and its error would
    point at the robot poses."""
    median_px = float(median(np.asarray(obs.pnp_rms_px, dtype=float)))
    if median_px > MAX_MEDIAN_BOARD_FIT_PX:
        raise SolveError(
            f"the board poses fit their own image points by {median_px:.3g} px RMS in the median of the "
            f"{len(obs.images)} images (a board seen as its file says fits within a pixel or two): the board file "
            "does not lay the points out as the printed board (check its counts and layout: squares_x and "
            "squares_y, tagCols and tagRows, inner corners), or the camera file is not this camera's at this "
            f"resolution (or rerun with {option('check_conventions', False)} if you are sure)"
        )


def corner_order_messages(obs: Observations) -> tuple[list[str], list[str]]:
    """(notes, warnings) on grid board images whose point order was turned or is undecided."""
    notes, warnings = [], []
    n = len(obs.images)
    turned = obs.corner_order_reversed
    if turned:
        notes.append(
            f"{GRID_ORDER} turned in {len(turned)} of {n} images "
            f"({', '.join(turned[:5])}{', ...' if len(turned) > 5 else ''}): "
            "a chessboard or a symmetric circle grid looks the same after a half turn (a square one after a "
            "quarter turn), the robot poses decided the order"
        )
    if obs.corner_order_ambiguous:
        warnings.append(
            f"{GRID_ORDER} could not be decided for {', '.join(obs.corner_order_ambiguous)}: "
            "use a ChArUco board or an AprilGrid, or a grid that no half turn maps onto itself (a chessboard "
            "with an odd and an even number of inner corners)"
        )
    return notes, warnings


def check_convention_mistakes(obs: Observations) -> None:
    """Refuse data that fit a convention mistake (inverted poses, mm, degrees, ...) far better.

    Needs 4 images or more; with fewer it checks nothing.
    """
    if len(obs.images) < 4:
        return
    check = diagnostics.check_conventions(
        obs.gripper2base, obs.target2cam, obs.setup, board_outer_corners(obs), obs.pose_vectors
    )
    message = check.message()
    if message:
        raise SolveError(message + f" (or rerun with {option('check_conventions', False)} if you are sure)")


def remove_bad_poses(obs: Observations, seed: int = 0) -> tuple[Observations, dict[str, str], list[str]]:
    """Leave out images whose robot or board pose disagrees with the consensus.

    Returns
    -------
    obs : the observations without the bad poses (the same object when none were found).
    outliers : image name -> reason, for the images left out.
    warnings : when too many disagree to be a few bad poses (all are then kept).
    """
    n = len(obs.images)
    if n < 6:
        return obs, {}, []
    search = diagnostics.find_bad_poses(
        obs.hand2world, obs.target2cam, board_outer_corners(obs), seed=seed
    )
    if search.capped:
        return (
            obs,
            {},
            [
                f"{int((search.error_mm > search.threshold_mm).sum())} of {n} images disagree with the consensus "
                f"by more than {search.threshold_mm:.2f} mm: too many to be a few bad poses, so all are kept; "
                "the error is systematic (check the intrinsics, the board dimensions and the setup)"
            ],
        )
    typical = float(median(search.error_mm[search.inliers]))
    outliers = {
        obs.images[i]: (
            f"bad pose: its robot or board pose disagrees with the others (board corners off by "
            f"{search.error_mm[i]:.2f} mm, typical {typical:.2f} mm); {option('keep_all')} keeps it"
        )
        for i in np.flatnonzero(~search.inliers)
    }
    if outliers:
        obs = subset_observations(obs, np.flatnonzero(search.inliers), outliers)
    return obs, outliers, []


def transform_in_model_frames(setup: str, model: RobotModel, transform: Array, first_offset_rad: float,
                              last_offset_rad: float) -> Array:
    """The true hand-eye transform in the frames of ``model`` when its first and last joint's zero offsets are off.

    Those two offsets are taken up by the unknowns (:func:`kinematic_terms`): the arm's
    true ``tcp2base(q)`` is ``B @ model'.tcp2base(q) @ H``, ``model'`` with the other
    offsets corrected, ``B`` the first joint's turn by ``first_offset_rad`` (base frame), ``H``
    the last one's by ``last_offset_rad`` (TCP frame); the answer a joint-offset correction
    converges to is then ``H @ cam2gripper`` (eye-in-hand) or ``inv(B) @ cam2base``
    (eye-to-hand): what a digital twin's answer is to be compared with.

    Parameters
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    model : the nominal model (its chain and TCP offset).
    transform : (4, 4) the true ``cam2gripper`` or ``cam2base``, metres.
    first_offset_rad, last_offset_rad : the first and the last joint's true zero offset errors.

    Returns
    -------
    (4, 4) the transform in the frames of the model's joint angles.
    """
    chain = model.chain

    def turn(axis: Array, angle: float) -> Array:
        out = np.eye(4)
        out[:3, :3] = rotation_from_rotvec(np.asarray(axis, dtype=float) * angle)
        return out

    first2base = chain.joint2parent[0]
    base_turn = first2base @ turn(chain.axes[0], first_offset_rad) @ invert_transform(first2base)
    tcp2last = chain.flange2last @ model.tcp2flange
    tcp_turn = invert_transform(tcp2last) @ turn(chain.axes[-1], last_offset_rad) @ tcp2last
    return transform_in_corrected_frames(setup, transform, base_turn, tcp_turn)


def transform_in_corrected_frames(setup: str, transform: Array, base_error: Array, tcp_error: Array) -> Array:
    """The true hand-eye transform in the frames of a corrected model, whose left-out parameters ride on the unknowns.

    When the true arm is ``true.tcp2base(q) = base_error @ corrected.tcp2base(q) @ tcp_error``
    (:func:`transform_in_model_frames` for joint offsets;
    :func:`~handeye_cli.core.kinematics.dh_delta_in_model_frames` for the DH correction), the
    answer a correction converges to is ``tcp_error @ cam2gripper`` (eye-in-hand) or
    ``inv(base_error) @ cam2base`` (eye-to-hand).

    Parameters
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    transform : (4, 4) the true ``cam2gripper`` or ``cam2base``, metres.
    base_error : (4, 4) the fixed motion of the base frame, metres.
    tcp_error : (4, 4) the fixed motion of the TCP in its own frame, metres.

    Returns
    -------
    (4, 4) the transform in the corrected model's frames.
    """
    x = np.asarray(transform, dtype=float)
    return tcp_error @ x if setup == "eye-in-hand" else invert_transform(base_error) @ x


def refine_step(obs: Observations, x0: Array, target0: Array, opts: SolveOptions) -> Refinement:
    """Refine the closed form on every board corner through the chain, then the focal check.

    See :func:`handeye_cli.core.refine.refine_chain`. The refined answer is kept only when
    its cost is not higher than the closed form's; the focal check is
    :func:`focal_check_step`.
    """
    camera = obs.camera
    pixel_sigma, image_scale = image_noise_from_pnp(obs.pnp_rms_px, [len(d.corner_ids) for d in obs.detections])
    kin_jacobians, kin_sigma = kinematic_terms(obs, opts)
    problem = RefineProblem(
        obs.setup,
        obs.gripper2base,
        [d.object_points for d in obs.detections],
        [d.image_points for d in obs.detections],
        camera.camera_matrix,
        camera.dist_coeffs,
        image_noise_scale=image_scale,
        global_prior=low_dof.fixed_prior(opts.fixed),
        kinematic_jacobians=kin_jacobians,
        kinematic_prior_sigma=kin_sigma,
    )
    fixed = opts.robot_sigma_mm is not None or opts.robot_sigma_deg is not None
    refined = refine_chain(problem, x0, target0, RefineSettings(
        pixel_sigma,
        (opts.robot_sigma_mm if opts.robot_sigma_mm is not None else DEFAULT_ROBOT_SIGMA_MM) * 1e-3,
        np.deg2rad(opts.robot_sigma_deg if opts.robot_sigma_deg is not None else DEFAULT_ROBOT_SIGMA_DEG),
        refine_intrinsics=opts.refine_intrinsics,
        estimate_noise=not fixed,
    ), opts.refine_start)
    info: dict[str, float | bool | str] = {
        "noise_model": "given" if fixed else "estimated from the data" if refined.noise_estimated else ASSUMED_NOISE,
        "pixel_sigma_px": refined.pixel_sigma,
        "robot_sigma_mm": refined.robot_sigma_m * 1000.0,
        "robot_sigma_deg": float(np.rad2deg(refined.robot_sigma_rad)),
        "cost_closed_form": refined.cost_start,
        "cost_refined": refined.cost_end,
        "chi2_reduced": refined.chi2_reduced,
        "converged": refined.converged,
    }
    if refined.noise_estimated:
        info["robot_noise_dof"] = refined.robot_noise_dof
    if refined.kinematic_params is not None and refined.kinematic_sigma is not None:
        info.update(kinematic_info(opts, obs.setup, refined.kinematic_params, refined.kinematic_sigma))
    if not _real_camera(refined.camera_matrix, refined.dist_coeffs, camera):
        # too few images for the intrinsics asked for: the refinement ran away
        return Refinement(
            x0, target0, None, None, camera, info,
            ["refining the intrinsics diverged (too few images or views for them): the closed-form result is kept; "
             "add images from more viewpoints, or refine fewer intrinsics"],
        )
    if not (refined.cost_end <= refined.cost_start and np.all(np.isfinite(refined.x))):
        return Refinement(
            x0,
            target0,
            None,
            None,
            camera,
            info,
            ["the refinement did not lower the cost; the closed-form result is kept"],
        )
    warnings = [] if fixed else noise_estimate_warnings(refined, len(obs.images))
    x, target, x_sigma, target_sigma = refined.x, refined.target, refined.x_sigma, refined.target_sigma
    parts, corrections = covariance_parts(refined), refined.robot_corrections
    kept = refined  # the refinement whose answer is returned
    moved_m, _ = transform_difference(x0, x)
    sigma_m = float(np.linalg.norm(x_sigma[:3]))
    if moved_m > max(8.0 * sigma_m, 1e-3):
        warnings.append(
            f"the refinement moved the answer {moved_m * 1000:.1f} mm from the closed form, far beyond its "
            f"stated uncertainty ({sigma_m * 1000:.2f} mm): the data do not fit the model well (a flipped "
            "chessboard, wrong intrinsics, a loose camera or board); compare the methods with "
            f"{option('method', 'all')}"
        )
    intrinsics_free = opts.refine_intrinsics not in (False, "none")
    if intrinsics_free:
        camera = replace(
            camera,
            camera_matrix=refined.camera_matrix,
            dist_coeffs=refined.dist_coeffs,
            source=camera.source + "+refined",
        )
    elif opts.check_focal_length:
        focal = focal_check_step(problem, refined, camera, info)
        if isinstance(focal, tuple):
            focal_result, focal_camera, warning = focal
            unfit = board_pose_failure(obs, focal_camera)
            if unfit is None:
                x, target, camera = focal_result.x, focal_result.target, focal_camera
                x_sigma, target_sigma = focal_result.x_sigma, focal_result.target_sigma
                parts, corrections = covariance_parts(focal_result), focal_result.robot_corrections
                kept = focal_result
                warnings.append(warning)
            else:
                focal = f"with fx, fy refined an image has no board pose within the cell ({unfit})"
        if isinstance(focal, str):  # an optional refinement that failed: the file's focal length is kept
            warnings.append(
                f"the robot motions say the camera file's focal length is off by "
                f"{format_figure(float(info['focal_check_percent']), 2)}%, but {focal}: the camera file is kept "
                "as it is; recalibrate the camera (handeye intrinsics)"
            )
    return Refinement(x, target, x_sigma, target_sigma, camera, info, warnings, parts, corrections,
                      kept.kinematic_params, kept.kinematic_sigma)


#: ``refinement.noise_model`` when the data leave the noise levels undetermined (some
#: sessions of 3 images: too little redundancy for the variance components) and none were given: the
#: refinement and its 1-sigma use the defaults, :data:`DEFAULT_ROBOT_SIGMA_MM` and
#: :data:`DEFAULT_ROBOT_SIGMA_DEG`.
ASSUMED_NOISE = "assumed, too few images to estimate it"


#: Fewer degrees of freedom than this behind the robot's estimated noise levels
#: (``RefineResult.robot_noise_dof``) get a warning: 3 images give 1.5-4 (their 1-sigma
#: understates the error: on simulated 3-image sessions 6% of the axes were off by more than
#: 3 sigma, against 0.3% for a known noise), 4 images ~5.
MIN_ROBOT_NOISE_DOF = 4.0


def noise_estimate_warnings(refined: RefineResult, n_images: int) -> list[str]:
    """Warnings on the noise levels a refinement of ``n_images`` images estimated (none given):
    none estimated (the defaults assumed), or estimated from under :data:`MIN_ROBOT_NOISE_DOF`
    degrees of freedom."""
    give = (f"give your robot's with {option('robot_sigma_mm', Metavar('MM'))} and "
            f"{option('robot_sigma_deg', Metavar('DEG'))}, or capture more images")
    if not refined.noise_estimated:
        return [
            f"{n_images} images are too few to estimate the robot's pose error from: the uncertainty assumes "
            f"{DEFAULT_ROBOT_SIGMA_MM} mm and {DEFAULT_ROBOT_SIGMA_DEG} deg per axis (a UR arm's), and may "
            f"understate the error several times over; {give}"
        ]
    if refined.robot_noise_dof < MIN_ROBOT_NOISE_DOF:
        return [
            f"{n_images} images leave the robot's pose error estimated from "
            f"{format_figure(refined.robot_noise_dof, 2)} degrees of freedom: the uncertainty built on it may "
            f"understate the error by a large factor; {give}"
        ]
    return []


def covariance_parts(refined: RefineResult) -> tuple[Array, Array] | None:
    """(robot, corners) parts of X's covariance from a refinement, or None when it states none."""
    if refined.x_covariance_robot is None or refined.x_covariance_corners is None:
        return None
    return refined.x_covariance_robot, refined.x_covariance_corners


def board_pose_failure(obs: Observations, camera: CameraIntrinsics) -> str | None:
    """Why an image of ``obs`` has no board pose through ``camera`` (image name and reason), or None."""
    try:
        replace_camera(obs, camera)
    except SolveError as err:
        return str(err)
    return None


def _real_camera(camera_matrix: Array, dist_coeffs: Array, camera: CameraIntrinsics) -> bool:
    """Whether refined intrinsics could be a real camera's (:func:`handeye_cli.core.camera.check_intrinsics_bounds`).

    A result file holding others would be refused by its own readers.
    """
    try:
        check_intrinsics_bounds(replace(camera, camera_matrix=camera_matrix, dist_coeffs=dist_coeffs))
    except ValueError:
        return False
    return True


def focal_check_step(
    problem: RefineProblem, refined: RefineResult, camera: CameraIntrinsics, info: dict[str, float | bool | str]
) -> tuple[RefineResult, CameraIntrinsics, str] | str | None:
    """Do the robot motions say the camera file's focal length is off? If so, refine fx, fy.

    A few iterations from the optimum with fx, fy free tell how far they would move and
    how many sigmas that is (written into ``info`` as ``focal_check_sigmas`` and
    ``focal_check_percent``). Beyond :data:`FOCAL_SIGNIFICANCE` sigmas and
    :data:`FOCAL_MIN_RELATIVE`, with a lower cost, fx, fy are refined to convergence.

    Returns
    -------
    None when the focal length is kept; else (the refinement with fx, fy free, the camera
    with the refined fx, fy, the warning to give); or, when the
    refinement ran away beyond a real camera's focal lengths, what it came to (str).
    """

    def with_focal(iterations: int) -> RefineResult:
        return refine_chain(problem, refined.x, refined.target, RefineSettings(
            refined.pixel_sigma,
            refined.robot_sigma_m,
            refined.robot_sigma_rad,
            refine_intrinsics="focal",
            estimate_noise=False,
            max_iterations=iterations,
            compare_start=False,
        ))

    focal = with_focal(4)
    f0 = np.array([camera.camera_matrix[0, 0], camera.camera_matrix[1, 1]])
    f1 = np.array([focal.camera_matrix[0, 0], focal.camera_matrix[1, 1]])
    z = float(np.max(np.abs(f1 - f0) / np.maximum(focal.intrinsics_sigma[:2], 1e-12)))
    rel = float(np.max(np.abs(f1 / f0 - 1.0)))
    info["focal_check_sigmas"] = z
    info["focal_check_percent"] = rel * 100.0
    if not (z > FOCAL_SIGNIFICANCE and rel > FOCAL_MIN_RELATIVE and focal.cost_end < refined.cost_end):
        return None
    focal = with_focal(50)  # they do: converge fully
    f1 = np.array([focal.camera_matrix[0, 0], focal.camera_matrix[1, 1]])
    if not _real_camera(focal.camera_matrix, camera.dist_coeffs, camera):
        return f"refined they ran away to {format_figure(f1[0], 2)}, {format_figure(f1[1], 2)} px"
    pct = float(np.max(np.abs(f1 / f0 - 1.0)) * 100.0)
    warning = (
        f"the camera file's focal length disagrees with the robot motions by {pct:.2f}% "
        f"({z:.0f} sigma): fx, fy were refined to {f1[0]:.2f}, {f1[1]:.2f} px (file: {f0[0]:.2f}, "
        f"{f0[1]:.2f}); recalibrate the camera (handeye intrinsics) or pass {option('fixed_intrinsics')}"
    )
    camera = replace(camera, camera_matrix=focal.camera_matrix, source=camera.source + "+focal refined")
    return focal, camera, warning


#: The scale check (:func:`board_scale_warnings`) speaks when the board poses' translations disagree with
#: the robot's by this many jackknife sigmas and by this fraction. 229 rendered sessions (6-40 images,
#: robot noise 0.02-2 mm) stay within 2.8 sigma, the four shared real ones within 5.6 sigma; a board
#: file 3% larger than the printed board is 124 sigma off on calib_data and beyond 8 sigma in 107 of
#: the 189 renders of 6-25 images (the others' robot noise hides it).
BOARD_SCALE_MIN_SIGMAS = 8.0
BOARD_SCALE_MIN_RELATIVE = 0.01


def board_scale_warnings(obs: Observations, x: Array) -> list[str]:
    """A warning when the board poses' translations and the robot's disagree in scale (a board file
    whose lengths are not the printed board's): :func:`~handeye_cli.core.diagnostics.translation_scale_error`
    beyond :data:`BOARD_SCALE_MIN_SIGMAS` and :data:`BOARD_SCALE_MIN_RELATIVE`. Such data
    are fitted, the robot's noise estimated high, and the answer's translation is off by
    about as much, far beyond its stated 1-sigma: measured, not refined away."""
    e, sigma = diagnostics.translation_scale_error(obs.hand2world, x, obs.target2cam)
    if not (np.isfinite(e) and abs(e) > BOARD_SCALE_MIN_SIGMAS * sigma and abs(e) > BOARD_SCALE_MIN_RELATIVE):
        return []
    board_pct = (-e / (1.0 + e)) * 100.0  # how much too long the board poses' translations are, %
    off_mm = abs(board_pct) / 100.0 * float(median(np.linalg.norm(obs.target2cam[:, :3, 3], axis=1))) * 1000.0
    return [
        f"the board poses' translations are {abs(board_pct):.1f}% {'longer' if board_pct > 0 else 'shorter'} than "
        f"the robot motions say ({abs(e) / sigma:.0f} sigma): check that the board file's lengths are the printed "
        "board's (measure a square: a page printed to fit is scaled) and that the robot's positions are not scaled; "
        f"until then the answer's translation is off by about as much of the board's distance ({off_mm:.0f} mm here)"
    ]


def capture_step_warnings(obs: Observations, x: Array, target: Array) -> list[str]:
    """A warning when the images before and after one of them put the board in two places (the board
    or the camera moved during the session): :func:`~handeye_cli.core.diagnostics.capture_order_step`
    beyond its thresholds. The answer then fits both parts at once, with the robot's pose
    error estimated larger than it is."""
    step = diagnostics.capture_order_step(obs.hand2world @ x @ obs.target2cam, target, board_outer_corners(obs))
    if step is None or not (step.ratio >= diagnostics.STEP_MIN_RATIO and step.jump_mm >= diagnostics.STEP_MIN_MM
                            and step.p_value <= diagnostics.STEP_MAX_P):
        return []
    before, after = obs.images[step.index - 1], obs.images[step.index]
    return [
        f"the board (or the camera) seems to have moved between {before} and {after}: where the images put the board "
        f"jumps {step.jump_mm:.1f} mm there, {step.ratio:.0f} times its scatter within the two parts (p = "
        f"{step.p_value:.3f}); the answer fits both parts at once, with the robot's pose error estimated larger than "
        "it is: keep the board and the camera fixed through a session, or solve the two parts apart"
    ]


def result_checks(obs: Observations, x: Array, target: Array) -> list[str]:
    """The warnings on the answer itself (not asked of the model choice's folds): the board's size
    (:func:`board_scale_warnings`) and a move during the session (:func:`capture_step_warnings`)."""
    return board_scale_warnings(obs, x) + capture_step_warnings(obs, x, target)


def final_checks(
    obs: Observations, x: Array, target: Array, sol: daniilidis.DaniilidisSolution | None, check_gross: bool
) -> list[str]:
    """Warn when the motions barely constrain X; refuse a chain that does not close at all.

    Raises
    ------
    SolveError
        With ``check_gross``, when the board poses implied by the images disagree by more
        than :data:`GROSS_ERROR_MM` in the median: a format mistake, not a calibration.
    """
    warnings = []
    if sol is not None and sol.constraint_ratio < 1e-3:
        warnings.append(
            f"the motions barely constrain the transform (singular value ratio "
            f"{sol.constraint_ratio:.1e}): add poses rotated about other axes"
        )
    if check_gross:
        implied = obs.hand2world @ x @ obs.target2cam
        median_mm = float(median(diagnostics.board_corner_error_mm(implied, target, board_outer_corners(obs))))
        if median_mm > GROSS_ERROR_MM:
            raise SolveError(
                f"the data do not fit one rigid hand-eye chain (the board poses implied by the images disagree by "
                f"{median_mm:.0f} mm in the median): check the setup, the robot pose format (the TCP pose in the "
                "base frame, metres, rotation vector in radians) and that each pose belongs to its image (or rerun "
                f"with {option('check_conventions', False)})"
            )
    return warnings


def check_within_cell(setup: str, x: Array, target: Array) -> None:
    """Refuse a transform or board pose beyond the cell (:func:`~handeye_cli.core.limits.check_cell_transform`).

    Such a result (a translation of 1e6 m, say) is no calibration: the result file's
    readers, verify and every export refuse it, so it is refused here, before anything
    is written.

    Parameters
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"`` (names the transforms).
    x, target : (4, 4) the hand-eye transform and the board pose, solved (closed form or refined).

    Raises
    ------
    SolveError
        Naming the transform, its length and the bound: robot poses or a board in other
        units than metres, intrinsics of another camera, or data that do not fit one chain.
    """
    for name, a2b in ((TRANSFORM_NAMES[setup], x), (TARGET_NAMES[setup], target)):
        try:
            check_cell_transform(a2b, name)
        except ValueError as err:
            raise SolveError(
                f"the solved {name} is beyond the cell's limits ({err}): check the units of the robot poses "
                "(metres) and of the board file, the camera file, and that each robot pose belongs to its image"
            ) from err


def check_working_point(point_cam_m: Array | tuple[float, float, float]) -> Array:
    """(3,) the error budget's working point, checked: three finite numbers in front of the camera.

    Parameters
    ----------
    point_cam_m : (3,) the point in the camera frame, metres.

    Raises
    ------
    UsageError
        Not three finite numbers, or not in front of the camera (z <= 0), or beyond the
        cell (:func:`~handeye_cli.core.limits.check_translation`).
    """
    point = np.asarray(point_cam_m, dtype=float).reshape(-1)
    shown = ", ".join(f"{v * 1000:g}" for v in point)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise UsageError(f"the working point ({shown}) mm is not three finite numbers: give a point in the camera "
                         "frame, in front of the camera")
    if point[2] <= 0.0:
        raise UsageError(f"the working point ({shown}) mm is not in front of the camera (its z must be > 0 in the "
                         "camera frame, which looks along +z)")
    try:
        check_translation(point, "the working point")
    except ValueError as err:
        raise UsageError(f"{err}: give a point the camera can see, in the camera frame") from err
    return point


def budget_step(obs: Observations, x: Array, refined: Refinement | None, opts: SolveOptions) -> ErrorBudget | None:
    """The error budget of the answer (:func:`handeye_cli.core.budget.error_budget`), or None.

    At ``opts.working_point_cam_m``, else at the board's mean position in the camera frame
    over ``obs`` (:func:`~handeye_cli.core.budget.mean_board_point_cam`); the point's
    1-sigma per axis of X's destination frame (gripper or base). None when the answer
    states no 1-sigma (not refined, the closed form kept, a singular covariance).
    """
    if refined is None or refined.x_covariance_parts is None or refined.transform_sigma is None:
        return None
    cov_robot, cov_corners = refined.x_covariance_parts
    if not np.all(np.isfinite(cov_robot)) or not np.all(np.isfinite(cov_corners)):
        return None
    if opts.working_point_cam_m is not None:
        point = check_working_point(opts.working_point_cam_m)
    else:
        point = mean_board_point_cam(obs.target2cam, [d.object_points for d in obs.detections])
    return error_budget(x, cov_robot, cov_corners, point)


def kinematics_choice_step(
    obs: Observations, x0: Array, target0: Array, opts: SolveOptions, refined: Refinement | None,
    intrinsics_model: str | None, default: Refinement | None = None, exact: bool = False,
) -> tuple[Refinement | None, SolveOptions, model_choice.KinematicChoice | None, str]:
    """``kinematics="auto"``: whether a kinematic correction is used, by held-out prediction.

    ``refined`` is the solve without correction with the intrinsics chosen (``intrinsics_model``,
    a key of :data:`~handeye_cli.pipeline.model_choice.MODELS`, None: as ``opts`` asks): the
    comparison starts from it (:func:`handeye_cli.pipeline.model_choice.choose_kinematics`,
    every kind of :data:`KINEMATICS`; ``exact``: every fold solved), and it stays the answer
    unless a correction wins. When the intrinsics choice kept the closed form unrefined (``refined`` None), no
    correction is that closed form and the corrections start from ``default``, the
    default model's refinement (a wrong robot model is a reason for the closed form to
    predict better than a refinement that trusts the poses).

    Returns
    -------
    The refinement of the answer, the options it was solved with (``kinematics`` the
    correction chosen, or None), the comparison (None when there was none: nothing refined,
    too few images), and the note for the user.
    """
    unrefined = intrinsics_model == "closed-form" and default is not None and default.transform is not x0
    start = default if unrefined else refined
    if start is None or start.transform is x0 or not model_choice.enough_images(len(obs.images)):
        why = "the answer is not refined" if start is None or start.transform is x0 else "too few images to compare"
        return refined, opts, None, f"kinematic correction: none ({why})"
    full = model_choice.FullSolve.from_solve(start.transform, start.target, start.camera, start.info, True,
                                             start.robot_corrections)
    assert full is not None  # refined, with its noise levels
    if unrefined:  # the corrections are refined as the default is
        opts = model_choice.options_for("file", opts)  # type: ignore[assignment]
    free = opts.refine_intrinsics if opts.refine_intrinsics not in (False, "none") else False
    if unrefined:
        intrinsics = f"none is the closed form kept, the corrections {model_choice.MODEL_TEXT['file']}"
    else:
        intrinsics = f"intrinsics {model_choice.MODEL_TEXT[intrinsics_model]}" if intrinsics_model else \
            "intrinsics as asked"

    def terms(part: Observations, kind: str) -> tuple[Array, Array]:
        jacobians, sigma = kinematic_terms(part, replace(opts, kinematics=kind))
        assert jacobians is not None and sigma is not None
        return jacobians, sigma

    choice = model_choice.choose_kinematics(obs, full, free, intrinsics, KINEMATICS, terms,
                                            exact=exact, unrefined_method=opts.method if unrefined else None)
    if choice.chosen == model_choice.NO_CORRECTION:
        if unrefined:  # the closed form stays, as the intrinsics choice decided
            return refined, model_choice.options_for("closed-form", opts), choice, choice.note()  # type: ignore[return-value]
        assert refined is not None
        refined.info["kinematics"] = model_choice.NO_CORRECTION
        return refined, opts, choice, choice.note()
    opts = replace(opts, kinematics=choice.chosen)
    return refine_step(obs, x0, target0, opts), opts, choice, choice.note()


@record(frozen=False)
class _Solved:
    """What :func:`_solve_steps` found: the answer and all the result is made of but its residuals and budget.

    Attributes
    ----------
    obs : the observations solved (after the bad-pose search); ``obs_final`` the same through ``camera``.
    opts : the options the answer was solved with (the model chosen).
    x0, target0, sol : the closed form (``sol`` None for an OpenCV method): X and ``target2world``.
    x, target, camera : the answer (refined, or the closed form) and the intrinsics in the end.
        X (4, 4) is ``cam2gripper`` eye-in-hand, ``cam2base`` eye-to-hand; ``target2world`` is
        ``target2base``, or ``target2gripper``; metres.
    refined : the refinement of the answer, None when not refined.
    low : the fixed component's handling (:mod:`handeye_cli.core.low_dof`), or None.
    choice, kinematic : the model choice and the kinematic correction's comparison, or None.
    notes, warnings, outliers : for the result.
    """

    obs: Observations
    obs_final: Observations
    opts: SolveOptions
    x0: Array
    target0: Array
    sol: daniilidis.DaniilidisSolution | None
    x: Array
    target: Array
    camera: CameraIntrinsics
    refined: Refinement | None
    low: low_dof.LowDof | None
    choice: model_choice.ModelChoice | None
    kinematic: model_choice.KinematicChoice | None
    notes: list[str]
    warnings: list[str]
    outliers: dict[str, str]

    @property
    def transform(self) -> Array:
        """The answer X (:class:`~handeye_cli.pipeline.model_choice.FoldAnswer`)."""
        return self.x

    @property
    def refinement(self) -> dict[str, float | bool | str]:
        """The ``refinement:`` figures, empty when not refined."""
        return self.refined.info if self.refined else {}

    @property
    def method(self) -> str:
        """The closed form's method, ``+refined`` when the answer is refined."""
        return self.opts.method + ("+refined" if self.x is not self.x0 else "")


def _solve_steps(obs: Observations, opts: SolveOptions) -> _Solved:
    """Steps 1-6 of :func:`solve_observations`: everything but the residuals and the error budget."""
    if opts.working_point_cam_m is not None:
        check_working_point(opts.working_point_cam_m)
    check_enough_images(obs)
    # observe_session checks every pose where it enters; observations made otherwise (the
    # API) are checked here, before any solver multiplies a NaN or a pose 1e77 m away
    diagnostics.check_chain_poses(obs.gripper2base, obs.target2cam)
    notes, warnings = corner_order_messages(obs)
    notes[:0] = list(obs.notes)
    if opts.check_conventions:  # before the robot poses are judged: the board poses' own fits
        check_board_fits(obs)
        check_convention_mistakes(obs)
    outliers: dict[str, str] = {}
    if not opts.keep_all:
        obs, outliers, bad_pose_warnings = remove_bad_poses(obs, opts.seed)
        warnings += bad_pose_warnings
    # after the bad poses are gone: a bad pose's rotation error tilts the motions of a SCARA,
    # which would pass them for motions that determine every component
    motion_warnings, low = low_dof.check_motions(obs.hand2world, obs.target2cam, obs.setup, opts.fixed)
    warnings[:0] = motion_warnings
    x0, target0, sol = closed_form(opts.method, obs.hand2world, obs.target2cam)
    if low is not None:  # the component the user fixed (core/low_dof.py)
        x0, target0, sol = low.closed_form(obs.hand2world, obs.target2cam, x0, target0, sol)
    check_within_cell(obs.setup, x0, target0)
    auto_kinematics = opts.kinematics == AUTO_KINEMATICS
    if auto_kinematics:  # the intrinsics are chosen without correction, the correction after them
        opts = replace(opts, kinematics=None)
    refined = default = None
    choice = None
    if opts.kinematics is None and model_choice.applies(obs, opts):
        # the default model's refinement: the comparison starts from it, and it is the
        # answer when the default stays (the same solve the default would run)
        asked, opts = opts, model_choice.options_for("file", opts)  # type: ignore[assignment]
        default = refine_step(obs, x0, target0, opts)
        full = model_choice.FullSolve.from_solve(default.transform, default.target, default.camera, default.info,
                                                 default.transform is not x0, default.robot_corrections)
        choice = model_choice.choose_model(obs, asked, solve_fold, full=full)
        opts = model_choice.options_for(choice.chosen, opts)  # type: ignore[assignment]
        notes.append(choice.note())
        warnings += choice.warnings
        refined = default if choice.chosen == "file" else None
    if refined is None and (opts.refine or opts.refine_intrinsics not in (False, "none")):
        refined = refine_step(obs, x0, target0, opts)
    kinematic = None
    if auto_kinematics:
        refined, opts, kinematic, note = kinematics_choice_step(obs, x0, target0, opts, refined,
                                                                choice.chosen if choice else None, default)
        notes.append(note)
    if refined is not None:
        warnings += refined.warnings
    x, target = (refined.transform, refined.target) if refined else (x0, target0)
    check_within_cell(obs.setup, x, target)
    camera = refined.camera if refined else obs.camera
    try:
        obs_final = obs if camera is obs.camera else replace_camera(obs, camera)
    except SolveError as err:
        raise SolveError(
            f"the intrinsics refined on these images do not fit them ({err}): refine fewer intrinsics, "
            "or add images from more viewpoints"
        ) from err
    warnings += final_checks(obs_final, x, target, sol, opts.check_conventions)
    return _Solved(obs, obs_final, opts, x0, target0, sol, x, target, camera, refined, low, choice, kinematic,
                   notes, warnings, outliers)


def solve_fold(obs: Observations, options: SolveOptions) -> model_choice.FoldAnswer:
    """:func:`solve_observations` as the model choice's folds need it: the answer, without the
    residuals and the error budget of a result (nobody reads them there; the residuals alone
    are ~15 ms of a 240-image fold)."""
    return _solve_steps(obs, options)


def solve_observations(obs: Observations, options: SolveOptions | None = None) -> CalibrationResult:
    """Solve AX = XB on gathered observations, step by step.

    1. :func:`check_enough_images`, every pose finite and within the cell
       (:func:`handeye_cli.core.diagnostics.check_chain_poses`);
    2. :func:`check_board_fits` and :func:`check_convention_mistakes` (unless ``check_conventions`` is off);
    3. :func:`remove_bad_poses` (unless ``keep_all``), then the motions of the poses kept
       (:func:`handeye_cli.core.low_dof.check_motions`: rotations about one axis need ``fixed``);
    4. :func:`closed_form` (Daniilidis, or an OpenCV method);
    5. :func:`refine_step` with the focal check (unless ``refine`` is off and the intrinsics are fixed),
       the model by held-out prediction where ``choose_model`` applies, and with
       ``kinematics="auto"`` whether a kinematic correction is used (:func:`kinematics_choice_step`);
    6. :func:`final_checks`, then on the answer :func:`result_checks` (the board's size against
       the robot's motions, a board or camera moved during the session: warnings);
    7. :func:`budget_step`: the error budget, when the answer states a 1-sigma.
    """
    options = options or SolveOptions()
    options.check_given_noise()
    s = _solve_steps(obs, options)
    obs, x, target, refined, sol, low = s.obs, s.x, s.target, s.refined, s.sol, s.low
    warnings = [*s.warnings, *result_checks(s.obs_final, x, target)]
    n = len(obs.images)
    return CalibrationResult(
        setup=obs.setup,
        transform=x,
        target=target,
        camera=s.camera,
        images_used=list(obs.images),
        images_skipped=dict(obs.skipped),
        residuals=residuals_for(s.obs_final, x, target),
        method=s.method,
        motions_used=sol.motions_used if sol else n * (n - 1) // 2,
        motions_dropped=sol.motions_dropped if sol else 0,
        singular_values=sol.singular_values if sol else np.full(8, np.nan),
        warnings=warnings,
        notes=s.notes,
        closed_form=(s.x0, s.target0),
        transform_sigma=refined.transform_sigma if refined else None,
        target_sigma=refined.target_sigma if refined else None,
        outliers=s.outliers,
        refinement=s.refinement,
        corner_order_reversed=list(obs.corner_order_reversed),
        model_choice={**(s.choice.as_mapping() if s.choice else {}),
                      **({"kinematics": s.kinematic.as_mapping()} if s.kinematic else {})},
        # a given component's sigma is neither the robot's nor the corners': no budget splits it
        budget=budget_step(s.obs_final, x, refined, s.opts) if low is None else None,
        fixed=low.as_mapping(x, target) if low else {},
    )


def solve_session(
    images_dir: str | os.PathLike[str],
    poses: RobotPoses | str | os.PathLike[str],
    board: Board,
    camera: CameraIntrinsics | None = None,
    setup: str = "eye-in-hand",
    options: SolveOptions | None = None,
    jobs: int | None = None,
) -> CalibrationResult:
    """Calibrate from a folder of board images and the robot poses taken with them.

    Parameters
    ----------
    images_dir : folder of images.
    poses : robot poses (``gripper2base``: the TCP pose in the base frame) as a
        :class:`RobotPoses` (from :func:`handeye_cli.io.poses.read_robot_csv`), or the path
        of any pose file ``handeye solve`` reads (per-image CSV, pose log with times,
        ur_rtde recording, record.py output), matched to the images with the default pose
        options (other options, session.yaml capture times: a
        :class:`~handeye_cli.pipeline.session_input.SessionInput` and
        :meth:`~handeye_cli.pipeline.session_input.OpenedSession.observe`).
    board : the target.
    camera : intrinsics; None calibrates them from the same images.
    setup : ``"eye-in-hand"`` (answer ``cam2gripper``) or ``"eye-to-hand"`` (answer ``cam2base``).
    options : how to solve (method, bad-pose search, refinement); see :class:`SolveOptions`.
    jobs : detection threads (None: all cores).

    Returns
    -------
    CalibrationResult
    """
    if isinstance(poses, RobotPoses):
        obs = gather_observations(Path(images_dir), poses, board, camera, setup, DetectionPass(jobs=jobs))
    else:
        obs = observe_session(SessionPaths(Path(images_dir), Path(poses)), board, camera, setup, jobs=jobs)
    return solve_observations(obs, options)
