"""Files -> observations: the one road from a session on disk to what the solver needs.

:func:`observe_session` is what ``handeye solve``, ``handeye verify`` and the Python API
call: it matches robot poses to images (any pose source, :mod:`handeye_cli.pipeline.poses`),
detects the board (once, also when ``--time-offset auto`` needed the board poses first),
calibrates the intrinsics when there is no camera file, estimates each board pose
(``target2cam``) and settles grid boards' point orders. :func:`gather_observations` is its
second half, for poses already matched to images.

Board poses are checked where they enter: an image whose board pose fit (through the
intrinsics given, or refined ones: :func:`replace_camera`) is not finite or lies beyond
the cell (:func:`board_pose_problem`, the bounds of :mod:`handeye_cli.core.limits`) is
left out with its reason, so that nothing downstream meets a pose of 1e77 m or NaN.

Copies are left out: images whose board corners and robot pose are both identical to an
earlier image's add no information but would shrink the stated uncertainty (15 copies of
each image: 4 times smaller), so one of each is kept and a note says so. Image files
whose names are not UTF-8 are left out with their reason (see
:func:`handeye_cli.io.session.scan_images`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import (
    DetectionError,
    ImageFileError,
    Metavar,
    SessionError,
    SolveError,
    UsageError,
    option,
)
from handeye_cli.core.geometry import invert_transform, rotation_angle
from handeye_cli.core.limits import MAX_TRANSLATION_M, check_bounded, check_cell_transform
from handeye_cli.core.model import TRANSFORM_NAMES, Detection, DetectionOutcome, ImageResidual, Observations
from handeye_cli.core.records import record
from handeye_cli.core.threads import thread_map, worker_count
from handeye_cli.io.poses import RobotPoses
from handeye_cli.io.session import SessionPaths, list_images, resolve_image_name, scan_images
from handeye_cli.pipeline.figures import format_figure
from handeye_cli.pipeline.poses import PoseSourceOptions, board_poses_from_detection, load_poses_for_images
from handeye_cli.vision.detect import detect_images_then, estimate_target2cam, project_points, read_gray

Array = NDArray[np.float64]


def observe_session(paths: SessionPaths, board: Board, camera: CameraIntrinsics | None, setup: str,
                    pose_options: PoseSourceOptions | None = None, jobs: int | None = None,
                    progress: Callable[[int, int], None] | None = None) -> Observations:
    """A session's images and robot pose file -> :class:`Observations`.

    Parameters
    ----------
    paths : the images folder, the pose file (per-image CSV, pose log with a time column,
        ur_rtde recording, record.py output) and session.yaml (capture times, clock
        offset) for pose files matched by time: :func:`handeye_cli.io.session.resolve_session`,
        or ``SessionPaths(images_dir, pose_file)``. Poses already read:
        :func:`gather_observations`.
    board, camera : the target, and the intrinsics (None: calibrated from the images).
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    pose_options : how to read the pose file and match it (None: the defaults).
    jobs : detection threads (None: all cores).

    Returns
    -------
    Observations
        Images without a robot pose are in ``skipped`` with the reason, and what the pose
        matching did is in ``notes``.
    """
    folder = Path(paths.images_dir)
    if not folder.is_dir():
        raise UsageError(f"images folder {folder} does not exist")
    detected: dict[str, DetectionOutcome] = {}  # filled when the clock offset estimate detects the board first
    matched, notes, pose_skipped = load_poses_for_images(
        scan_images(folder)[0], Path(paths.robot_poses), paths.session_file, pose_options,
        board_poses_fn=board_poses_from_detection(board, camera, jobs=jobs, keep=detected),
    )
    obs = gather_observations(folder, matched, board, camera, setup, DetectionPass(jobs, progress, detected))
    return replace(obs, skipped={**pose_skipped, **obs.skipped}, notes=(*notes, *obs.notes))


def match_images_to_poses(images_dir: Path, poses: RobotPoses) -> list[tuple[Path, int]]:
    """Pair image files with pose rows: by the ``image`` column, else by natural file order.

    Returns
    -------
    list of (image path, index into poses).
    """
    if not images_dir.is_dir():
        raise UsageError(f"images folder {images_dir} does not exist")
    if poses.image_names is not None:
        return [(resolve_image_name(images_dir, name, f"{poses.source}:{line}"), k)
                for k, (name, line) in enumerate(zip(poses.image_names, poses.lines))]
    files = list_images(images_dir)
    if not files:
        raise SessionError(f"no images (.png, .jpg, ...) in {images_dir}")
    if len(files) != len(poses.gripper2base):
        raise SessionError(
            f"{len(files)} images in {images_dir} but {len(poses.gripper2base)} poses in {poses.source}: "
            "add an 'image' column to the pose file to say which pose belongs to which image"
        )
    return [(f, k) for k, f in enumerate(files)]


@record
class DetectionPass:
    """How :func:`gather_observations` detects the board.

    Attributes
    ----------
    jobs : detection threads (None: all cores).
    progress : called with (done, total) as images are detected.
    detected : outcomes already known by image file name (from an earlier pass over the
        same files with the same board); only the other images are detected.
    """

    jobs: int | None = None
    progress: Callable[[int, int], None] | None = None
    detected: Mapping[str, DetectionOutcome] | None = None


#: What a board found in no image is told when its images say nothing more (:func:`why_not_found_in`).
NOT_FOUND_ADVICE = "check the board file matches the printed board"
#: Images a failed session's diagnosis looks at (:meth:`~handeye_cli.core.board.Board.why_not_found`, a few
#: tenths of a second each).
DIAGNOSED_IMAGES = 2


def why_not_found_in(board: Board, images: list[Path]) -> str | None:
    """What the first :data:`DIAGNOSED_IMAGES` readable ``images``, where ``board`` was not found, tell of
    why (:meth:`~handeye_cli.core.board.Board.why_not_found`), naming the image; None when they tell nothing."""
    for path in images[:DIAGNOSED_IMAGES]:
        try:
            gray = read_gray(path)
        except ImageFileError:  # beyond the size limits: its detection said so
            continue
        why = None if gray is None else board.why_not_found(gray)
        if why is not None:
            return f"in {path.name}, {why}"
    return None


def gather_observations(images_dir: Path, poses: RobotPoses, board: Board, camera: CameraIntrinsics | None, setup: str,
                        detection: DetectionPass = DetectionPass()) -> Observations:
    """Detect the board in every image, calibrate intrinsics if needed, estimate board poses.

    ``detection``: threads, progress and detections already known (:class:`DetectionPass`).
    """
    if setup not in TRANSFORM_NAMES:
        raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")
    pairs = match_images_to_poses(images_dir, poses)
    known = detection.detected or {}
    todo = [p for p, _ in pairs if p.name not in known]
    # with the camera known, each worker fits the board pose of its image as soon as it is detected
    fit_pose = None if camera is None else _pose_fit(camera)
    fresh = dict(zip((p.name for p in todo), detect_images_then(todo, board, fit_pose, detection.jobs,
                                                                detection.progress)))
    outcomes = [known[p.name] if p.name in known else fresh[p.name][0] for p, _ in pairs]
    fitted = {outcome.detection.image: pose for outcome, pose in fresh.values()
              if outcome.detection is not None and pose is not None}
    skipped: dict[str, str] = {}
    found: list[tuple[Detection, int]] = []
    for (path, k), outcome in zip(pairs, outcomes):
        if outcome.detection is None:
            skipped[path.name] = outcome.reason or "not detected"
        else:
            found.append((outcome.detection, k))
    skipped.update(scan_images(images_dir)[1])
    if not found:
        reasons = sorted(set(skipped.values()))
        why = why_not_found_in(board, [p for p, _ in pairs]) or NOT_FOUND_ADVICE
        raise DetectionError(f"the board ({board.describe()}) was found in none of the {len(pairs)} images "
                             f"({'; '.join(reasons[:3])}): {why}")
    missed = [path for (path, _), outcome in zip(pairs, outcomes) if outcome.detection is None]
    why = why_not_found_in(board, missed) if len(missed) >= 2 and 2 * len(missed) >= len(pairs) else None
    found, notes = _drop_copies(found, poses.gripper2base, skipped)
    if why is not None:  # half the images or more lost: what they show
        notes = [f"the board was not found in {len(missed)} of {len(pairs)} images; {why}", *notes]
    image_size = one_image_size([d for d, _ in found], images_dir)
    if camera is None:
        from handeye_cli.vision.intrinsics import calibrate_detections  # not at import: only without a camera file

        try:
            camera = calibrate_detections([d for d, _ in found], image_size, board=board).camera
        except DetectionError as err:
            raise DetectionError(
                f"no camera file and cannot calibrate the camera: {err}; pass {option('camera', Metavar('FILE'))}"
            ) from err
    elif camera.image_size is not None and camera.image_size != image_size:
        raise SessionError(
            f"the camera file is for {camera.image_size[0]}x{camera.image_size[1]} images but the images are "
            f"{image_size[0]}x{image_size[1]}: use the camera file of this resolution"
        )
    images, detections, g2b, t2c, pnp, rows = [], [], [], [], [], []
    unfitted = [det for det, _ in found if det.image not in fitted]  # detected earlier, or before the camera was known
    fitted.update(zip((det.image for det in unfitted), estimate_board_poses(unfitted, camera, detection.jobs)))
    board_poses = [fitted[det.image] for det, _ in found]
    for (det, k), pose in zip(found, board_poses):
        if isinstance(pose, str):
            skipped[det.image] = pose
            continue
        target2cam, rms = pose
        images.append(det.image)
        detections.append(det)
        g2b.append(poses.gripper2base[k])
        t2c.append(target2cam)
        pnp.append(rms)
        rows.append(k)
    vectors = None if poses.pose_vectors is None else np.asarray(poses.pose_vectors)[rows]
    obs = Observations(setup, images, detections, np.array(g2b), np.array(t2c), pnp, camera, skipped, vectors,
                       notes=tuple(notes))
    if board.point_grid() is not None and len(images) >= 2:  # a grid: its points may be numbered from either end
        from handeye_cli.core.flips import has_turn_symmetry, resolve_observation_flips  # not at import: grids only

        if has_turn_symmetry(board):
            # A chessboard's corner order can turn by a half turn (a quarter turn if square)
            # between images; only one ordering per image makes the chain consistent
            # (handeye_cli.core.flips).
            obs, flips = resolve_observation_flips(obs, board)
            obs = replace(obs, corner_order_reversed=tuple(obs.images[k] for k in np.flatnonzero(flips.flipped)),
                          corner_order_ambiguous=tuple(obs.images[k] for k in flips.ambiguous))
    return correct_point_bias(obs, board)


def correct_point_bias(obs: Observations, board: Board) -> Observations:
    """The observations with each image's points moved by the detector's bias for the board
    at its pose (:func:`unbiased_points`: circle centres), and the board poses fitted again;
    ``obs`` itself for a board whose points have none. A note says how far the points moved.
    """
    detections, target2cam, rms = list(obs.detections), obs.target2cam.copy(), list(obs.pnp_rms_px)
    shifts = []
    for k, det in enumerate(obs.detections):
        unbiased = unbiased_points(det, obs.target2cam[k], obs.camera, board)
        if unbiased is not None:
            detections[k], target2cam[k], rms[k] = unbiased
            shifts.append(np.linalg.norm(detections[k].image_points - det.image_points, axis=1))
    if not shifts:
        return obs
    moved = np.concatenate(shifts)
    rms_px, most_px = format_figure(float(np.sqrt(np.mean(moved**2)))), format_figure(float(moved.max()))
    note = (f"the points found moved to where the board's points project, by the detector's bias at each board "
            f"pose (a tilted circle's image is off the image of its centre): {rms_px} px RMS, at most {most_px} px")
    return replace(obs, detections=detections, target2cam=target2cam, pnp_rms_px=rms, notes=(*obs.notes, note))


def unbiased_points(detection: Detection, target2cam: Array, camera: CameraIntrinsics,
                    board: Board) -> tuple[Detection, Array, float] | None:
    """The detection with its points moved to where the board's points project, its board pose
    fitted again and the fit's RMS (px); None when the detector sees the board's points where
    they project (:meth:`~handeye_cli.core.board.Board.point_bias_px`: every target but circles),
    or the moved points give no pose.

    The bias is taken at ``target2cam``, the pose fitted to the points as detected: its error
    from the bias (0.2-0.9 mm of depth at 0.6 m) changes the bias by a fraction of a per cent,
    so one pass is enough.
    """
    bias = board.point_bias_px(detection.corner_ids, target2cam, camera.camera_matrix, camera.dist_coeffs)
    if bias is None:
        return None
    moved = replace(detection, image_points=detection.image_points - bias)
    pose = estimate_board_pose(moved, camera)
    return None if isinstance(pose, str) else (moved, *pose)


def one_image_size(detections: Sequence[Detection], images_dir: Path) -> tuple[int, int]:
    """The one image size of the detections; raises SessionError naming an image of each size."""
    by_size: dict[tuple[int, int], list[str]] = {}
    for det in detections:
        by_size.setdefault(det.image_size, []).append(det.image)
    if len(by_size) == 1:
        return next(iter(by_size))
    parts = sorted(by_size.items(), key=lambda item: -len(item[1]))
    described = ", ".join(f"{len(names)} {'is' if len(names) == 1 else 'are'} {w}x{h} "
                          f"({names[0] if len(names) == 1 else 'e.g. ' + names[0]})" for (w, h), names in parts)
    odd = parts[-1][1][0]
    raise SessionError(f"the images in {images_dir} have different sizes: {described}; one camera at one resolution is "
                       f"needed: move the others (such as {odd}) out of the folder")


def _drop_copies(found: list[tuple[Detection, int]], gripper2base: NDArray[np.float64],
                 skipped: dict[str, str]) -> tuple[list[tuple[Detection, int]], list[str]]:
    """Leave out images whose corners and robot pose repeat an earlier image's; notes for the user.

    Corners are compared to 1e-6 px (a copy of a file detects the same to the last bit;
    two photographs never agree that well), poses exactly. Images with the same corners
    but another robot pose are kept, with a note (one image filed under two poses?).
    """
    first_of: dict[tuple[bytes, bytes, bytes], str] = {}
    first_by_corners: dict[tuple[bytes, bytes], tuple[str, bytes]] = {}
    kept: list[tuple[Detection, int]] = []
    copies: list[tuple[str, str]] = []
    same_corners: list[tuple[str, str]] = []
    for det, k in found:
        corners = (np.asarray(det.corner_ids).tobytes(), np.round(det.image_points, 6).tobytes())
        pose = np.asarray(gripper2base[k], dtype=float).tobytes()
        key = (*corners, pose)
        if key in first_of:
            copies.append((det.image, first_of[key]))
            skipped[det.image] = f"a copy of {first_of[key]} (identical board corners and robot pose): left out"
            continue
        first_of[key] = det.image
        earlier = first_by_corners.setdefault(corners, (det.image, pose))
        if earlier[0] != det.image and earlier[1] != pose:
            same_corners.append((det.image, earlier[0]))
        kept.append((det, k))
    notes = []
    if copies:
        examples = ", ".join(f"{c} of {o}" for c, o in copies[:3])
        notes.append(
            f"{len(copies)} image(s) are copies of others (identical board corners and robot pose: {examples}"
            f"{', ...' if len(copies) > 3 else ''}): one of each kept; copies add no information and would make "
            "the stated uncertainty too small"
        )
    if same_corners:
        examples = ", ".join(f"{a} and {b}" for a, b in same_corners[:3])
        notes.append(f"{len(same_corners)} image(s) have the same board corners as another image but a different robot "
                     f"pose ({examples}): one image filed under two poses? check the pose file")
    return kept, notes


def subset_observations(obs: Observations, indices: NDArray[np.int64] | list[int],
                        skipped: dict[str, str] | None = None) -> Observations:
    """The observations of the images at ``indices`` (in that order); ``skipped`` joins the skipped ones."""
    idx = list(np.asarray(indices, dtype=int))
    return replace(obs, images=[obs.images[i] for i in idx], detections=[obs.detections[i] for i in idx],
                   gripper2base=obs.gripper2base[idx], target2cam=obs.target2cam[idx],
                   pnp_rms_px=[obs.pnp_rms_px[i] for i in idx], skipped={**obs.skipped, **(skipped or {})},
                   pose_vectors=None if obs.pose_vectors is None else obs.pose_vectors[idx])


def board_outer_corners(obs: Observations) -> Array:
    """(4, 3) corners of the board's bounding box in the target frame, from its object points."""
    pts = np.concatenate([d.object_points for d in obs.detections])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return np.array([[lo[0], lo[1], 0.0], [hi[0], lo[1], 0.0], [hi[0], hi[1], 0.0], [lo[0], hi[1], 0.0]])


