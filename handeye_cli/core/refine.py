"""Joint refinement of the hand-eye chain on the board corners (numpy only).

Model, for image i with detected corners u_ik (pixels) of target points P_k::

    hand2world_i = gripper2base_i @ exp(delta_i)       (eye-in-hand)
                 = inv(gripper2base_i @ exp(delta_i))  (eye-to-hand)
    u_ik = project(K, dist, inv(hand2world_i @ X) @ T @ P_k) + pixel noise

Unknowns: X (the hand-eye transform), T (the board pose ``target2world``), one small
correction ``delta_i = (dx, dy, dz, drx, dry, drz)`` of every robot pose in its TCP
frame with a Gaussian prior (``robot_sigma_m``, ``robot_sigma_rad`` per axis: the
robot's own pose error), and optionally the intrinsics. The cost is the sum of squared
whitened residuals: pixel residuals / ``pixel_sigma`` (with a robust Huber loss) plus
the prior terms. Treating robot poses as exact (no delta) makes the answer worse
than the closed form whenever robot noise dominates; with the prior it is the
maximum-likelihood estimate of the model.

Uncertainty: the covariance of (X, T, ...) is the inverse of the Schur complement S of the
normal equations at the optimum (the robot corrections eliminated), scaled by a variance
factor ``max(1, chi2_reduced, k2_images)``. The reduced chi-square covers noise levels that
were under-stated. It pools the corners and the robot priors, so a robot error larger
than its level can hide behind corners better than theirs (levels given, not estimated);
``k2_images`` does not pool them: it compares S^-1 with the cluster-robust ("sandwich")
covariance that treats each image as one independent cluster (whatever the errors within
an image), ``S^-1 (N/(N-1) sum_i s_i s_i^T) S^-1`` with ``s_i``
image i's reduced score (its gradient of the cost, its correction eliminated), over X's
six parameters: ``k2_images = tr(C_X^-1 C_X,sandwich) / 6``. On data that fit the model
k2_images is about 1 (or less: the sandwich is biased low on few images) and the factor
stays at the chi-square's; only a data set whose images scatter more than the model says
inflates it. The covariance is also split into the part from the robot's pose error
(the priors on the corrections) and the part from the image corners:
``S^-1 = S^-1 (sum_i W_i V_i^-1 P V_i^-1 W_i^T) S^-1 + the rest`` (the inverse of the
full normal matrix ``N = N_pixels + P`` is ``N^-1 N_pixels N^-1 + N^-1 P N^-1``),
see :mod:`handeye_cli.core.budget`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import field, replace

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.geometry import invert_transform, rotation_from_rotvec
from handeye_cli.core.numeric import complement, index_mask, median
from handeye_cli.core.projection import (
    distort,
    full_distortion,
    pixels_of_distorted,
    project_camera_points,
    project_with_jacobian,
)
from handeye_cli.core.records import record

Array = NDArray[np.float64]
Indices = NDArray[np.int_]


@record
class RefineProblem:
    """Observations for :func:`refine_chain`.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    gripper2base : (N, 4, 4) reported robot poses (base -> TCP).
    object_points : list of N arrays (K_i, 3), target-frame corners, metres.
    image_points : list of N arrays (K_i, 2), detected corners, pixels.
    camera_matrix : (3, 3), dist_coeffs : (k,) starting intrinsics.
    image_noise_scale : optional (N,) relative corner noise of each image (1 = the
        common level ``pixel_sigma``): image i's corners are weighted by
        ``1 / (pixel_sigma * image_noise_scale[i])**2``. Images differ in blur,
        contrast and size of the board in pixels, and so in corner noise.
    global_prior : optional measured values of X or T: a function of (X, T) giving whitened
        residuals (P,) and their Jacobian (P, 12) w.r.t. (dX, dT), added to the cost
        (:func:`handeye_cli.core.low_dof.fixed_prior`: a component the motions leave open).
    kinematic_jacobians : optional (N, 6, P): for image i, column k is the small motion
        ``(dx, dy, dz, drx, dry, drz)`` of its robot pose in its own TCP frame (metres,
        radians) per unit of kinematic parameter k (for the joint zero offsets,
        :meth:`handeye_cli.core.kinematics.RobotModel.joint_offset_jacobian` at the image's
        joint angles, P = 6, per radian). The P parameters p are then estimated with X and
        T: image i's robot pose is ``gripper2base_i @ exp(delta_i + J_i p)`` (linear in p:
        the parameters are small corrections of the model the poses came from), the prior
        on ``delta_i`` unchanged. None: no kinematic parameters (the model as reported).
    kinematic_prior_sigma : (P,) the prior 1-sigma of each kinematic parameter, in its
        unit (radians for joint offsets); needed with ``kinematic_jacobians``.
    """

    setup: str
    gripper2base: Array
    object_points: list[Array]
    image_points: list[Array]
    camera_matrix: Array
    dist_coeffs: Array
    image_noise_scale: Array | None = None
    global_prior: Callable[[Array, Array], tuple[Array, Array]] | None = None
    kinematic_jacobians: Array | None = None
    kinematic_prior_sigma: Array | None = None


@record
class RefineSettings:
    """How :func:`refine_chain` refines: its starting noise levels and its options.

    Attributes
    ----------
    pixel_sigma : per-coordinate corner noise, pixels (the starting value when
        ``estimate_noise``).
    robot_sigma_m, robot_sigma_rad : per-axis prior sigma of the robot pose error in the
        TCP frame, metres and radians (starting values when ``estimate_noise``).
    refine_intrinsics : False/"none", "focal" (fx, fy), "pinhole" (fx, fy, cx, cy) or
        True/"all" (those and the distortion, at least k1, k2, p1, p2, k3).
    huber_sigmas : corner residuals beyond this many sigmas are down-weighted.
    max_iterations : Levenberg-Marquardt iterations of the final solve.
    estimate_noise : re-estimate the three noise levels from the data (variance
        component estimation) before the final solve.
    noise_rounds : at most this many rounds of that estimation.
    compare_start : also compute ``RefineResult.cost_start`` (else NaN).
    """

    pixel_sigma: float
    robot_sigma_m: float
    robot_sigma_rad: float
    refine_intrinsics: bool | str = False
    huber_sigmas: float = 3.0
    max_iterations: int = 50
    estimate_noise: bool = True
    noise_rounds: int = 4
    compare_start: bool = True


@record
class RefineResult:
    """Output of :func:`refine_chain`.

    Attributes
    ----------
    x : (4, 4) refined hand-eye transform.
    target : (4, 4) refined ``target2world``.
    camera_matrix, dist_coeffs : intrinsics (refined when asked, else as given).
    robot_corrections : (N, 6) estimated robot pose corrections (m, rad) in the TCP frame.
    x_sigma : (6,) 1-sigma of X: translation (m) per axis of X's destination frame (the
        frame its translation vector is written in, e.g. the gripper frame of
        ``cam2gripper``), rotation (rad) about the axes of X's source frame (a right
        perturbation ``X @ exp(d)``).
    target_sigma : (6,) same for the target pose (translation in the world frame).
    cost_start, cost_end : robust cost at the start and at the optimum.
    pixel_rms_start, pixel_rms_end : RMS pixel residual before and after.
    chi2_reduced : cost per degree of freedom at the optimum (about 1 when the noise
        model fits).
    converged : whether the optimiser reported convergence.
    pixel_sigma, robot_sigma_m, robot_sigma_rad : the noise levels of the final model
        (estimated from the data unless fixed).
    noise_estimated : whether those levels were estimated from the data (at least one round
        of the variance components); False when ``estimate_noise`` was off, or when the data
        have too little redundancy to estimate them (some sessions of 3 images): the levels
        are then the starting values, an assumption.
    robot_noise_dof : the degrees of freedom (redundancy) the robot's noise levels were
        estimated from, the smaller of the translation's and the rotation's (NaN when not
        estimated). About 2.5 per image beyond the fourth: 1.5-4 at 3 images, 10-12 at 6,
        ~50 at 20. Under a few, the estimate and the 1-sigma built on it are themselves
        uncertain by a large factor.
    intrinsics_sigma : 1-sigma of the refined intrinsics (pixels, in the order fx, fy,
        cx, cy, distortion, of those refined), or None; scaled by ``max(1, chi2_reduced)``
        only (not ``variance_factor``: it is the yardstick of the solve's focal check).
    x_covariance : (6, 6) the covariance of X (frames as ``x_sigma``, which is the square
        root of its diagonal), or None where the data leave X open.
    x_covariance_robot, x_covariance_corners : (6, 6) its parts from the robot's pose error
        and from the image corners (they add up to ``x_covariance``), or None.
    variance_factor : the factor the model's covariance was scaled by,
        ``max(1, chi2_reduced, images_variance_factor)`` (module docstring).
    images_variance_factor : ``k2_images``: the images' own scatter over the model's, from
        the cluster-robust covariance with the images as clusters (NaN without a covariance).
    kinematic_params : (P,) the estimated kinematic parameters (``RefineProblem.kinematic_jacobians``'
        units: radians for joint offsets), None without them.
    kinematic_sigma : (P,) their 1-sigma, scaled by ``variance_factor`` as ``x_sigma``
        (NaN where the data leave them open), None without them.
    """

    x: Array
    target: Array
    camera_matrix: Array
    dist_coeffs: Array
    robot_corrections: Array
    x_sigma: Array
    target_sigma: Array
    cost_start: float
    cost_end: float
    pixel_rms_start: float
    pixel_rms_end: float
    chi2_reduced: float
    converged: bool
    pixel_sigma: float = float("nan")
    robot_sigma_m: float = float("nan")
    robot_sigma_rad: float = float("nan")
    intrinsics_sigma: Array | None = None
    x_covariance: Array | None = None
    x_covariance_robot: Array | None = None
    x_covariance_corners: Array | None = None
    variance_factor: float = float("nan")
    images_variance_factor: float = float("nan")
    kinematic_params: Array | None = None
    kinematic_sigma: Array | None = None
    noise_estimated: bool = False
    robot_noise_dof: float = float("nan")


#: What ``refine_intrinsics`` may free: nothing, fx and fy, fx fy cx cy, or all with the distortion.
INTRINSICS_MODES = ("none", "focal", "pinhole", "all")


def _perturb(a2b: Array, delta: Array) -> Array:
    """``a2b @ [R(delta[3:]) | delta[:3]]`` for (6,) or (N, 6) deltas (right perturbation)."""
    d = np.atleast_2d(delta)
    out = np.zeros((len(d), 4, 4))
    out[:, :3, :3] = rotation_from_rotvec(d[:, 3:]).reshape(-1, 3, 3)
    out[:, :3, 3] = d[:, :3]
    out[:, 3, 3] = 1.0
    res = a2b @ out
    return res if np.ndim(delta) == 2 else res[0]


def _intrinsics_vector(k: Array, dist: Array) -> Array:
    return np.r_[k[0, 0], k[1, 1], k[0, 2], k[1, 2], dist]


def _intrinsics_from_vector(v: Array, n_dist: int) -> tuple[Array, Array]:
    k = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
    return k, v[4 : 4 + n_dist]


def image_noise_from_pnp(pnp_rms_px: list[float], corners: list[int]) -> tuple[float, Array]:
    """Corner noise from the board-pose fits: a common level and each image's scale of it.

    Image i's per-coordinate noise is ``rms_i * sqrt(K_i / (2 K_i - 6))`` (K_i corners,
    6 pose parameters). The common level ``pixel_sigma`` is the median image's (floored
    at 0.02 px); each image's scale is its own noise over that, clipped to [1/3, 3] so
    that no image is trusted far more than the rest on the strength of a lucky fit of a
    few corners. Image i's corners then count with ``pixel_sigma * scale[i]``.

    Returns
    -------
    pixel_sigma : float, pixels.
    scale : (N,) the images' scales (all 1 when no fit left a residual).
    """
    rms = np.asarray(pnp_rms_px, dtype=float)
    k = np.asarray(corners, dtype=float)
    own = rms * np.sqrt(k / np.maximum(2 * k - 6, 1.0))
    mid = float(median(own)) if len(own) else float("nan")
    if not np.isfinite(mid) or mid <= 0:
        return 0.02, np.ones(len(rms))
    return max(mid, 0.02), np.clip(own / mid, 1 / 3, 3.0)


def _intrinsics_mode(refine_intrinsics: bool | str) -> str:
    """``refine_intrinsics`` (False, True or a name) as one of :data:`INTRINSICS_MODES`."""
    mode = INTRINSICS_MODES[0] if refine_intrinsics is False else (
        "all" if refine_intrinsics is True else str(refine_intrinsics))
    if mode not in INTRINSICS_MODES:
        raise ValueError(f"refine_intrinsics must be one of {INTRINSICS_MODES}, got {refine_intrinsics!r}")
    return mode


def _free_intrinsics(mode: str, n_intr: int) -> NDArray[np.int_]:
    """Indices into the intrinsics vector (fx, fy, cx, cy, dist...) of length ``n_intr`` that ``mode`` frees."""
    return {"none": np.zeros(0, int), "focal": np.array([0, 1]), "pinhole": np.arange(4),
            "all": np.arange(n_intr)}[mode]


class _Chain:
    """The model of :func:`refine_chain` with its Jacobian blocks (see the module docstring).

    Global parameters g = (dX (6), dT (6)[, intrinsics][, kinematic parameters p (P)]), dX,
    dT as right perturbations of X and T; local parameters per image: delta_i (6), the robot
    pose correction (metres, radians). Image i's pose is corrected by ``delta_i + J_i p``.
    """

    def __init__(self, problem: RefineProblem, refine_intrinsics: bool | str) -> None:
        self.eye_in_hand = problem.setup == "eye-in-hand"
        self.g0 = np.asarray(problem.gripper2base, dtype=float)
        self.n = len(self.g0)
        counts = np.array([len(p) for p in problem.object_points])
        self.starts = np.r_[0, np.cumsum(counts)[:-1]]
        self.img = np.repeat(np.arange(self.n), counts)
        # where each of the 2M rows (a corner's u, v) goes in the (N, 2 K_max) rows of by_image()
        self.rows_per_image = 2 * int(counts.max(initial=0))
        self.equal_counts = bool(np.all(counts == counts[0])) if self.n else True
        first = self.img * self.rows_per_image + 2 * (np.arange(len(self.img)) - self.starts[self.img])
        self.padded_rows = (first[:, None] + np.arange(2)).ravel()
        self.obj = np.concatenate(problem.object_points).astype(float)
        self.uv = np.concatenate(problem.image_points).astype(float)
        scale = np.ones(self.n) if problem.image_noise_scale is None else np.asarray(problem.image_noise_scale, float)
        if scale.shape != (self.n,) or not np.all(scale > 0):
            raise ValueError("image_noise_scale must hold one positive number per image")
        self.corner_scale = scale[self.img]  # (M,) per corner
        mode = _intrinsics_mode(refine_intrinsics)
        dist = np.asarray(problem.dist_coeffs, dtype=float).ravel()
        if mode == "all" and dist.size < 5:
            dist = np.r_[dist, np.zeros(5 - dist.size)]
        self.intr = _intrinsics_vector(np.asarray(problem.camera_matrix, dtype=float), dist)
        self.n_dist = dist.size
        self.free_intr = _free_intrinsics(mode, len(self.intr))
        self.refine_intrinsics = len(self.free_intr) > 0
        self.kin_jacobians, self.kin_prior_w = _kinematic_terms(problem, self.n)
        self.n_kin = 0 if self.kin_jacobians is None else self.kin_jacobians.shape[2]
        self.kin_start = 12 + len(self.free_intr)  # where p starts in g
        self.n_global = self.kin_start + self.n_kin
        self.global_prior = problem.global_prior

    def by_image(self, rows: Array) -> Array:
        """(2M, k) rows, two per corner (u, v), as (N, 2 K_max, k): image i's rows, then zero rows.

        One batched matrix product over the images then gives every image's block (zero rows
        add nothing); images of one corner count need no copy.
        """
        if self.equal_counts:
            return rows.reshape(self.n, self.rows_per_image, rows.shape[1])
        out = np.zeros((self.n * self.rows_per_image, rows.shape[1]))
        out[self.padded_rows] = rows
        return out.reshape(self.n, self.rows_per_image, rows.shape[1])

    def image_blocks(self, weighted: Array, rows: Array) -> Array:
        """(N, a, b) per image, ``weighted[image's rows].T @ rows[image's rows]`` of (2M, a) and (2M, b) rows."""
        return np.matmul(self.by_image(weighted).transpose(0, 2, 1), self.by_image(rows))

    def times_image_matrices(self, rows: Array, mats: Array) -> Array:
        """(M, 2, b) each corner's rows (M, 2, a) times its image's matrix of ``mats`` (N, a, b).

        One matrix product per image (:meth:`by_image`) instead of one per corner: the same
        sums, as many products as images.
        """
        m = len(rows)
        prod = (self.by_image(rows.reshape(2 * m, rows.shape[2])) @ mats).reshape(-1, mats.shape[2])
        return (prod if self.equal_counts else prod[self.padded_rows]).reshape(m, 2, mats.shape[2])

    def pose_corrections(self, deltas: Array | None, kin: Array | None) -> Array | None:
        """(N, 6) each image's robot pose correction ``delta_i + J_i p`` (``deltas`` alone without p)."""
        if self.kin_jacobians is None or kin is None or deltas is None:
            return deltas
        return deltas + self.kin_jacobians @ kin

    def camera(self, intr: Array) -> tuple[Array, Array]:
        return _intrinsics_from_vector(intr, self.n_dist)

    def points_cam(
        self, x: Array, t: Array, deltas: Array | None, corners: NDArray[np.bool_] | None = None
    ) -> tuple[Array, Array, Array]:
        """Corner points in the camera frame (M, 3), plus the frames the Jacobian needs.

        ``deltas`` None: the robot poses as reported; ``corners``: only the corners of this (M,) mask.
        """
        g = self.g0 if deltas is None else _perturb(self.g0, deltas)
        if self.eye_in_hand:
            t2c = invert_transform(g @ x) @ t
        else:
            t2c = invert_transform(x) @ g @ t
        img, obj = (self.img, self.obj) if corners is None else (self.img[corners], self.obj[corners])
        return _per_corner_points(t2c, img, obj), g, t2c

    def residuals(self, x: Array, t: Array, deltas: Array, intr: Array, kin: Array | None = None,
                  points: tuple[Array, Array, Array] | None = None) -> Array:
        """Residuals (M, 2), pixels; ``points``: :meth:`points_cam` at (x, t, deltas, kin), when known."""
        pc, _, _ = self.points_cam(x, t, self.pose_corrections(deltas, kin)) if points is None else points
        k, d = self.camera(intr)
        return project_camera_points(pc, k, d) - self.uv

    def jacobians(
        self, x: Array, t: Array, deltas: Array, intr: Array, kin: Array | None = None, with_global: bool = True,
        points: tuple[Array, Array, Array] | None = None,
    ) -> tuple[Array, Array | None, Array]:
        """Residuals (M, 2) and Jacobians w.r.t. global and local parameters.

        Returns the residuals, the Jacobian w.r.t. all parameters (M, 2, G + 6), the global
        ones (G) first, then the image's robot correction (6), and the local part (M, 2, 6)
        (a view of its last columns). ``with_global`` False: the global part is not computed
        (None instead of the whole), for a step of the robot corrections alone (``freeze_global``).
        ``points``: :meth:`points_cam` at (x, t, deltas, kin), when known.
        """
        pc, g, t2c = self.points_cam(x, t, self.pose_corrections(deltas, kin)) if points is None else points
        k, d = self.camera(intr)
        uv, jp = project_with_jacobian(pc, k, d)  # and d(pixel)/d(point in camera frame)
        m = len(pc)
        # each block of columns is computed contiguous, then the Jacobian written in one pass
        # (filled in place, column group by column group, every group was a pass over all of it)
        if self.eye_in_hand:
            # point_cam = inv(X) exp(-d) inv(g) T P, s = inv(g) T P in the TCP frame
            g2t = invert_transform(g) @ t
            s_pts = _per_corner_points(g2t, self.img, self.obj)
            jx = (jp.reshape(2 * m, 3) @ x[:3, :3].T).reshape(m, 2, 3)
            local = [-jx, _times_skew(jx, s_pts)]
        else:
            # point_cam = inv(X) g exp(d) T P, s = T P in the TCP frame
            s_pts = self.obj @ t[:3, :3].T + t[:3, 3]
            jx = self.times_image_matrices(jp, (invert_transform(x) @ g)[:, :3, :3])
            local = [jx, _times_skew(jx, s_pts, negate=True)]
        if not with_global:
            return uv - self.uv, None, np.concatenate(local, axis=2)
        # X -> X exp(dX): point_cam -> exp(-dX) point_cam: d/d(dX) = [-I, [pc]x]
        # T -> T exp(dT): point_cam = t2c exp(dT) P: d/d(dT) = R_t2c [I, -[P]x]
        jr = self.times_image_matrices(jp, t2c[:, :3, :3])
        parts = [-jp, _times_skew(jp, pc), jr, _times_skew(jr, self.obj, negate=True)]
        if self.refine_intrinsics:  # central differences, each the difference of two projections of pc
            xn, yn = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
            undisturbed = distort(xn, yn, full_distortion(d))  # a pinhole parameter leaves them as they are
            j_intr = np.empty((m, 2, len(self.free_intr)))
            for col, a in enumerate(self.free_intr):
                step = np.zeros(len(intr))
                hh = 1e-6 * max(1.0, abs(intr[a]))
                step[a] = hh
                (kp, dp), (km, dm) = self.camera(intr + step), self.camera(intr - step)
                up, vp = pixels_of_distorted(*(undisturbed if a < 4 else distort(xn, yn, full_distortion(dp))), kp)
                um, vm = pixels_of_distorted(*(undisturbed if a < 4 else distort(xn, yn, full_distortion(dm))), km)
                j_intr[:, 0, col] = (up - um) / (2 * hh)
                j_intr[:, 1, col] = (vp - vm) / (2 * hh)
            parts.append(j_intr)
        jl = np.concatenate(local, axis=2)
        if self.kin_jacobians is not None:  # p moves image i's pose by J_i p: d res / d p = jl @ J_i
            parts.append(self.times_image_matrices(jl, self.kin_jacobians))
        both = np.concatenate([*parts, jl], axis=2)
        return uv - self.uv, both, both[:, :, self.n_global:]


