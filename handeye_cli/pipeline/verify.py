"""``handeye verify``: independent checks of a hand-eye result on a session of board images.

The solve's own residuals say how well a model fits the data it was fitted to. This
module checks a result file against a session, ideally a fresh one captured after the
solve with the same rig, through the whole chain a robot cell relies on. For every
image i with robot pose ``gripper2base_i`` and detected board corners:

* **reprojection**: the board pose the result predicts for the image,
  ``target2cam_i = inv(hand2world_i @ X) @ target2world`` (``X`` = ``cam2gripper`` or
  ``cam2base``, ``target2world`` = the result's ``target2base`` or ``target2gripper``,
  ``hand2world_i`` = ``gripper2base_i`` or its inverse for eye-to-hand), projects the
  board's corners through the intrinsics; the distances to the detected corners are
  the error in pixels. Each detected corner is also cast back as a ray onto the
  predicted board plane: its distance from the corner's true position on the board is
  the same error in millimetres.
* **consistency**: the board pose implied by this image alone,
  ``hand2world_i @ X @ target2cam_pnp_i``, against the result's target (mm, degrees).
* **AX = XB**: for every other image j, the hand motion ``A = inv(hand2world_j) @
  hand2world_i`` and the camera motion ``B = target2cam_j @ inv(target2cam_i)`` should
  satisfy ``A X = X B``; ``inv(A X) @ X B`` (a motion of the camera frame of image i)
  is the residual, in mm and degrees.

Cross-validation (:func:`cross_validate`) solves without each fold of images and
predicts the fold's images with that solution: the honest figure of how well the
calibration predicts images it has not seen.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import (
    DetectionError,
    Metavar,
    ResultFileError,
    SessionError,
    SolveError,
    UsageError,
    option,
)
from handeye_cli.core.flips import has_turn_symmetry, orient_to_chain
from handeye_cli.core.geometry import mean_transform, transform_difference
from handeye_cli.core.model import GRID_ORDER, CalibrationResult, Observations
from handeye_cli.core.records import record
from handeye_cli.io.result_file import load_result
from handeye_cli.io.session import read_session_setup
from handeye_cli.pipeline.figures import format_figure
from handeye_cli.pipeline.observe import subset_observations, usable_board_poses
from handeye_cli.pipeline.predict import ImageCheck, check_images, motion_residuals, pooled_rms_px
from handeye_cli.pipeline.session_input import OpenedSession, SessionInput, open_session
from handeye_cli.pipeline.solve import MIN_POSES, solve_observations

Array = NDArray[np.float64]

#: Overall reprojection RMS (pixels) the verdict is judged against when no threshold is given.
DEFAULT_MAX_RMS_PX = 1.0
#: An image is pointed out when its RMS exceeds this many times the median image RMS ...
OUTLIER_FACTOR = 3.0
#: ... and this many pixels.
OUTLIER_MIN_PX = 0.5


@record
class VerifyChecks:
    """What ``handeye verify`` judges and measures besides the figures.

    Attributes
    ----------
    max_rms_px : verdict threshold, pixels (None: :data:`DEFAULT_MAX_RMS_PX`).
    cv_folds : K-fold cross-validation, an int >= 2 or ``"loo"`` (None: none).

    Raises
    ------
    UsageError
        A threshold that is not a positive number of pixels, or folds that are neither.
    """

    max_rms_px: float | None = None
    cv_folds: int | str | None = None

    def __post_init__(self) -> None:
        folds = self.cv_folds
        if isinstance(folds, str):
            text = folds.strip().lower()
            if text in ("loo", "leave-one-out"):
                folds = "loo"
            else:
                try:
                    folds = int(text)
                except ValueError:
                    raise UsageError(f"{option('cv_folds', folds)} is not a number of folds: "
                                     "give an integer >= 2, or loo for leave-one-out") from None
        if isinstance(folds, int) and folds < 2:
            raise UsageError(
                f"{option('cv_folds', folds)}: cross-validation needs 2 folds or more, or loo for leave-one-out"
            )
        object.__setattr__(self, "cv_folds", folds)
        px = self.max_rms_px
        if px is not None and not (px > 0 and math.isfinite(px)):
            raise UsageError(f"{option('max_rms_px')} must be a positive number of pixels, got {px}")

    def folds_for(self, n_images: int) -> int | None:
        """K for ``n_images`` images (leave-one-out: ``n_images``), or None."""
        return n_images if self.cv_folds == "loo" else self.cv_folds  # type: ignore[return-value]


# ------------------------------------------------------------ cross-validation


@record
class CrossValidation:
    """K-fold cross-validation of the solve on one session.

    Attributes
    ----------
    folds : number of folds (= number of images for leave-one-out).
    fold_of : (N,) fold of each image (image i is in fold ``i % folds``).
    predicted : per image, the checks of the fold's solution (solved without the image).
    rms_px, max_px : predicted reprojection error over every corner, pixels.
    rms_mm : the same back-projected onto the board, millimetres (RMS over images).
    in_sample_rms_px : the same figure for the solution on all images, evaluated on them.
    spread_translation_mm, spread_rotation_deg : RMS distance of the fold solutions from
        the all-image solution: how much the answer moves when some images are left out.
    """

    folds: int
    fold_of: list[int]
    predicted: list[ImageCheck]
    rms_px: float
    max_px: float
    rms_mm: float
    in_sample_rms_px: float
    spread_translation_mm: float
    spread_rotation_deg: float

    @property
    def leave_one_out(self) -> bool:
        return self.folds == len(self.fold_of)


def check_folds(n_images: int, folds: int) -> None:
    """Refuse a fold count that leaves a training set too small to solve.

    Raises
    ------
    UsageError
        ``folds`` < 2, more folds than images, or fewer than the minimum images to solve
        left once the largest fold is taken out.
    """
    if folds < 2:
        raise UsageError(f"{option('cv_folds')} needs at least 2 folds, got {folds}: use {option('cv_folds', 5)}, "
                         f"or {option('cv_folds', 'loo')} for leave-one-out")
    if folds > n_images:
        raise UsageError(
            f"{option('cv_folds', folds)} but only {n_images} usable images: use {option('cv_folds', n_images)} "
            "(leave-one-out) or fewer folds"
        )
    largest = -(-n_images // folds)
    if n_images - largest < MIN_POSES:
        raise UsageError(
            f"{option('cv_folds', folds)} on {n_images} images leaves {n_images - largest} images to solve from, "
            f"at least {MIN_POSES} are needed: use more images or more folds"
        )


def cross_validate(obs: Observations, folds: int,
                   solve: Callable[[Observations], object] = solve_observations) -> CrossValidation:
    """Solve without each fold, predict the fold's images; compare with the in-sample fit.

    Parameters
    ----------
    obs : the session's observations (all usable images).
    folds : K; image i belongs to fold ``i % K`` (interleaved, so that every fold spans
        the capture). ``K = N`` is leave-one-out.
    solve : the solver; returns an object with ``transform`` and ``target``
        (:func:`handeye_cli.pipeline.solve.solve_observations`).

    Raises
    ------
    UsageError
        A fold count the images cannot support (see :func:`check_folds`).
    SolveError
        The images left after taking out a fold do not determine the transform.
    """
    n = len(obs.images)
    check_folds(n, folds)
    full = solve(obs)
    full_camera = getattr(full, "camera", None)
    in_obs = replace(obs, camera=full_camera) if isinstance(full_camera, CameraIntrinsics) else obs
    in_sample = check_images(in_obs, full.transform, full.target)  # type: ignore[attr-defined]
    fold_of = [k % folds for k in range(n)]
    predicted: list[ImageCheck | None] = [None] * n
    spreads_t, spreads_r = [], []
    for f in range(folds):
        test = [k for k in range(n) if fold_of[k] == f]
        train = [k for k in range(n) if fold_of[k] != f]
        try:
            sol = solve(subset_observations(obs, train))
        except SolveError as err:
            held = ", ".join(obs.images[k] for k in test[:3]) + (", ..." if len(test) > 3 else "")
            raise SolveError(f"cross-validation fold {f + 1}/{folds} (without {held}): {err}") from err
        held_out = subset_observations(obs, test)
        fold_camera = getattr(sol, "camera", None)
        if isinstance(fold_camera, CameraIntrinsics) and fold_camera is not obs.camera:
            held_out = replace(held_out, camera=fold_camera)  # a solve that refines the intrinsics predicts with them
        checks = check_images(held_out, sol.transform, sol.target)  # type: ignore[attr-defined]
        for k, c in zip(test, checks):
            predicted[k] = c
        dt, dr = transform_difference(sol.transform, full.transform)  # type: ignore[attr-defined]
        spreads_t.append(dt)
        spreads_r.append(dr)
    preds = [p for p in predicted if p is not None]
    mm = np.array([p.rms_mm for p in preds])
    return CrossValidation(folds=folds, fold_of=fold_of, predicted=preds, rms_px=pooled_rms_px(preds),
                           max_px=float(max(p.max_px for p in preds)), rms_mm=float(np.sqrt(np.nanmean(mm**2))),
                           in_sample_rms_px=pooled_rms_px(in_sample),
                           spread_translation_mm=float(np.sqrt(np.mean(np.square(spreads_t))) * 1000.0),
                           spread_rotation_deg=float(np.rad2deg(np.sqrt(np.mean(np.square(spreads_r))))))


# ------------------------------------------------------------------ overall


@record
class Verification:
    """Everything ``handeye verify`` measured.

    Attributes
    ----------
    result : the result checked.
    camera : intrinsics used for the projection.
    camera_source : ``"result"`` or the camera file given with ``--camera``.
    images : per-image checks, in capture order.
    skipped : image name -> why it could not be checked (board not found, ...).
    same_images_as_solve : True when these are the images the result was solved from
        (same names, same board pose fit figures): the check then measures the fit.
    rms_px, max_px : reprojection error over every corner of every image, pixels.
    median_image_rms_px : median of the per-image RMS.
    rms_mm : per-image board-plane RMS, pooled, millimetres.
    pnp_rms_px : RMS of the images' own board pose fits: the floor set by detection.
    consistency_translation_mm, consistency_rotation_deg : RMS over images of the
        distance between the board pose implied by each image and the result's target.
    motion_translation_mm, motion_rotation_deg : RMS of the AX = XB residual over every
        pair of images (NaN with one image).
    session_target : (4, 4) the board pose this session implies (mean over images).
    target_offset_translation_mm, target_offset_rotation_deg : its distance from the
        result's target: large when the board (or its mount) moved since the solve.
    refit_target_rms_px : reprojection RMS with ``session_target`` in place of the result's.
    max_rms_px : the threshold of the verdict, pixels; ``threshold_given`` says whether
        the user set it (``--max-rms-px``) or it is :data:`DEFAULT_MAX_RMS_PX`.
    passed : ``rms_px <= max_rms_px``.
    notes : things the user should look at.
    cross_validation : present when asked for.
    """

    result: CalibrationResult
    camera: CameraIntrinsics
    camera_source: str
    images: list[ImageCheck]
    skipped: dict[str, str]
    same_images_as_solve: bool
    rms_px: float
    max_px: float
    median_image_rms_px: float
    rms_mm: float
    pnp_rms_px: float
    consistency_translation_mm: float
    consistency_rotation_deg: float
    motion_translation_mm: float
    motion_rotation_deg: float
    motions: int
    session_target: Array
    target_offset_translation_mm: float
    target_offset_rotation_deg: float
    refit_target_rms_px: float
    max_rms_px: float
    threshold_given: bool
    passed: bool
    notes: list[str] = field(default_factory=list)
    cross_validation: CrossValidation | None = None

    @property
    def verdict(self) -> str:
        """``"pass"`` or ``"fail"``."""
        return "pass" if self.passed else "fail"

    def worst_images(self, count: int = 3) -> list[ImageCheck]:
        """The images with the largest reprojection RMS, worst first."""
        return sorted(self.images, key=lambda c: -c.rms_px)[:count]

    @property
    def verdict_line(self) -> str:
        """One sentence: pass or fail, the figure, the threshold and where it came from."""
        how = "threshold as given" if self.threshold_given else f"default threshold; set it with {option('max_rms_px')}"
        rel = "<=" if self.passed else ">"
        worst = self.worst_images(1)[0]
        return (
            f"{self.verdict.upper()}: reprojection RMS {format_figure(self.rms_px)} px {rel} {self.max_rms_px:g} px "
            f"({how}) over {len(self.images)} images; worst {worst.name} {format_figure(worst.rms_px)} px"
        )


def _same_images(result: CalibrationResult, checks: Sequence[ImageCheck]) -> bool:
    """True when every image the result was solved from is here, with the same board pose fit.

    The images a solve left out as bad poses may be here too. The board pose fit
    (``pnp_rms_px``) depends on the image and the intrinsics only, so a fresh session
    whose images happen to have the same names does not match.
    """
    by_name = {c.name: c for c in checks}
    if not result.images_used:
        return False
    for name in result.images_used:
        stored = result.per_image_pnp_rms_px.get(name)
        c = by_name.get(name)
        if c is None or stored is None or abs(stored - c.pnp_rms_px) > 1e-6 * max(1.0, stored):
            return False
    return True


def verify_observations(obs: Observations, result: CalibrationResult, check: VerifyChecks | None = None,
                        camera_source: str = "result") -> Verification:
    """Check a result against a session's observations.

    Parameters
    ----------
    obs : the session's detections, robot poses and board poses (with the intrinsics to
        use in ``obs.camera``), from :func:`handeye_cli.pipeline.observe.gather_observations`.
    result : the result to check; its setup must be ``obs.setup``.
    check : the verdict threshold and the cross-validation folds on these observations
        (None: the default threshold, no cross-validation).
    camera_source : where ``obs.camera`` came from, for the report.

    Raises
    ------
    SessionError
        The setups differ.
    DetectionError
        No image could be checked.
    """
    check = check or VerifyChecks()
    max_rms_px, cv_folds = check.max_rms_px, check.folds_for(len(obs.images))
    if obs.setup != result.setup:
        raise SessionError(f"the session is {obs.setup} but {result.path} is an {result.setup} result")
    obs = usable_board_poses(obs)
    if not obs.images:
        raise DetectionError("no image has a board pose to check: " + "; ".join(sorted(set(obs.skipped.values()))[:3]))
    x, target = result.transform, result.target
    checks = check_images(obs, x, target)
    hand2world = obs.hand2world
    implied = np.array([hand2world[k] @ x @ obs.target2cam[k] for k in range(len(checks))])
    session_target = mean_transform(implied)
    off_t, off_r = transform_difference(session_target, target)
    refit = check_images(obs, x, session_target)
    _, mt, mr = motion_residuals(hand2world, x, obs.target2cam)
    n_motions = len(mt)
    rms = pooled_rms_px(checks)
    per_rms = np.array([c.rms_px for c in checks])
    mm = np.array([c.rms_mm for c in checks])
    counts = np.array([c.corners for c in checks], dtype=float)
    mm_ok = np.isfinite(mm)
    rms_mm = float(np.sqrt(np.sum(mm[mm_ok] ** 2 * counts[mm_ok]) / counts[mm_ok].sum())) if mm_ok.any() else math.nan
    threshold = DEFAULT_MAX_RMS_PX if max_rms_px is None else float(max_rms_px)
    pnp = np.sqrt(np.sum(np.square(obs.pnp_rms_px) * counts) / counts.sum())
    ct = np.array([c.target_translation_mm for c in checks])
    cr = np.array([c.target_rotation_deg for c in checks])
    cv = cross_validate(obs, cv_folds) if cv_folds is not None else None
    # Scatter of the implied board poses about their own mean (not about the result's target).
    scatter_mm = float(np.sqrt(np.mean(np.sum((implied[:, :3, 3] - session_target[:3, 3]) ** 2, axis=1)))) * 1000.0
    notes = list(obs.notes) + _notes(result, checks, rms, float(np.median(per_rms)), off_t * 1000.0,
                                     float(np.rad2deg(off_r)), scatter_mm, pooled_rms_px(refit), threshold, obs, cv)
    return Verification(result=result,
                        camera=obs.camera,
                        camera_source=camera_source,
                        images=checks,
                        skipped=dict(obs.skipped),
                        same_images_as_solve=_same_images(result, checks),
                        rms_px=rms,
                        max_px=float(max(c.max_px for c in checks)),
                        median_image_rms_px=float(np.median(per_rms)),
                        rms_mm=rms_mm,
                        pnp_rms_px=float(pnp),
                        consistency_translation_mm=float(np.sqrt(np.mean(ct**2))),
                        consistency_rotation_deg=float(np.sqrt(np.mean(cr**2))),
                        motion_translation_mm=float(np.sqrt(np.mean(mt**2)) * 1000.0) if n_motions else float("nan"),
                        motion_rotation_deg=float(np.rad2deg(np.sqrt(np.mean(mr**2)))) if n_motions else float("nan"),
                        motions=n_motions,
                        session_target=session_target,
                        target_offset_translation_mm=off_t * 1000.0,
                        target_offset_rotation_deg=float(np.rad2deg(off_r)),
                        refit_target_rms_px=pooled_rms_px(refit),
                        max_rms_px=threshold,
                        threshold_given=max_rms_px is not None,
                        passed=bool(rms <= threshold),
                        notes=notes,
                        cross_validation=cv)


def _notes(result: CalibrationResult, checks: Sequence[ImageCheck], rms: float, median: float, offset_mm: float,
           offset_deg: float, scatter_mm: float, refit_rms: float, threshold: float, obs: Observations,
           cv: CrossValidation | None) -> list[str]:
    notes = []
    if _same_images(result, checks):
        notes.append("these are the images the result was solved from: the figures measure the fit, not the accuracy; "
                     "verify on a session captured afterwards, or quote the cross-validation figure "
                     f"({option('cv_folds')})")
    behind = [c.name for c in checks if c.behind_camera]
    if behind:
        notes.append(
            f"the result puts the board behind the camera in {len(behind)} image(s) ({', '.join(behind[:3])}): "
            f"is {result.path.name} the result of this rig and setup?"
        )
    for c in sorted(checks, key=lambda c: -c.rms_px):
        if c.rms_px > OUTLIER_FACTOR * median and c.rms_px > OUTLIER_MIN_PX:
            notes.append(f"{c.name} reprojects at {format_figure(c.rms_px, 2)} px, "
                         f"{format_figure(c.rms_px / max(median, 1e-12), 1)}x the median image "
                         f"(its own board fit: {format_figure(c.pnp_rms_px, 2)} px): check its robot pose "
                         "(recorded while moving?)")
    board_off = len(checks) >= 3 and offset_mm > max(1.0, 3.0 * scatter_mm / np.sqrt(len(checks)))
    if board_off and rms > threshold:
        if refit_rms <= threshold and _same_images(result, checks):
            notes.append(
                f"the result's {result.target_name} is {offset_mm:.2f} mm, {offset_deg:.3f} deg from the board pose "
                f"its own images imply (with that pose the transform reprojects at {format_figure(refit_rms)} px): "
                "was the result file edited?"
            )
        elif refit_rms <= threshold:
            what = "the board" if result.setup == "eye-in-hand" else "the board on its flange mount"
            notes.append(
                f"the board pose this session implies is {offset_mm:.2f} mm, {offset_deg:.3f} deg from the result's "
                f"{result.target_name}, and with the board pose re-fitted to this session the transform reprojects at "
                f"{format_figure(refit_rms)} px: if {what} moved since the solve, the transform itself still holds"
            )
        else:
            notes.append(
                f"re-fitting the board pose to these images still leaves {format_figure(refit_rms)} px: "
                "the transform itself is off (or the camera mount, the TCP or the intrinsics changed since the solve)"
            )
    if (
        cv is not None
        and result.camera is not None
        and result.camera.source == "calibrated"
        and obs.camera is result.camera
    ):
        notes.append("the intrinsics were calibrated from the solving images: cross-validation keeps them fixed, "
                     "so its figure is still slightly optimistic")
    return notes


# ------------------------------------------------------------------ sessions


def _check_image_size(camera: CameraIntrinsics, camera_source: str, images: Sequence[Path]) -> None:
    """Refuse intrinsics made for another resolution than the session's first readable image."""
    if camera.image_size is None:
        return
    from handeye_cli.vision.detect import read_gray

    for path in images:
        gray = read_gray(path)
        if gray is None:
            continue
        size = (int(gray.shape[1]), int(gray.shape[0]))
        if size != camera.image_size:
            where = (
                "the result's intrinsics are" if camera_source == "result" else f"the camera file {camera_source} is"
            )
            raise SessionError(f"{where} for {camera.image_size[0]}x{camera.image_size[1]} images but {path.name} is "
                               f"{size[0]}x{size[1]}: verify with a result of this camera at this resolution, "
                               f"or pass {option('camera', Metavar('FILE'))}")
        return


