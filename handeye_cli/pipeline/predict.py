"""Predicting images through a hand-eye chain: the per-image checks verify and the model choice share.

For image i the chain ``hand2world_i @ X @ target2cam_i = target2world`` predicts the
board pose ``target2cam_i = inv(hand2world_i @ X) @ target2world``; its corners projected
through the intrinsics, against the detected corners, are the image's error in pixels
(:func:`check_images`). :mod:`handeye_cli.pipeline.verify` reports these figures;
:mod:`handeye_cli.pipeline.model_choice` predicts held-out images with them.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import daniilidis
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import invert_transform, rotation_angle, transform_difference
from handeye_cli.core.model import Observations
from handeye_cli.core.records import record
from handeye_cli.vision.detect import project_points

Array = NDArray[np.float64]


@record
class ImageCheck:
    """The checks of one image.

    Attributes
    ----------
    name : image file name.
    corner_ids : (K,) board corner ids detected.
    object_points : (K, 3) those corners in the target frame, metres.
    detected_px : (K, 2) detected corners, pixels.
    predicted_px : (K, 2) the corners projected through robot pose, hand-eye transform,
        target pose and intrinsics, pixels.
    rms_px, max_px : RMS and largest of ``|predicted_px - detected_px|``, pixels.
    rms_mm : RMS distance, on the predicted board plane, between where each detected
        corner's ray meets the board and where the corner is on the board, millimetres.
    target_translation_mm, target_rotation_deg : board pose implied by this image alone
        against the result's target.
    motion_translation_mm, motion_rotation_deg : RMS over the motions to every other image
        of the AX = XB residual ``inv(A X) @ X B``; NaN with a single image.
    pnp_rms_px : RMS of this image's own board pose fit (detection quality).
    predicted_target2cam : (4, 4) board pose in the camera frame predicted by the chain.
    measured_target2cam : (4, 4) board pose in the camera frame from this image (PnP).
    behind_camera : True when the prediction puts some corners behind the camera.
    """

    name: str
    corner_ids: NDArray[np.int64]
    object_points: Array
    detected_px: Array
    predicted_px: Array
    rms_px: float
    max_px: float
    rms_mm: float
    target_translation_mm: float
    target_rotation_deg: float
    motion_translation_mm: float
    motion_rotation_deg: float
    pnp_rms_px: float
    predicted_target2cam: Array
    measured_target2cam: Array
    behind_camera: bool = False

    @property
    def corners(self) -> int:
        return int(len(self.corner_ids))

    @property
    def errors_px(self) -> Array:
        """(K,) per-corner reprojection error, pixels."""
        return np.linalg.norm(self.predicted_px - self.detected_px, axis=1)


def board_plane_errors_m(object_points: Array, detected_px: Array, target2cam: Array,
                         camera: CameraIntrinsics) -> Array:
    """Distances on the board between the detected corners' rays and the corners.

    Each detected corner (pixels) is undistorted into a ray from the camera centre and
    intersected with the board plane (target z = 0) placed at ``target2cam``.

    Parameters
    ----------
    object_points : (K, 3) corners in the target frame, metres.
    detected_px : (K, 2) detected corners, pixels.
    target2cam : (4, 4) board pose in the camera frame.
    camera : intrinsics.

    Returns
    -------
    (K,) distances in metres, NaN where the ray misses the board plane (grazing view).
    """
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    norm = cv2.undistortPoints(np.asarray(detected_px, dtype=np.float64).reshape(-1, 1, 2), camera.camera_matrix,
                               camera.dist_coeffs, criteria=criteria).reshape(-1, 2)
    rays = np.c_[norm, np.ones(len(norm))]  # (K, 3) in the camera frame
    normal = target2cam[:3, 2]
    origin = target2cam[:3, 3]
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (origin @ normal) / denom
    hit_cam = rays * depth[:, None]
    hit_target = (hit_cam - origin) @ target2cam[:3, :3]  # R^T (p - t), row-wise
    dist = np.linalg.norm(hit_target[:, :2] - np.asarray(object_points)[:, :2], axis=1)
    bad = ~np.isfinite(depth) | (depth <= 0) | (np.abs(denom) < 1e-6)
    dist[bad] = np.nan
    return dist


def motion_residuals(hand2world: Array, x: Array, target2cam: Array) -> tuple[NDArray[np.int64], Array, Array]:
    """AX = XB residuals of the image pairs the solver uses (:func:`handeye_cli.core.daniilidis.motion_pairs`).

    Parameters
    ----------
    hand2world : (N, 4, 4) ``gripper2base`` (eye-in-hand) or ``base2gripper`` (eye-to-hand).
    x : (4, 4) the hand-eye transform.
    target2cam : (N, 4, 4) board poses from the images.

    Returns
    -------
    pairs : (P, 2) image pairs (i, j): every pair up to
        :data:`~handeye_cli.core.daniilidis.MAX_MOTION_PAIRS`, a bounded set beyond.
    translation_m, rotation_rad : (P,) the size of ``inv(A X) @ X B`` for
        ``A = inv(hand2world_j) @ hand2world_i``, ``B = target2cam_j @ inv(target2cam_i)``.
    """
    if len(hand2world) < 2:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros(0)
    a, b, pairs = daniilidis.motions_from_poses(hand2world, target2cam)
    e = invert_transform(a @ x) @ (x @ b)
    return pairs, np.linalg.norm(e[:, :3, 3], axis=1), np.asarray(rotation_angle(e[:, :3, :3]))


def _per_image_rms(pairs: NDArray[np.int64], values: Array, n: int) -> Array:
    """(n,) RMS of ``values`` over the pairs each image is in; NaN for an image in none."""
    img = pairs.ravel()
    sq = np.repeat(values**2, 2)
    counts = np.bincount(img, minlength=n).astype(float)
    sums = np.bincount(img, weights=sq, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(sums / counts)


def check_images(obs: Observations, x: Array, target2world: Array) -> list[ImageCheck]:
    """Run every per-image check of ``x`` and ``target2world`` on the observations.

    Parameters
    ----------
    obs : detections, robot poses and board poses of the images.
    x : (4, 4) ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand).
    target2world : (4, 4) ``target2base`` (eye-in-hand) or ``target2gripper`` (eye-to-hand).
    """
    hand2world = obs.hand2world
    pairs, mt, mr = motion_residuals(hand2world, x, obs.target2cam)
    n = len(obs.images)
    per_mt, per_mr = _per_image_rms(pairs, mt, n), _per_image_rms(pairs, mr, n)
    out = []
    for k, det in enumerate(obs.detections):
        predicted = invert_transform(hand2world[k] @ x) @ target2world
        proj = project_points(det.object_points, predicted, obs.camera)
        depth = det.object_points @ predicted[:3, :3].T[:, 2] + predicted[2, 3]
        err = np.linalg.norm(proj - det.image_points, axis=1)
        mm = board_plane_errors_m(det.object_points, det.image_points, predicted, obs.camera) * 1000.0
        implied = hand2world[k] @ x @ obs.target2cam[k]
        dt, dr = transform_difference(implied, target2world)
        out.append(
            ImageCheck(
                name=det.image,
                corner_ids=det.corner_ids,
                object_points=det.object_points,
                detected_px=det.image_points,
                predicted_px=proj,
                rms_px=float(np.sqrt(np.mean(err**2))),
                max_px=float(err.max()),
                rms_mm=float(np.sqrt(np.nanmean(mm**2))) if np.isfinite(mm).any() else float("nan"),
                target_translation_mm=dt * 1000.0,
                target_rotation_deg=float(np.rad2deg(dr)),
                motion_translation_mm=float(per_mt[k] * 1000.0),
                motion_rotation_deg=float(np.rad2deg(per_mr[k])),
                pnp_rms_px=float(obs.pnp_rms_px[k]),
                predicted_target2cam=predicted,
                measured_target2cam=obs.target2cam[k],
                behind_camera=bool(np.any(depth <= 0)),
            )
        )
    return out


def pooled_rms_px(checks: Sequence[ImageCheck]) -> float:
    """RMS over every corner of every image, pixels."""
    sq = np.concatenate([c.errors_px**2 for c in checks])
    return float(np.sqrt(np.mean(sq)))
