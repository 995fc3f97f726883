"""The touch test's prediction: board points in the robot base frame, each with its 1-sigma.

A result says where the camera is (``cam2gripper`` or ``cam2base``) and, eye-in-hand, where
the board lay during the calibration (``target2base``). The touch test checks it in the
cell: it predicts where board points are in the base frame, and the arm's tool tip is
driven to them (:mod:`handeye_cli.capture.touch`). This module is the prediction.

Estimates of the board pose in the base frame (``target2base``), each with a 6x6
covariance of a perturbation ``d = (dt, dr)``: ``dt`` added to the translation (metres,
base axes), ``dr`` a rotation on the right (radians, target axes), the parameterisation of
the result file's ``uncertainty`` block (docs/conventions.md):

- each fresh view :math:`k` (:func:`fresh_view`): eye-in-hand
  ``target2base = gripper2base_k @ cam2gripper @ target2cam_k``, eye-to-hand (the board now
  lies in the cell, in view of the fixed camera) ``target2base = cam2base @ target2cam_k``.
  Its covariance comes from the board pose's own fit (the corners' noise, estimated from
  the fit's residual and at least :data:`MIN_PIXEL_SIGMA_PX`, through the projection's
  Jacobian: :func:`target2cam_covariance`), the answer's stated 1-sigma and,
  eye-in-hand, the robot's pose noise the refinement estimated
  (``refinement.robot_sigma_mm``, ``robot_sigma_deg``), propagated to first order.
  Views from one still viewpoint share their errors (a rendered or real board seen from
  the same place has the same corner biases: the issue measured 20 stacked frames still
  0.64 mm off), so the views' mean keeps a single view's covariance, plus their scatter;
- eye-in-hand, the solve's own ``target2base`` (its stated 1-sigma): the board where it
  was during the calibration, from every calibration image, whose rotation is far better
  determined than one view's.

The two are combined by their information (:func:`combine_estimates`), after checking
that they agree (a Mahalanobis distance on 6 degrees of freedom, :data:`AGREE_CHI2`): a
board moved since the calibration, or an answer that puts it elsewhere, is told and the
fresh views alone are used. The correlation of the solve's board pose with its answer
(they come from the same images) is not in the result file; it is left out, which
overstates the fresh views' weight a little.

A point ``p_target`` then lies at ``R p_target + t`` in the base frame with covariance
``J C J^T``, ``J = [I, -R [p_target]x]``; the robot's own positioning error at the touch
(translation, and its rotation times the tip's distance from the TCP) is added to give
the 1-sigma of the miss the user will see (:class:`PointPrediction`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, DetectionError, UsageError
from handeye_cli.core.geometry import (
    mean_transform,
    rotation_from_rotvec,
    rotvec_from_rotation,
    skew,
    transform_from_rotation_translation,
)
from handeye_cli.core.model import CalibrationResult
from handeye_cli.core.records import record
from handeye_cli.pipeline.observe import unbiased_points
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam, project_points

Array = NDArray[np.float64]

#: The fresh views and the solve's board pose disagree beyond this squared Mahalanobis
#: distance (chi-square, 6 degrees of freedom, p = 0.001): the board moved, or the answer is off.
AGREE_CHI2 = 22.46
#: Smallest corner noise assumed for a fresh view's board pose, pixels per coordinate
#: (a fit's residual underestimates it with few corners; rendered images reach 0.04 px).
MIN_PIXEL_SIGMA_PX = 0.02
#: Farthest a board point given in the board frame may lie from the board's origin, metres.
MAX_POINT_DISTANCE_M = 2.0
#: Finite-difference step of the first-order propagation (metres and radians).
_STEP = 1e-7


@record
class FreshView:
    """One fresh camera frame's board pose, and where the arm was.

    Attributes
    ----------
    gripper2base : (4, 4) the TCP pose the controller reported while the frame was taken.
    target2cam : (4, 4) the board pose in the camera frame (PnP).
    target2cam_cov : (6, 6) its covariance: translation (m, camera axes) added, rotation (rad) on the right.
    corners : corners detected.
    pnp_rms_px : RMS reprojection error of the board pose fit, pixels.
    """

    gripper2base: Array
    target2cam: Array
    target2cam_cov: Array
    corners: int
    pnp_rms_px: float


@record
class PoseEstimate:
    """A board pose in the base frame with its covariance (the module docstring's perturbation)."""

    target2base: Array
    cov: Array


@record
class PointPrediction:
    """Where a board point is predicted in the robot base frame.

    Attributes
    ----------
    name : "corner 1".."corner 4", "centre", or "point k".
    point_target_m : (3,) the point in the board frame, metres.
    point_base_m : (3,) predicted in the base frame, metres.
    cov_base_m2 : (3, 3) covariance of the miss the user will see (prediction and the
        robot's positioning at the touch), base axes, m^2.
    sigma_mm : RMS length of that miss, sqrt(trace), mm: a miss beyond 3 of these is not chance.
    sigma_lateral_mm, sigma_normal_mm : its RMS parts in the board's plane and along its normal, mm.
    """

    name: str
    point_target_m: Array
    point_base_m: Array
    cov_base_m2: Array
    sigma_mm: float
    sigma_lateral_mm: float
    sigma_normal_mm: float


@record
class TouchPrediction:
    """The touch test's predicted board points (see the module docstring).

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    points : per board point, in the order given.
    target2base : (4, 4) the board pose used.
    normal_base : (3,) unit normal of the board's plane pointing to the camera's side (the printed face), base frame.
    views : fresh views used.
    fresh_vs_solve_mm, fresh_vs_solve_deg : eye-in-hand, how far the fresh views' board pose
        is from the solve's (translation, rotation); None eye-to-hand.
    fresh_vs_solve_chi2 : their squared Mahalanobis distance (6 degrees of freedom), None eye-to-hand.
    used : ``"fresh views and the solve's board pose"`` or ``"fresh views"``.
    notes : what the user should know (the board moved, ...).
    """

    setup: str
    points: list[PointPrediction]
    target2base: Array
    normal_base: Array
    views: int
    fresh_vs_solve_mm: float | None
    fresh_vs_solve_deg: float | None
    fresh_vs_solve_chi2: float | None
    used: str
    notes: list[str]


def board_moved(prediction: TouchPrediction) -> str | None:
    """Where the fresh views put the board against the solve's board pose, when they disagree beyond chance.

    None eye-to-hand (no solve's board pose to compare with) or when they agree
    (chi-square at most :data:`AGREE_CHI2`).
    """
    chi2, mm, deg = prediction.fresh_vs_solve_chi2, prediction.fresh_vs_solve_mm, prediction.fresh_vs_solve_deg
    if chi2 is None or mm is None or deg is None or chi2 <= AGREE_CHI2:
        return None
    return (f"the fresh views put the board {mm:.1f} mm and {deg:.2f} deg from the result's board pose (chi-square "
            f"{chi2:.0f} on 6 degrees of freedom, more than {AGREE_CHI2:g}): the result is off, or the board moved")


def _perturbed(a2b: Array, d: Array) -> Array:
    """``a2b`` with ``d[:3]`` added to its translation and the rotation ``d[3:]`` applied on the right."""
    return transform_from_rotation_translation(a2b[:3, :3] @ rotation_from_rotvec(d[3:]), a2b[:3, 3] + d[:3])


def _difference(a2b: Array, c2b: Array) -> Array:
    """The perturbation ``d`` (6,) with ``_perturbed(a2b, d) == c2b``."""
    return np.r_[c2b[:3, 3] - a2b[:3, 3], rotvec_from_rotation(a2b[:3, :3].T @ c2b[:3, :3])]


def board_points(board: Board, points_m: Sequence[Sequence[float]] | None = None) -> tuple[list[str], Array]:
    """The board points to touch: names and (K, 3) positions in the board frame, metres.

    Default: the four outermost points of the board's point grid (the corners of its
    bounding box in the board's plane, counter-clockwise from the first) and its centre.

    Raises
    ------
    UsageError
        A given point that is not 3 finite numbers within :data:`MAX_POINT_DISTANCE_M` of the board's origin.
    """
    if points_m is not None:
        arr = np.asarray(points_m, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0 or not np.all(np.isfinite(arr)):
            raise UsageError(f"touch points must be X,Y,Z triples of finite numbers in the board frame, got {points_m}")
        far = np.linalg.norm(arr, axis=1) > MAX_POINT_DISTANCE_M
        if np.any(far):
            k = int(np.argmax(far))
            raise UsageError(f"touch point {k + 1} lies {np.linalg.norm(arr[k]) * 1000:.0f} mm from the board's "
                             f"origin, more than {MAX_POINT_DISTANCE_M * 1000:.0f} mm: points are in the board frame")
        return [f"point {k + 1}" for k in range(len(arr))], arr
    grid = board.corner_points()
    (x0, y0), (x1, y1) = grid[:, :2].min(axis=0), grid[:, :2].max(axis=0)
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0],
                        [(x0 + x1) / 2, (y0 + y1) / 2, 0.0]])
    return ["corner 1", "corner 2", "corner 3", "corner 4", "centre"], corners