def _times_skew(rows: Array, v: Array, negate: bool = False) -> Array:
    """``rows @ [v]x`` (or its negative), (M, 2, 3), for rows (M, 2, 3) and v (M, 3): each row crossed with its v.

    The chain rule of :meth:`_Chain.jacobians` through a rotation's skew matrix, with
    cross products instead of (M, 3, 3) matrix products, component by component: the
    arithmetic of ``np.cross`` (``a1 b2 - a2 b1``, ...; ``negate`` swaps the two terms, the
    exact negative) without its per-call overhead.
    """
    out = np.empty(rows.shape)
    r0, r1, r2 = rows[:, :, 0], rows[:, :, 1], rows[:, :, 2]
    v0, v1, v2 = v[:, None, 0], v[:, None, 1], v[:, None, 2]
    for col, (a, b, c, d) in enumerate(((r1, v2, r2, v1), (r2, v0, r0, v2), (r0, v1, r1, v0))):
        if negate:  # -(a b - c d) == c d - a b exactly
            np.subtract(c * d, a * b, out=out[:, :, col])
        else:
            np.subtract(a * b, c * d, out=out[:, :, col])
    return out


def _per_corner_points(a2b: Array, img: Indices, points: Array) -> Array:
    """(M, 3) each point (M, 3) mapped by its image's transform: ``a2b[img] @ point`` for a2b (N, 4, 4)."""
    rows = np.take(a2b[:, :3, :], img, axis=0)  # (M, 3, 4): one gather of the rows, not two of the blocks
    return np.einsum("mij,mj->mi", rows[:, :, :3], points) + rows[:, :, 3]


