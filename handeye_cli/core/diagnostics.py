"""Diagnostics of hand-eye data: screw congruence, bad poses, wrong conventions (numpy only).

Screw congruence (Daniilidis eq. 15, Chen 1991): a robot motion A and the camera
motion B it causes are the same screw seen from two frames, so their rotation angles
and pitches (translation along the screw axis) are equal whatever X is. Their
mismatch measures the data's noise without solving anything, and a reading of the
robot poses that makes the data far more congruent (inverted poses, millimetres,
Euler angles) points at a convention mistake.

Bad poses are found with a robust (LMedS-style) consensus over minimal subsets of
images: the hypothesis whose median per-image error is least wins, and images whose
error exceeds a multiple of that median (the data's own noise level) are outliers; on
a few images each error is standardized by the image's pull on the fit, so that an image
in the fit and one left out are judged alike.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import daniilidis
from handeye_cli.core.errors import SolveError, option
from handeye_cli.core.geometry import (
    dual_quaternion_from_transform,
    invert_transform,
    mean_transform,
    quaternion_wxyz_from_rotation,
    rotation_angle,
    rotation_from_quaternion_wxyz,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotvec_from_rotation,
    transform_from_dual_quaternion,
)
from handeye_cli.core.limits import MAX_TRANSLATION_M, safe_norms
from handeye_cli.core.numeric import median
from handeye_cli.core.records import record

Array = NDArray[np.float64]


def check_pose_values(poses: Array, what: str) -> Array:
    """Return ``poses`` (N, 4, 4) as floats after checking each is finite and within the cell.

    The diagnostics multiply and decompose the poses: a NaN or a pose 1e77 m away would
    come out as a failed SVD or a mean that does not converge. Translations may reach
    :data:`~handeye_cli.core.limits.MAX_TRANSLATION_M`.

    Raises
    ------
    SolveError
        Naming ``what`` (e.g. "board pose (target2cam)") and the first image (1-based) at fault.
    """
    arr = np.asarray(poses, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise SolveError(f"{what}: expected (N, 4, 4) transforms, got shape {arr.shape}")
    finite = np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise SolveError(
            f"the {what} of {len(bad)} of {len(arr)} images hold NaN or infinite values "
            f"(the first is image {bad[0] + 1}): they are no poses; leave those images out"
        )
    lengths = safe_norms(arr[:, :3, 3])
    if np.any(lengths > MAX_TRANSLATION_M):
        k = int(np.argmax(lengths))
        raise SolveError(
            f"the {what} of image {k + 1} (of {len(arr)}) is {lengths[k]:.3g} m away, beyond {MAX_TRANSLATION_M:g} m, "
            "the size of a robot cell: check the units and the data of that image"
        )
    return arr


def check_chain_poses(hand2world: Array, target2cam: Array) -> tuple[Array, Array]:
    """Both pose sets of a hand-eye chain through :func:`check_pose_values`: robot poses, board poses."""
    return check_pose_values(hand2world, "robot pose"), check_pose_values(target2cam, "board pose (target2cam)")


def screw_of(motions: Array) -> tuple[Array, Array]:
    """Per motion (M, 4, 4): its rotation angle (radians) and its pitch, the translation along its
    screw axis (metres; the whole translation's length for a motion that does not rotate)."""
    m = np.asarray(motions, dtype=float)
    rv = rotvec_from_rotation(m[:, :3, :3]).reshape(-1, 3)
    angle = np.linalg.norm(rv, axis=1)
    safe = np.maximum(angle, 1e-12)
    pitch = np.where(angle > 1e-9, np.sum(m[:, :3, 3] * rv, axis=1) / safe, np.linalg.norm(m[:, :3, 3], axis=1))
    return angle, pitch


def screw_mismatch(a_motions: Array, b_motions: Array) -> tuple[Array, Array]:
    """Per motion: |angle(A) - angle(B)| (radians) and |pitch(A) - pitch(B)| (metres)."""
    (ang_a, pitch_a), (ang_b, pitch_b) = screw_of(a_motions), screw_of(b_motions)
    return np.abs(ang_a - ang_b), np.abs(pitch_a - pitch_b)


@record
class Congruence:
    """Screw congruence of a data set.

    Attributes
    ----------
    angle_deg : median over motions of the rotation-angle mismatch, degrees.
    pitch_mm : median over motions of the pitch mismatch, millimetres.
    per_image_angle_deg, per_image_pitch_mm : (N,) median over the motions that involve
        each image; None when not asked for (the convention check's readings use the medians alone).
    """

    angle_deg: float
    pitch_mm: float
    per_image_angle_deg: Array | None
    per_image_pitch_mm: Array | None


def spread_pairs(n_images: int, max_pairs: int) -> NDArray[np.int64]:
    """All index pairs i < j, or an evenly spread subset of ``max_pairs`` of them (never all built)."""
    total = daniilidis.pair_count(n_images)
    k = np.arange(total) if total <= max_pairs else np.linspace(0, total - 1, max_pairs).astype(np.int64)
    return daniilidis.pairs_from_linear_index(n_images, k)


def per_image_median(pairs: NDArray[np.int64], values: Array, n: int) -> Array:
    """(n,) median of ``values`` over the pairs (P, 2) each image is in; NaN for none."""
    img = np.concatenate([pairs[:, 0], pairs[:, 1]])
    val = np.concatenate([values, values]).astype(float)
    order = np.lexsort((val, img))  # by image, then by value
    img, val = img[order], val[order]
    counts = np.bincount(img, minlength=n)[:n]
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    out = np.full(n, np.nan)
    has = counts > 0
    lo = starts[has] + (counts[has] - 1) // 2
    hi = starts[has] + counts[has] // 2
    out[has] = 0.5 * (val[lo] + val[hi])
    return out


def _congruence_of(angle_a: Array, screw_a: tuple[Array, Array], b_screw: tuple[Array, Array],
                   pairs: NDArray[np.int64], n: int, per_image: bool = True) -> Congruence:
    """Screw congruence of the motions A, from their rotation angles (M,) and :func:`screw_of` (radians,
    metres), with B's :func:`screw_of` (of the same pairs (M, 2) of n images); ``per_image`` False:
    without the per-image medians."""
    keep = angle_a > daniilidis.MIN_MOTION_ANGLE_RAD
    if not keep.any():
        keep = np.ones(len(angle_a), dtype=bool)
    ang, pitch = np.abs(screw_a[0][keep] - b_screw[0][keep]), np.abs(screw_a[1][keep] - b_screw[1][keep])
    angle_deg, pitch_mm = float(np.rad2deg(median(ang))), float(median(pitch) * 1000)
    if not per_image:
        return Congruence(angle_deg, pitch_mm, None, None)
    pairs = pairs[keep]
    per_a = per_image_median(pairs, ang, n)
    per_p = per_image_median(pairs, pitch, n)
    return Congruence(angle_deg, pitch_mm, np.rad2deg(per_a), per_p * 1000)


# ------------------------------------------------------------------ bad poses


def board_corner_error_mm(implied: Array, target2world: Array, corners: Array) -> Array:
    """RMS distance (mm) of the board's outer corners between implied poses (N,4,4) and one pose
    ``target2world`` (4,4), or one pose each (N,4,4)."""
    pts = np.c_[corners, np.ones(len(corners))].T  # (4, 4)
    a = implied @ pts  # (N, 4, 4 corners)
    b = np.asarray(target2world) @ pts
    if b.ndim == 2:
        b = b[None]
    return np.sqrt(np.mean(np.sum((a[:, :3] - b[:, :3]) ** 2, axis=1), axis=1)) * 1000.0


def _fit(hand2world: Array, target2cam: Array, idx: NDArray[np.integer[Any]]) -> tuple[Array, Array] | None:
    """X and target2world from the images ``idx``, or None when they are degenerate."""
    a, b, _ = daniilidis.motions_from_poses(hand2world[idx], target2cam[idx])
    try:
        sol = daniilidis.solve_ax_xb(a, b)
    except ValueError:
        return None
    if sol.singular_values[5] < 1e-6 * sol.singular_values[0] or not np.all(np.isfinite(sol.x)):
        return None
    implied = hand2world[idx] @ sol.x @ target2cam[idx]
    return sol.x, mean_transform(implied)


def _fit_triplets(hand2world: Array, target2cam: Array, triplets: NDArray[np.integer[Any]]) -> Array:
    """X (H, 4, 4) solved from each triplet of images at once (NaN where degenerate)."""
    pairs = np.concatenate([triplets[:, [0, 1]], triplets[:, [1, 2]], triplets[:, [0, 2]]], axis=0)
    a, b, _ = daniilidis.motions_from_poses(hand2world, target2cam, pairs)
    h = len(triplets)
    usable: NDArray[np.bool_] = np.asarray(daniilidis.usable_motion_mask(a, b).reshape(3, h).all(axis=0))
    blocks = daniilidis.motion_blocks(a, b).reshape(3, h, 6, 8).transpose(1, 0, 2, 3).reshape(h, 18, 8)
    xs = np.full((h, 4, 4), np.nan)
    try:
        _, sv, vt = np.linalg.svd(blocks, full_matrices=False)
    except np.linalg.LinAlgError:  # no hypothesis from these triplets: the caller fits all images
        return xs
    good = np.flatnonzero(usable & (sv[:, 5] >= 1e-6 * sv[:, 0]))
    dq = daniilidis.combine_null_vectors(vt[good, 6], vt[good, 7])
    found = np.all(np.isfinite(dq), axis=1)
    if found.any():
        xs[good[found]] = daniilidis.transform_from_dual_quaternion(dq[found])
    return xs


def motion_grams(hand2world: Array, target2cam: Array) -> tuple[Array, NDArray[np.int64]]:
    """Each usable motion's share ``S_i^T S_i`` (8, 8) of Daniilidis' ``T^T T`` (eq. 17, its
    blocks :func:`~handeye_cli.core.daniilidis.motion_blocks`), (M, 8, 8), and the image pair
    (i, j) of each, (M, 2): what :func:`standardized_errors` sums over any set of images."""
    a, b, pairs = daniilidis.motions_from_poses(hand2world, target2cam)
    usable = daniilidis.usable_motion_mask(a, b)
    blocks = daniilidis.motion_blocks(a[usable], b[usable])
    return np.einsum("mki,mkj->mij", blocks, blocks), pairs[usable]


def standardized_errors(hand2world: Array, target2cam: Array, board_corners: Array, inliers: NDArray[np.bool_],
                        err: Array, grams: tuple[Array, NDArray[np.int64]] | None = None) -> Array:
    """(N,) each image's error judged alike whether it is in the fit or not: ``sqrt(e_i d_i)``.

    ``err`` are the board-corner errors (mm, :func:`board_corner_error_mm`) under X and the
    board pose fitted to ``inliers``. For an inlier that is its fitted error ``e_i``, shrunk
    by its own pull on the fit; for an image left out it is its deleted error ``d_i``,
    grown by the fit's error in the direction that image would have pulled. On a few images,
    the more so for those that lever the fit most, the one looks better and the other worse
    than its noise: a good image left out by a first, noisy fit stayed out, and an inlier of
    high leverage held out looks bad. The other error of each image comes from the fit with
    it toggled (an inlier taken out, an image left out put in): Daniilidis' X from the 8x8
    normal matrix ``T^T T`` of the fit's motions less or plus the blocks of the motions
    between that image and the inliers, its two smallest eigenvectors combined as eq. 18
    (:func:`~handeye_cli.core.daniilidis.combine_null_vectors`), and the mean of the implied
    board poses of the toggled set. For a linear fit ``e_i = (1 - h_i) d_i`` (h_i the
    image's leverage), so ``sqrt(e_i d_i) = e_i / sqrt(1 - h_i)``: the residual standardized
    by its leverage, the same for an image in or out of the fit. ``err`` is kept where the
    toggled fit leaves X open. ``grams``: :func:`motion_grams` of these poses, when already made
    (they do not depend on ``inliers``).
    """
    n = len(hand2world)
    gram, pairs = grams if grams is not None else motion_grams(hand2world, target2cam)
    fitted = gram[inliers[pairs[:, 0]] & inliers[pairs[:, 1]]].sum(axis=0)
    toggled = np.zeros((n, 8, 8))  # the motions between each image and the inliers
    np.add.at(toggled, pairs[:, 0], gram * inliers[pairs[:, 1]][:, None, None])
    np.add.at(toggled, pairs[:, 1], gram * inliers[pairs[:, 0]][:, None, None])
    sign = np.where(inliers, -1.0, 1.0)
    values, vectors = np.linalg.eigh(fitted[None] + sign[:, None, None] * toggled)  # ascending eigenvalues
    members = inliers[None, :] ^ np.eye(n, dtype=bool)  # (N, N): the toggled set of each image
    # rank 6 as :func:`_fit` asks it of the singular values (sv5 >= 1e-6 sv0), squared; 3 images or more
    solved = np.flatnonzero((values[:, 2] >= 1e-12 * values[:, -1]) & (members.sum(axis=1) >= 3))
    out = np.array(err, dtype=float)
    if len(solved) == 0:
        return out
    dq = daniilidis.combine_null_vectors(vectors[solved, :, 1], vectors[solved, :, 0])
    found = np.all(np.isfinite(dq), axis=1)
    solved, dq = solved[found], dq[found]
    x = daniilidis.transform_from_dual_quaternion(dq)  # (S, 4, 4)
    implied = hand2world[None] @ x[:, None] @ target2cam[None]  # (S, N, 4, 4)
    target = mean_transform(implied, weights=members[solved])
    other = board_corner_error_mm(implied[np.arange(len(solved)), solved], target, board_corners)
    out[solved] = np.sqrt(out[solved] * other)
    return out


@record
class OutlierSearch:
    """Result of :func:`find_bad_poses`.

    Attributes
    ----------
    inliers : (N,) bool.
    error_mm : (N,) per-image error under the final inlier fit: RMS displacement of the
        board's outer corners between the board pose implied by that image and the
        consensus board pose, millimetres; up to :data:`STANDARDIZED_MAX_IMAGES` images
        standardized (:func:`standardized_errors`).
    threshold_mm : the cut-off used (a multiple of the inliers' median error).
    capped : True when more images looked bad than may be dropped (the errors are then
        systematic, not a few bad poses); all images are kept.
    """

    inliers: NDArray[np.bool_]
    error_mm: Array
    threshold_mm: float
    capped: bool


#: Random triplet hypotheses of :func:`find_bad_poses` beyond 8 images.
N_HYPOTHESES = 80
#: An image is an outlier beyond this many times the inliers' median error ...
CUT = 4.0
#: ... and beyond this error (mm), so that noise-free data keep every image.
FLOOR_MM = 1e-4
#: The largest fraction of the images :func:`find_bad_poses` drops.
MAX_FRACTION = 0.25


#: Up to this many images :func:`find_bad_poses` judges the images by their
#: :func:`standardized_errors`; beyond, an image's pull on a fit of so many is too small to
#: matter (its leverage is about 2/N), and they would cost N^2 implied poses.
STANDARDIZED_MAX_IMAGES = 40


def find_bad_poses(
    hand2world: Array,
    target2cam: Array,
    board_corners: Array,
    seed: int = 0,
) -> OutlierSearch:
    """Robustly find images whose robot pose or board pose disagrees with the rest.

    Hypotheses X are solved from triplets of images (all of them up to 8 images, else
    :data:`N_HYPOTHESES` random ones, drawn by Python's :class:`random.Random` from ``seed``;
    numpy.random would cost a fresh process ~20 ms of imports for 80 draws: with a quarter of
    the images bad, 80 draws all miss a clean triplet with probability 0.58**80 < 1e-18); the one with the least
    median per-image error wins (LMedS). The inliers are then refit and the error
    recomputed until the set is stable; up to :data:`STANDARDIZED_MAX_IMAGES` images the
    errors are standardized by each image's pull on the fit (:func:`standardized_errors`:
    judged by their errors under a fit that included them, 6-8 good images with 2 mm of
    robot noise lost 21 of 1680 to a first, noisy fit that left them out; now 2). An image
    is an outlier when its error exceeds :data:`CUT` times the median error of the inliers
    (at least :data:`FLOOR_MM`): the threshold is the data's own noise level, not a constant.
    At most :data:`MAX_FRACTION` of the images are dropped.

    Parameters
    ----------
    hand2world : (N, 4, 4), target2cam : (N, 4, 4) as for AX = XB.
    board_corners : (4, 3) outer corners of the board in the target frame, metres.
    seed : seed of the triplets' draw (the search is reproducible).

    Raises
    ------
    SolveError
        A pose that is not finite or lies beyond the cell (:func:`check_chain_poses`).
    """
    hand2world, target2cam = check_chain_poses(hand2world, target2cam)
    n = len(hand2world)
    all_idx = np.arange(n)
    if n < 6:
        fit = _fit(hand2world, target2cam, all_idx)
        err = (np.zeros(n) if fit is None
               else board_corner_error_mm(hand2world @ fit[0] @ target2cam, fit[1], board_corners))
        return OutlierSearch(np.ones(n, dtype=bool), err, float("inf"), False)
    if n <= 8:
        triplets = np.array([(i, j, k) for i in range(n) for j in range(i + 1, n) for k in range(j + 1, n)])
    else:
        draw = random.Random(seed)
        triplets = np.array([sorted(draw.sample(range(n), 3)) for _ in range(N_HYPOTHESES)])
    best_fit = None
    xs = _fit_triplets(hand2world, target2cam, triplets)
    ok = np.all(np.isfinite(xs), axis=(1, 2))
    xs, triplets = xs[ok], triplets[ok]
    if len(xs):
        implied = hand2world[None] @ xs[:, None] @ target2cam[None]  # (H, N, 4, 4)
        target_h = mean_transform(np.take_along_axis(implied, triplets[:, :, None, None], axis=1))  # (H, 4, 4)
        pts = np.c_[board_corners, np.ones(len(board_corners))].T
        diff = (implied @ pts)[:, :, :3] - (target_h @ pts)[:, None, :3]
        err_h = np.sqrt(np.mean(np.sum(diff**2, axis=2), axis=2)) * 1000.0
        h = int(np.argmin(median(err_h, axis=1)))
        best_fit = (xs[h], target_h[h])
    if best_fit is None:
        best_fit = _fit(hand2world, target2cam, all_idx)
    if best_fit is None:
        return OutlierSearch(np.ones(n, dtype=bool), np.zeros(n), float("inf"), False)
    inliers = np.ones(n, dtype=bool)
    err = board_corner_error_mm(hand2world @ best_fit[0] @ target2cam, best_fit[1], board_corners)
    grams = motion_grams(hand2world, target2cam) if n <= STANDARDIZED_MAX_IMAGES else None  # once for every refit
    for _ in range(5):
        threshold = max(CUT * float(median(err[inliers] if inliers.any() else err)), FLOOR_MM)
        new_inliers = err <= threshold
        if new_inliers.sum() < 3:
            break
        fit = _fit(hand2world, target2cam, all_idx[new_inliers])
        if fit is None:
            break
        err = board_corner_error_mm(hand2world @ fit[0] @ target2cam, fit[1], board_corners)
        if grams is not None:
            err = standardized_errors(hand2world, target2cam, board_corners, new_inliers, err, grams)
        if np.array_equal(new_inliers, inliers):
            inliers = new_inliers
            break
        inliers = new_inliers
    threshold = max(CUT * float(median(err[inliers])), FLOOR_MM)
    inliers = err <= threshold
    if (~inliers).sum() > MAX_FRACTION * n:
        return OutlierSearch(np.ones(n, dtype=bool), err, threshold, True)
    return OutlierSearch(inliers, err, threshold, False)


# ------------------------------------------------------------------ conventions


@record
class Reading:
    """How well one reading of the robot poses fits the camera motions.

    Attributes
    ----------
    congruence : screw congruence (solver-free).
    consistency_mm : median over images of the board-corner error (see
        :func:`board_corner_error_mm`) after solving AX = XB under this reading. Screw
        congruence cannot see inverted poses or the wrong setup (the inverse of a motion
        has the same angle and pitch), this can.
    """

    congruence: Congruence
    consistency_mm: float

    def describe(self) -> str:
        return (
            f"screw congruence {self.congruence.angle_deg:.3f} deg / {self.congruence.pitch_mm:.2f} mm, "
            f"board consistency {self.consistency_mm:.2f} mm"
        )


@record
class ConventionCheck:
    """The data as read and under common convention mistakes.

    Attributes
    ----------
    given : the reading as given.
    alternatives : name -> (reading, what to do).
    suspect : the name of an alternative that fits far better, or None.
    """

    given: Reading
    alternatives: dict[str, tuple[Reading, str]]
    suspect: str | None

    def message(self) -> str | None:
        if self.suspect is None:
            return None
        alt, advice = self.alternatives[self.suspect]
        return (
            f"the robot poses fit the camera motions far better if {self.suspect} "
            f"({alt.describe()}, against {self.given.describe()} as read): {advice}"
        )


@record
class _CameraMotions:
    """What every reading of the robot poses shares: the board poses, the pairs and their camera motions B.

    Attributes
    ----------
    target2cam : (N, 4, 4) the board poses.
    pairs : (M, 2) the image pairs (:func:`spread_pairs`).
    b : (M, 4, 4) the camera motions of the pairs (:func:`~handeye_cli.core.daniilidis.motions_from_poses`).
    screw : B's :func:`screw_of`.
    angle : (M,) B's rotation angles (radians).
    dual_quaternions : (M, 8) B's unit dual quaternions ``(qw, qx, qy, qz, dw, dx, dy, dz)``, ``qw >= 0``
        (:func:`~handeye_cli.core.geometry.dual_quaternion_from_transform`).
    """

    target2cam: Array
    pairs: NDArray[np.int64]
    b: Array
    screw: tuple[Array, Array]
    angle: Array
    dual_quaternions: Array

    @classmethod
    def of(cls, target2cam: Array, max_pairs: int = 300) -> _CameraMotions:
        """The camera motions of :func:`spread_pairs` (at most ``max_pairs``) of the board poses (N, 4, 4)."""
        pairs = spread_pairs(len(target2cam), max_pairs)
        b = target2cam[pairs[:, 1]] @ invert_transform(target2cam[pairs[:, 0]])  # as motions_from_poses' B
        return cls(target2cam, pairs, b, screw_of(b), np.asarray(rotation_angle(b[:, :3, :3])),
                   dual_quaternion_from_transform(b))


def _readings(hand2worlds: Array, camera: _CameraMotions, board_corners: Array) -> list[Reading]:
    """Congruence and solved consistency of each reading (R, N, 4, 4) of the robot poses, on the shared
    camera motions: the figures of one reading at a time, with one batched solve for all
    (:func:`~handeye_cli.core.daniilidis.solve_motion_sets`: the 7 readings of a 20-image session in a
    median 10 ms instead of 21, benchmarks/RESULTS.md)."""
    r, n = hand2worlds.shape[:2]
    target2cam, pairs = camera.target2cam, camera.pairs
    a = invert_transform(hand2worlds[:, pairs[:, 1]]) @ hand2worlds[:, pairs[:, 0]]  # as motions_from_poses' A
    angle_a = np.asarray(rotation_angle(a[..., :3, :3]))  # (R, M)
    screw_a = [v.reshape(angle_a.shape) for v in screw_of(a.reshape(-1, 4, 4))]
    congruences = [_congruence_of(angle_a[k], (screw_a[0][k], screw_a[1][k]), camera.screw, pairs, n, False)
                   for k in range(r)]
    used = daniilidis.usable_angles(angle_a, camera.angle)
    solvable = np.flatnonzero(used.sum(axis=1) >= 2)  # fewer: no solution (solve_ax_xb refuses them)
    consistency = np.full(r, np.inf)
    if len(solvable):
        blocks = daniilidis.blocks_of_dual_quaternions(dual_quaternion_from_transform(a[solvable]),
                                                       camera.dual_quaternions)
        x_dq, sv = daniilidis.solve_motion_sets(blocks, used[solvable])
        x = transform_from_dual_quaternion(x_dq)
        with np.errstate(invalid="ignore"):  # NaN singular values: no solution
            good = (sv[:, 5] >= 1e-6 * sv[:, 0]) & np.all(np.isfinite(x), axis=(1, 2))
        k = solvable[good]
        implied = hand2worlds[k] @ x[good][:, None] @ target2cam  # (G, N, 4, 4)
        means = np.repeat(mean_transform(implied), n, axis=0)
        err = board_corner_error_mm(implied.reshape(-1, 4, 4), means, board_corners).reshape(len(k), n)
        consistency[k] = np.asarray(median(err, axis=1))
    return [Reading(c, float(e)) for c, e in zip(congruences, consistency)]


def check_conventions(
    gripper2base: Array,
    target2cam: Array,
    setup: str,
    board_corners: Array,
    pose_vectors: Array | None = None,
    ratio: float = 8.0,
) -> ConventionCheck:
    """Compare the data as read with common convention mistakes.

    Readings tried: robot poses inverted (TCP -> base) / the other setup (the two give
    the same equations and cannot be told apart from the data); positions in
    millimetres read as metres and the reverse; Euler angles (roll-pitch-yaw, fixed
    axes x-y-z, radians or degrees) read as a rotation vector (radians needs
    ``pose_vectors``, the (N, 6) numbers as written in the file: a canonical rotation
    vector cannot be re-read); a rotation vector in degrees read as radians; a
    quaternion's components in the order (x, y, z, w) read as (w, x, y, z), and the reverse
    (a header that names the columns in another order than the values'); and, when the
    given reading does not fit (:func:`_fits`), the robot poses one image off in capture
    order (:func:`_shifted_readings`).

    Each reading gets three figures: the rotation-angle and pitch mismatch of screw
    congruence and the board consistency after solving. Each is divided by the best
    value any reading reaches (floored at 0.01 deg, 0.1 mm and 0.1 mm), so the scale is
    the data's own noise; a reading's score is its worst ratio. An alternative is a
    suspect when its score is ``ratio`` times better than the given reading's and it fits the
    motions itself (:func:`_fits`: at most :data:`SUSPECT_MAX_ANGLE_DEG` and
    :data:`SUSPECT_MAX_CONSISTENCY_MM`).

    Raises
    ------
    SolveError
        A pose that is not finite or lies beyond the cell (:func:`check_chain_poses`).
    """
    gripper2base, target2cam = check_chain_poses(gripper2base, target2cam)
    other = "eye-to-hand" if setup == "eye-in-hand" else "eye-in-hand"

    def hand(g: Array, s: str) -> Array:
        return g if s == "eye-in-hand" else invert_transform(g)

    camera = _CameraMotions.of(target2cam)
    # each reading: its name, its robot poses, what to do; all solved at once (_readings)
    readings_of: list[tuple[str, Array, str]] = [
        ("the setup is " + other + " or the poses are TCP -> base", hand(gripper2base, other),
         f"if the camera is {'fixed in the cell' if other == 'eye-to-hand' else 'on the gripper'} rerun with "
         f"{option('setup', other)}; otherwise the robot poses are inverted "
         "(give the TCP pose in the base frame, as the robot reports it)"),
    ]
    for scale, name, advice in (
        (
            1e-3,
            "the positions are in millimetres",
            "the pose file's x, y, z look like millimetres: rerun with " + option("pose_units", "mm"),
        ),
        (1e3, "the positions are in metres but were scaled down", "check the units of x, y, z (metres expected)"),
    ):
        g = gripper2base.copy()
        g[:, :3, 3] *= scale
        readings_of.append((name, hand(g, setup), advice))
    rv = (
        pose_vectors[:, 3:6]
        if pose_vectors is not None
        else rotvec_from_rotation(gripper2base[:, :3, :3]).reshape(-1, 3)
    )
    for unit, factor in (("radians", 1.0), ("degrees", np.pi / 180)):
        if unit == "radians" and pose_vectors is None:
            continue
        g = gripper2base.copy()
        g[:, :3, :3] = rotation_from_rpy(rv * factor)
        readings_of.append((
            f"rx, ry, rz are roll-pitch-yaw in {unit}", hand(g, setup),
            f"the rotation columns look like roll, pitch, yaw ({unit}): rerun with {option('euler', 'xyz')}"
            + (" " + option("angle_units", "deg") if unit == "degrees" else ""),
        ))
    if pose_vectors is not None:
        g = gripper2base.copy()
        g[:, :3, :3] = rotation_from_rotvec(rv * np.pi / 180)
        readings_of.append(("rx, ry, rz are a rotation vector in degrees", hand(g, setup),
                            "the rotation vector looks like degrees: rerun with " + option("angle_units", "deg")))
    # a quaternion file's header naming its columns in the other order (ROS writes x, y, z, w;
    # many tools w, x, y, z): the file is read by the names, so its rotations are the quaternion's
    # components moved round by one. Tried on every pose source (the rotations as read are all it
    # needs): the rotations of any other file do not fit so re-read
    q = quaternion_wxyz_from_rotation(gripper2base[:, :3, :3]).reshape(-1, 4)  # (w, x, y, z) as read
    for order, names, fix, wxyz in (("x, y, z, w", "qw,qx,qy,qz", "qx,qy,qz,qw", q[:, [3, 0, 1, 2]]),
                                    ("w, x, y, z", "qx,qy,qz,qw", "qw,qx,qy,qz", q[:, [1, 2, 3, 0]])):
        g = gripper2base.copy()
        g[:, :3, :3] = rotation_from_quaternion_wxyz(wxyz)
        readings_of.append((f"the quaternion columns hold ({order}) under the names {names}", hand(g, setup),
                            f"name the pose file's quaternion columns in the order of their values ({fix})"))
    given, *others = _readings(np.stack([hand(gripper2base, setup), *(h for _, h, _ in readings_of)]), camera,
                               board_corners)
    alts = {name: (reading, advice) for (name, _, advice), reading in zip(readings_of, others)}
    if not _fits(given) and len(gripper2base) >= MIN_SHIFT_IMAGES:
        alts.update(_shifted_readings(gripper2base, target2cam, lambda g: hand(g, setup), board_corners))
    readings = [given] + [r for r, _ in alts.values()]
    floors = (
        max(min(r.congruence.angle_deg for r in readings), 0.01),
        max(min(r.congruence.pitch_mm for r in readings), 0.1),
        max(min(r.consistency_mm for r in readings), 0.1),
    )

    def score(r: Reading) -> float:
        return max(r.congruence.angle_deg / floors[0], r.congruence.pitch_mm / floors[1], r.consistency_mm / floors[2])

    given_score = score(given)
    suspect, best = None, None
    for name, (r, _) in alts.items():
        sc = score(r)
        if sc * ratio < given_score and _fits(r) and (best is None or sc < best):
            suspect, best = name, sc
    return ConventionCheck(given, alts, suspect)


#: Images a session needs for the one-image shift readings (:func:`_shifted_readings`): one image
#: is lost to the shift, and fewer than 4 leave no convention check at all.
MIN_SHIFT_IMAGES = 5


def _shifted_readings(gripper2base: Array, target2cam: Array, hand: Callable[[Array], Array],
                      board_corners: Array) -> dict[str, tuple[Reading, str]]:
    """The readings of robot poses one image off: each image (in capture order) with the pose given
    for the next image, and with the pose given for the one before (a pose read before the robot
    reached its station, or after it left). Each on the images the shift leaves paired, with their
    own camera motions; ``hand`` turns robot poses (N, 4, 4) into the setup's hand poses."""
    out = {}
    for shift, name, advice in (
        (1, "each image's robot pose is the one given for the next image",
         "the robot's pose was read before it reached each station: pair each image with the next image's pose "
         "(in a per-image pose file, move the poses one row up) and read the pose after the move ends"),
        (-1, "each image's robot pose is the one given for the image before it",
         "the robot's pose was read after it left each station: pair each image with the previous image's pose "
         "(in a per-image pose file, move the poses one row down) and read the pose before the next move"),
    ):
        poses, boards = (gripper2base[1:], target2cam[:-1]) if shift > 0 else (gripper2base[:-1], target2cam[1:])
        (reading,) = _readings(hand(poses)[None], _CameraMotions.of(boards), board_corners)
        out[name] = (reading, advice)
    return out


#: A reading named as the convention mistake must itself fit the camera motions: its screw
#: congruence rotation mismatch at most this (degrees; no robot and board pose have half a
#: degree of rotation noise, :data:`MAX_ROTATION_NOISE_RAD`) ...
SUSPECT_MAX_ANGLE_DEG = 2.0
#: ... and its board consistency at most this (millimetres; a bad pose is 30 mm off).
SUSPECT_MAX_CONSISTENCY_MM = 50.0


def _fits(reading: Reading) -> bool:
    """Whether a reading fits the camera motions as a robot's poses do (:data:`SUSPECT_MAX_ANGLE_DEG`,
    :data:`SUSPECT_MAX_CONSISTENCY_MM`). Scores are relative to the best reading: on data that no
    reading fits (intrinsics that bend every board pose) the least bad one can score ``ratio``
    times better than the given one and still be no answer; a units change, which leaves the
    rotations as they are, cannot mend a rotation mismatch of tens of degrees."""
    return (reading.congruence.angle_deg <= SUSPECT_MAX_ANGLE_DEG
            and reading.consistency_mm <= SUSPECT_MAX_CONSISTENCY_MM)


#: Below these (degrees) the rotations between poses are too small for a good translation.
WEAK_MEDIAN_ROTATION_DEG = 15.0


WEAK_MAX_ROTATION_DEG = 25.0
#: Robot rotation axes that span less than this (degrees), but more than their noise, are warned about.
WEAK_AXIS_SPREAD_DEG = 10.0
#: The robot's tilts away from one common rotation axis are "within the noise" unless a
#: chi-square test rejects that at this false-alarm level (one in a thousand sessions of a
#: SCARA called 6-axis) ...
PARALLEL_FALSE_ALARM = 1e-3
#: ... the standard normal quantile of 1 - :data:`PARALLEL_FALSE_ALARM`.
_PARALLEL_Z = 3.0902
#: Floor of the rotation noise (radians) the tilts are compared with: noise-free data have none.
MIN_ROTATION_NOISE_RAD = 1e-6
#: ... and its ceiling: no robot and board pose have half a degree of rotation noise per axis; a
#: larger screw congruence mismatch is misread poses (:func:`check_conventions` names them), and
#: against it any tilts would look like noise.
MAX_ROTATION_NOISE_RAD = np.deg2rad(0.5)


def chi2_quantile(dof: float, z: float) -> float:
    """Wilson-Hilferty approximation of the chi-square quantile with ``dof`` degrees of freedom
    at the standard normal quantile ``z`` (0.1% accurate from 3 degrees of freedom on)."""
    h = 2.0 / (9.0 * dof)
    return float(dof * max(1.0 - h + z * np.sqrt(h), 0.0) ** 3)


@record
class ParallelAxes:
    """Whether every robot rotation is about one axis (a SCARA or 4-axis arm), within the noise.

    The hand's absolute rotations R_i (``hand2world``) share a rotation axis when one
    direction k of the hand frame keeps one direction w of the world frame in every pose:
    ``R_i k = w`` (then every relative rotation ``R_j^T R_i`` is about k). k maximises
    ``|sum_i R_i k|`` (the top right singular vector of ``sum_i R_i``); the tilts
    ``e_i = R_i k - w`` (w the normalised mean) are the poses' rotations away from that,
    two components each, radians. Under one common axis the tilts are noise:
    ``sum |e_i|^2 / sigma^2`` is chi-square with ``2 N - 4`` degrees of freedom (k and w take
    2 each), where sigma is the per-axis rotation noise of a pose, robot and board pose
    together, from the screw congruence of the data (the rotation angles of A and B differ
    by noise alone, with variance ``2 sigma^2``, robustly from the median). The axes are
    parallel when the test does not reject that at :data:`PARALLEL_FALSE_ALARM`. Tilts the
    noise could make cannot pin the translation along k however large the session.

    Attributes
    ----------
    parallel : True when the tilts are within the noise.
    axis_hand : (3,) unit k in the hand frame (X's destination frame: the gripper for
        eye-in-hand, the base for eye-to-hand), its largest component positive.
    axis_world : (3,) unit w in the world frame (the board pose's destination frame: the
        base for eye-in-hand, the gripper for eye-to-hand).
    tilt_rms_rad, tilt_max_rad : RMS and largest over the poses of |e_i|.
    noise_rad : sigma, the rotation noise per axis of a pose.
    statistic, threshold : the chi-square value and its bound.
    """

    parallel: bool
    axis_hand: Array
    axis_world: Array
    tilt_rms_rad: float
    tilt_max_rad: float
    noise_rad: float
    statistic: float
    threshold: float


def common_rotation_axis(rotations: Array) -> tuple[Array, Array, Array]:
    """The direction k kept closest to one direction w by every rotation R_i, and the tilts.

    Parameters
    ----------
    rotations : (N, 3, 3) R_i, each mapping the frame of k into the frame of w.

    Returns
    -------
    k : (3,) unit, its largest component positive; w : (3,) unit; tilts : (N, 3) ``R_i k - w``.
    """
    rot = np.asarray(rotations, dtype=float)
    _, _, vt = np.linalg.svd(rot.sum(axis=0))
    k = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
    kept = rot @ k
    w = kept.mean(axis=0)
    w /= np.linalg.norm(w)
    return k, w, kept - w


def parallel_rotation_axes(hand2world: Array, target2cam: Array,
                           motions: tuple[Array, Array] | None = None) -> ParallelAxes:
    """Test whether the robot's rotations are all about one axis, within the data's noise.

    See :class:`ParallelAxes`. The noise is the screw congruence's angle mismatch over the
    motions :func:`handeye_cli.core.daniilidis.motion_pairs` chooses (those rotated by more
    than :data:`~handeye_cli.core.daniilidis.MIN_MOTION_ANGLE_RAD`), within
    :data:`MIN_ROTATION_NOISE_RAD` and :data:`MAX_ROTATION_NOISE_RAD`.

    Parameters
    ----------
    hand2world : (N, 4, 4), target2cam : (N, 4, 4) as for AX = XB.
    motions : their motions A, B (M, 4, 4) each of
        :func:`~handeye_cli.core.daniilidis.motions_from_poses` (default pairs), when the caller has them.

    Raises
    ------
    SolveError
        A pose that is not finite or lies beyond the cell (:func:`check_chain_poses`).
    """
    hand2world, target2cam = check_chain_poses(hand2world, target2cam)
    k, w, tilts = common_rotation_axis(hand2world[:, :3, :3])
    a, b = motions if motions is not None else daniilidis.motions_from_poses(hand2world, target2cam)[:2]
    keep = np.asarray(rotation_angle(a[:, :3, :3])) > daniilidis.MIN_MOTION_ANGLE_RAD
    angle_mismatch, _ = screw_mismatch(a[keep], b[keep]) if keep.any() else (np.zeros(1), None)
    noise = float(np.clip(1.4826 * float(median(angle_mismatch)) / np.sqrt(2.0), MIN_ROTATION_NOISE_RAD,
                          MAX_ROTATION_NOISE_RAD))
    n = len(hand2world)
    dof = max(2 * n - 4, 1)
    statistic = float(np.sum(tilts**2)) / noise**2
    threshold = chi2_quantile(dof, _PARALLEL_Z)
    tilt = np.linalg.norm(tilts, axis=1)
    return ParallelAxes(statistic <= threshold, k, w, float(np.sqrt(np.mean(tilt**2))), float(tilt.max()), noise,
                        statistic, threshold)


def check_motion_diversity(hand2world: Array, parallel_axes: bool = False,
                           a_motions: Array | None = None) -> list[str]:
    """Refuse motions that barely rotate; return warnings for weak ones.

    Parameters
    ----------
    hand2world : (N, 4, 4) as for AX = XB.
    parallel_axes : the caller found every rotation to be about one axis within the noise
        (:func:`parallel_rotation_axes`) and handles that (the component it leaves open is
        given, or refused there): no warning that the axes span little.
    a_motions : (M, 4, 4) the robot motions A of
        :func:`~handeye_cli.core.daniilidis.motions_from_poses` (default pairs), when the caller has them.

    Raises
    ------
    SolveError
        When the robot barely rotates between poses; a pose that is not finite or lies
        beyond the cell (:func:`check_pose_values`).
    """
    hand2world = check_pose_values(hand2world, "robot pose")
    if a_motions is None:
        a_motions, _, _ = daniilidis.motions_from_poses(hand2world, hand2world)
    angles = np.asarray(rotation_angle(a_motions[:, :3, :3]))
    usable = angles > daniilidis.MIN_MOTION_ANGLE_RAD
    if usable.sum() < 2:
        raise SolveError(
            f"the robot barely rotates between poses (largest rotation {np.rad2deg(angles.max()):.1f} deg): "
            "add poses rotated by 20 degrees or more about different axes"
        )
    axes = rotvec_from_rotation(a_motions[usable][:, :3, :3]).reshape(-1, 3)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # Spread of the axes (up to sign): the largest angle between any axis and the main one.
    _, _, vt = np.linalg.svd(axes, full_matrices=False)
    main = vt[0]
    spread_deg = float(np.rad2deg(np.arccos(np.clip(np.abs(axes @ main), 0.0, 1.0))).max())
    warnings = []
    if spread_deg < WEAK_AXIS_SPREAD_DEG and not parallel_axes:
        warnings.append(
            f"robot rotation axes span only {spread_deg:.1f} deg: the result is poorly constrained; "
            "add poses tilted about other axes by 20 degrees or more"
        )
    median_deg, max_deg = float(np.rad2deg(median(angles))), float(np.rad2deg(angles.max()))
    if median_deg < WEAK_MEDIAN_ROTATION_DEG or max_deg < WEAK_MAX_ROTATION_DEG:
        # The translation error of X grows like 1 / sin(angle / 2) of the motions.
        warnings.append(
            f"weak rotation diversity: the rotations between poses are small (median {median_deg:.1f} deg, "
            f"largest {max_deg:.1f} deg), so the translation is poorly determined and methods disagree; "
            "rotate the robot by 30 degrees or more between poses, about different axes"
        )
    return warnings


# ------------------------------------------------------------------ board scale

#: Fewest images the scale check asks of a session (its jackknife needs a few to spare).
SCALE_CHECK_MIN_IMAGES = 6


def translation_scale_error(hand2world: Array, x: Array, target2cam: Array) -> tuple[float, float]:
    """How much the board poses' translations must be scaled to agree with the robot's: (e, its 1-sigma).

    ``hand2world`` (N, 4, 4), ``x`` (4, 4) and ``target2cam`` (N, 4, 4) are the chain's
    transforms (metres): X is ``cam2hand`` (``cam2gripper`` eye-in-hand, ``cam2base``
    eye-to-hand), the world the base (eye-in-hand) or the gripper (eye-to-hand). With the
    rotation of X as solved, every image i gives three equations linear in the translation of
    X, the translation of the board pose ``target2world`` and e:
    ``R_hi R_X (1 + e) t_Ci + R_hi t_X + t_hi = t_T`` (``hand2world_i = [R_hi | t_hi]``,
    ``target2cam_i = [R_Ci | t_Ci]``). e is a pure number (-0.03: the board poses'
    translations 3% too long, about). A board file whose lengths are the printed board's
    times ``(1 + f)`` makes every board pose's translation ``(1 + f)`` times too long, and e
    about ``-f / (1 + f)``; so does a robot whose reported translations are short by e (its
    kinematics), which the data cannot tell apart. The 1-sigma is the jackknife's over the
    images (each image's equations left out in turn), which holds when the errors are not
    the white noise a model assumes (a real robot's are systematic).

    Returns
    -------
    (e, sigma), or (nan, nan) with fewer than :data:`SCALE_CHECK_MIN_IMAGES` images or
    motions that leave e undetermined.
    """
    h, c = np.asarray(hand2world, dtype=float), np.asarray(target2cam, dtype=float)
    n = len(h)
    if n < SCALE_CHECK_MIN_IMAGES:
        return float("nan"), float("nan")
    r_h, t_h = h[:, :3, :3], h[:, :3, 3]
    seen = np.einsum("nij,jk,nk->ni", r_h, np.asarray(x, dtype=float)[:3, :3], c[:, :3, 3])  # R_hi R_X t_Ci
    a = np.zeros((n, 3, 7))
    a[:, :, 0:3] = r_h
    a[:, :, 3:6] = -np.eye(3)
    a[:, :, 6] = seen
    b = -(t_h + seen)
    grams = np.einsum("nki,nkj->nij", a, a)  # each image's share of the normal equations
    rhs = np.einsum("nki,nk->ni", a, b)
    total, total_rhs = grams.sum(axis=0), rhs.sum(axis=0)
    if np.linalg.cond(total) > 1e12:
        return float("nan"), float("nan")
    e = float(np.linalg.solve(total, total_rhs)[6])
    try:
        e_i = np.linalg.solve(total[None] - grams, (total_rhs[None] - rhs)[..., None])[:, 6, 0]
    except np.linalg.LinAlgError:  # an image whose equations alone fix a direction: least squares
        e_i = np.einsum("nij,nj->ni", np.linalg.pinv(total[None] - grams), total_rhs[None] - rhs)[:, 6]
    sigma = float(np.sqrt((n - 1) / n * np.sum((e_i - e_i.mean()) ** 2)))
    return e, sigma


# ------------------------------------------------------------------ a step in the capture order

#: Fewest images on each side of a step.
STEP_MIN_PART = 3
#: A step is reported when it is this many times the scatter within the two parts, at least
#: :data:`STEP_MIN_MM`, and beyond chance (:data:`STEP_MAX_P`, :data:`STEP_PERMUTATIONS` shuffles of the
#: images' order). Rendered sessions (186, 8-40 images) stay under 1.95 times, the shared real ones
#: under 1.38; calib_data with its board moved 4.5 mm and 0.5 deg after its 10th image is 8.5 times.
STEP_MIN_RATIO = 4.0
STEP_MIN_MM = 1.0
STEP_MAX_P = 0.01
STEP_PERMUTATIONS = 200


@record
class PoseStep:
    """A step, along the images' order, in where the images put the board.

    Attributes
    ----------
    index : the first image after the step (an index into the images).
    jump_mm : how far the board's centre moves at the step (the mean of each part), millimetres.
    ratio : the jump over the RMS scatter of the board's centre within the two parts.
    p_value : the share of shuffled image orders whose largest step is as large (permutation test);
        NaN when the step is below :data:`STEP_MIN_RATIO` or :data:`STEP_MIN_MM` (not tested).
    """

    index: int
    jump_mm: float
    ratio: float
    p_value: float


def _largest_steps(centres: Array, part: int) -> tuple[Array, Array, Array, Array]:
    """For centres (P, N, 3) in P orders: the largest standardized step's (P,) statistic, index, jump and ratio."""
    n = centres.shape[1]
    k = np.arange(part, n - part + 1)
    prefix = np.cumsum(centres, axis=1)
    total = prefix[:, -1:]
    before = prefix[:, k - 1] / k[None, :, None]
    after = (total - prefix[:, k - 1]) / (n - k)[None, :, None]
    jump = np.linalg.norm(after - before, axis=2)  # (P, K)
    squares = np.sum(centres**2, axis=(1, 2))[:, None]
    within = squares - k * np.sum(before**2, axis=2) - (n - k) * np.sum(after**2, axis=2)
    rms = np.sqrt(np.maximum(within, 1e-30) / (n - 2))
    stat = jump * np.sqrt(k * (n - k) / n) / rms
    best = np.argmax(stat, axis=1)
    rows = np.arange(len(centres))
    return stat[rows, best], k[best], jump[rows, best], (jump / rms)[rows, best]


def capture_order_step(implied: Array, target2world: Array, board_corners: Array, seed: int = 0) -> PoseStep | None:
    """The largest step in where the images put the board along their order, or None with too few images.

    ``implied`` (N, 4, 4) are the board poses ``target2world`` each image implies through the
    chain (``hand2world_i @ X @ target2cam_i``, metres; the world is the base eye-in-hand, the
    gripper eye-to-hand), in the order the images were taken; ``target2world`` (4, 4) the
    board pose solved; the board's centre is the mean of its outer corners ``board_corners``
    (4, 3, target frame, metres), and the step is measured between where the parts put it
    (world frame). Where the board (or the camera) was moved during a session, the images before
    and after put it in two places. The step is the split into two parts (each of at least
    :data:`STEP_MIN_PART` images) whose means differ most against the scatter within them.
    """
    n = len(implied)
    if n < 2 * STEP_MIN_PART + 2:
        return None
    centre = np.r_[np.mean(board_corners, axis=0), 1.0]
    centres = (np.asarray(implied) @ centre)[:, :3] - (np.asarray(target2world) @ centre)[:3]
    stat, index, jump, ratio = _largest_steps(centres[None], STEP_MIN_PART)
    if not (ratio[0] >= STEP_MIN_RATIO and jump[0] * 1000.0 >= STEP_MIN_MM):  # too small to report: not tested
        return PoseStep(int(index[0]), float(jump[0]) * 1000.0, float(ratio[0]), float("nan"))
    draw = random.Random(seed)  # Python's, as the bad-pose search's: a solve loads no numpy.random
    keys = np.frombuffer(draw.randbytes(4 * STEP_PERMUTATIONS * n), dtype=np.uint32).reshape(STEP_PERMUTATIONS, n)
    shuffled = centres[np.argsort(keys, axis=1)]
    p = (1 + int(np.sum(_largest_steps(shuffled, STEP_MIN_PART)[0] >= stat[0]))) / (STEP_PERMUTATIONS + 1)
    return PoseStep(int(index[0]), float(jump[0]) * 1000.0, float(ratio[0]), p)