@record
class SessionVerification:
    """:func:`verify_session`'s answer: the verification and what it was computed from.

    Attributes
    ----------
    verification : the figures.
    observations : detections, robot poses and board poses of the session.
    board : the target.
    images_dir : the session's images folder.
    robot_poses : the session's robot pose file.
    image_paths : image name (as in the checks) -> its file.
    """

    verification: Verification
    observations: Observations
    board: Board
    images_dir: Path
    robot_poses: Path
    image_paths: dict[str, Path] = field(default_factory=dict)


def verify_session(result_path: str | os.PathLike[str], session: SessionInput | str | os.PathLike[str] | None = None,
                   max_rms_px: float | None = None, cv_folds: int | str | None = None, jobs: int | None = None,
                   progress: Callable[[int, int], None] | None = None) -> SessionVerification:
    """Verify a result file on a session (a folder, images and a pose file, or a bag).

    Parameters
    ----------
    result_path : the result file (``handeye.yaml``).
    session : the session (a path: a session folder or a bag, read with the defaults); its
        ``source`` None: the result file's folder (where ``handeye solve`` writes it). Robot
        poses are read and matched to the images as for ``handeye solve`` (with a robot model,
        through the kinematic correction the result records). By default the
        intrinsics stored in the result are used (else the session's ``camera.yaml``).
    max_rms_px : verdict threshold, pixels (positive).
    cv_folds : K-fold cross-validation (an int >= 2, or ``"loo"``), None for none.
    jobs : detection threads (None: all cores).

    Returns
    -------
    SessionVerification
        For a bag, its images and robot poses are named by the bag; the image files
        (``image_paths``) are gone once this returns (:func:`verify_opened` keeps them).

    Raises
    ------
    UsageError, ResultFileError, SessionError, DetectionError, SolveError
        See the messages: each says what is wrong and what to do.
    """
    check = VerifyChecks(max_rms_px, cv_folds)
    result = load_result(result_path)
    with open_session(SessionInput.of(session), (), result.path.parent) as opened:
        return verify_opened(result, opened, check, jobs, progress)


