"""Physical limits of a robot cell and its camera: the bounds every reader of a file checks against.

A number that passed a file's syntax can still be no measurement of any real cell: a
translation of 1e308 m, a focal length of 1e308 px, a distortion coefficient of 1e308.
Carried on, such a number overflows (NumPy warnings, ``inf px``), breaks a solver
(``LinAlgError``) or is exported as it is to a robot (``set_tcp(p[1e+308, ...])``). Each
reader refuses it where it enters, with one line naming the file, the key and the bound.

The limits are here, in one place, so that the result file, the camera file, the
exports and any other reader (plans, rigs) apply the same ones. Each is chosen so that
no real setup comes near it while every absurd value (a unit error of a thousand, an
overflow, a hand-edit gone wrong) lies beyond it. The checks raise :class:`ValueError`
naming the key, the value and the bound; the ``io`` readers add the file.
"""

from __future__ import annotations

import math
import numbers
from typing import TypeGuard

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.geometry import check_transform

Array = NDArray[np.float64]

#: The farthest apart two frames of one robot cell can be, metres: the hand-eye transform
#: (camera to TCP or to base), the board pose (board to base or to TCP) and a board pose
#: seen by the camera alike. An arm reaches 1 to 2 m and a camera sees a board usefully
#: from a few metres; 20 m leaves room for gantries and arms on rails (and is the reach
#: the robot pose readers allow), and still refuses millimetres written as metres for
#: anything longer than 20 mm.
MAX_TRANSLATION_M = 20.0
#: How far ``R @ R.T`` of a rotation matrix may be from the identity (largest entry). A
#: file written by handeye holds 17 digits (error ~1e-16); six correct digits typed by
#: hand still pass.
ROTATION_TOLERANCE = 1e-6
#: The longest rotation vector (axis * angle) a file may hold, radians: one full turn.
#: Every rotation has a vector no longer than pi; a UR controller reports at most pi.
MAX_ROTATION_VECTOR_RAD = 2.0 * math.pi
#: Smallest length of a board (a square, marker, circle, spacing or tag), metres. A printed
#: millimetre is 12 dots of a 300 dpi printer, and the smallest square ``handeye board
#: create`` ever took; smaller values (1e-300 printed a 0.0 x 0.0 mm board) are unit slips.
MIN_BOARD_LENGTH_M = 1e-3
#: Largest single length, metres: a larger one is a length in millimetres written as metres.
MAX_BOARD_LENGTH_M = 1.0
#: Largest side of a whole board, metres: more than any printed target (an A0 sheet is
#: 1.19 m; a wall-sized banner a few metres) that a camera of a robot cell sees whole.
MAX_BOARD_SIDE_M = 4.0
#: The largest image width or height, pixels (a 1-gigapixel sensor is 32768 a side).
MAX_IMAGE_SIDE_PX = 1 << 20
#: The shortest focal length, pixels: a pinhole camera with f = 1 px sees 170 degrees
#: across an image only 23 px wide. Real cameras are hundreds of pixels and more.
MIN_FOCAL_PX = 1.0
#: The longest focal length, pixels (focal length over pixel pitch): a 1000 mm lens on
#: 1 um pixels. Machine-vision cameras are 500 to 50000 px.
MAX_FOCAL_PX = 1e6
#: How far outside the image the principal point (cx, cy) may lie, in image widths
#: (heights): cx from -1 to 2 widths. It is near the middle of a real sensor, off it
#: only for a crop or a shift lens; without an image size, :data:`MAX_IMAGE_SIDE_PX`
#: stands in for the width and height.
PRINCIPAL_POINT_MARGIN = 1.0
#: The largest distortion coefficient (k1..k6, p1, p2, s1..s4) by magnitude. Rational
#: model calibrations of real lenses reach a few thousand in k2, k3, k5, k6 (numerator
#: and denominator cancelling); beyond a million the model maps no image point anywhere
#: meaningful, and its polynomials overflow.
MAX_DISTORTION_COEFFICIENT = 1e6
#: The largest sensor tilt (OpenCV's tau_x, tau_y), radians: a Scheimpflug sensor tilts
#: a few degrees; at 90 degrees the tilt model divides by zero.
MAX_SENSOR_TILT_RAD = math.pi / 4
#: The largest robot pose noise a solve or a plan may assume, metres per axis (1-sigma).
#: An arm's reported TCP position is off by 0.01-5 mm; a pose off by 100 mm is not the
#: arm's (the bad-pose search leaves such images out), and a prior that wide states
#: uncertainties of metres.
MAX_ROBOT_SIGMA_M = 0.1
#: The largest robot rotation noise a solve or a plan may assume, radians per axis
#: (1-sigma): 10 degrees; an arm's reported orientation is off by 0.001-0.1 degree.
MAX_ROBOT_SIGMA_RAD = math.radians(10.0)
#: The largest corner noise a plan may assume, pixels per coordinate: detected corners are
#: good to 0.02-1 px; at 100 px a corner is not located at all.
MAX_PIXEL_SIGMA_PX = 100.0