def target2cam_covariance(object_points: Array, target2cam: Array, camera: CameraIntrinsics,
                          pixel_sigma_px: float) -> Array:
    """(6, 6) covariance of a board pose fit to corners with ``pixel_sigma_px`` noise per coordinate.

    ``sigma^2 (J^T J)^-1`` with ``J`` the (2K, 6) Jacobian of the projected corners
    with respect to the perturbation (translation added, camera axes; rotation on the
    right, target axes), by central differences.

    Raises
    ------
    DetectionError
        The corners leave the pose undetermined (too few, or all in a line).
    """
    obj = np.asarray(object_points, dtype=float)
    jac = np.zeros((2 * len(obj), 6))
    for i in range(6):
        step = np.zeros(6)
        step[i] = 1e-6
        plus = project_points(obj, _perturbed(target2cam, step), camera)
        minus = project_points(obj, _perturbed(target2cam, -step), camera)
        jac[:, i] = ((plus - minus) / 2e-6).ravel()
    info = jac.T @ jac
    if np.linalg.cond(info) > 1e14:
        raise DetectionError("the board's corners in the fresh frame leave its pose undetermined: show more of it")
    return pixel_sigma_px**2 * np.linalg.inv(info)


def fresh_view(gray: NDArray[np.uint8], detector: BoardDetector, camera: CameraIntrinsics, gripper2base: Array,
               image: str = "fresh frame") -> FreshView:
    """Detect the board in a fresh grey frame and fit its pose (with its covariance).

    Parameters
    ----------
    gray : (H, W) uint8 image.
    gripper2base : (4, 4) the TCP pose while it was taken.

    Raises
    ------
    DetectionError
        The board is not found, or too little of it.
    """
    outcome = detector.detect(gray, image)
    if outcome.detection is None or len(outcome.detection.corner_ids) < 6:
        why = outcome.reason or "too few corners"
        raise DetectionError(f"the board is not in view in the {image} ({why}): the camera must see the whole "
                             "board before anything moves")
    detection = outcome.detection
    target2cam, rms = estimate_target2cam(detection, camera)
    unbiased = unbiased_points(detection, target2cam, camera, detector.board)  # circle centres: see its docstring
    if unbiased is not None:
        detection, target2cam, rms = unbiased
    k = len(detection.corner_ids)
    sigma = max(rms * math.sqrt(2 * k / max(2 * k - 6, 1)) / math.sqrt(2.0), MIN_PIXEL_SIGMA_PX)
    cov = target2cam_covariance(detection.object_points, target2cam, camera, sigma)
    return FreshView(np.asarray(gripper2base, dtype=float), target2cam, cov, k, rms)


