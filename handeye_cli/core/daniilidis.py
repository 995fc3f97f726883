"""Hand-eye calibration AX = XB with dual quaternions and one SVD (numpy only).

Implements K. Daniilidis and E. Bayro-Corrochano, "The dual quaternion approach to
hand-eye calibration" (ICPR 1996; extended in IJRR 18(3), 1999), equations 14-19:

* every motion pair (A_i, B_i) becomes a pair of unit dual quaternions (a_i, b_i);
* the scalar parts are equal by screw congruence (eq. 15) and only the vector parts
  enter (eq. 16);
* each motion gives the 6x8 block S_i of eq. 17, stacked into T (eq. 19);
* the last two right singular vectors of T span the solutions;
  ``x = l1 v7 + l2 v8`` is fixed by the two quadratic constraints of eq. 18,
  ``q.q = 1`` and ``q.q' = 0``.

Notation: ``A X = X B`` with ``A = hand motion``, ``B = camera motion`` and
``X = cam2gripper`` in the eye-in-hand case (see :func:`motions_from_poses`).
We use the vector parts of the unit dual quaternions as they are: dividing them by
the common dual sine sin((theta + eps d)/2) gives the screw lines of eq. 16 exactly,
and keeping the factor weights each motion by the sine of its half angle, so that
small rotations, whose screw axes are poorly defined, count less.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.geometry import (
    dual_quaternion_from_transform,
    invert_transform,
    rotation_angle,
    skew,
    transform_from_dual_quaternion,
)
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Motions whose rotation angle is below this (radians) carry no usable screw axis.
MIN_MOTION_ANGLE_RAD = np.deg2rad(2.0)
#: Motions whose rotation angle is above pi minus this carry no usable screw axis either.
MAX_MOTION_ANGLE_MARGIN_RAD = np.deg2rad(2.0)


@record
class DaniilidisSolution:
    """Result of :func:`solve_ax_xb`.

    Attributes
    ----------
    x : (4, 4) the transform X of A X = X B (metres).
    singular_values : (8,) singular values of T (eq. 19), largest first. In the
        noise-free case the last two are zero; the ratio of the sixth to the first
        tells how well the data constrain the solution.
    motions_used : number of motions that entered T.
    motions_dropped : number of motions left out because their rotation angle was
        near 0 or 180 degrees (no screw axis, eq. 9-10).
    used_mask : (M,) bool, which of the given motions entered T.
    null_dimension : how many singular values of T the noise-free solution set leaves
        zero: 2 (eq. 18), or 3 when every motion is about parallel axes and the
        translation along them was given (:mod:`handeye_cli.core.low_dof`).
    """

    x: Array
    singular_values: Array
    motions_used: int
    motions_dropped: int
    used_mask: NDArray[np.bool_]
    null_dimension: int = 2

    @property
    def constraint_ratio(self) -> float:
        """The smallest singular value the solution needs non-zero over the largest: how well
        the motions constrain X (about 0: barely)."""
        return float(self.singular_values[7 - self.null_dimension] / self.singular_values[0])


#: Up to this many image pairs every pair is a motion (all pairs of up to 63 images);
#: beyond it :func:`motion_pairs` chooses this many, so that solvers and checks stay
#: linear in the number of images.
MAX_MOTION_PAIRS = 2000
#: Candidate partners drawn per image and per chosen partner when choosing pairs.
CANDIDATES_PER_PARTNER = 4


def pair_count(n_images: int) -> int:
    """Number of image pairs i < j."""
    return n_images * (n_images - 1) // 2


def pairs_from_linear_index(n_images: int, k: ArrayLike) -> NDArray[np.int64]:
    """(P, 2) pairs i < j for linear indices k into the row-major upper triangle.

    ``k = 0`` is (0, 1), ``k = n - 2`` is (0, n - 1), ``k = n - 1`` is (1, 2), ...: the
    order of ``np.triu_indices(n, 1)``, without building all of it.
    """
    kk = np.asarray(k, dtype=np.int64)
    n = int(n_images)
    # row i holds n - 1 - i pairs; start(i) = i n - i (i + 1) / 2
    i = (n - 2 - np.floor(np.sqrt(-8.0 * kk + 4.0 * n * (n - 1) - 7) / 2.0 - 0.5)).astype(np.int64)
    start = i * n - i * (i + 1) // 2
    # guard the float root at row boundaries
    i = np.where(kk < start, i - 1, i)
    start = i * n - i * (i + 1) // 2
    nxt = (i + 1) * n - (i + 1) * (i + 2) // 2
    i = np.where(kk >= nxt, i + 1, i)
    start = i * n - i * (i + 1) // 2
    j = kk - start + i + 1
    return np.stack([i, j], axis=-1).astype(np.int64)


def motion_pairs(hand2world: ArrayLike, max_pairs: int = MAX_MOTION_PAIRS, seed: int = 0) -> NDArray[np.int64]:
    """Image pairs (P, 2), i < j, whose motions the solver and the checks use.

    Every pair while there are at most ``max_pairs`` of them; beyond that about
    ``max(max_pairs, N)`` pairs, each image paired with the partners it is rotated from most
    (among candidates drawn at random over the whole session, so that the pairs spread
    over it), leaving out rotations near 0 and 180 degrees, which carry no screw axis.
    Large rotations between the poses of a motion are what determine X well (Tsai and
    Lenz; HALCON's guidance); pairs of consecutive video frames carry almost none.

    Parameters
    ----------
    hand2world : (N, 4, 4) hand poses (only their rotations are used).
    max_pairs : the bound.
    seed : the candidates' random draw (the choice is reproducible).
    """
    h = np.asarray(hand2world, dtype=float)
    n = len(h)
    if pair_count(n) <= max_pairs:
        i, j = np.triu_indices(n, k=1)
        return np.stack([i, j], axis=1).astype(np.int64)
    partners = max(1, -(-max_pairs // n))  # at least one partner each: linear in N beyond max_pairs
    draws = min(n - 1, CANDIDATES_PER_PARTNER * partners)
    rng = np.random.default_rng(seed)
    # candidates: j = i + offset (mod n), random offsets in 1..n-1 (a repeat only repeats a pair)
    offsets = rng.integers(1, n, size=(n, draws))
    cand = (np.arange(n)[:, None] + offsets) % n  # (n, draws)
    rot = h[:, :3, :3]
    # rotation angle between R_i and R_j from trace(R_i^T R_j), batched per image
    cos = (np.einsum("nab,ncab->nc", rot, rot[cand]) - 1.0) / 2.0
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    usable = (angle > MIN_MOTION_ANGLE_RAD) & (angle < np.pi - MAX_MOTION_ANGLE_MARGIN_RAD)
    score = np.where(usable, angle, -1.0)
    best = np.argsort(-score, axis=1)[:, :partners]
    chosen = np.take_along_axis(cand, best, axis=1)
    keep = np.take_along_axis(score, best, axis=1) > 0
    i = np.repeat(np.arange(n), partners)[keep.ravel()]
    j = chosen.ravel()[keep.ravel()]
    pairs = np.unique(np.sort(np.stack([i, j], axis=1), axis=1), axis=0)
    if len(pairs) < 2:  # nothing rotates: let the solver say so on evenly spread pairs
        pairs = pairs_from_linear_index(n, np.linspace(0, pair_count(n) - 1, max_pairs).astype(np.int64))
    return pairs.astype(np.int64)


def motions_from_poses(
    hand2world: ArrayLike, target2cam: ArrayLike, pairs: ArrayLike | None = None
) -> tuple[Array, Array, NDArray[np.int64]]:
    """Relative motions A (hand) and B (camera) of A X = X B from absolute poses.

    For eye-in-hand pass ``hand2world = gripper2base`` and get ``X = cam2gripper``;
    for eye-to-hand pass ``hand2world = base2gripper`` (the inverted robot poses) and
    get ``X = cam2base``. The chain ``hand2world_i @ X @ target2cam_i`` is the same
    for every i, which gives, for a pair (i, j),
    ``A = inv(hand2world_j) @ hand2world_i`` and ``B = target2cam_j @ inv(target2cam_i)``.

    Parameters
    ----------
    hand2world : (N, 4, 4)
    target2cam : (N, 4, 4) pose of the target (board) in the camera frame.
    pairs : (M, 2) int, optional
        Index pairs (i, j); default: :func:`motion_pairs` (every pair i < j up to
        :data:`MAX_MOTION_PAIRS` pairs, a bounded well-rotated set beyond).

    Returns
    -------
    a_motions : (M, 4, 4), b_motions : (M, 4, 4), pairs : (M, 2)
    """
    h = np.asarray(hand2world, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    if h.ndim != 3 or h.shape[1:] != (4, 4) or c.shape != h.shape:
        raise ValueError(
            f"Expected hand2world and target2cam with the same shape (N, 4, 4), got {h.shape} and {c.shape}"
        )
    if pairs is None:
        pair_arr = motion_pairs(h)
    else:
        pair_arr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    hi, hj = h[pair_arr[:, 0]], h[pair_arr[:, 1]]
    ci, cj = c[pair_arr[:, 0]], c[pair_arr[:, 1]]
    a_motions = invert_transform(hj) @ hi
    b_motions = cj @ invert_transform(ci)
    return a_motions, b_motions, pair_arr


def _check_motion_shapes(a: NDArray[np.float64], b: NDArray[np.float64]) -> None:
    """Refuse A and B motions that are not both (M, 4, 4) (they are converted together, then split)."""
    if a.ndim != 3 or a.shape[1:] != (4, 4) or b.shape != a.shape:
        raise ValueError(f"Expected A and B motions with the same shape (M, 4, 4), got {a.shape} and {b.shape}")


def usable_motion_mask(a_motions: ArrayLike, b_motions: ArrayLike) -> NDArray[np.bool_]:
    """True for motions whose rotation angle (both A and B) is away from 0 and 180 degrees."""
    a, b = np.asarray(a_motions), np.asarray(b_motions)
    _check_motion_shapes(a, b)
    ang_a, ang_b = np.split(np.asarray(rotation_angle(np.concatenate([a[:, :3, :3], b[:, :3, :3]]))), 2)
    return usable_angles(ang_a, ang_b)


def usable_angles(angle_a: Array, angle_b: Array) -> NDArray[np.bool_]:
    """:func:`usable_motion_mask` of the motions' rotation angles (radians; broadcast: A's of several
    readings of the robot poses against one B's)."""
    hi = np.pi - MAX_MOTION_ANGLE_MARGIN_RAD
    return (
        (angle_a > MIN_MOTION_ANGLE_RAD)
        & (angle_b > MIN_MOTION_ANGLE_RAD)
        & (angle_a < hi)
        & (angle_b < hi)
    )


def motion_blocks(a_motions: ArrayLike, b_motions: ArrayLike) -> Array:
    """The 6x8 blocks S_i of eq. 17 for each motion, shape (M, 6, 8).

    The unknown vector is ``(q, q')`` = ``(qw, qx, qy, qz, dw, dx, dy, dz)`` of X.
    Signs: a unit dual quaternion and its negative are the same motion, and the
    vector parts cancel correctly only when a_i and b_i are taken with the same
    sign. Screw congruence (eq. 15) says their scalar parts are equal, so both are
    taken with a non-negative real scalar part (``qw = cos(theta/2) >= 0``). This is
    unambiguous because motions near 180 degrees (``qw`` near 0) are left out by
    :func:`usable_motion_mask` before this is called.
    """
    a_arr, b_arr = np.asarray(a_motions, dtype=float), np.asarray(b_motions, dtype=float)
    _check_motion_shapes(a_arr, b_arr)
    dq_a, dq_b = np.split(dual_quaternion_from_transform(np.concatenate([a_arr, b_arr])), 2)
    return blocks_of_dual_quaternions(dq_a, dq_b)


def blocks_of_dual_quaternions(dq_a: Array, dq_b: Array) -> Array:
    """:func:`motion_blocks` of the motions' unit dual quaternions (..., 8), ``(qw, qx, qy, qz, dw, dx, dy, dz)``
    with ``qw >= 0`` (:func:`~handeye_cli.core.geometry.dual_quaternion_from_transform`; broadcast: A's
    (R, M, 8) of several readings of the robot poses against one B's (M, 8)), (..., 6, 8)."""
    # the vector parts of the real (1:4) and dual (5:8) quaternions, both at once
    a = dq_a[..., [1, 2, 3, 5, 6, 7]].reshape(*dq_a.shape[:-1], 2, 3)
    b = dq_b[..., [1, 2, 3, 5, 6, 7]].reshape(*dq_b.shape[:-1], 2, 3)
    diff, skews = a - b, skew(a + b)  # (..., 2, 3), (..., 2, 3, 3): real, dual
    s = np.zeros((*diff.shape[:-2], 6, 8))
    s[..., 0:3, 0] = diff[..., 0, :]
    s[..., 0:3, 1:4] = skews[..., 0, :, :]
    s[..., 3:6, 0] = diff[..., 1, :]
    s[..., 3:6, 1:4] = skews[..., 1, :, :]
    s[..., 3:6, 4] = diff[..., 0, :]
    s[..., 3:6, 5:8] = skews[..., 0, :, :]
    return s


def _row_dot(a: Array, b: Array) -> Array:
    """(...,) the dot product of each row pair of (..., k) arrays, as ``a[i] @ b[i]`` gives it (bit for bit:
    numpy's matmul of one vector by one vector is the same BLAS dot)."""
    return np.matmul(a[..., None, :], b[..., :, None])[..., 0, 0]


def combine_null_vectors(v7: Array, v8: Array) -> Array:
    """Solve eq. 18 for x = l1 v7 + l2 v8 with q.q = 1 and q.q' = 0, for each row of (H, 8) null vectors.

    ``q.q' = 0`` is a homogeneous quadratic in (l1, l2):
    ``l1^2 u1.v1 + l1 l2 (u1.v2 + u2.v1) + l2^2 u2.v2 = 0``. Of its two roots
    s = l1/l2 (or l2/l1, whichever ratio keeps the leading coefficient large), the one
    whose ``l1 v7 + l2 v8`` has the larger share of its length in the real part,
    ``q.q / (l1^2 + l2^2)`` (v7, v8 orthonormal), is taken: the other root is the spurious
    solution (0, q), which the null space of T always holds, with no real part. The paper
    compares ``q.q`` with ``l2 = 1``; with ``l1 = 1`` (the other ratio) that comparison
    can take the spurious root, whose coefficient is large when v8 lies near (0, q) (a
    planned session: 49 km and 180 degrees off). Then ``q.q = 1`` fixes the scale, and
    ``qw >= 0`` the sign.

    Returns
    -------
    (H, 8) the unit dual quaternions ``(qw, qx, qy, qz, dw, dx, dy, dz)``: real part q (the
    rotation of X), dual part q' (:func:`~handeye_cli.core.geometry.dual_quaternion_from_transform`'s
    order); NaN in the rows whose null space gives none.
    """
    u1, w1, u2, w2 = v7[:, :4], v7[:, 4:], v8[:, :4], v8[:, 4:]
    c_aa, c_bb = _row_dot(u1, w1), _row_dot(u2, w2)
    c_ab = _row_dot(u1, w2) + _row_dot(u2, w1)
    by_first = np.abs(c_aa) >= np.abs(c_bb)  # l1 = s l2: c_aa s^2 + c_ab s + c_bb = 0; else l2 = s l1
    root = np.sqrt(np.maximum(c_ab * c_ab - 4.0 * c_aa * c_bb, 0.0))
    lead = np.where(by_first, c_aa, c_bb)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = ((-c_ab + root) / (2.0 * lead), (-c_ab - root) / (2.0 * lead))
        pairs = [(np.where(by_first, r, 1.0), np.where(by_first, 1.0, r)) for r in ratios]
        norms = [_row_dot(q, q) for q in (l1[:, None] * u1 + l2[:, None] * u2 for l1, l2 in pairs)]
        shares = [nq / (l1 * l1 + l2 * l2) for nq, (l1, l2) in zip(norms, pairs)]
        # the first root unless the second's real share is larger (or the first's is NaN)
        second = (shares[1] > shares[0]) | (np.isnan(shares[0]) & ~np.isnan(shares[1]))
        best_norm = np.where(second, norms[1], norms[0])
        l1, l2 = (np.where(second, b, a) for a, b in zip(*pairs))
        x = (1.0 / np.sqrt(best_norm))[:, None] * (l1[:, None] * v7 + l2[:, None] * v8)
    x = np.where(x[:, :1] < 0, -x, x)
    x[~((best_norm > 0.0) & np.isfinite(best_norm))] = np.nan
    return x


def solve_motion_sets(blocks: Array, used: NDArray[np.bool_]) -> tuple[Array, Array]:
    """Eq. 18-19 for H sets of motions at once: one batched SVD instead of one solve per set.

    Parameters
    ----------
    blocks : the blocks S_i of eq. 17 (:func:`motion_blocks`): (M, 6, 8) shared by every set
        (the folds of one session), or (H, M, 6, 8), each set's own (readings of the robot poses).
    used : (H, M) the motions each set's T is made of, at least 2 per set (a fold's training pairs,
        the usable motions of :func:`usable_motion_mask`).

    A set's other motions enter its T as rows of zeros, which leave T's singular values and
    right singular vectors as those of the used motions' rows alone (equal to :func:`solve_ax_xb`'s
    up to rounding). The SVD is that of the 8x8 R of T = QR, with the same singular values and
    right singular vectors as T's; a third of the time of the tall matrices' SVD.

    Returns
    -------
    (H, 8) each set's X as a unit dual quaternion ``(qw, qx, qy, qz, dw, dx, dy, dz)``
    (:func:`combine_null_vectors`; X in metres as :func:`solve_ax_xb`'s; NaN in a row
    whose null space gives none or whose SVD failed), and (H, 8) the singular values of each
    set's T, largest first (NaN where the SVD failed).
    """
    t = np.linalg.qr((blocks * used[..., None, None]).reshape(len(used), -1, 8), mode="r")  # (H, 8, 8)
    try:
        _, sv, vt = np.linalg.svd(t)
    except np.linalg.LinAlgError:  # one set's SVD failed: each set alone, the failed ones without an answer
        sv, vt = np.full((len(t), 8), np.nan), np.full((len(t), 8, 8), np.nan)
        for k, tk in enumerate(t):
            try:
                _, sv[k], vt[k] = np.linalg.svd(tk)
            except np.linalg.LinAlgError:
                pass
    return combine_null_vectors(vt[:, 6], vt[:, 7]), sv


def _combine_null_vectors(v7: Array, v8: Array) -> Array:
    """(8,) :func:`combine_null_vectors` of one pair of null vectors (8,).

    Raises
    ------
    ValueError
        The null space gives no unit dual quaternion.
    """
    x = combine_null_vectors(v7[None], v8[None])[0]
    if not np.all(np.isfinite(x)):
        raise ValueError("the null space of T gives no unit dual quaternion")
    return x


def solve_ax_xb(a_motions: ArrayLike, b_motions: ArrayLike) -> DaniilidisSolution:
    """Solve A_i X = X B_i for X with Daniilidis' dual-quaternion SVD method.

    Parameters
    ----------
    a_motions : (M, 4, 4) motions of the hand (see :func:`motions_from_poses`).
    b_motions : (M, 4, 4) the same motions seen by the camera.

    Returns
    -------
    DaniilidisSolution

    Raises
    ------
    ValueError
        If fewer than two motions with a usable rotation remain. Whether the
        solution is well constrained is for the caller to judge from the
        singular values (rank 6 needed: at least two non-parallel screw axes).
    """
    a = np.asarray(a_motions, dtype=float)
    b = np.asarray(b_motions, dtype=float)
    _check_motion_shapes(a, b)
    mask = usable_motion_mask(a, b)
    n_used = int(mask.sum())
    if n_used < 2:
        raise ValueError(
            f"only {n_used} motion(s) with a rotation between "
            f"{np.rad2deg(MIN_MOTION_ANGLE_RAD):.0f} and "
            f"{180 - np.rad2deg(MAX_MOTION_ANGLE_MARGIN_RAD):.0f} degrees; at least 2 are needed"
        )
    t_mat = motion_blocks(a[mask], b[mask]).reshape(-1, 8)
    _, sv, vt = np.linalg.svd(t_mat, full_matrices=False)
    x_dq = _combine_null_vectors(vt[6], vt[7])
    x = transform_from_dual_quaternion(x_dq)
    return DaniilidisSolution(
        x=x,
        singular_values=sv,
        motions_used=n_used,
        motions_dropped=int(len(a) - n_used),
        used_mask=mask,
    )