def _kinematic_terms(problem: RefineProblem, n: int) -> tuple[Array | None, Array | None]:
    """The problem's kinematic Jacobians (N, 6, P) and prior weights ``1 / sigma**2`` (P,), checked.

    (None, None) when the problem has no kinematic parameters.
    """
    if problem.kinematic_jacobians is None:
        return None, None
    jac = np.asarray(problem.kinematic_jacobians, dtype=float)
    if jac.ndim != 3 or jac.shape[:2] != (n, 6) or not np.all(np.isfinite(jac)):
        raise ValueError(f"kinematic_jacobians must be finite, of shape ({n}, 6, P), got {jac.shape}")
    sigma = np.asarray(problem.kinematic_prior_sigma if problem.kinematic_prior_sigma is not None else [], float)
    if sigma.shape != (jac.shape[2],) or not np.all(sigma > 0) or not np.all(np.isfinite(sigma)):
        raise ValueError(f"kinematic_prior_sigma must hold {jac.shape[2]} positive numbers, got {sigma.shape}")
    return jac, 1.0 / sigma**2


@record(frozen=False)
class _State:
    x: Array
    t: Array
    deltas: Array
    intr: Array
    kin: Array = field(default_factory=lambda: np.zeros(0))  # (P,) kinematic parameters


