"""The data types of a calibration: detections, observations and the result (numpy only).

:class:`Detection` and :class:`DetectionOutcome` are what detection made of one image;
:class:`Observations` are the per-image robot poses, board poses and corners the solver
takes; :class:`CalibrationResult` (with an :class:`ImageResidual` per image) is what it
returns. The names of the answer and of the board pose for each setup
(:data:`TRANSFORM_NAMES`, :data:`TARGET_NAMES`) and the setups themselves
(:data:`SETUPS`) are defined here once.
"""

from __future__ import annotations

import math
from dataclasses import field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.budget import ErrorBudget
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import (
    invert_transform,
)
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Fewest usable images (board found, pose estimated) a solve accepts.
MIN_POSES = 3

#: OpenCV's hand-eye methods, by the names ``--method`` takes
#: (:mod:`handeye_cli.vision.opencv_methods` maps each to its OpenCV constant).
OPENCV_METHODS = ("tsai", "park", "horaud", "andreff", "opencv-daniilidis", "shah", "li")

#: The answer's name for each setup, and the board's.
TRANSFORM_NAMES = {"eye-in-hand": "cam2gripper", "eye-to-hand": "cam2base"}


TARGET_NAMES = {"eye-in-hand": "target2base", "eye-to-hand": "target2gripper"}


def destination_frame(transform_name: str) -> str:
    """The frame a transform named ``<source>2<destination>`` maps points into.

    ``cam2gripper`` -> ``gripper``, ``target2base`` -> ``base`` (docs/conventions.md: ``a2b``
    maps points in frame a into frame b). The names of :data:`TRANSFORM_NAMES` and
    :data:`TARGET_NAMES` hold one ``2``.
    """
    source, two, destination = transform_name.partition("2")
    if not (source and two and destination) or "2" in destination:
        raise ValueError(f"not a transform name <source>2<destination>: {transform_name!r}")
    return destination


@record(frozen=False)
class ImageResidual:
    """How well one image agrees with the solved chain.

    Attributes
    ----------
    reprojection_rms_px : RMS distance between detected corners and the corners
        projected through robot pose, hand-eye transform and target pose, pixels.
    reprojection_max_px : the largest such distance, pixels.
    target_translation_mm, target_rotation_deg : distance of the target pose implied
        by this image alone from the solved target pose.
    pnp_rms_px : RMS reprojection error of this image's own board pose (detection quality).
    corners : number of corners detected.
    """

    reprojection_rms_px: float
    reprojection_max_px: float
    target_translation_mm: float
    target_rotation_deg: float
    pnp_rms_px: float
    corners: int