def _result_sigma(result: CalibrationResult, key: str) -> Array:
    """(6,) the result's stated 1-sigma of ``transform`` or ``target`` in metres and radians."""
    sigma = result.transform_sigma if key == "transform" else result.target_sigma
    if sigma is None:
        raise DataError(f"{result_name(result)} states no 1-sigma (no uncertainty block: the solve was not refined, "
                        "or its covariance was singular): the touch test needs it to say how near the tip should come")
    return np.asarray(sigma, dtype=float)


def result_name(result: CalibrationResult) -> str:
    """The result's file name, or "the result" for one solved in this process."""
    return str(result.path) if result.path is not None else "the result"


def robot_sigma(result: CalibrationResult) -> tuple[float, float]:
    """(metres, radians) the robot's pose noise per axis the refinement estimated; (0, 0) when not stated."""
    mm, deg = result.refinement.get("robot_sigma_mm"), result.refinement.get("robot_sigma_deg")
    if not isinstance(mm, (int, float)) or not isinstance(deg, (int, float)) or not (
            math.isfinite(mm) and math.isfinite(deg)):
        return 0.0, 0.0
    return float(mm) / 1000.0, math.radians(float(deg))


def _propagate(function: Callable[..., Array], centres: Sequence[Array], covs: Sequence[Array], out: Array) -> Array:
    """First-order covariance (6, 6) of ``_difference(out, function(*perturbed centres))`` (central differences)."""
    blocks = []
    for index in range(len(centres)):
        jac = np.zeros((6, 6))
        for i in range(6):
            step = np.zeros(6)
            step[i] = _STEP
            args_plus = [_perturbed(c, step) if j == index else c for j, c in enumerate(centres)]
            args_minus = [_perturbed(c, -step) if j == index else c for j, c in enumerate(centres)]
            jac[:, i] = (_difference(out, function(*args_plus)) - _difference(out, function(*args_minus))) / (2 * _STEP)
        blocks.append(jac @ covs[index] @ jac.T)
    return np.sum(blocks, axis=0)