def replace_camera(obs: Observations, camera: CameraIntrinsics) -> Observations:
    """The same observations seen through other intrinsics (board poses estimated anew).

    Raises
    ------
    SolveError
        An image has no board pose of a real cell through ``camera`` (see
        :func:`board_pose_problem`): these intrinsics do not fit the images.
    """
    poses = estimate_board_poses(obs.detections, camera)
    for det, pose in zip(obs.detections, poses):
        if isinstance(pose, str):
            raise SolveError(pose if pose.startswith(f"{det.image}: ") else f"{det.image}: {pose}")
    fitted = [p for p in poses if not isinstance(p, str)]
    return replace(obs, camera=camera, target2cam=np.array([p for p, _ in fitted]), pnp_rms_px=[r for _, r in fitted])


#: Why an image whose board pose fit is no pose of a real cell is left out.
UNUSABLE_BOARD_POSE = (f"the board pose fitted through the intrinsics is not finite or beyond {MAX_TRANSLATION_M:g} m: "
                       "the intrinsics do not fit this camera")


def board_pose_problem(target2cam: Array, pnp_rms_px: float) -> str | None:
    """Why a board pose fit is no pose of a real cell (:data:`UNUSABLE_BOARD_POSE`), or None.

    A board pose fitted through intrinsics the images do not agree with (a distortion
    model that folds over, say) can come out at 1e77 m, or NaN. The bound is that of
    :func:`handeye_cli.core.limits.check_cell_transform`; the fit's RMS must be finite.

    Parameters
    ----------
    target2cam : (4, 4) the board pose in the camera frame, metres.
    pnp_rms_px : RMS reprojection error of the fit, pixels.
    """
    try:
        check_cell_transform(target2cam, "board pose")
        check_bounded(pnp_rms_px, "board pose fit RMS", 0.0, math.inf, " px")
    except ValueError:
        return UNUSABLE_BOARD_POSE
    return None


