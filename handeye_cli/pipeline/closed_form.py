"""The closed-form answer of a hand-eye method: X and the board pose, before any refinement.

Daniilidis' dual-quaternion solver (:mod:`handeye_cli.core.daniilidis`) or one of OpenCV's
methods (:mod:`handeye_cli.vision.opencv_methods`); used by the solve and by the model
choice's closed-form candidate.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import daniilidis
from handeye_cli.core.errors import SolveError
from handeye_cli.core.geometry import mean_transform, transform_from_dual_quaternion

Array = NDArray[np.float64]


def closed_form(
    method: str, hand2world: Array, target2cam: Array, motions: tuple[Array, Array] | None = None
) -> tuple[Array, Array, daniilidis.DaniilidisSolution | None]:
    """X and target2world from a closed-form method; ours is ``daniilidis``.

    ``motions``: the motions A, B (M, 4, 4) each of :func:`~handeye_cli.core.daniilidis.motions_from_poses`
    on these poses, when the caller has them (``daniilidis`` only; None: computed here).
    """
    if method == "daniilidis":
        a_motions, b_motions = motions if motions is not None else \
            daniilidis.motions_from_poses(hand2world, target2cam)[:2]
        try:
            sol = daniilidis.solve_ax_xb(a_motions, b_motions)
        except ValueError as err:
            raise SolveError(f"{err}: add poses rotated by 20 degrees or more about different axes") from err
        x = sol.x
    else:
        from handeye_cli.vision import opencv_methods

        x, sol = opencv_methods.solve(method, hand2world, target2cam), None
    if not np.all(np.isfinite(x)):
        raise SolveError("the solver returned no finite transform: the poses do not determine it")
    target2world = mean_transform(hand2world @ x @ target2cam)
    return x, target2world, sol


def daniilidis_folds(hand2world: Array, target2cam: Array, a_motions: Array, b_motions: Array,
                     pairs: NDArray[np.int64], held_out: list[NDArray[np.int64]]) -> list[tuple[Array, Array]] | None:
    """:func:`closed_form` ``daniilidis`` on each fold's training images (all but ``held_out``), all at once.

    ``a_motions``, ``b_motions`` (M, 4, 4) and ``pairs`` (M, 2) are those of
    :func:`~handeye_cli.core.daniilidis.motions_from_poses` over all image pairs; a fold's
    motions are the pairs of two training images, as ``closed_form`` on those images builds
    them. One batched solve (:func:`~handeye_cli.core.daniilidis.solve_motion_sets`) instead of
    one per fold; the answers equal ``closed_form``'s up to rounding.

    Returns
    -------
    per fold, X (``cam2gripper`` eye-in-hand, ``cam2base`` eye-to-hand) and ``target2world`` (the
    board in the base frame eye-in-hand, in the gripper frame eye-to-hand), (4, 4) each in metres, as
    ``closed_form`` returns them; None when a fold's motions give no finite X
    (``closed_form`` on that fold raises the error that says why).
    """
    n = len(hand2world)
    train = np.ones((len(held_out), n), dtype=bool)
    for k, test in enumerate(held_out):
        train[k, test] = False
    used = train[:, pairs].all(axis=2) & daniilidis.usable_motion_mask(a_motions, b_motions)  # (F, M)
    if np.any(used.sum(axis=1) < 2):
        return None
    x_dq, _ = daniilidis.solve_motion_sets(daniilidis.motion_blocks(a_motions, b_motions), used)
    x = transform_from_dual_quaternion(x_dq)
    if not np.all(np.isfinite(x)):
        return None
    target2world = mean_transform(hand2world @ x[:, None] @ target2cam, weights=train)
    return list(zip(x, target2world))