def _state_key(st: _State) -> tuple[Array, ...]:
    """The arrays that make a state, for :func:`_same_state`."""
    return st.x, st.t, st.deltas, st.intr, st.kin


def _same_state(a: tuple[Array, ...], b: tuple[Array, ...]) -> bool:
    """Whether two state keys hold the same arrays (identity: a state's arrays are never changed in place)."""
    return all(u is v for u, v in zip(a, b))


@record(frozen=False)
class _Normal:
    """Normal equations at a state: global block u, per-image blocks v, cross blocks w."""

    u: Array
    v: Array
    w: Array
    bg: Array
    bl: Array
    res: Array
    huber_w: Array
    bg_images: Array  # (N, G) each image's share of bg
    u_images: Array | None = None  # (N, G, G) each image's share of u, when asked for


class _Solver:
    """Levenberg-Marquardt for :class:`_Chain` with a Huber loss and Schur elimination."""

    def __init__(self, chain: _Chain, huber_sigmas: float) -> None:
        self.chain = chain
        self.c = huber_sigmas
        self.damping = 1e-3  # the damping the last minimisation ended with
        # the last state's residuals and Jacobians: the noise estimation and the next solve
        # build the normal equations at the same state with other weights
        self._last: tuple[tuple[Array, ...], tuple[Array, Array, Array]] | None = None  # (res, jall, jl)
        # the last state whose residuals were computed (a step tried, or a Jacobian's state):
        # a minimisation starts where the last one ended, the noise rounds at the same state
        self._last_res: tuple[tuple[Array, ...], Array] | None = None
        # the last state's corner points in the camera frame (they do not depend on the intrinsics)
        self._last_points: tuple[tuple[Array, ...], tuple[Array, Array, Array]] | None = None

    def _jacobians(self, st: _State) -> tuple[Array, Array, Array]:
        """:meth:`_Chain.jacobians` at ``st``, reused when the last call was at the same state.

        The same state means the same arrays (identity, :func:`_same_state`): every step makes
        new ones (:meth:`apply`), nothing changes them in place.
        """
        key = _state_key(st)
        if self._last is not None and _same_state(self._last[0], key):
            return self._last[1]
        res, both, jl = self.chain.jacobians(st.x, st.t, st.deltas, st.intr, st.kin, points=self._points(st))
        assert both is not None
        self._last = key, (res, both, jl)
        self._last_res = key, res
        return res, both, jl

    def _residuals(self, st: _State) -> Array:
        """:meth:`_Chain.residuals` at ``st`` (M, 2), reused when the last residuals were at the same state.

        The Jacobians' residuals are the same numbers (the same projection of the same points).
        """
        key = _state_key(st)
        if self._last_res is not None and _same_state(self._last_res[0], key):
            return self._last_res[1]
        res = self.chain.residuals(st.x, st.t, st.deltas, st.intr, st.kin, points=self._points(st))
        self._last_res = key, res
        return res

    def _points(self, st: _State) -> tuple[Array, Array, Array]:
        """:meth:`_Chain.points_cam` at ``st`` (its robot poses corrected), reused at the same pose state."""
        key = (st.x, st.t, st.deltas, st.kin)
        if self._last_points is not None and _same_state(self._last_points[0], key):
            return self._last_points[1]
        points = self.chain.points_cam(st.x, st.t, self.chain.pose_corrections(st.deltas, st.kin))
        self._last_points = key, points
        return points

    def cost(self, res: Array, deltas: Array, pixel_sigma: float, prior_w: Array) -> float:
        e = np.linalg.norm(res, axis=1) / (pixel_sigma * self.chain.corner_scale)
        rho = np.where(e <= self.c, 0.5 * e * e, self.c * e - 0.5 * self.c * self.c)
        return float(np.sum(rho) + 0.5 * np.sum(deltas**2 * prior_w))

    def state_cost(self, st: _State, pixel_sigma: float, prior_w: Array) -> float:
        """:meth:`cost` of a state, with the problem's ``global_prior`` on (X, T) when it has one."""
        ch = self.chain
        extra = 0.0 if ch.global_prior is None else 0.5 * float(np.sum(ch.global_prior(st.x, st.t)[0] ** 2))
        if ch.kin_prior_w is not None:
            extra += 0.5 * float(np.sum(st.kin**2 * ch.kin_prior_w))
        return self.cost(self._residuals(st), st.deltas, pixel_sigma, prior_w) + extra

    def normal(self, st: _State, pixel_sigma: float, prior_w: Array, by_image: bool = False) -> _Normal:
        ch = self.chain
        res, jall, jl = self._jacobians(st)
        sig = pixel_sigma * ch.corner_scale
        e = np.linalg.norm(res, axis=1) / sig
        hw = np.where(e <= self.c, 1.0, self.c / np.maximum(e, 1e-12))
        w = hw / sig**2
        m, ng = len(res), ch.n_global
        # (M, 2, k) -> (2M, k): the per-corner sums become matrix products; the global and
        # local columns weighted at once
        both = jall.reshape(2 * m, ng + 6)
        jg2, jl2 = both[:, :ng], jl.reshape(2 * m, 6)
        wboth = both * np.repeat(w, 2)[:, None]
        wjg2 = wboth[:, :ng]
        u_images = ch.image_blocks(wjg2, jg2) if by_image else None
        u = u_images.sum(axis=0) if u_images is not None else wjg2.T @ jg2
        # per image, one small matrix product gives its cross block (G x 6), its local block
        # (6 x 6) and its gradient (G + 6): [wjg | wjl]^T @ [jl | r] over the image's rows
        blocks = ch.image_blocks(wboth, np.concatenate([jl2, res.reshape(2 * m, 1)], axis=1))
        cross, v = blocks[:, :ng, :6], blocks[:, ng:, :6].copy()
        v[:, np.arange(6), np.arange(6)] += prior_w
        sums = -blocks[:, :, 6]  # (N, G + 6)
        bg_images = sums[:, :ng]
        bl = sums[:, ng:] - st.deltas * prior_w
        bg = bg_images.sum(axis=0)
        if ch.global_prior is not None:  # measured values of X or T: their information and gradient
            pr, pj = ch.global_prior(st.x, st.t)
            u[:12, :12] += pj.T @ pj
            bg[:12] -= pj.T @ pr
        if ch.kin_prior_w is not None:  # the prior on the kinematic parameters
            kin = slice(ch.kin_start, ch.n_global)
            u[kin, kin] += np.diag(ch.kin_prior_w)
            bg[kin] -= ch.kin_prior_w * st.kin
        return _Normal(u, v, cross, bg, bl, res, hw, bg_images, u_images)

    def local_normal(self, st: _State, pixel_sigma: float, prior_w: Array) -> _Normal:
        """The normal equations of the robot corrections alone (the rest fixed: ``freeze_global``).

        Only ``v`` and ``bl`` (with ``res``, ``huber_w``) are computed, as :meth:`normal` does;
        the global blocks are zeros, so that :meth:`step` gives the same step without the
        global Jacobian.
        """
        ch = self.chain
        res, _, jl = ch.jacobians(st.x, st.t, st.deltas, st.intr, st.kin, with_global=False, points=self._points(st))
        self._last_res = _state_key(st), res
        sig = pixel_sigma * ch.corner_scale
        e = np.linalg.norm(res, axis=1) / sig
        hw = np.where(e <= self.c, 1.0, self.c / np.maximum(e, 1e-12))
        wjl = jl * (hw / sig**2)[:, None, None]
        m = len(res)
        jl2, wjl2 = jl.reshape(2 * m, 6), wjl.reshape(2 * m, 6)
        blocks = ch.image_blocks(wjl2, np.concatenate([jl2, res.reshape(2 * m, 1)], axis=1))  # [v | gradient]
        v = blocks[:, :, :6].copy()
        v[:, np.arange(6), np.arange(6)] += prior_w
        bl = -blocks[:, :, 6] - st.deltas * prior_w
        ng = ch.n_global
        return _Normal(np.zeros((ng, ng)), v, np.zeros((ch.n, ng, 6)), np.zeros(ng), bl, res, hw, np.zeros((ch.n, ng)))

    def step(self, nm: _Normal, lam: float, freeze_global: bool) -> tuple[Array, Array]:
        v_d = nm.v + lam * (nm.v * np.eye(6))
        v_inv = np.linalg.inv(v_d)
        if freeze_global:
            dg = np.zeros(len(nm.bg))
        else:
            wv = nm.w @ v_inv
            s_mat = nm.u + lam * np.diag(np.diag(nm.u)) - np.einsum("nij,nkj->ik", wv, nm.w)
            dg = np.linalg.solve(s_mat, nm.bg - np.einsum("nij,nj->i", wv, nm.bl))
        dl = np.einsum("nij,nj->ni", v_inv, nm.bl - np.einsum("nji,j->ni", nm.w, dg))
        return dg, dl

    def apply(self, st: _State, dg: Array, dl: Array) -> _State:
        intr = st.intr.copy()
        ks = self.chain.kin_start
        intr[self.chain.free_intr] += dg[12:ks]
        return _State(_perturb(st.x, dg[0:6]), _perturb(st.t, dg[6:12]), st.deltas + dl, intr, st.kin + dg[ks:])

    def minimise(
        self, st: _State, pixel_sigma: float, prior_w: Array, max_iterations: int, freeze_global: bool = False,
        damping: float = 1e-3,
    ) -> tuple[_State, float, bool]:
        cost = self.state_cost(st, pixel_sigma, prior_w)
        lam = damping
        converged = False
        for _ in range(max_iterations):
            nm = self.local_normal(st, pixel_sigma, prior_w) if freeze_global else self.normal(st, pixel_sigma, prior_w)
            improved = False
            for _attempt in range(12):
                try:
                    dg, dl = self.step(nm, lam, freeze_global)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                new = self.apply(st, dg, dl)
                new_cost = self.state_cost(new, pixel_sigma, prior_w)
                if np.isfinite(new_cost) and new_cost < cost:
                    rel = (cost - new_cost) / max(cost, 1e-300)
                    st, cost = new, new_cost
                    lam = max(lam / 3.0, 1e-9)
                    improved = True
                    converged = rel < 1e-8
                    break
                lam *= 10.0
            if not improved:
                converged = True  # no step lowers the cost: at the minimum
                break
            if converged:
                break
        self.damping = lam  # where the next minimisation from this state may start (refine_chain)
        return st, cost, converged