@record(frozen=False)
class CalibrationResult:
    """A solved hand-eye calibration: what a solve returns and what a result file reads back as
    (:func:`handeye_cli.io.result_file.load_result`).

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    transform : (4, 4) the answer, named by :attr:`transform_name`: ``cam2gripper``
        (eye-in-hand) or ``cam2base`` (eye-to-hand); maps camera-frame points into
        the gripper (base) frame, metres.
    target : (4, 4) the board pose, named by :attr:`target_name`: ``target2base``
        (eye-in-hand) or ``target2gripper`` (eye-to-hand).
    camera : the intrinsics used (None for a result file that has none).
    images_used : image file names that entered the solve, in order.
    images_skipped : image file name -> reason it was left out.
    residuals : per image residuals (same order as ``images_used``).
    method : name of the solver.
    motions_used, motions_dropped : motion pairs used by the solver and left out
        because their rotation was near 0 or 180 degrees.
    singular_values : (8,) singular values of Daniilidis' T matrix.
    warnings : things the user should know.
    closed_form : (transform, target) of the closed-form solution before refinement.
    transform_sigma, target_sigma : (6,) 1-sigma uncertainty from the refinement:
        translation per axis of the destination frame (metres: gripper or base for the
        answer), rotation about the axes of the source frame (radians: camera, target).
    outliers : image -> reason, for images left out as bad poses (also in images_skipped).
    refinement : figures of the refinement (noise levels, costs, chi-square).
    notes : things done to the data the user should know of (not problems).
    model_choice : how the model was chosen by held-out prediction (``chosen``, ``folds``,
        ``images``, ``held_out_rms_px`` per candidate), or empty when it was given.
    corner_order_reversed : chessboard images whose corner order was turned (a half turn,
        or a quarter or half turn for a square board; see :mod:`handeye_cli.core.flips`).
    budget : the error budget (:func:`handeye_cli.core.budget.error_budget`): X's 1-sigma
        split into the robot's and the corners' parts, and the 1-sigma of the working
        point located through X, per axis of X's destination frame (gripper or base); None
        when the answer states no 1-sigma (or an older file has none).
    fixed : the translation component the user gave (``component``, ``transform``, ``frame``,
        ``value_mm``, ``sigma_mm``, ``how``, ...; :meth:`handeye_cli.core.low_dof.LowDof.as_mapping`),
        empty when the motions determined everything.
    path : the result file it was read from, None when solved here.

    A result read from a file holds what the file states; an older file's missing keys
    leave the defaults (no residuals of an image: NaN figures; unknown singular values: NaN).
    """

    setup: str
    transform: Array
    target: Array
    camera: CameraIntrinsics | None
    images_used: list[str]
    images_skipped: dict[str, str]
    residuals: list[ImageResidual]
    method: str = "daniilidis"
    motions_used: int = 0
    motions_dropped: int = 0
    singular_values: Array = field(default_factory=lambda: np.zeros(8))
    warnings: list[str] = field(default_factory=list)
    closed_form: tuple[Array, Array] | None = None
    transform_sigma: Array | None = None
    target_sigma: Array | None = None
    outliers: dict[str, str] = field(default_factory=dict)
    refinement: dict[str, float | bool | str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    corner_order_reversed: list[str] = field(default_factory=list)
    model_choice: dict[str, object] = field(default_factory=dict)
    budget: ErrorBudget | None = None
    fixed: dict[str, object] = field(default_factory=dict)
    path: Path | None = None

    @property
    def transform_name(self) -> str:
        """``cam2gripper`` or ``cam2base``."""
        return TRANSFORM_NAMES[self.setup]

    @property
    def target_name(self) -> str:
        """``target2base`` or ``target2gripper``."""
        return TARGET_NAMES[self.setup]

    @property
    def per_image_pnp_rms_px(self) -> dict[str, float]:
        """Image name -> RMS of its own board-pose fit at solve time (a fingerprint of the images)."""
        return {name: r.pnp_rms_px for name, r in zip(self.images_used, self.residuals) if math.isfinite(r.pnp_rms_px)}

    def summary_figures(self) -> dict[str, float]:
        """Overall residual figures (pixels, millimetres, degrees)."""
        rms = np.array([r.reprojection_rms_px for r in self.residuals])
        counts = np.array([r.corners for r in self.residuals])
        dt = np.array([r.target_translation_mm for r in self.residuals])
        dr = np.array([r.target_rotation_deg for r in self.residuals])
        return {
            "reprojection_rms_px": float(np.sqrt(np.sum(rms**2 * counts) / np.sum(counts))),
            "reprojection_max_px": float(max(r.reprojection_max_px for r in self.residuals)),
            "target_scatter_translation_mm": float(np.sqrt(np.mean(dt**2))),
            "target_scatter_rotation_deg": float(np.sqrt(np.mean(dr**2))),
        }


@record
class Observations:
    """Everything the solver needs, per used image: what a session's files become.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    images : image file names (no folder), in capture order.
    detections : the board corners found in each image.
    gripper2base : (N, 4, 4) the robot's TCP pose in its base frame (maps TCP-frame points
        into the base frame), metres, as the robot reported it for each image.
    target2cam : (N, 4, 4) board pose in the camera frame from PnP.
    pnp_rms_px : per image, the RMS reprojection error of its own board pose fit.
    camera : the intrinsics the board poses were estimated with.
    skipped : image name -> why it is not among ``images`` (no robot pose at its time,
        board not found, ...).
    pose_vectors : (N, 6) the pose file's own numbers per image, when it has them (for the
        convention checks), else None.
    corner_order_reversed, corner_order_ambiguous : chessboard images whose corner order
        was turned to agree with the others, or could not be decided.
    notes : what was done to the data on the way (pose file read, clock offset, images
        matched by time), for the user.

    ``hand2world`` is (N, 4, 4) ``gripper2base`` (eye-in-hand) or ``base2gripper`` (eye-to-hand).
    """

    setup: str
    images: list[str]
    detections: list[Detection]
    gripper2base: Array
    target2cam: Array
    pnp_rms_px: list[float]
    camera: CameraIntrinsics
    skipped: dict[str, str]
    pose_vectors: Array | None = None
    corner_order_reversed: tuple[str, ...] = ()
    corner_order_ambiguous: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def hand2world(self) -> Array:
        return self.gripper2base if self.setup == "eye-in-hand" else invert_transform(self.gripper2base)


@record
class Detection:
    """Corners of the target found in one image.

    Attributes
    ----------
    image : file name of the image (no folder).
    image_size : (width, height) pixels.
    corner_ids : (K,) int, corner ids of the board (see ``Board.corner_points``).
    image_points : (K, 2) float, pixel coordinates.
    object_points : (K, 3) float, the same corners in the target frame, metres.
    """

    image: str
    image_size: tuple[int, int]
    corner_ids: NDArray[np.int64]
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]


@record
class DetectionOutcome:
    """What detection made of one image: a detection, or the reason there is none."""

    image: str
    detection: Detection | None
    reason: str | None = None


#: How messages name the order of a grid board's points (a chessboard's inner corners, a circle
#: grid's centres), which a turn of the board maps onto itself (:mod:`handeye_cli.core.flips`).
GRID_ORDER = "grid point order"
SETUPS = ("eye-in-hand", "eye-to-hand")