def is_whole_number(value: object) -> bool:
    """Whether ``value`` is an integer (Python's or NumPy's), and not a bool: the test every count,
    seed or index read from a file or given to the API passes before its range is checked."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real_number(value: object) -> TypeGuard[numbers.Real]:
    """Whether ``value`` is a real number (Python's or NumPy's, inf and NaN included), and not a bool: the
    test every length, time or speed given to the API passes before its range is checked."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def noise_problem(value: object, maximum: float) -> str | None:
    """What is wrong with ``value`` as a noise level to assume (a 1-sigma), or None when nothing is.

    ``"not positive"``: not a finite real number above 0 (a bool, a string, NaN, inf, 0 or
    less); ``"beyond"``: above ``maximum`` (:data:`MAX_ROBOT_SIGMA_M`, :data:`MAX_ROBOT_SIGMA_RAD`,
    :data:`MAX_PIXEL_SIGMA_PX`, in the unit of ``value``). The solve's and the plan's noise
    options both ask this; each words the refusal in its own units.
    """
    if not is_real_number(value):
        return "not positive"
    number = float(value)
    if not math.isfinite(number) or number <= 0:
        return "not positive"
    return "beyond" if number > maximum else None


def safe_norm(vector: ArrayLike) -> float:
    """Euclidean length of a finite vector without overflow (``np.linalg.norm`` of 1e308 warns)."""
    v = np.asarray(vector, dtype=float).ravel()
    largest = float(np.abs(v).max()) if v.size else 0.0
    return largest * float(np.linalg.norm(v / largest)) if largest > 0.0 else 0.0


def safe_norms(rows: ArrayLike) -> Array:
    """Euclidean length of each row (N, k) of finite numbers, shape (N,): no overflow on the way
    (``np.linalg.norm`` of 1e308 warns); a length beyond the largest float is inf."""
    v = np.asarray(rows, dtype=float)
    largest = np.abs(v).max(axis=-1) if v.size else np.zeros(v.shape[:-1])
    scale = np.where(largest > 0.0, largest, 1.0)
    with np.errstate(over="ignore"):
        return np.asarray(largest * np.linalg.norm(v / scale[..., None], axis=-1), dtype=float)


def check_translation(translation_m: ArrayLike, name: str = "translation") -> Array:
    """Return ``translation_m`` (3,) after checking it is finite and within :data:`MAX_TRANSLATION_M`.

    Raises
    ------
    ValueError
        Not 3 finite numbers, or longer than :data:`MAX_TRANSLATION_M`.
    """
    t = np.asarray(translation_m, dtype=float)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"{name} must be 3 finite numbers (metres), got shape {t.shape}")
    length = safe_norm(t)
    if length > MAX_TRANSLATION_M:
        raise ValueError(f"{name} is {length:.6g} m long, beyond {MAX_TRANSLATION_M:g} m, the farthest apart two "
                         "frames of a robot cell are (millimetres written as metres?)")
    return t


def check_cell_transform(a2b: ArrayLike, name: str = "transform") -> Array:
    """Return ``a2b`` as a float (4, 4) array after checking it is a rigid transform of a robot cell.

    A rigid transform (:func:`~handeye_cli.core.geometry.check_transform`: last row
    (0, 0, 0, 1); a proper rotation, orthonormal to :data:`ROTATION_TOLERANCE` with
    determinant +1, no entry beyond 1 so that nothing overflows) whose translation is
    within :data:`MAX_TRANSLATION_M`.

    Raises
    ------
    ValueError
        Not (4, 4) numbers, non-finite, not rigid, or translated beyond the cell.
    """
    try:
        arr = np.asarray(a2b, dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise ValueError(f"{name} must be a 4x4 matrix of numbers") from err
    check_transform(arr, name, atol=ROTATION_TOLERANCE)
    check_translation(arr[:3, 3], f"{name} translation")
    return arr


def check_bounded(values: ArrayLike, name: str, low: float, high: float, unit: str = "") -> Array:
    """Return ``values`` as a float array after checking each is a finite number in [low, high].

    For figures a file states about itself (1-sigma values, residuals, coefficients).

    Raises
    ------
    ValueError
        A value that is not a number, not finite, or outside [low, high]; the message
        names ``name`` (with the index of the value when there are several) and the bounds.
    """
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise ValueError(f"{name} must be numbers, got {str(values)[:40]!r}") from err
    flat = arr.ravel()
    for k, v in enumerate(flat):
        if not (math.isfinite(v) and low <= v <= high):
            which = f"{name}[{k}]" if arr.ndim else name
            raise ValueError(f"{which} is {v:.6g}{unit}, outside [{low:g}, {high:g}]{unit}")
    return arr