@record
class RefineStart:
    """Where :func:`refine_chain` starts, instead of its ``x0, target0`` with zero robot corrections.

    The optimum is the same from any start near it (to the optimiser's stopping test, a
    relative cost change of 1e-8); a start close to it saves iterations (the model choice's
    folds start from the solve on all the images). ``x0, target0`` stay what the refinement
    is compared with (``RefineResult.cost_start``, ``pixel_rms_start``).

    Attributes
    ----------
    x : (4, 4) X to start from, ``cam2hand`` as in the module's model (``cam2gripper`` eye-in-hand,
        ``cam2base`` eye-to-hand), metres.
    target : (4, 4) ``target2world`` to start from, metres.
    robot_corrections : (N, 6) robot pose corrections (m, rad, TCP frame) of the problem's
        images to start from, or None (zero).
    kinematic_params : (P,) kinematic parameters to start from (the problem's units), or None (zero).
    damping : the Levenberg-Marquardt damping the iterations start with (relative to the
        diagonal of the normal equations; the closed form's start has 1e-3). Near the optimum
        a small one lets the steps be Gauss-Newton's, which converge in a few iterations where
        1e-3, shrinking by 3 per step, takes 5-7; a step that does not lower the cost raises it.
    """

    x: Array
    target: Array
    robot_corrections: Array | None = None
    kinematic_params: Array | None = None
    damping: float = 1e-3


