"""Hand-eye calibration when every robot rotation is about one axis: SCARA and 4-axis arms (numpy only).

The degeneracy. When the hand's rotations R_i all keep one direction k of the hand frame
on one direction w of the world frame (``R_i k = w``: a SCARA turning about base z), the
chain ``hand2world_i @ X @ target2cam_i = target2world`` is unchanged by moving X's
translation along k by s and the board pose's (``target2world``) along w by the same s:
``R_i (t_X + s k) + p_i = R_i t_X + p_i + s w``. No motion of such an arm tells s; the
rotation of X and its translation across k (5 parameters) are determined, the rotation
about k through the translation equations. :func:`handeye_cli.core.diagnostics.parallel_rotation_axes`
tests for it; here the missing component comes from the user (:class:`FixedComponent`):
the z of X's translation in its destination frame (``--fixed z=VALUE_MM``: cam2gripper in
the gripper frame, cam2base in the base frame), or the z of the board pose's
(``board_z``: target2base in the base frame, the board's height; target2gripper in the
gripper frame, the board's offset along the tool axis).

The closed form (:func:`closed_form_fixed`) is Daniilidis' SVD (:mod:`handeye_cli.core.daniilidis`)
with the null space that this case leaves: for parallel screw axes the vector parts of
eq. 17 have a 3-dimensional null space, ``(q, q')``, ``(0, q)`` and ``(0, k q)`` (k as a
pure quaternion in the hand frame): the second is the spurious solution of eq. 18, the
third moves the translation ``t = 2 q' conj(q)`` along k (``2 (k q) conj(q) = 2 k``). Of the
three singular vectors, the real parts span one direction only (the last two have none),
which gives q; the dual part is ``q'_1 + beta q'_2 + gamma q'_3`` with the two linear
conditions ``q . q' = 0`` (eq. 18) and ``k . t = 0``; then the whole chain is moved along
the gauge (k, w) until the given component holds. The refinement
(:func:`handeye_cli.core.refine.refine_chain`) then takes the given value as a Gaussian
prior of the given sigma (:func:`fixed_prior`): the data carry no information on it, so
the refined answer keeps it and its stated 1-sigma is that sigma.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import daniilidis
from handeye_cli.core.diagnostics import ParallelAxes, check_chain_poses, check_motion_diversity, parallel_rotation_axes
from handeye_cli.core.errors import Metavar, SolveError, UsageError, option
from handeye_cli.core.geometry import (
    mean_transform,
    quaternion_conjugate,
    quaternion_multiply,
    transform_from_dual_quaternion,
)
from handeye_cli.core.limits import MAX_TRANSLATION_M
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, destination_frame
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: The 1-sigma of a fixed component given without one (``z=VALUE_MM``), metres: a measurement by hand.
DEFAULT_FIXED_SIGMA_M = 1e-3
#: The axes a component may be fixed along, and the prefix naming the board pose's.
AXES = "xyz"
BOARD_PREFIX = "board_"
#: Rotations tilted from one common axis by less than this (degrees) at most, but beyond the noise, are warned about.
WEAK_TILT_DEG = 10.0
#: A fixed axis must be within this angle (degrees) of the axis the motions leave open: fixing
#: a component across it tells nothing, one at 60 degrees is known only to twice the sigma.
MAX_FIXED_AXIS_ANGLE_DEG = 60.0

_FIXED_TEXT = re.compile(
    r"\s*(?P<key>(?:board_)?[xyz])\s*=\s*(?P<value>[-+]?[0-9.]+(?:e[-+]?[0-9]+)?)\s*"
    r"(?:(?:\+-|\+/-|±)\s*(?P<sigma>[0-9.]+(?:e[-+]?[0-9]+)?))?\s*",
    re.IGNORECASE,
)


@record
class FixedComponent:
    """One translation component the robot's motions cannot give, given by the user.

    Attributes
    ----------
    key : ``"z"`` (or ``"x"``, ``"y"``): that component of the answer's translation (X =
        cam2gripper or cam2base) in its destination frame (the gripper or the base);
        ``"board_z"`` (...): that component of the board pose's translation (target2base
        in the base frame: the board's height; target2gripper in the gripper frame).
    value_m : the component, metres.
    sigma_m : its 1-sigma, metres (> 0).
    """

    key: str
    value_m: float
    sigma_m: float = DEFAULT_FIXED_SIGMA_M

    def __post_init__(self) -> None:
        if self.key.removeprefix(BOARD_PREFIX) not in AXES or len(self.key.removeprefix(BOARD_PREFIX)) != 1:
            raise UsageError(f"a fixed component is x, y or z (or board_x, board_y, board_z), got {self.key!r}")
        if not np.isfinite(self.value_m) or abs(self.value_m) > MAX_TRANSLATION_M:
            raise UsageError(
                f"the fixed {self.key} must be a finite length within {MAX_TRANSLATION_M:g} m, got {self.value_m!r} m"
            )
        if not np.isfinite(self.sigma_m) or not 0.0 < self.sigma_m <= 1.0:
            raise UsageError(f"the 1-sigma of the fixed {self.key} must be > 0 and at most 1 m, got {self.sigma_m!r} m")

    @classmethod
    def parse(cls, text: str) -> FixedComponent:
        """``"z=VALUE_MM"`` or ``"z=VALUE_MM+-SIGMA_MM"`` (also ``board_z=...``), millimetres.

        Raises
        ------
        UsageError
            Not of that form, or out of bounds.
        """
        match = _FIXED_TEXT.fullmatch(text)
        if match is None:
            raise UsageError(
                f"fixed component {text!r} is not AXIS=VALUE_MM or AXIS=VALUE_MM+-SIGMA_MM, AXIS x, y, z, board_x, "
                "board_y or board_z (e.g. z=112.5+-0.5)"
            )
        try:
            value = float(match["value"]) / 1000.0
            sigma = float(match["sigma"]) / 1000.0 if match["sigma"] else DEFAULT_FIXED_SIGMA_M
        except ValueError as err:
            raise UsageError(f"fixed component {text!r}: {err}") from err
        return cls(match["key"].lower(), value, sigma)

    @property
    def on_board(self) -> bool:
        """True for a component of the board pose, False for one of the answer."""
        return self.key.startswith(BOARD_PREFIX)

    @property
    def axis(self) -> Array:
        """(3,) the unit axis of the component in its frame."""
        return np.eye(3)[AXES.index(self.key[-1])]

    def describe(self, setup: str) -> str:
        """``"the z of cam2gripper's translation (gripper frame)"``."""
        name = (TARGET_NAMES if self.on_board else TRANSFORM_NAMES)[setup]
        return f"the {self.key[-1]} of {name}'s translation ({name.split('2')[1]} frame)"


@record
class LowDof:
    """What :func:`check_motions` found: the axes of the rotations, and what the user fixed.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    axes : the common-axis test of the robot's rotations.
    fixed : the component given, or None (then ``axes.parallel`` is False: nothing to do).
    """

    setup: str
    axes: ParallelAxes
    fixed: FixedComponent | None

    @property
    def degenerate(self) -> bool:
        """True when the motions leave the component open (the rotations about one axis)."""
        return self.axes.parallel

    def gauge_shift(self, x: Array, target: Array) -> tuple[Array, Array]:
        """X and the board pose moved along the freedom (k, w) until the fixed component holds.

        Moving X's translation by s k and the board pose's by s w leaves every image's
        chain as it is (module docstring); s is chosen so that the fixed component takes
        its value. Nothing moves when nothing is fixed or the motions determine it.
        """
        if self.fixed is None or not self.degenerate:
            return x, target
        k, w = self.axes.axis_hand, self.axes.axis_world
        e = self.fixed.axis
        along, t = (w, target) if self.fixed.on_board else (k, x)
        s = (self.fixed.value_m - float(e @ t[:3, 3])) / float(e @ along)
        x, target = x.copy(), target.copy()
        x[:3, 3] += s * k
        target[:3, 3] += s * w
        return x, target

    def closed_form(
        self, hand2world: Array, target2cam: Array, x: Array, target: Array, sol: daniilidis.DaniilidisSolution | None
    ) -> tuple[Array, Array, daniilidis.DaniilidisSolution | None]:
        """The closed form with the fixed component: :func:`closed_form_fixed` when the motions leave it
        open and the closed form was ours (``sol`` given), else ``(x, target, sol)`` moved along the
        freedom (:meth:`gauge_shift`; an OpenCV method's answer as it came otherwise)."""
        if self.degenerate and sol is not None:
            x, target, sol = closed_form_fixed(hand2world, target2cam, self.axes.axis_hand)
        x, target = self.gauge_shift(x, target)
        return x, target, sol

    def as_mapping(self, x: Array, target: Array) -> dict[str, object]:
        """The result file's ``fixed`` block (docs/conventions.md); empty when nothing was fixed."""
        if self.fixed is None:
            return {}
        f = self.fixed
        name = (TARGET_NAMES if f.on_board else TRANSFORM_NAMES)[self.setup]
        value = float((target if f.on_board else x)[AXES.index(f.key[-1]), 3])
        return {
            "component": f.key,
            "transform": name,
            "frame": destination_frame(name),
            "value_mm": f.value_m * 1000.0,
            "sigma_mm": f.sigma_m * 1000.0,
            "result_mm": value * 1000.0,
            "how": (
                "given: the robot's rotations are all about one axis, so its motions leave this component open; "
                "the closed form takes the value, the refinement a prior of sigma_mm on it"
                if self.degenerate
                else "given as a prior of sigma_mm in the refinement (the motions determine it too)"
            ),
            "rotation_axis": [float(v) for v in self.axes.axis_hand],
            "rotation_axis_frame": destination_frame(TRANSFORM_NAMES[self.setup]),
            "axis_tilt_rms_deg": float(np.rad2deg(self.axes.tilt_rms_rad)),
            "rotation_noise_deg": float(np.rad2deg(self.axes.noise_rad)),
        }


def axis_name(axis: Array, frame: str) -> str:
    """``"the z axis of the gripper frame"``, or, when the axis is more than 1 degree off every
    coordinate axis, ``"the axis (0.1, 0.0, 0.99) of the gripper frame (4.2 deg from its z)"``."""
    j = int(np.argmax(np.abs(axis)))
    off_deg = float(np.rad2deg(np.arccos(min(abs(float(axis[j])), 1.0))))
    if off_deg <= 1.0:
        return f"the {AXES[j]} axis of the {frame} frame"
    shown = ", ".join(f"{v:.3f}" for v in axis)
    return f"the axis ({shown}) of the {frame} frame ({off_deg:.1f} deg from its {AXES[j]})"


def check_motions(
    hand2world: Array, target2cam: Array, setup: str, fixed: FixedComponent | None = None
) -> tuple[list[str], LowDof | None]:
    """The motions' checks: :func:`~handeye_cli.core.diagnostics.check_motion_diversity` and the common axis.

    Parameters
    ----------
    hand2world : (N, 4, 4), target2cam : (N, 4, 4) as for AX = XB.
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    fixed : the component the user gives, or None.

    Returns
    -------
    warnings : what the user should know of the motions.
    low : the axes and the fixed component, or None when the motions determine everything
        and nothing was fixed.

    Raises
    ------
    SolveError
        The rotations are all about one axis (within the noise) and nothing is fixed: the
        message names the component left open and the setting that gives it; or the fixed
        axis is nearly across the open one (it cannot tell it); or the robot barely rotates.
    """
    hand2world, target2cam = check_chain_poses(hand2world, target2cam)
    a, b, _ = daniilidis.motions_from_poses(hand2world, target2cam)  # both checks' motions, the pairs chosen once
    axes = parallel_rotation_axes(hand2world, target2cam, (a, b))
    warnings = check_motion_diversity(hand2world, parallel_axes=axes.parallel, a_motions=a)
    x_name, t_name = TRANSFORM_NAMES[setup], TARGET_NAMES[setup]
    x_frame, t_frame = destination_frame(x_name), destination_frame(t_name)
    j = AXES[int(np.argmax(np.abs(axes.axis_hand)))]
    if axes.parallel and fixed is None:
        raise SolveError(
            f"all robot rotations are about parallel axes, {axis_name(axes.axis_hand, x_frame)} (tilts "
            f"{np.rad2deg(axes.tilt_rms_rad):.4f} deg RMS, within the rotation noise of "
            f"{np.rad2deg(axes.noise_rad):.4f} deg): the motions of a SCARA or 4-axis arm leave the {j} of "
            f"{x_name}'s translation ({x_frame} frame) undetermined; give it, in mm with an optional 1-sigma: "
            f"{option('fixed', Metavar(f'{j}=VALUE_MM'))} (or {j}=VALUE_MM+-SIGMA_MM; or the {j} of {t_name} in the "
            f"{t_frame} frame: {option('fixed', Metavar(f'board_{j}=VALUE_MM'))}), or add poses tilted about "
            "another axis by 20 degrees or more"
        )
    if not axes.parallel and np.rad2deg(axes.tilt_max_rad) < WEAK_TILT_DEG:
        warnings.append(
            f"the robot's rotations are nearly all about one axis, {axis_name(axes.axis_hand, x_frame)} (tilted "
            f"from it by {np.rad2deg(axes.tilt_max_rad):.1f} deg at most): the {j} of {x_name}'s translation is "
            f"poorly determined (see its 1-sigma); tilt poses by 20 degrees or more about another axis, or give it "
            f"with {option('fixed', Metavar(f'{j}=VALUE_MM+-SIGMA_MM'))}"
        )
    if fixed is None:
        return warnings, None
    if axes.parallel:
        along = axes.axis_world if fixed.on_board else axes.axis_hand
        angle = float(np.rad2deg(np.arccos(min(abs(float(fixed.axis @ along)), 1.0))))
        if angle > MAX_FIXED_AXIS_ANGLE_DEG:
            frame = t_frame if fixed.on_board else x_frame
            suggested = f"{fixed.key[:-1]}{AXES[int(np.argmax(np.abs(along)))]}=VALUE_MM"
            raise SolveError(
                f"the fixed {fixed.key} is {angle:.0f} deg from the axis the motions leave open "
                f"({axis_name(along, frame)}): it cannot tell the translation along that axis; fix the component "
                f"along it ({option('fixed', Metavar(suggested))})"
            )
    return warnings, LowDof(setup, axes, fixed)


def _translation_of(dual: Array, q: Array) -> Array:
    """(3,) ``2 vec(dual conj(q))``: the translation a dual part gives with the real part q (linear in dual)."""
    return 2.0 * quaternion_multiply(dual, quaternion_conjugate(q))[1:]


def closed_form_fixed(
    hand2world: Array, target2cam: Array, axis_hand: Array
) -> tuple[Array, Array, daniilidis.DaniilidisSolution]:
    """X and the board pose from motions whose rotations are all about one axis; X's translation along it 0.

    Daniilidis' T (eq. 17, 19) of the usable motions; its last three right singular vectors
    v6, v7, v8 span the solutions (module docstring). With ``V = [v6 v7 v8]`` (8 x 3) and
    ``U`` its real parts (4 x 3), the right singular vectors of U give the combination with
    the real part (r1: ``x1 = V r1``, q its real part, scaled to |q| = 1) and the two without
    (``n2 = V r2``, ``n3 = V r3``, real parts left out: noise). Then
    ``q' = q'_1 + beta q'_2 + gamma q'_3`` with ``q . q' = 0`` (eq. 18) and
    ``axis_hand . t = 0`` for ``t = 2 q' conj(q)``: two linear equations in (beta, gamma).
    The caller moves the answer along the freedom to the given component
    (:meth:`LowDof.gauge_shift`).

    Parameters
    ----------
    hand2world : (N, 4, 4), target2cam : (N, 4, 4) as for AX = XB.
    axis_hand : (3,) unit k, the common rotation axis in the hand frame (X's destination frame).

    Returns
    -------
    x : (4, 4), target2world : (4, 4), the solution (its ``null_dimension`` 3).

    Raises
    ------
    SolveError
        Fewer than two usable motions, or the rotation and the axis leave the equations singular.
    """
    a, b, _ = daniilidis.motions_from_poses(hand2world, target2cam)
    mask = daniilidis.usable_motion_mask(a, b)
    if mask.sum() < 2:
        raise SolveError(
            f"only {int(mask.sum())} motion(s) with a usable rotation: add poses turned by 20 degrees or more"
        )
    _, sv, vt = np.linalg.svd(daniilidis.motion_blocks(a[mask], b[mask]).reshape(-1, 8), full_matrices=False)
    v = vt[5:8].T  # (8, 3)
    _, _, rt = np.linalg.svd(v[:4])
    x1, n2, n3 = v @ rt[0], v @ rt[1], v @ rt[2]
    scale = float(np.linalg.norm(x1[:4]))
    if scale < 1e-9:
        raise SolveError("the motions give no rotation of the hand-eye transform: add poses turned about the axis")
    x1, n2, n3 = x1 / scale, n2 / scale, n3 / scale
    if x1[0] < 0:
        x1 = -x1
    q = x1[:4]
    k = np.asarray(axis_hand, dtype=float)
    lhs = np.array([[q @ n2[4:], q @ n3[4:]], [k @ _translation_of(n2[4:], q), k @ _translation_of(n3[4:], q)]])
    rhs = -np.array([q @ x1[4:], k @ _translation_of(x1[4:], q)])
    try:
        beta, gamma = np.linalg.solve(lhs, rhs)
    except np.linalg.LinAlgError as err:
        raise SolveError("the motions do not determine the hand-eye rotation: add poses turned about the axis") from err
    x = transform_from_dual_quaternion(np.r_[q, x1[4:] + beta * n2[4:] + gamma * n3[4:]])
    target2world = mean_transform(hand2world @ x @ target2cam)
    sol = daniilidis.DaniilidisSolution(x, sv, int(mask.sum()), int(len(a) - mask.sum()), mask, null_dimension=3)
    return x, target2world, sol


def fixed_prior(fixed: FixedComponent | None) -> Callable[[Array, Array], tuple[Array, Array]] | None:
    """The refinement's prior on the fixed component (:attr:`handeye_cli.core.refine.RefineProblem.global_prior`).

    Returns
    -------
    None without a fixed component; else a function of (X, target2world), both (4, 4),
    giving the whitened residual ``(e . t - value) / sigma`` (1,) and its Jacobian (1, 12)
    with respect to the right perturbations (dX (6), dT (6)): a right perturbation moves
    the translation by ``R d_t``, so the row is ``R^T e / sigma`` on d_t.
    """
    if fixed is None:
        return None
    e, value, sigma = fixed.axis, fixed.value_m, fixed.sigma_m
    col = 6 if fixed.on_board else 0

    def prior(x: Array, target: Array) -> tuple[Array, Array]:
        a2b = target if fixed.on_board else x
        jac = np.zeros((1, 12))
        jac[0, col:col + 3] = a2b[:3, :3].T @ e / sigma
        return np.array([(float(e @ a2b[:3, 3]) - value) / sigma]), jac

    return prior
