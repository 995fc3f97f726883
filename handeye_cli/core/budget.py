"""The error budget of a hand-eye result: what limits it, and a point's 1-sigma in the robot's frame.

The refinement (:mod:`handeye_cli.core.refine`) states the covariance of X in two parts
that add up: the part from the robot's pose error (the priors on the per-image pose
corrections, at the noise levels the refinement estimated) and the part from the image
corners (``RefineResult.x_covariance_robot``, ``x_covariance_corners``). Each is a
(6, 6) covariance of X: translation (m) per axis of X's destination frame (the gripper
for ``cam2gripper``, the base for ``cam2base``), rotation (rad) about the camera axes
(a right perturbation ``X @ exp(d)``).

A point ``p_cam`` seen by the camera is located in X's destination frame at
``p = R_X p_cam + t_X``; to first order X's error moves it by

    dp = d_t - R_X [p_cam]x d_r = J d,   J = [I | -R_X [p_cam]x]   (3 x 6),

so its covariance is ``J C J^T`` for each part. For eye-to-hand the destination frame is
the base; for eye-in-hand it is the gripper, and the point in the base frame is
``gripper2base @ p`` (its covariance turned by the gripper's rotation: the same total).
The rotation's share grows with the distance, so the working distance matters: the
default point is the board's mean position in the camera frame over the session.

This is the calibration's share only: the robot's own error when it later moves to the
point adds on top of it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.geometry import skew
from handeye_cli.core.records import record

Array = NDArray[np.float64]


@record
class ErrorBudget:
    """The split of a result's 1-sigma and the 1-sigma of a point located through it.

    Attributes
    ----------
    x_sigma_robot, x_sigma_corners : (6,) 1-sigma of X from each part (frames: module
        docstring; translation m, rotation rad). Their squares add up to X's variance.
    point_cam_m : (3,) the point, camera frame, metres.
    point_sigma_m : (3,) its 1-sigma per axis of the frame it is located in (X's
        destination frame, or the base when a ``gripper2base`` was given), metres.
    point_sigma_robot_m, point_sigma_corners_m : (3,) the same from each part.
    point_total_m, point_total_robot_m, point_total_corners_m : the root of the summed
        variances over the three axes (the RMS length of the point's error; frame-free).
    limiting : ``"robot"`` or ``"corners"``: the part with the larger share of the point's
        variance.
    advice : one sentence naming the limiting part and what would reduce it.
    """

    x_sigma_robot: Array
    x_sigma_corners: Array
    point_cam_m: Array
    point_sigma_m: Array
    point_sigma_robot_m: Array
    point_sigma_corners_m: Array
    point_total_m: float
    point_total_robot_m: float
    point_total_corners_m: float
    limiting: str
    advice: str


def point_jacobian(x: Array, point_cam_m: Array) -> Array:
    """(3, 6) d(point in X's destination frame) / d(X's error), frames of the module docstring.

    Parameters
    ----------
    x : (4, 4) the hand-eye transform (``cam2gripper`` or ``cam2base``).
    point_cam_m : (3,) the point in the camera frame, metres.
    """
    p = np.asarray(point_cam_m, dtype=float).reshape(3)
    return np.hstack([np.eye(3), -np.asarray(x, dtype=float)[:3, :3] @ skew(p)])


def mean_board_point_cam(target2cam: Array, object_points: list[Array]) -> Array:
    """(3,) the board's mean position in the camera frame over a session's images, metres.

    Parameters
    ----------
    target2cam : (N, 4, 4) the board pose of each image (target -> camera).
    object_points : N arrays (K_i, 3), the image's detected points in the target frame.
    """
    t2c = np.asarray(target2cam, dtype=float)
    centres = [t[:3, :3] @ np.mean(np.asarray(p, dtype=float), axis=0) + t[:3, 3] for t, p in zip(t2c, object_points)]
    return np.asarray(np.mean(centres, axis=0), dtype=float)


def error_budget(x: Array, cov_robot: Array, cov_corners: Array, point_cam_m: Array,
                 gripper2base: Array | None = None) -> ErrorBudget:
    """The error budget of X at a point: see the module docstring.

    Parameters
    ----------
    x : (4, 4) the hand-eye transform (``cam2gripper`` or ``cam2base``).
    cov_robot, cov_corners : (6, 6) X's covariance from the robot's pose error and from
        the image corners (``RefineResult.x_covariance_robot``, ``x_covariance_corners``).
    point_cam_m : (3,) the point in the camera frame, metres (e.g.
        :func:`mean_board_point_cam`).
    gripper2base : optional (4, 4) an arm pose, for eye-in-hand: the point's 1-sigma per
        axis is then given in the base frame (the totals do not change).
    """
    jac = point_jacobian(x, point_cam_m)
    if gripper2base is not None:
        jac = np.asarray(gripper2base, dtype=float)[:3, :3] @ jac
    c_rob = jac @ np.asarray(cov_robot, dtype=float) @ jac.T
    c_pix = jac @ np.asarray(cov_corners, dtype=float) @ jac.T
    var_rob, var_pix = np.clip(np.diag(c_rob), 0.0, None), np.clip(np.diag(c_pix), 0.0, None)
    tot_rob, tot_pix = float(np.sqrt(var_rob.sum())), float(np.sqrt(var_pix.sum()))
    total = float(np.hypot(tot_rob, tot_pix))
    limiting = "robot" if tot_rob >= tot_pix else "corners"
    share = 100.0 * max(tot_rob, tot_pix) ** 2 / max(total**2, 1e-300)
    if limiting == "robot":
        advice = (f"The robot's pose error limits the result ({share:.0f}% of the variance at this point): more "
                  "stations, spread wider in rotation, or a more repeatable robot would reduce it.")
    else:
        advice = (f"The image corners limit the result ({share:.0f}% of the variance at this point): a closer "
                  "or larger board, a finer camera, or more stations would reduce it.")
    return ErrorBudget(x_sigma_robot=np.sqrt(np.clip(np.diag(cov_robot), 0.0, None)),
                       x_sigma_corners=np.sqrt(np.clip(np.diag(cov_corners), 0.0, None)),
                       point_cam_m=np.asarray(point_cam_m, dtype=float).reshape(3),
                       point_sigma_m=np.sqrt(var_rob + var_pix), point_sigma_robot_m=np.sqrt(var_rob),
                       point_sigma_corners_m=np.sqrt(var_pix), point_total_m=total, point_total_robot_m=tot_rob,
                       point_total_corners_m=tot_pix, limiting=limiting, advice=advice)
