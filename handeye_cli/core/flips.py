"""The point-order ambiguity of grid boards (half turns; quarter turns if square), resolved with the robot poses.

Grid boards are chessboards (their inner corners) and circle grids (their centres):
both are a :class:`handeye_cli.core.board.PointGrid` of ``nx`` columns by ``ny`` rows,
``s`` apart, point (col, row) at ``((col + 1) s, (row + 1) s)`` (an asymmetric circle
grid staggers every other row, see :func:`grid_symmetry`). Below, "corner" is any
grid point and the chessboard's formulas hold for every grid with its ``nx, ny, s``.

A chessboard detector returns the inner corners row by row, but it cannot tell which
end of the board is which: from one image to the next the order may start at either
end, i.e. be reversed. Reversing the corner ids ``k -> K - 1 - k`` of a board with
``(nx, ny)`` inner corners is the half turn of the board about its centre::

    F = [[-1,  0, 0, (nx + 1) s],
         [ 0, -1, 0, (ny + 1) s],
         [ 0,  0, 1, 0         ],
         [ 0,  0, 0, 1         ]]         (s = square length, target frame)

so that a board pose estimated from reversed ids is ``target2cam @ F``
(:func:`half_turn_transform`). For every image ``i`` the chain
``hand2world_i @ X @ target2cam_i`` is the same constant ``target2world`` (see
:mod:`handeye_cli.pipeline.solve`). Images whose order is reversed instead satisfy it with the
constant ``target2world @ F``: the images fall in two classes, each self-consistent.
Which class is "unflipped" is a matter of convention (it changes ``target2world`` by
``F`` but leaves ``X`` alone); here the larger class keeps its order.

A square board (as many inner corners across as down) also maps onto itself under
the quarter turn ``Q`` about its centre (:func:`quarter_turn_transform`, ``Q @ Q = F``),
and a detector may start its rows at any of the four outer corners: each image's
order is then off by ``Q^k``, k in 0..3, and the images fall in four classes.
:func:`resolve_turns` handles both: the board's turn ``G`` (``F`` or ``Q``, from
:func:`board_symmetry`) and its order m (2 or 4); below, "the other ordering" is
every other power of ``G``.

How the classes are found (:func:`resolve_turns`; the half turn is its order-2 case):

1. **Pairwise screw congruence, no X needed.** For a pair (i, j) the hand motion
   ``A = inv(h_j) @ h_i`` and the camera motion ``B = C_j @ inv(C_i)`` have the same
   rotation angle when both images are in the same class; when they are not, the
   camera motion is ``C_j @ F @ inv(C_i)`` instead (``F`` is its own inverse). Each
   pair votes "same" or "different" with the weight of how much better one
   hypothesis fits. A pair whose relative rotation is a quarter turn about the board
   normal cannot tell (both hypotheses give the same angle), which is why votes are
   weighted and every pair of the session votes.
2. **Labels from the votes**: the labelling that agrees with the most vote weight
   (spectral start: the leading eigenvector of the pairs' best relative turns as
   m-th roots of unity; then single-image changes while they improve).
3. **Chain check with a solved X**: Daniilidis' X from the labelled poses, the
   consensus ``target2world`` (medoid, then mean of the agreeing images), and for
   each image the ordering whose implied board pose is closer to it. The wrong
   ordering of an image is off by about 180 degrees, so this is decisive as soon as X
   is right to a few tens of degrees. Repeated until the labels settle.

Pure numpy (no OpenCV), like the solvers.
"""

from __future__ import annotations

from dataclasses import field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core import daniilidis
from handeye_cli.core.board import PointGrid
from handeye_cli.core.geometry import invert_transform, mean_transform, rotation_angle
from handeye_cli.core.model import GRID_ORDER
from handeye_cli.core.records import record

if TYPE_CHECKING:  # pragma: no cover
    from handeye_cli.core.board import Board
    from handeye_cli.core.model import Observations

Array = NDArray[np.float64]

#: An image whose two orderings' chain residuals differ by less than this (degrees of
#: rotation) is reported as ambiguous. The wrong ordering is normally ~180 deg off.
AMBIGUOUS_MARGIN_DEG = 30.0
#: Translation residual (metres) that counts as much as one radian of rotation when
#: picking the consensus board pose.
LENGTH_SCALE_M = 0.1
MAX_ITERATIONS = 10
#: The pairwise votes (an N x N problem) are solved among at most this many images,
#: spread over the session; the others are placed by their votes with those.
SPECTRAL_MAX_IMAGES = 300
#: The medoid of the implied board poses is looked for among at most this many images.
MEDOID_CANDIDATES = 200


