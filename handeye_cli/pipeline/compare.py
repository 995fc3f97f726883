"""``handeye solve --method all``: every closed-form hand-eye method on the same observations.

:func:`compare_methods` runs the default solve, then each closed form
(:data:`handeye_cli.vision.opencv_methods.METHODS` and ours) on the images that solve
kept, and reports each one's reprojection RMS and target-pose scatter (:class:`MethodRow`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import low_dof
from handeye_cli.core.errors import SolveError
from handeye_cli.core.model import CalibrationResult, Observations
from handeye_cli.core.records import record
from handeye_cli.pipeline.observe import residuals_for, subset_observations
from handeye_cli.pipeline.solve import SolveOptions, closed_form, solve_observations

Array = NDArray[np.float64]


@record
class MethodRow:
    """One line of :func:`compare_methods`: a method's answer and how well it fits."""

    method: str
    transform: Array
    reprojection_rms_px: float
    target_scatter_translation_mm: float
    target_scatter_rotation_deg: float
    seconds: float
    #: the direction (unit, in the transform's destination frame) along which the motions leave the
    #: translation open and this method does not take it from the fixed component: its translation
    #: along it is arbitrary (a SCARA's closed forms); None when the method's translation is determined
    open_axis: Array | None = None


def compare_methods(obs: Observations,
                    options: SolveOptions | None = None) -> tuple[CalibrationResult, list[MethodRow]]:
    """Every closed-form method on the same observations, plus the default solve.

    The bad-pose search of the default solve decides which images every method sees,
    so that all are compared on the same data. Returns the default result and one row
    per method (closed forms as they come, then ``daniilidis+refined``).
    """
    import time

    from handeye_cli.vision.opencv_methods import METHODS

    opts = options or SolveOptions()
    start = time.perf_counter()
    result = solve_observations(obs, opts)
    elapsed = time.perf_counter() - start
    used = set(result.images_used)
    sub = subset_observations(obs, [k for k, name in enumerate(obs.images) if name in used])
    # the solve refused motions about one axis without a fixed component; with one, the closed
    # forms below still leave the translation along that axis open (only the solve used it)
    low = low_dof.check_motions(sub.hand2world, sub.target2cam, sub.setup, opts.fixed)[1]
    open_axis = low.axes.axis_hand if low is not None and low.degenerate else None
    rows = []
    for method in ("daniilidis",) + METHODS:
        t0 = time.perf_counter()
        try:
            x, target, _ = closed_form(method, sub.hand2world, sub.target2cam)
        except SolveError as err:
            result.warnings.append(f"method {method} failed: {err}")
            continue
        seconds = time.perf_counter() - t0
        fitted = CalibrationResult(sub.setup, x, target, sub.camera, sub.images, {}, residuals_for(sub, x, target))
        rows.append(_row(method, fitted, seconds, open_axis))
    rows.append(_row(result.method, result, elapsed, None))
    return result, rows


def _row(method: str, result: CalibrationResult, seconds: float, open_axis: Array | None) -> MethodRow:
    fig = result.summary_figures()
    return MethodRow(method, result.transform, fig["reprojection_rms_px"], fig["target_scatter_translation_mm"],
                     fig["target_scatter_rotation_deg"], seconds, open_axis)