def refine_chain(problem: RefineProblem, x0: Array, target0: Array, settings: RefineSettings,
                 start: RefineStart | None = None) -> RefineResult:
    """Refine X, the target pose, the robot pose corrections (and intrinsics) jointly.

    Levenberg-Marquardt on the normal equations, whose block-arrow structure (a few
    global parameters, a 6x6 block per image) is solved by eliminating the per-image
    blocks (Schur complement), as in bundle adjustment; the Huber loss by reweighting.

    Noise levels: with ``settings.estimate_noise`` the three variance components (corner
    noise, robot translation noise, robot rotation noise) are re-estimated from the data
    after each round (Foerstner's variance component estimation: a group's weighted
    squared residuals over its redundancy), starting from the given values; otherwise
    they are used as given. Each pass after the first (a noise round, the final solve) starts
    with the damping the one before ended with: it starts near the optimum. The covariance:
    see the module docstring.

    Parameters
    ----------
    problem : observations.
    x0, target0 : (4, 4) starting hand-eye transform and ``target2world`` (closed form).
    settings : the starting noise levels and the options (:class:`RefineSettings`).
    start : where the iterations start (:class:`RefineStart`); None: at ``x0, target0``.

    Returns
    -------
    RefineResult ; ``cost_start`` is the cost of the closed form (X, T as given, robot
    corrections optimised) under the final noise model, comparable with ``cost_end``.
    """
    refine_intrinsics, huber_sigmas = settings.refine_intrinsics, settings.huber_sigmas
    max_iterations, noise_rounds = settings.max_iterations, settings.noise_rounds
    pixel_sigma, robot_sigma_m, robot_sigma_rad = settings.pixel_sigma, settings.robot_sigma_m, settings.robot_sigma_rad
    estimate_noise, compare_start = settings.estimate_noise, settings.compare_start
    chain = _Chain(problem, refine_intrinsics)
    solver = _Solver(chain, huber_sigmas)
    n, ng = chain.n, chain.n_global
    sig_px, sig_t, sig_r = float(pixel_sigma), float(robot_sigma_m), float(robot_sigma_rad)
    kin0 = np.zeros(chain.n_kin)
    st = _State(np.array(x0, dtype=float), np.array(target0, dtype=float), np.zeros((n, 6)), chain.intr.copy(), kin0)
    res0 = chain.residuals(st.x, st.t, st.deltas, st.intr, st.kin)
    if start is not None:
        deltas = np.zeros((n, 6)) if start.robot_corrections is None else np.array(start.robot_corrections, float)
        kin = kin0 if start.kinematic_params is None else np.array(start.kinematic_params, float)
        if deltas.shape != (n, 6) or kin.shape != kin0.shape:
            raise ValueError(f"the start's robot corrections must be ({n}, 6) and its kinematic parameters "
                             f"({len(kin0)},), got {deltas.shape} and {kin.shape}")
        st = _State(np.array(start.x, dtype=float), np.array(start.target, dtype=float), deltas, chain.intr.copy(), kin)
    damping = 1e-3 if start is None else start.damping
    converged = noise_estimated = False
    noise_dof = float("nan")
    if estimate_noise:
        for _round in range(noise_rounds):
            prior_w = 1.0 / np.r_[np.full(3, sig_t), np.full(3, sig_r)] ** 2
            # these rounds only need to come close: the final solve below converges fully
            st, _, _ = solver.minimise(st, sig_px, prior_w, 5, damping=damping)
            damping = solver.damping  # the next round starts near this one's optimum: Gauss-Newton's steps
            new = _variance_components(solver, st, sig_px, prior_w)
            if new is None:
                break
            noise_estimated = True
            change = max(abs(np.log(new[0] / sig_px)), abs(np.log(new[1] / sig_t)), abs(np.log(new[2] / sig_r)))
            sig_px, sig_t, sig_r, noise_dof = new
            if change < 0.05:
                break
    prior_w = 1.0 / np.r_[np.full(3, sig_t), np.full(3, sig_r)] ** 2
    st, cost, converged = solver.minimise(st, sig_px, prior_w, max_iterations, damping=damping)
    # The closed form under the same noise model, its robot corrections optimised.
    cost_start = float("nan")
    if compare_start:
        st0 = _State(np.array(x0, dtype=float), np.array(target0, dtype=float), np.zeros((n, 6)), chain.intr.copy(),
                     kin0.copy())
        st0, cost_start, _ = solver.minimise(st0, sig_px, prior_w, 4, freeze_global=True)
    # Marginal covariance of the global parameters: the inverse of the Schur complement
    # of the undamped normal equations at the optimum.
    nm = solver.normal(st, sig_px, prior_w)
    dof = max(2 * len(nm.res) - (ng - chain.n_kin), 1)  # pixel residuals + prior terms - all parameters
    chi2 = float(2.0 * cost / dof)
    stated = _stated_covariance(nm, prior_w, chi2)
    if stated is None:  # singular where the data leave parameters open (an image's block too): no 1-sigma then
        sig = np.full(ng, np.nan)
        parts: list[Array | None] = [None, None, None]
        factor = k2_images = float("nan")
    else:
        cov_all, cov_robot, factor, k2_images = stated
        cov = covariance_in_destination_frames(cov_all, st.x, st.t)
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        # the intrinsics keep the chi-square's scaling: their 1-sigma is the focal check's yardstick
        sig[12:chain.kin_start] *= np.sqrt(max(chi2, 1.0) / factor)
        robot6 = covariance_in_destination_frames(cov_robot, st.x, st.t)[:6, :6]
        parts = [cov[:6, :6], robot6, cov[:6, :6] - robot6]
    k, d = chain.camera(st.intr)
    return RefineResult(
        x=st.x,
        target=st.t,
        camera_matrix=k,
        dist_coeffs=d,
        robot_corrections=st.deltas,
        x_sigma=sig[0:6],
        target_sigma=sig[6:12],
        cost_start=cost_start,
        cost_end=cost,
        pixel_rms_start=float(np.sqrt(np.mean(np.sum(res0**2, axis=1)))),
        pixel_rms_end=float(np.sqrt(np.mean(np.sum(nm.res**2, axis=1)))),
        chi2_reduced=chi2,
        converged=converged,
        pixel_sigma=sig_px,
        robot_sigma_m=sig_t,
        robot_sigma_rad=sig_r,
        intrinsics_sigma=sig[12:chain.kin_start] if chain.refine_intrinsics else None,
        x_covariance=parts[0],
        x_covariance_robot=parts[1],
        x_covariance_corners=parts[2],
        variance_factor=factor,
        images_variance_factor=k2_images,
        kinematic_params=st.kin.copy() if chain.n_kin else None,
        kinematic_sigma=sig[chain.kin_start:] if chain.n_kin else None,
        noise_estimated=noise_estimated,
        robot_noise_dof=noise_dof,
    )


def _stated_covariance(nm: _Normal, prior_w: Array, chi2: float) -> tuple[Array, Array, float, float] | None:
    """The stated covariance of the global parameters, its robot part and its variance factors.

    See the module docstring: ``S^-1`` scaled by ``max(1, chi2, k2_images)``, k2_images
    from the cluster-robust covariance with the images as clusters (CR1: N/(N-1)).

    Returns
    -------
    (G, G) covariance, (G, G) its part from the robot priors (both as right
    perturbations), the variance factor applied, k2_images; None when S or an image's
    block is singular.
    """
    try:
        v_inv = np.linalg.inv(nm.v)
        wv = nm.w @ v_inv  # (N, G, 6)
        s_inv = np.linalg.inv(nm.u - np.einsum("nij,nkj->ik", wv, nm.w))
    except np.linalg.LinAlgError:
        return None
    n = len(nm.v)
    scores = nm.bg_images - np.einsum("nij,nj->ni", wv, nm.bl)  # (N, G) reduced scores s_i
    scores = scores - scores.mean(axis=0)  # they sum to 0 at the optimum; not after a few iterations
    meat = scores.T @ scores * (n / max(n - 1, 1))
    sandwich = s_inv @ meat @ s_inv
    try:
        k2_images = float(np.trace(np.linalg.solve(s_inv[:6, :6], sandwich[:6, :6])) / 6.0)
    except np.linalg.LinAlgError:
        k2_images = float("nan")
    factor = max(1.0, chi2, k2_images if np.isfinite(k2_images) else 1.0)
    robot_info = np.einsum("nij,j,nkj->ik", wv, prior_w, wv)  # sum_i W_i V_i^-1 P V_i^-1 W_i^T
    return s_inv * factor, s_inv @ robot_info @ s_inv * factor, factor, k2_images