def half_turn_transform(inner_corners_x: int, inner_corners_y: int, square_length: float) -> Array:
    """The half turn ``F`` (4, 4) about the chessboard's centre, in the target frame.

    Corner id ``k`` sits at ``((col + 1) s, (row + 1) s, 0)`` with ``col = k % nx``,
    ``row = k // nx`` (a chessboard's :class:`handeye_cli.core.board.PointGrid`); corner ``K - 1 - k``
    sits at ``F @ p_k``. ``F`` is its own inverse.

    Parameters
    ----------
    inner_corners_x, inner_corners_y : inner corners per row (nx) and per column (ny).
    square_length : side of a square, metres.

    Returns
    -------
    F : (4, 4) maps target-frame points to the points the board's half turn takes them to.
    """
    return _half_turn(*PointGrid(inner_corners_x, inner_corners_y, square_length).extent_m)


def _half_turn(width_m: float, height_m: float) -> Array:
    """The half turn (4, 4) about the centre of the area ``[0, width_m] x [0, height_m]``."""
    f = np.diag([-1.0, -1.0, 1.0, 1.0])
    f[0, 3], f[1, 3] = width_m, height_m
    return f


@record
class FlipResolution:
    """Which images of a chessboard session had their corner order turned, and by how much.

    Attributes
    ----------
    turns : (N,) int in ``0 .. order-1``: how many times the board's symmetry turn
        ``G`` (a half turn; a quarter turn for a square board) was applied to the
        image's detected order; the consistent board pose is ``target2cam @ G^turns``.
    order : 2 (half turn) or 4 (quarter turn, square boards).
    x : (4, 4) the hand-eye transform solved with the chosen orderings (``X`` of
        ``hand2world_i @ X @ target2cam_i = target2world``), a by-product; NaN when
        ``method == "pairwise"``.
    target2world : (4, 4) the consensus board pose under the chosen orderings (NaN likewise).
    chain_translation_mm, chain_rotation_deg : (N,) distance of each image's implied
        board pose ``hand2world_i @ X @ target2cam_i`` (chosen ordering) from
        ``target2world``.
    other_translation_mm, other_rotation_deg : (N,) the same for the best other
        ordering (~180 degrees off for a half turn, ~90 for a quarter turn, when the
        decision is clear).
    pair_agreement : fraction of the pairwise vote weight (step 1) that agrees with
        the final turns; near 1 when the robot poses and the board poses tell the
        same story.
    ambiguous : indices of images whose best two orderings differ by less than
        :data:`AMBIGUOUS_MARGIN_DEG` in chain rotation; their ordering is a guess.
    iterations : chain-check iterations until the turns settled.
    method : ``"chain"`` (steps 1-3) or ``"pairwise"`` (X could not be solved; the
        pairwise votes alone decided).
    """

    turns: NDArray[np.int64]
    order: int
    x: Array
    target2world: Array
    chain_translation_mm: Array
    chain_rotation_deg: Array
    other_translation_mm: Array
    other_rotation_deg: Array
    pair_agreement: float
    ambiguous: list[int] = field(default_factory=list)
    iterations: int = 0
    method: str = "chain"

    @property
    def flipped(self) -> NDArray[np.bool_]:
        """(N,) True where the detected order was changed."""
        return np.asarray(self.turns) != 0

    @property
    def n_flipped(self) -> int:
        return int(np.count_nonzero(self.flipped))

    def describe(self, images: list[str] | None = None) -> str:
        """One human line: how many images were turned (and which)."""
        n = len(self.turns)
        if not self.n_flipped:
            text = f"{GRID_ORDER}: consistent in all {n} images"
        else:
            which = np.flatnonzero(self.flipped)
            names = [images[k] for k in which] if images is not None else [str(k) for k in which]
            shown = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
            if self.order == 2:
                text = f"{GRID_ORDER} reversed in {self.n_flipped} of {n} images ({shown})"
            else:
                by = {r * 360 // self.order: int(np.count_nonzero(self.turns == r)) for r in range(1, self.order)}
                counts = ", ".join(f"{k} by {deg} deg" for deg, k in by.items() if k)
                text = f"{GRID_ORDER} turned in {self.n_flipped} of {n} images ({counts}: {shown})"
        if self.ambiguous:
            text += f"; {len(self.ambiguous)} image(s) ambiguous"
        return text


def _angles(rot: Array) -> Array:
    return np.asarray(rotation_angle(rot), dtype=float)


def _powers(generator: Array, order: int) -> Array:
    """(order, 4, 4): I, G, G^2, ..."""
    out = [np.eye(4)]
    for _ in range(order - 1):
        out.append(out[-1] @ generator)
    return np.array(out)


def pair_costs(hand2world: Array, target2cam: Array, powers: Array) -> Array:
    """Screw-congruence mismatch (N, N, m) of every pair under every relative turn.

    ``costs[i, j, r] = |angle(A) - angle(C_j G^r inv(C_i))|`` (radians) with
    ``A = inv(h_j) h_i``: small when image j needs ``r`` more turns than image i.
    Only rotation angles enter: they are invariant under the unknown X and do not
    depend on the board's size. ``costs[j, i, -r] = costs[i, j, r]``.
    """
    n, m = len(hand2world), len(powers)
    i, j = np.triu_indices(n, k=1)
    rh = hand2world[:, :3, :3]
    rc = target2cam[:, :3, :3]
    ang_a = _angles(np.swapaxes(rh[j], -1, -2) @ rh[i])
    costs = np.zeros((n, n, m))
    for r in range(m):
        c = np.abs(ang_a - _angles(rc[j] @ powers[r, :3, :3] @ np.swapaxes(rc[i], -1, -2)))
        costs[i, j, r] = c
        costs[j, i, (-r) % m] = c
    return costs


def turns_from_costs(costs: Array) -> NDArray[np.int64]:
    """Turns (N,) in 0..m-1 minimising ``sum costs[i, j, t_j - t_i]``; image 0 gets 0.

    Spectral start (the synchronisation of the group of m turns: the leading
    eigenvector of the Hermitian matrix of each pair's best relative turn as a unit
    complex number, weighted by how much better it fits than the next best), then
    single-image changes while they lower the total mismatch.
    """
    n, _, m = costs.shape
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    order = np.sort(costs, axis=2)
    best = np.argmin(costs, axis=2)
    weight = order[:, :, 1] - order[:, :, 0] if m > 1 else np.zeros((n, n))
    np.fill_diagonal(weight, 0.0)
    h = weight * np.exp(2j * np.pi * best / m)
    _, vecs = np.linalg.eigh(h)
    lead = vecs[:, -1]
    t = np.round(-np.angle(lead) * m / (2 * np.pi)).astype(np.int64) % m
    idx = np.arange(n)
    for _ in range(4 * n * m):
        # total[k, v]: mismatch of image k's pairs if it had v turns
        rel = (t[None, :] - np.arange(m)[:, None]) % m  # (m, n): t_j - v
        total = costs[:, idx, rel].sum(axis=2)  # (n, m)
        gain = total[idx, t] - total.min(axis=1)
        k = int(np.argmax(gain))
        if gain[k] <= 1e-12:
            break
        t[k] = int(np.argmin(total[k]))
    return (t - t[0]) % m


def _turns_against(hand2world: Array, target2cam: Array, powers: Array, rest: NDArray[np.int64], sub: NDArray[np.int64],
                   sub_turns: NDArray[np.int64], chunk: int = 256) -> NDArray[np.int64]:
    """Turns of the images ``rest`` that agree best with the images ``sub`` of known turns.

    Image k's total mismatch with turn v is ``sum_s costs[k, s, (t_s - v) % m]`` over
    ``s`` in ``sub`` (the costs of :func:`pair_costs`); O(len(rest) * len(sub) * m).
    """
    m = len(powers)
    rh, rc = hand2world[:, :3, :3], target2cam[:, :3, :3]
    out = np.zeros(len(rest), dtype=np.int64)
    for start in range(0, len(rest), chunk):
        k = rest[start:start + chunk]
        # pairs (k as i, s as j): A = inv(h_s) h_k, camera C_s G^r inv(C_k)
        ang_a = _angles(np.swapaxes(rh[sub], -1, -2)[None] @ rh[k][:, None])  # (K, S)
        total = np.zeros((len(k), m))
        for r in range(m):
            ang_c = _angles(rc[sub][None] @ powers[r, :3, :3] @ np.swapaxes(rc[k], -1, -2)[:, None])
            cost = np.abs(ang_a - ang_c)  # small when t_s - t_k = r
            for v in range(m):
                total[:, v] += np.sum(cost * ((sub_turns - v) % m == r)[None], axis=1)
        out[start:start + chunk] = np.argmin(total, axis=1)
    return out


def _agreement(costs: Array, turns: NDArray[np.int64]) -> float:
    """Fraction of the pairwise decision weight that agrees with the turns."""
    m = costs.shape[2]
    order = np.sort(costs, axis=2)
    weight = order[:, :, 1] - order[:, :, 0]
    np.fill_diagonal(weight, 0.0)
    total = weight.sum()
    if total <= 0:
        return 1.0
    rel = (turns[None, :] - turns[:, None]) % m
    agree = np.argmin(costs, axis=2) == rel
    return float(np.sum(weight * agree) / total)


def _pose_distance(a2b: Array, c2b: Array) -> tuple[Array, Array]:
    """Translation distance (m) and rotation angle (rad) between (N, 4, 4) and (4, 4)."""
    dt = np.linalg.norm(a2b[:, :3, 3] - c2b[:3, 3], axis=1)
    dr = _angles(np.swapaxes(a2b[:, :3, :3], -1, -2) @ c2b[:3, :3])
    return dt, dr


def _consensus(implied: Array) -> Array:
    """Robust mean of (N, 4, 4) board poses: medoid, then the mean of those near it."""
    n = len(implied)
    cands = np.unique(np.linspace(0, n - 1, min(n, MEDOID_CANDIDATES)).astype(np.int64))
    cost = np.zeros((len(cands), n))
    for row, k in enumerate(cands):
        dt, dr = _pose_distance(implied, implied[k])
        cost[row] = dr + dt / LENGTH_SCALE_M
    medoid = int(np.argmin(np.median(cost, axis=1)))
    dist = cost[medoid]
    near = dist <= max(3.0 * float(np.median(dist)), np.deg2rad(2.0))
    return mean_transform(implied[near])


def _solve_x(hand2world: Array, target2cam: Array) -> Array | None:
    a, b, _ = daniilidis.motions_from_poses(hand2world, target2cam)
    try:
        x = daniilidis.solve_ax_xb(a, b).x
    except ValueError:
        return None
    return x if np.all(np.isfinite(x)) else None


def _check_stack(value: ArrayLike, name: str, n: int | None) -> Array:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or (n is not None and len(arr) != n):
        want = "(N, 4, 4)" if n is None else f"({n}, 4, 4)"
        raise ValueError(f"Expected {name} with shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def resolve_turns(hand2world: ArrayLike, target2cam: ArrayLike, generator: ArrayLike, order: int) -> FlipResolution:
    """Choose, per image, the power of the board's symmetry turn that makes the chain consistent.

    ``generator`` is the turn ``G`` (4, 4) of the board onto itself (a half turn,
    ``order`` 2, or a quarter turn of a square board, ``order`` 4); image i's board
    pose becomes ``target2cam[i] @ G^turns[i]``. The most common turn is taken as 0
    (ties: image 0's). Steps as in the module docstring, with the pairwise votes over
    the ``order`` relative turns.
    """
    h = _check_stack(hand2world, "hand2world", None)
    n = len(h)
    c = _check_stack(target2cam, "target2cam", n)
    if n < 3:
        raise ValueError(f"resolving corner-order flips needs at least 3 images, got {n}")
    if order not in (2, 4):
        raise ValueError(f"order must be 2 or 4, got {order}")
    powers = _powers(np.asarray(generator, dtype=float), order)
    if not np.allclose(powers[-1] @ generator, np.eye(4), atol=1e-9):
        raise ValueError(f"generator is not a turn of order {order}")
    candidates = c[:, None] @ powers[None]  # (N, m, 4, 4)
    # The pairwise votes decide among a spread subset of at most SPECTRAL_MAX_IMAGES
    # images (all of them in an ordinary session); every other image then takes the
    # turn its votes with that subset favour: linear in N beyond the subset.
    sub = np.unique(np.linspace(0, n - 1, min(n, SPECTRAL_MAX_IMAGES)).astype(np.int64))
    costs = pair_costs(h[sub], c[sub], powers)
    turns = np.zeros(n, dtype=np.int64)
    turns[sub] = turns_from_costs(costs)
    if len(sub) < n:
        rest = np.setdiff1d(np.arange(n), sub)
        turns[rest] = _turns_against(h, c, powers, rest, sub, turns[sub])
    idx = np.arange(n)
    method = "chain"
    x = _solve_x(h, candidates[idx, turns])
    iterations = 0
    if x is None:
        method = "pairwise"
    else:
        for iterations in range(1, MAX_ITERATIONS + 1):  # noqa: B007 - the count is reported below
            target2world = _consensus(h @ x @ candidates[idx, turns])
            dr = np.stack([_pose_distance(h @ x @ candidates[:, r], target2world)[1] for r in range(order)], axis=1)
            new = np.argmin(dr, axis=1)
            if np.array_equal(new, turns):
                break
            turns = new
            x_new = _solve_x(h, candidates[idx, turns])
            if x_new is None:
                break
            x = x_new
    # Convention: the most common turn keeps its detected order (ties: image 0's).
    counts = np.bincount(turns, minlength=order)
    ref = int(turns[0]) if counts[turns[0]] == counts.max() else int(np.argmax(counts))
    # turns of the detected order, so that the reference class keeps it: every image's
    # pose moves by the same G^-ref, which leaves the chain consistent
    turns = (turns - ref) % order
    if x is None:
        x = np.full((4, 4), np.nan)
        target2world = np.full((4, 4), np.nan)
        nan = np.full(n, np.nan)
        dt_c = dr_c = dt_o = dr_o = nan
        ambiguous: list[int] = []
    else:
        target2world = _consensus(h @ x @ candidates[idx, turns])
        dists = [_pose_distance(h @ x @ candidates[:, r], target2world) for r in range(order)]
        dt_all = np.stack([d[0] for d in dists], axis=1)
        dr_all = np.stack([d[1] for d in dists], axis=1)
        dt_c, dr_c = dt_all[idx, turns], dr_all[idx, turns]
        masked = dr_all.copy()
        masked[idx, turns] = np.inf
        other = np.argmin(masked, axis=1)
        dt_o, dr_o = dt_all[idx, other], dr_all[idx, other]
        ambiguous = [int(k) for k in np.flatnonzero(np.rad2deg(dr_o - dr_c) < AMBIGUOUS_MARGIN_DEG)]
    return FlipResolution(
        turns=turns.astype(np.int64), order=order, x=x, target2world=target2world, chain_translation_mm=dt_c * 1000.0,
        chain_rotation_deg=np.rad2deg(dr_c), other_translation_mm=dt_o * 1000.0, other_rotation_deg=np.rad2deg(dr_o),
        pair_agreement=_agreement(costs, turns[sub]), ambiguous=ambiguous, iterations=iterations, method=method
    )


def relabel_detection(detection, board: Board, turn: Array):  # type: ignore[no-untyped-def]
    """The same detection with its points relabelled so that its board pose becomes ``target2cam @ turn``.

    ``turn`` (4, 4) maps the board's point grid onto itself (a power of
    :func:`board_symmetry`'s turn). The point seen at a pixel keeps its pixel; its id
    becomes that of ``inv(turn) @ p`` for its old position ``p``. Works on
    :class:`handeye_cli.core.model.Detection` (any dataclass with ``corner_ids``,
    ``image_points``, ``object_points``) of a board with a point grid (a chessboard, a
    circle grid); the result is sorted by id again.
    """
    grid = board.point_grid()
    if grid is None:
        raise ValueError(f"{board.describe()} has no point grid to turn")
    all_points = board.corner_points()
    ids = np.asarray(detection.corner_ids, dtype=np.int64)
    pts = all_points[ids]
    inv = invert_transform(np.asarray(turn, dtype=float))
    moved = pts @ inv[:3, :3].T + inv[:3, 3]
    # every grid point is at whole multiples of the spacing: look the moved points up there
    index = {(int(x), int(y)): k for k, (x, y) in enumerate(np.rint(all_points[:, :2] / grid.spacing).astype(np.int64))}
    cells = np.rint(moved[:, :2] / grid.spacing).astype(np.int64)
    found = [index.get((int(x), int(y)), -1) for x, y in cells]
    new_ids = np.array(found, dtype=np.int64)
    if len(new_ids) and (new_ids.min() < 0 or not np.allclose(all_points[new_ids], moved, atol=1e-6 * grid.spacing)):
        raise ValueError("turn does not map the board's point grid onto itself")
    order = np.argsort(new_ids, kind="stable")
    new_ids = new_ids[order]
    return replace(detection, corner_ids=new_ids, image_points=np.asarray(detection.image_points)[order],
                   object_points=all_points[new_ids])


def quarter_turn_transform(inner_corners: int, square_length: float) -> Array:
    """The quarter turn ``Q`` (4, 4) of a square chessboard about its centre (+90 deg about z).

    Corner (col, row) goes to (n - 1 - row, col) for ``n`` inner corners per side;
    ``Q @ Q`` is the half turn of :func:`half_turn_transform`.
    """
    q = np.eye(4)
    q[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    q[0, 3] = (inner_corners + 1) * square_length
    return q


def grid_symmetry(grid: PointGrid) -> tuple[Array, int] | None:
    """The turn of a point grid onto itself that a detector cannot tell apart, and its order; None if none.

    A symmetric grid (``staggered`` False) looks the same after a half turn about its
    centre (order 2); a square one (``columns == rows``) after a quarter turn (order 4).
    A staggered grid (asymmetric circles, rows shifted by turns) maps onto itself under
    the half turn only when it has an even number of rows (the half turn swaps the
    shifted and unshifted rows); with an odd number it has no turn (None).
    """
    if not grid.staggered and grid.columns == grid.rows:
        return quarter_turn_transform(grid.columns, grid.spacing), 4
    if grid.staggered and grid.rows % 2:
        return None
    return _half_turn(*grid.extent_m), 2


def has_turn_symmetry(board: Board) -> bool:
    """True for the boards whose point order a detector may turn between images (see :func:`board_symmetry`)."""
    grid = board.point_grid()
    return grid is not None and grid_symmetry(grid) is not None


def board_symmetry(board: Board) -> tuple[Array, int]:
    """The turn of a grid board onto itself that a detector cannot tell apart, and its order
    (:func:`grid_symmetry` of its point grid).

    Raises
    ------
    ValueError
        The board has no such turn (:func:`has_turn_symmetry` is False).
    """
    grid = board.point_grid()
    found = grid_symmetry(grid) if grid is not None else None
    if found is None:
        raise ValueError(f"{board.describe()} does not look the same after any turn")
    return found


def resolve_observation_flips(obs: Observations, board: Board) -> tuple[Observations, FlipResolution]:
    """Resolve the point-order ambiguity of a grid board session's observations.

    Returns the observations with the turned images' detections relabelled
    (:func:`relabel_detection`) and their board poses replaced by ``target2cam @ G^k``
    (what PnP gives on the relabelled ids), and the :class:`FlipResolution`.
    With fewer than 3 images, or a board without a turn onto itself
    (:func:`has_turn_symmetry`: ChArUco, AprilGrid, asymmetric circle grids with an odd
    number of rows), nothing is changed.
    """
    n = len(obs.images)
    symmetric = has_turn_symmetry(board)
    generator, order = board_symmetry(board) if symmetric else (np.eye(4), 1)
    if n < 3 or not symmetric:
        empty = np.zeros(n)
        return obs, FlipResolution(np.zeros(n, dtype=np.int64), order, np.full((4, 4), np.nan), np.eye(4), empty, empty,
                                   empty, empty, 1.0, method="none")
    target2cam = np.asarray(obs.target2cam, dtype=float)
    res = resolve_turns(obs.hand2world, target2cam, generator, order)
    if not res.n_flipped:
        return obs, res
    powers = _powers(generator, order)
    detections = [relabel_detection(d, board, powers[t]) if t else d for d, t in zip(obs.detections, res.turns)]
    new_t2c = target2cam @ powers[res.turns]
    return replace(obs, detections=detections, target2cam=new_t2c), res


def orient_to_chain(obs: Observations, board: Board, x: Array, target2world: Array) -> tuple[Observations, list[str]]:
    """Give each image the corner order that agrees best with a known chain.

    For ``handeye verify``: the result's ``x`` and ``target2world`` are the reference, so
    every image is judged on its own, whatever else the session holds (a session of one
    turned image included). Image i takes the turn ``G^r`` whose implied board pose
    ``hand2world_i @ x @ target2cam_i @ G^r`` is nearest (rotation first, then
    translation) to ``target2world``.

    Returns
    -------
    the observations with the turned images relabelled (as
    :func:`resolve_observation_flips` does), and the names of the turned images.
    """
    generator, order = board_symmetry(board)
    powers = _powers(generator, order)
    t2c = np.asarray(obs.target2cam, dtype=float)
    h = obs.hand2world
    dists = [_pose_distance(h @ x @ t2c @ powers[r], target2world) for r in range(order)]
    score = np.stack([dr + dt / LENGTH_SCALE_M for dt, dr in dists], axis=1)  # (N, m)
    turns = np.argmin(score, axis=1)
    if not turns.any():
        return obs, []
    detections = [relabel_detection(d, board, powers[t]) if t else d for d, t in zip(obs.detections, turns)]
    turned = [obs.images[k] for k in np.flatnonzero(turns)]
    return replace(obs, detections=detections, target2cam=t2c @ powers[turns]), turned