def _target2base_eye_in_hand(gripper2base: Array, cam2gripper: Array, target2cam: Array) -> Array:
    return gripper2base @ cam2gripper @ target2cam


def _target2base_eye_to_hand(cam2base: Array, target2cam: Array) -> Array:
    return cam2base @ target2cam


def fresh_estimate(result: CalibrationResult, views: Sequence[FreshView]) -> PoseEstimate:
    """The board pose in the base frame from the fresh views (see the module docstring)."""
    if not views:
        raise DetectionError("no fresh frame of the board: the camera must see it before anything moves")
    x_cov = np.diag(_result_sigma(result, "transform") ** 2)
    robot_m, robot_rad = robot_sigma(result)
    g_cov = np.diag(np.r_[np.full(3, robot_m**2), np.full(3, robot_rad**2)])
    cam2hand = np.asarray(result.transform, dtype=float)
    estimates, covs = [], []
    for view in views:
        chain: Callable[..., Array]
        if result.setup == "eye-in-hand":
            chain = _target2base_eye_in_hand
            centres = [view.gripper2base, cam2hand, view.target2cam]
            parts = [g_cov, x_cov, view.target2cam_cov]
        else:
            chain = _target2base_eye_to_hand
            centres, parts = [cam2hand, view.target2cam], [x_cov, view.target2cam_cov]
        target2base = chain(*centres)
        estimates.append(target2base)
        covs.append(_propagate(chain, centres, parts, target2base))
    mean = mean_transform(np.array(estimates))
    cov = np.mean(covs, axis=0)  # one viewpoint: the views share their errors (no 1/N)
    if len(views) > 1:
        spread = np.array([_difference(mean, e) for e in estimates])
        cov = cov + np.cov(spread.T)
    return PoseEstimate(mean, cov)