def covariance_in_destination_frames(cov: Array, x: Array, target: Array) -> Array:
    """The covariance of the global parameters with the translations in their destination frames.

    The right perturbations ``X @ exp(d)`` move X's translation by ``R_X @ d_t`` (and T's
    by ``R_T @ d_t``): their covariance blocks are rotated into the frames the translation
    vectors are written in; the rotations stay about the source frames' axes.

    Parameters
    ----------
    cov : (G, G) covariance of (dX (6), dT (6)[, intrinsics]) as right perturbations.
    x, target : (4, 4) the hand-eye transform and ``target2world`` it was computed at.

    Returns
    -------
    (G, G) the same covariance, translations of X and T in their destination frames.
    """
    to_dest = np.eye(len(cov))
    to_dest[0:3, 0:3] = np.asarray(x, dtype=float)[:3, :3]
    to_dest[6:9, 6:9] = np.asarray(target, dtype=float)[:3, :3]
    return to_dest @ cov @ to_dest.T


def image_information(
    problem: RefineProblem, x: Array, target: Array, pixel_sigma: float, robot_sigma_m: float, robot_sigma_rad: float
) -> Array:
    """What each image adds to the information on (X, T), its robot pose correction eliminated.

    The normal matrix of :func:`refine_chain` (intrinsics fixed) at ``(x, target)`` with
    zero robot corrections and unit Huber weights, split by image: image i's block of the
    Schur complement ``S_i = U_i - W_i V_i^-1 W_i^T``, where ``U_i`` is its corners'
    information on the 12 global parameters, ``V_i`` the 6x6 block of its own correction
    (prior included) and ``W_i`` the cross block. The correction is per image, so the
    reduced information of a set of images is the sum of theirs, and the marginal
    covariance of (X, T) from that set is ``inv(sum S_i)``: the covariance
    :func:`refine_chain` states, without its chi-square scaling, for data at ``(x, target)``
    (pass it through :func:`covariance_in_destination_frames` for the frames of
    ``RefineResult.x_sigma``). Only the geometry of the image points matters, not their
    residuals.

    Parameters
    ----------
    problem : the images (their ``image_points`` are not used but must have the right shapes).
    x, target : (4, 4) the hand-eye transform and ``target2world``.
    pixel_sigma : per-coordinate corner noise, pixels.
    robot_sigma_m, robot_sigma_rad : per-axis robot pose noise in the TCP frame.

    Returns
    -------
    (N, 12, 12) per image, over (dX (6), dT (6)) as right perturbations; (N, 12 + P, 12 + P)
    over (dX, dT, p) when the problem has ``kinematic_jacobians`` (N, 6, P), without their
    prior (``kinematic_prior_sigma`` is not used: the prior is added once, not per image).
    """
    prior_w = 1.0 / np.r_[np.full(3, float(robot_sigma_m)), np.full(3, float(robot_sigma_rad))] ** 2
    scale = problem.image_noise_scale
    kin = None if problem.kinematic_jacobians is None else np.asarray(problem.kinematic_jacobians, dtype=float)
    n_kin = 0 if kin is None else kin.shape[2]
    out = np.empty((len(problem.object_points), 12 + n_kin, 12 + n_kin))
    for i in range(len(out)):
        one = RefineProblem(problem.setup, np.asarray(problem.gripper2base)[i : i + 1], [problem.object_points[i]],
                            [problem.image_points[i]], problem.camera_matrix, problem.dist_coeffs,
                            None if scale is None else np.asarray(scale)[i : i + 1],
                            kinematic_jacobians=None if kin is None else kin[i : i + 1],
                            kinematic_prior_sigma=None if kin is None else np.ones(n_kin))
        solver = _Solver(_Chain(one, False), huber_sigmas=np.inf)
        st = _State(np.asarray(x, dtype=float), np.asarray(target, dtype=float), np.zeros((1, 6)), solver.chain.intr,
                    np.zeros(n_kin))
        nm = solver.normal(st, float(pixel_sigma), prior_w)
        out[i] = nm.u - nm.w[0] @ np.linalg.solve(nm.v[0], nm.w[0].T)
        out[i, 12:, 12:] -= np.eye(n_kin)  # the unit prior normal() added
    return out


def _variance_components(
    solver: _Solver, st: _State, pixel_sigma: float, prior_w: Array
) -> tuple[float, float, float, float] | None:
    """New (pixel, robot translation, robot rotation) sigmas by variance component estimation,
    and the smaller of the two robot groups' redundancies (their degrees of freedom).

    For each group k of observations, sigma_k^2 <- (weighted squared residuals of k) /
    r_k, where the redundancy r_k = m_k - tr(P_k J_k N^-1 J_k^T) and the r_k add up to
    (observations - parameters). The robot groups' redundancy comes from the diagonal
    of the per-image blocks of N^-1, the pixels take the rest.
    """
    chain = solver.chain
    n = chain.n
    nm = solver.normal(st, pixel_sigma, prior_w)
    try:  # singular where the data leave parameters open (an image's block too): no estimate
        v_inv = np.linalg.inv(nm.v)
        s_mat = nm.u - np.einsum("nij,nkj->ik", nm.w @ v_inv, nm.w)
        s_inv = np.linalg.inv(s_mat)
    except np.linalg.LinAlgError:
        return None
    vw = v_inv @ np.swapaxes(nm.w, 1, 2)  # (n, 6, G)
    ninv_ll = v_inv + vw @ s_inv @ np.swapaxes(vw, 1, 2)  # per-image blocks of N^-1
    diag = np.diagonal(ninv_ll, axis1=1, axis2=2) * prior_w  # (n, 6)
    red_t = 3 * n - float(diag[:, :3].sum())
    red_r = 3 * n - float(diag[:, 3:].sum())
    m_pix = 2 * len(nm.res)
    red_pix = (m_pix + 6 * n) - (chain.n_global + 6 * n) - red_t - red_r
    if chain.kin_prior_w is not None:  # the kinematic priors: P observations, their redundancy
        kin = np.arange(chain.kin_start, chain.n_global)
        # P observations whose redundancy is P - tr(P_kin N^-1_kin): the pixels' grows by that trace
        red_pix += float(np.sum(np.diag(s_inv)[kin] * chain.kin_prior_w))
    if min(red_t, red_r) < 0.5 or red_pix < 1.0:
        return None
    pix_ss = float(np.sum(nm.huber_w * np.sum(nm.res**2, axis=1) / chain.corner_scale**2))
    sig_px = max(np.sqrt(pix_ss / red_pix), 0.01)
    sig_t = max(np.sqrt(float(np.sum(st.deltas[:, :3] ** 2)) / red_t), 1e-6)
    sig_r = max(np.sqrt(float(np.sum(st.deltas[:, 3:] ** 2)) / red_r), 1e-7)
    return sig_px, sig_t, sig_r, min(red_t, red_r)


#: Gauss-Newton iterations of the robot corrections (the rest fixed) before
#: :func:`leave_out_prediction` linearises.
CORRECTION_ITERATIONS = 2


@record
class CandidateModel:
    """A model whose held-out prediction :func:`leave_out_prediction` approximates.

    Attributes
    ----------
    refine_intrinsics : which intrinsics it refines, as ``RefineSettings.refine_intrinsics``.
    camera_matrix : (3, 3), dist_coeffs : (k,) its intrinsics where it does not refine
        them (the camera it predicts with), pixels.
    kinematics : it also estimates the problem's kinematic parameters p
        (``RefineProblem.kinematic_jacobians``), and predicts a held-out image through its
        robot pose corrected by ``J_i p`` (its own correction at its prior mean, 0).
    """

    refine_intrinsics: bool | str
    camera_matrix: Array
    dist_coeffs: Array
    kinematics: bool = False