def verify_opened(result: CalibrationResult, opened: OpenedSession, check: VerifyChecks, jobs: int | None = None,
                  progress: Callable[[int, int], None] | None = None) -> SessionVerification:
    """:func:`verify_session` on a result already loaded and a session already opened."""
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.io.session import list_images

    opened = opened.corrected_by(result.refinement, str(result.path))  # joint-space poses as the solve corrected them
    paths = opened.paths
    session_setup = read_session_setup(paths.session_file)
    if session_setup is not None and session_setup != result.setup:
        raise SessionError(
            f"{result.path} is an {result.setup} result ({result.transform_name}) but {paths.session_file} says "
            f"{session_setup}: verify with a result solved for this rig"
        )
    board_obj = opened.board
    camera = opened.input.camera
    if camera is not None:
        cam = load_camera(camera)
        camera_source = str(camera)
    elif result.camera is not None:
        cam = result.camera
        camera_source = "result"
    elif paths.camera_file is not None:
        cam = load_camera(paths.camera_file)
        camera_source = str(paths.camera_file)
    else:
        raise ResultFileError(f"{result.path} has no camera intrinsics and the session no camera.yaml: "
                              f"pass {option('camera', Metavar('FILE'))}")
    images = list_images(paths.images_dir)
    _check_image_size(cam, camera_source, images)
    obs = opened.observe(cam, result.setup, jobs, progress)
    if has_turn_symmetry(board_obj) and obs.images:
        # A chessboard's corner order may turn between images; the result is the reference
        # here, so each image is oriented against it alone (any session, one image included).
        obs, turned = orient_to_chain(obs, board_obj, result.transform, result.target)
        notes = [n for n in obs.notes if not n.startswith(GRID_ORDER)]
        if turned:
            notes.append(
                f"{GRID_ORDER} turned in {len(turned)} of {len(obs.images)} images "
                f"({', '.join(turned[:5])}{', ...' if len(turned) > 5 else ''}) to agree with {result.path.name}"
            )
        obs = replace(obs, notes=tuple(notes), corner_order_reversed=tuple(turned))
    verification = verify_observations(obs, result, check, camera_source)
    image_paths = {p.name: p for p in images}
    return SessionVerification(verification, obs, board_obj, *opened.shown, image_paths)
