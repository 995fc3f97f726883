"""The deploy verdict: one line, DEPLOY or DO NOT DEPLOY with its reasons (``handeye verify --gate``).

A result is deployed when every piece of evidence there is says it predicts the cell:

- **held-out reprojection**: the RMS on a session captured after the solve, through the
  robot poses, the result and the intrinsics, at most ``max_rms_px``. The images the result
  was solved from are no evidence (the RMS then measures the fit, not the prediction): a
  gate on them is refused with that reason;
- **1-sigma at the working distance**: the 1-sigma (mm, the RMS length of a point's error)
  of a point at the board's mean position in the camera frame over the session (or a
  given point), located through the result's stated per-axis 1-sigma
  (:func:`handeye_cli.core.budget.point_jacobian`; the correlations between axes are not
  in the result file and are left out), at most ``max_sigma_mm``; a result without a
  stated 1-sigma is refused;
- **touch misses**: every miss measured in a touch test at most ``max_miss_mm``;
- **the board where the result says** (eye-in-hand touch test): the fresh views' board pose
  agrees with the solve's within chance (:data:`handeye_cli.pipeline.touch.AGREE_CHI2`);
  a board that has not moved since the solve and is found elsewhere means the result is
  off (or the board was moved: then the touch test's points are still measured afresh).

Checks without data (no touch test run, no session) are named in the line as not run; a
verdict without any held-out check (neither a fresh session nor a measured touch test) is
DO NOT DEPLOY.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.budget import point_jacobian
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.model import CalibrationResult
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Default limits: 1 px held out (verify's own default verdict), 2 mm of 1-sigma at the
#: working distance and 2 mm of touch miss: a typical pick-and-place tolerance.
DEFAULT_GATE_RMS_PX = 1.0
DEFAULT_MAX_SIGMA_MM = 2.0
DEFAULT_MAX_MISS_MM = 2.0


@record
class GateLimits:
    """The limits of the deploy verdict (each a positive finite number).

    Attributes
    ----------
    max_rms_px : held-out reprojection RMS, pixels.
    max_sigma_mm : 1-sigma of a point at the working distance, mm.
    max_miss_mm : a touch test's measured miss, mm.
    """

    max_rms_px: float = DEFAULT_GATE_RMS_PX
    max_sigma_mm: float = DEFAULT_MAX_SIGMA_MM
    max_miss_mm: float = DEFAULT_MAX_MISS_MM

    def __post_init__(self) -> None:
        for name in ("max_rms_px", "max_sigma_mm", "max_miss_mm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UsageError(f"{option(name)} must be a positive number, got {value}")


@record
class GateVerdict:
    """The verdict: ``deploy``, the reasons against (empty when deployed) and what was checked."""

    deploy: bool
    reasons: list[str]
    checked: list[str]

    def line(self) -> str:
        """``DEPLOY: ...`` or ``DO NOT DEPLOY: reason; reason`` (one line)."""
        if self.deploy:
            return "DEPLOY: " + "; ".join(self.checked)
        return "DO NOT DEPLOY: " + "; ".join(self.reasons)


@record
class TouchEvidence:
    """What a touch test found, for the verdict.

    Attributes
    ----------
    misses_mm : the misses the user measured (empty: none measured).
    touched_sigma_mm : the largest predicted 1-sigma of the points visited (None: none).
    board_disagreement : the fresh views put the board elsewhere than the result's board
        pose (how far, in words); None when they agree or it was not checked.
    """

    misses_mm: Sequence[float] = ()
    touched_sigma_mm: float | None = None
    board_disagreement: str | None = None


def sigma_at_point_mm(result: CalibrationResult, point_cam_m: Array) -> float | None:
    """The 1-sigma (mm, RMS length over three axes) of ``point_cam_m`` located through the result.

    From the result's stated per-axis 1-sigma of its transform (translation m, rotation rad
    about the camera axes); None when the result states none.
    """
    if result.transform_sigma is None:
        return None
    sigma = np.asarray(result.transform_sigma, dtype=float)
    if sigma.shape != (6,) or not np.all(np.isfinite(sigma)):
        return None
    jac = point_jacobian(np.asarray(result.transform, dtype=float), np.asarray(point_cam_m, dtype=float))
    return float(np.sqrt(np.trace(jac @ np.diag(sigma**2) @ jac.T))) * 1000.0


def gate_verdict(result: CalibrationResult, limits: GateLimits, held_out_rms_px: float | None,
                 same_images_as_solve: bool, point_cam_m: Array | None, touch: TouchEvidence | None) -> GateVerdict:
    """The deploy verdict of a result (module docstring).

    Parameters
    ----------
    result : the result under test.
    limits : the limits.
    held_out_rms_px : the session's reprojection RMS (None: no session checked).
    same_images_as_solve : the session is the solve's own images (no held-out evidence).
    point_cam_m : (3,) the working point in the camera frame, metres (None: no session and
        no point given: the 1-sigma check is not run).
    touch : what a touch test found (None: no touch test). Without a working point, the
        1-sigma check uses its touched points' (its fresh views put the board at the
        working distance).
    """
    misses_mm = None if touch is None else list(touch.misses_mm)
    touched_sigma_mm = None if touch is None else touch.touched_sigma_mm
    reasons: list[str] = []
    checked: list[str] = []
    held_out = False
    if held_out_rms_px is None:
        checked.append("no session checked")
    elif same_images_as_solve:
        reasons.append("the session is the images the result was solved from, which measure the fit, not the "
                       "prediction: capture a fresh session after the solve and verify on it")
    elif not math.isfinite(held_out_rms_px) or held_out_rms_px > limits.max_rms_px:
        reasons.append(f"held-out reprojection RMS {held_out_rms_px:.3g} px is over {limits.max_rms_px:g} px")
    else:
        held_out = True
        checked.append(f"held-out reprojection RMS {held_out_rms_px:.3g} px <= {limits.max_rms_px:g} px")
    if point_cam_m is not None or touched_sigma_mm is not None:
        if point_cam_m is not None:
            sigma_mm = sigma_at_point_mm(result, point_cam_m)
            where = f"the working distance ({float(np.linalg.norm(point_cam_m)):.2f} m)"
        else:
            sigma_mm, where = touched_sigma_mm, "the touched points"
        if sigma_mm is None:
            reasons.append("the result states no 1-sigma (solved without refinement, or its covariance was "
                           "singular): its accuracy at the working distance is unknown")
        elif sigma_mm > limits.max_sigma_mm:
            reasons.append(f"1-sigma {sigma_mm:.2f} mm at {where} is over {limits.max_sigma_mm:g} mm")
        else:
            checked.append(f"1-sigma {sigma_mm:.2f} mm at {where} <= {limits.max_sigma_mm:g} mm")
    if misses_mm is None:
        checked.append("no touch test")
    elif not misses_mm:
        checked.append("touch test without measured misses")
    else:
        worst = max(misses_mm)
        if worst > limits.max_miss_mm:
            reasons.append(f"touch miss {worst:.2f} mm is over {limits.max_miss_mm:g} mm "
                           f"({sum(m > limits.max_miss_mm for m in misses_mm)} of {len(misses_mm)} points)")
        else:
            held_out = True
            checked.append(f"touch misses <= {worst:.2f} mm ({len(misses_mm)} points) <= {limits.max_miss_mm:g} mm")
    if touch is not None and touch.board_disagreement is not None:
        reasons.append(touch.board_disagreement)
    if not reasons and not held_out:
        reasons.append("no held-out evidence: verify on a session captured after the solve, or measure a touch test")
    return GateVerdict(not reasons, reasons, checked)