def leave_out_prediction(
    problem: RefineProblem,
    x: Array,
    target: Array,
    settings: RefineSettings,
    folds: list[Indices],
    models: dict[str, CandidateModel],
    robot_corrections: Array | None = None,
) -> dict[str, Array | None]:
    """Approximate K-fold held-out prediction of several models, without solving a fold.

    Exact K-fold prediction refines each model on the images outside each fold, then
    predicts the fold's corners through their robot poses (no correction), the fold's
    X, target pose and intrinsics. Here one Gauss-Newton step stands for each of those
    refinements: the normal equations of :func:`refine_chain` are built once, at
    ``(x, target)`` with zero robot corrections and every intrinsic free, and split by
    image (each image's block of the Schur complement ``S_i = U_i - W_i V_i^-1 W_i^T``
    and its reduced score ``s_i = b_i - W_i V_i^-1 c_i``, its correction eliminated:
    leaving an image out removes exactly its terms). A model refines a subset of the
    global parameters and holds the other intrinsics at its own values; its fold
    estimate is the step ``sum_(i not in fold) S_i d = sum_(i not in fold) s_i``
    restricted to that subset. Near the full-data optimum of a model this is the
    classic one-Newton-step approximation of leave-out (exact for a quadratic cost);
    a model far from ``(x, target)`` (a lens model the camera file lacks) is predicted
    less accurately, but still far apart from the rest. The held-out corners are then
    projected exactly (not linearised) with the fold's estimate.

    Parameters
    ----------
    problem : the images; its ``camera_matrix`` and ``dist_coeffs`` are the
        linearisation point of the intrinsics (those ``x``, ``target`` were solved with).
        Its kinematic parameters, if any, are among the parameters only of the models
        with ``kinematics`` (the others predict through the poses as given); the
        linearisation point has them at 0.
    x, target : (4, 4) the hand-eye transform and ``target2world``, the solve on all images.
    settings : the noise levels (``pixel_sigma``, ``robot_sigma_m``, ``robot_sigma_rad``,
        fixed) and ``huber_sigmas``; the rest is not used.
    folds : each fold's image indices into ``problem`` (the images it holds out).
    models : name -> :class:`CandidateModel`.

    Returns
    -------
    name -> (N,) per image, the summed squared corner error (px^2) as predicted by the
    fold that held it out (images in no fold: 0); None for a model whose reduced normal
    equations are singular on a fold (the data leave its parameters open).
    """
    prior_w = 1.0 / np.r_[np.full(3, settings.robot_sigma_m), np.full(3, settings.robot_sigma_rad)] ** 2
    if not any(model.kinematics for model in models.values()):  # the models hold the poses
        problem = replace(problem, kinematic_jacobians=None, kinematic_prior_sigma=None)
    n = len(problem.object_points)
    st = _State(np.asarray(x, dtype=float), np.asarray(target, dtype=float), np.zeros((n, 6)), np.zeros(0))
    if robot_corrections is not None:
        st.deltas = np.array(robot_corrections, dtype=float).reshape(n, 6)
    else:  # the robot corrections at (x, target): the Huber weights are those of the optimum
        fixed = _Solver(_Chain(problem, False), settings.huber_sigmas)
        st.intr = fixed.chain.intr.copy()
        st, _, _ = fixed.minimise(st, settings.pixel_sigma, prior_w, CORRECTION_ITERATIONS, freeze_global=True)
    chain = _Chain(problem, "all")
    solver = _Solver(chain, settings.huber_sigmas)
    st = _State(st.x, st.t, st.deltas, chain.intr.copy(), np.zeros(chain.n_kin))
    nm = solver.normal(st, settings.pixel_sigma, prior_w, by_image=True)
    assert nm.u_images is not None
    wv = nm.w @ np.linalg.inv(nm.v)  # (N, G, 6)
    s_images = nm.u_images - wv @ np.swapaxes(nm.w, 1, 2)  # (N, G, G)
    b_images = nm.bg_images - np.einsum("nij,nj->ni", wv, nm.bl)  # (N, G)
    # terms of no image (none yet; a prior on X or T) stay in every fold
    s_all = s_images.sum(axis=0) + (nm.u - nm.u_images.sum(axis=0))
    b_all = b_images.sum(axis=0) + (nm.bg - nm.bg_images.sum(axis=0))
    n_intr = len(chain.intr)
    out: dict[str, Array | None] = {}
    for name, model in models.items():
        own = _intrinsics_vector(np.asarray(model.camera_matrix, dtype=float),
                                 np.asarray(model.dist_coeffs, dtype=float).ravel())
        if len(own) > n_intr:
            raise ValueError(f"model {name!r} has {len(own) - 4} distortion coefficients, the problem {n_intr - 4}")
        # its held intrinsics, from the linearisation point
        offset = np.r_[own, np.zeros(n_intr - len(own))] - chain.intr
        free = _free_intrinsics(_intrinsics_mode(model.refine_intrinsics), n_intr)
        held = complement(n_intr, free)
        sel = np.r_[np.arange(12), 12 + np.asarray(free, dtype=int)]
        if model.kinematics:
            sel = np.r_[sel, np.arange(chain.kin_start, chain.n_global)]
        sq = np.zeros(chain.n)
        try:
            for test in folds:
                s_mat = s_all - s_images[test].sum(axis=0)
                rhs = b_all - b_images[test].sum(axis=0) - s_mat[:, 12 + held] @ offset[held]
                d = np.zeros(chain.n_global)
                d[sel] = np.linalg.solve(s_mat[np.ix_(sel, sel)], rhs[sel])
                d[12 + held] = offset[held]
                sq += _held_out_squared_error(chain, _perturb(st.x, d[0:6]), _perturb(st.t, d[6:12]),
                                              chain.intr + d[12:chain.kin_start], np.asarray(test),
                                              d[chain.kin_start:] if model.kinematics else None)
        except np.linalg.LinAlgError:
            out[name] = None
            continue
        out[name] = sq
    return out


def held_out_squared_error(problem: RefineProblem, estimates: list[tuple[Indices, Array, Array]]) -> Array:
    """Per image, the summed squared corner error (px^2) of its prediction by a fold's estimate.

    Parameters
    ----------
    problem : the images and the intrinsics to predict with.
    estimates : per fold, (its held-out image indices, its (4, 4) hand-eye transform, its
        (4, 4) ``target2world``); each held-out image is predicted through its reported
        robot pose (no correction), as in :func:`leave_out_prediction`.

    Returns
    -------
    (N,) px^2; 0 for images in no fold.
    """
    chain = _Chain(problem, False)
    sq = np.zeros(chain.n)
    for images, x, target in estimates:
        sq += _held_out_squared_error(chain, np.asarray(x, dtype=float), np.asarray(target, dtype=float), chain.intr,
                                      np.asarray(images))
    return sq


def _held_out_squared_error(chain: _Chain, x: Array, t: Array, intr: Array, images: Indices,
                            kin: Array | None = None) -> Array:
    """(N,) per image of ``images``, the summed squared corner error (px^2) through its reported
    robot pose (no correction; with ``kin`` (P,), corrected by ``J_i kin`` alone); 0 for the other images."""
    mask = index_mask(chain.n, images)[chain.img]  # the corners of those images
    pc, _, _ = chain.points_cam(x, t, chain.pose_corrections(np.zeros((chain.n, 6)), kin) if kin is not None else None,
                                mask)
    k, d = chain.camera(intr)
    err = project_camera_points(pc, k, d) - chain.uv[mask]
    return np.bincount(chain.img[mask], weights=np.sum(err**2, axis=1), minlength=chain.n).astype(float)