def estimate_board_pose(detection: Detection, camera: CameraIntrinsics) -> tuple[Array, float] | str:
    """The board pose ``target2cam`` (4, 4) and its fit RMS (px) of one detection, or why there is none.

    :func:`handeye_cli.vision.detect.estimate_target2cam`, checked by :func:`board_pose_problem`.
    """
    try:
        target2cam, rms = estimate_target2cam(detection, camera)
    except ValueError as err:
        return str(err)
    return board_pose_problem(target2cam, rms) or (target2cam, rms)


def _pose_fit(camera: CameraIntrinsics) -> Callable[[Detection], tuple[Array, float] | str]:
    """:func:`estimate_board_pose` through ``camera``, as a function of the detection alone."""
    return lambda detection: estimate_board_pose(detection, camera)


def estimate_board_poses(detections: Sequence[Detection], camera: CameraIntrinsics,
                         jobs: int | None = None) -> list[tuple[Array, float] | str]:
    """:func:`estimate_board_pose` of every detection, in threads (``jobs``; None: all cores)."""
    if not detections:
        return []
    # OpenCV releases the GIL in solvePnP: the board poses run in parallel (Ctrl-C: the rest are dropped).
    return thread_map(lambda det: estimate_board_pose(det, camera), detections, worker_count(jobs, len(detections)))