def combine_estimates(a: PoseEstimate, b: PoseEstimate) -> tuple[PoseEstimate, float]:
    """The information-weighted combination of two board poses, and their squared Mahalanobis distance."""
    d = _difference(a.target2base, b.target2base)
    chi2 = float(d @ np.linalg.solve(a.cov + b.cov, d))
    info_a, info_b = np.linalg.inv(a.cov), np.linalg.inv(b.cov)
    cov = np.linalg.inv(info_a + info_b)
    return PoseEstimate(_perturbed(a.target2base, cov @ info_b @ d), cov), chi2


def predict_points(result: CalibrationResult, views: Sequence[FreshView], names: Sequence[str], points_target_m: Array,
                   tip_lever_m: float = 0.0) -> TouchPrediction:
    """Board points in the base frame with the 1-sigma of the miss (see the module docstring).

    Parameters
    ----------
    result : the calibration.
    views : fresh views of the board (:func:`fresh_view`), taken with the arm still.
    names, points_target_m : (K,) and (K, 3) from :func:`board_points`.
    tip_lever_m : distance of the tool tip from the TCP the controller reports (its
        rotation noise moves the tip by this lever), metres.

    Raises
    ------
    DataError
        The result states no 1-sigma; no fresh view.
    """
    fresh = fresh_estimate(result, views)
    notes: list[str] = []
    moved_mm = moved_deg = chi2 = None
    used = "fresh views"
    estimate = fresh
    if result.setup == "eye-in-hand":
        solve = PoseEstimate(np.asarray(result.target, dtype=float), np.diag(_result_sigma(result, "target") ** 2))
        d = _difference(solve.target2base, fresh.target2base)
        moved_mm, moved_deg = float(np.linalg.norm(d[:3]) * 1000.0), math.degrees(float(np.linalg.norm(d[3:])))
        combined, chi2 = combine_estimates(solve, fresh)
        if chi2 <= AGREE_CHI2:
            estimate, used = combined, "fresh views and the solve's board pose"
        else:
            notes.append(f"the board is {moved_mm:.1f} mm and {moved_deg:.2f} deg from where the solve put it "
                         f"(chi-square {chi2:.0f} on 6 degrees of freedom, more than {AGREE_CHI2:g}): it was moved "
                         "since the calibration, or the result is off; the points come from the fresh views alone")
    rotation, translation = estimate.target2base[:3, :3], estimate.target2base[:3, 3]
    normal = rotation[:, 2].copy()
    cam2hand = np.asarray(result.transform, dtype=float)
    camera_position = (views[0].gripper2base @ cam2hand if result.setup == "eye-in-hand" else cam2hand)[:3, 3]
    if float(normal @ (camera_position - translation)) < 0:
        normal = -normal  # towards the camera: the printed face
    robot_m, robot_rad = robot_sigma(result)
    robot_cov = (robot_m**2 + (robot_rad * tip_lever_m) ** 2) * np.eye(3)
    points = []
    for name, p in zip(names, np.asarray(points_target_m, dtype=float), strict=True):
        jac = np.hstack([np.eye(3), -rotation @ skew(p)])
        cov = jac @ estimate.cov @ jac.T + robot_cov
        normal_var = float(normal @ cov @ normal)
        total = float(np.trace(cov))
        points.append(PointPrediction(
            name, p, rotation @ p + translation, cov, math.sqrt(total) * 1000.0,
            math.sqrt(max(total - normal_var, 0.0)) * 1000.0, math.sqrt(max(normal_var, 0.0)) * 1000.0))
    return TouchPrediction(result.setup, points, estimate.target2base, normal, len(views), moved_mm, moved_deg, chi2,
                           used, notes)