def usable_board_poses(obs: Observations) -> Observations:
    """The observations without the images whose board pose is no pose of a real cell.

    :func:`gather_observations` and :func:`replace_camera` apply the same rule
    (:func:`board_pose_problem`) where the board poses are fitted; this is for
    observations made otherwise. The images left out are listed in ``skipped`` with the
    reason, so that no figure of the others turns non-finite and no mean of poses fails
    to converge.
    """
    bad = {
        name: reason
        for k, name in enumerate(obs.images)
        if (reason := board_pose_problem(obs.target2cam[k], obs.pnp_rms_px[k])) is not None
    }
    if not bad:
        return obs
    return subset_observations(obs, [k for k, name in enumerate(obs.images) if name not in bad], bad)


def residuals_for(obs: Observations, x: Array, target2world: Array) -> list[ImageResidual]:
    """Per-image residuals of the chain ``hand2world_i @ x @ target2cam_i = target2world``."""
    hand2world = obs.hand2world
    out = []
    for k, det in enumerate(obs.detections):
        predicted_target2cam = invert_transform(hand2world[k] @ x) @ target2world
        proj = project_points(det.object_points, predicted_target2cam, obs.camera)
        err = np.linalg.norm(proj - det.image_points, axis=1)
        implied = hand2world[k] @ x @ obs.target2cam[k]
        dt = float(np.linalg.norm(implied[:3, 3] - target2world[:3, 3])) * 1000.0
        dr = float(np.rad2deg(rotation_angle(implied[:3, :3].T @ target2world[:3, :3])))
        out.append(
            ImageResidual(reprojection_rms_px=float(np.sqrt(np.mean(err**2))), reprojection_max_px=float(err.max()),
                          target_translation_mm=dt, target_rotation_deg=dr, pnp_rms_px=float(obs.pnp_rms_px[k]),
                          corners=int(len(det.corner_ids)))
        )
    return out
