"""Matching robot poses to images by time (numpy only).

A robot log (an RTDE recording, a pose log with a time column) is a *track*: poses
``gripper2base`` at times ``times_s`` on the robot's clock (UR: seconds since the
controller started). Images carry capture times on their own clock (the capture host's,
or whatever a file name says). The two are related by one constant **clock offset**::

    t_robot = t_image + offset_s

What this module does:

* :func:`interpolate_gripper2base`: the pose at any time inside the track, linear in
  translation and slerp (shortest arc) in rotation between the two samples around it.
* :func:`track_speeds`, :func:`still_runs`, :func:`motion_near`: how fast the TCP moves
  (from the recorded ``actual_TCP_speed`` when there is one, else from the pose
  derivative) and where it stands still.
* :func:`estimate_offset_video` (video-rate sequences): the offset that best aligns
  the camera's rotation speed (from consecutive board poses ``target2cam``) with the
  robot's, as the ETH hand-eye toolbox does with angular-velocity norms.
* :func:`estimate_offset_stop_and_go` (one image per station): the offsets under which
  every image falls in a still period, and among them the ones whose motions are most
  screw-congruent (the rotation angle of a camera motion equals that of the matching
  robot motion, whatever the hand-eye transform: see
  :func:`handeye_cli.core.geometry.screw_parameters`).
* :func:`match_images_to_track`: one pose per image, images taken while the arm moved
  faster than a limit (or outside the recording, or in a gap of it) left out and named.

The image times come from file names (:mod:`handeye_cli.io.timestamps`) or session.yaml
(:func:`handeye_cli.io.session.session_image_times`).

The rotation angle of a relative motion is frame-invariant, so both estimators work for
eye-in-hand (the camera moves with the gripper) and eye-to-hand (the board does).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.errors import DataError, Metavar, UsageError, option
from handeye_cli.core.geometry import rotation_angle, rotation_from_rotvec, rotvec_from_rotation, stack_transforms
from handeye_cli.core.records import record
from handeye_cli.core.still import DEFAULT_WINDOW_S, SpeedLimit

Array = NDArray[np.float64]

#: A gap in the recording longer than this many sample periods is not interpolated across
#: unless the pose is the same on both sides (see :func:`untrusted_gaps`).
MAX_GAP_PERIODS = 10.0


@record
class PoseTrack:
    """Robot poses over time.

    Attributes
    ----------
    times_s : (M,) strictly increasing sample times on the robot's clock, seconds.
    gripper2base : (M, 4, 4) TCP pose in the robot base frame at each time, metres.
    tcp_speed : (M, 6) recorded TCP speed (UR ``actual_TCP_speed``: linear m/s and angular
        rad/s, base frame) or None; then speeds come from the pose derivative.
    lines : (M,) line (or record) number of each sample in its file, or None.
    """

    times_s: Array
    gripper2base: Array
    tcp_speed: Array | None = None
    lines: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        g = np.asarray(self.gripper2base, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise ValueError(f"Expected times_s with shape (M,), M >= 2, got {t.shape}")
        if g.shape != (len(t), 4, 4):
            raise ValueError(f"Expected gripper2base with shape ({len(t)}, 4, 4), got {g.shape}")
        if not np.all(np.diff(t) > 0):
            raise ValueError("times_s must be strictly increasing")
        if self.tcp_speed is not None and np.asarray(self.tcp_speed).shape != (len(t), 6):
            raise ValueError(f"Expected tcp_speed with shape ({len(t)}, 6), got {np.asarray(self.tcp_speed).shape}")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "gripper2base", g)

    @property
    def period_s(self) -> float:
        """Median sample period, seconds."""
        return float(np.median(np.diff(self.times_s)))

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.times_s[0]), float(self.times_s[-1])

    def line_of(self, k: int) -> int | None:
        return None if self.lines is None else int(self.lines[k])


def _relative_rotvecs(rotations: Array) -> Array:
    """Rotation vectors (M-1, 3) of ``R_k^T R_{k+1}`` (the motion in the k-th frame)."""
    rel = np.einsum("kji,kjl->kil", rotations[:-1], rotations[1:])
    return np.asarray(rotvec_from_rotation(rel)).reshape(-1, 3)


def track_speeds(track: PoseTrack) -> tuple[Array, Array]:
    """Linear (m/s) and angular (rad/s) TCP speed at every sample, (M,) each.

    From the recorded ``tcp_speed`` when there is one; else from the pose derivative: the
    larger of the speeds over the intervals before and after each sample (a sample where
    the arm starts or stops moving counts as moving).
    """
    if track.tcp_speed is not None:
        v = np.asarray(track.tcp_speed, dtype=float)
        return np.linalg.norm(v[:, :3], axis=1), np.linalg.norm(v[:, 3:], axis=1)
    dt = np.diff(track.times_s)
    lin_int = np.linalg.norm(np.diff(track.gripper2base[:, :3, 3], axis=0), axis=1) / dt
    ang_int = np.linalg.norm(_relative_rotvecs(track.gripper2base[:, :3, :3]), axis=1) / dt
    lin = np.maximum(np.r_[lin_int[:1], lin_int], np.r_[lin_int, lin_int[-1:]])
    ang = np.maximum(np.r_[ang_int[:1], ang_int], np.r_[ang_int, ang_int[-1:]])
    return lin, ang


#: Across a long gap the TCP counts as having stood still when the poses on both sides
#: agree this closely (metres, radians): moving away and back to the same pose within a
#: gap is not plausible.
BRIDGE_TOLERANCE_M = 5e-5
BRIDGE_TOLERANCE_RAD = 5e-4


def untrusted_gaps(track: PoseTrack) -> NDArray[np.bool_]:
    """(M-1,) True for intervals longer than :data:`MAX_GAP_PERIODS` periods across which
    the pose changed (more than :data:`BRIDGE_TOLERANCE_M` / :data:`BRIDGE_TOLERANCE_RAD`):
    what the TCP did there is unknown. Long gaps with the same pose on both sides are
    taken as still."""
    long = np.diff(track.times_s) > MAX_GAP_PERIODS * track.period_s
    if not long.any():
        return long
    g = track.gripper2base
    moved = np.linalg.norm(np.diff(g[:, :3, 3], axis=0), axis=1) > BRIDGE_TOLERANCE_M
    turned = np.linalg.norm(_relative_rotvecs(g[:, :3, :3]), axis=1) > BRIDGE_TOLERANCE_RAD
    return long & (moved | turned)


def still_runs(track: PoseTrack, limit: SpeedLimit, speeds: tuple[Array, Array] | None = None) -> Array:
    """Maximal runs of consecutive samples where the TCP is within the speed limit.

    Returns
    -------
    runs : (R, 2) first and last sample time of each run (robot clock, seconds). A run
        never spans an :func:`untrusted_gaps` interval.
    """
    lin, ang = speeds if speeds is not None else track_speeds(track)
    still = (lin <= limit.linear_m_s) & (ang <= limit.angular_rad_s)
    t = track.times_s
    gap = np.r_[False, untrusted_gaps(track)]
    runs = []
    start = None
    for k in range(len(t)):
        if still[k] and start is not None and gap[k]:
            runs.append((t[start], t[k - 1]))
            start = k
        elif still[k] and start is None:
            start = k
        elif not still[k] and start is not None:
            runs.append((t[start], t[k - 1]))
            start = None
    if start is not None:
        runs.append((t[start], t[-1]))
    return np.asarray(runs, dtype=float).reshape(-1, 2)


def motion_near(
    track: PoseTrack, times_s: ArrayLike, window_s: float, speeds: tuple[Array, Array] | None = None
) -> tuple[Array, Array]:
    """Largest linear (m/s) and angular (rad/s) speed within ``window_s`` of each time.

    The samples bracketing ``t - window_s`` and ``t + window_s`` are included, so the
    answer covers every sample that influences the interpolated pose. Times outside the
    track give NaN.
    """
    lin, ang = speeds if speeds is not None else track_speeds(track)
    t = np.atleast_1d(np.asarray(times_s, dtype=float))
    ts = track.times_s
    lo = np.clip(np.searchsorted(ts, t - window_s, side="right") - 1, 0, len(ts) - 1)
    hi = np.clip(np.searchsorted(ts, t + window_s, side="left"), 0, len(ts) - 1)
    max_lin = np.full(len(t), np.nan)
    max_ang = np.full(len(t), np.nan)
    inside = (t >= ts[0]) & (t <= ts[-1])
    for k in np.flatnonzero(inside):
        max_lin[k] = lin[lo[k] : hi[k] + 1].max()
        max_ang[k] = ang[lo[k] : hi[k] + 1].max()
    return max_lin, max_ang


def interpolate_gripper2base(
    track: PoseTrack, times_s: ArrayLike
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int64]]:
    """The TCP pose at arbitrary times: linear in translation, slerp in rotation.

    Parameters
    ----------
    times_s : (K,) query times on the robot clock.

    Returns
    -------
    gripper2base : (K, 4, 4); NaN where a time is outside the track.
    inside : (K,) bool, the time is within ``[times_s[0], times_s[-1]]``.
    left : (K,) index of the sample at or before each time (clipped to [0, M-2]).
    """
    t = np.atleast_1d(np.asarray(times_s, dtype=float))
    ts = track.times_s
    inside = (t >= ts[0]) & (t <= ts[-1])
    left = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    frac = np.clip((t - ts[left]) / (ts[left + 1] - ts[left]), 0.0, 1.0)
    g0 = track.gripper2base[left]
    g1 = track.gripper2base[left + 1]
    rel = np.einsum("kji,kjl->kil", g0[:, :3, :3], g1[:, :3, :3])  # R0^T R1
    rv = np.asarray(rotvec_from_rotation(rel)).reshape(-1, 3)  # shortest arc, angle in [0, pi]
    step = np.asarray(rotation_from_rotvec(rv * frac[:, None])).reshape(-1, 3, 3)
    out = stack_transforms(g0[:, :3, :3] @ step, g0[:, :3, 3] + frac[:, None] * (g1[:, :3, 3] - g0[:, :3, 3]))
    out[~inside] = np.nan
    return out, inside, left


@record
class OffsetEstimate:
    """An estimated clock offset ``t_robot = t_image + offset_s``.

    Attributes
    ----------
    offset_s : the estimate, seconds.
    low_s, high_s : the range of offsets that fit equally well: within 3 sigma of the estimate
        (video), or every offset that keeps the images in their still periods (stop-and-go).
    confidence : 0..1; how much better the best offset fits than the best clearly
        different one (1 - cost_best / cost_other). Below 0.5 the estimate is doubtful.
    method : ``"video"`` or ``"stop-and-go"``.
    images_used : images that entered the estimate.
    residual : RMS disagreement at the estimate: rotation speed, deg/s (video), or
        rotation angle of the motions, deg (stop-and-go).
    detail : the evidence, one line for the user.
    """

    offset_s: float
    low_s: float
    high_s: float
    confidence: float
    method: str
    images_used: int
    residual: float
    detail: str


def _sorted_pairs(times: Array, target2cam: Array) -> tuple[Array, Array, Array]:
    """Consecutive image pairs of a video: (t0 (P,), t1 (P,), camera rotation speed rad/s (P,))."""
    order = np.argsort(times)
    t = times[order]
    rot = target2cam[order, :3, :3]
    dt = np.diff(t)
    positive = dt[dt > 0]
    if positive.size == 0:
        raise DataError("all images have the same time: cannot align clocks")
    ok = (dt > 0) & (dt <= 2.5 * np.median(positive))
    rel = np.einsum("kij,klj->kil", rot[1:], rot[:-1])  # R_{k+1} R_k^T: camera motion between frames
    angle = np.asarray(rotation_angle(rel))
    return t[:-1][ok], t[1:][ok], angle[ok] / dt[ok]


def _gap_count(track: PoseTrack) -> Array:
    """(M,) piecewise-linear count of untrusted gaps: it rises by 1 across each such interval."""
    return np.r_[0.0, np.cumsum(untrusted_gaps(track))]


def _exact_robot_speeds(track: PoseTrack, t0: Array, t1: Array) -> tuple[Array, NDArray[np.bool_]]:
    g0, in0, _ = interpolate_gripper2base(track, t0)
    g1, in1, _ = interpolate_gripper2base(track, t1)
    count = _gap_count(track)
    inside = in0 & in1 & (np.interp(t1, track.times_s, count) - np.interp(t0, track.times_s, count) <= 0)
    rel = np.einsum("kji,kjl->kil", g0[inside, :3, :3], g1[inside, :3, :3])
    speed = np.full(len(t0), np.nan)
    speed[inside] = np.asarray(rotation_angle(rel)) / (t1[inside] - t0[inside])
    return speed, inside


def _trimmed_cost(rob_speed: Array, inside: NDArray[np.bool_], cam_speed: Array, trim: int, min_pairs: int) -> Array:
    """(D,) per offset: the mean of the ``trim`` smallest squared differences of the robot's rotation
    speeds (D, P) from the camera's (P,), rad/s, over the pairs ``inside``; inf with fewer than ``min_pairs``."""
    sq = np.where(inside, (rob_speed - cam_speed[None, :]) ** 2, np.inf)
    sq.sort(axis=1)
    count = inside.sum(axis=1)
    k_trim = np.minimum(count, trim)
    csum = np.cumsum(np.where(np.isfinite(sq), sq, 0.0), axis=1)
    part = csum[np.arange(len(sq)), np.maximum(k_trim - 1, 0)] / np.maximum(k_trim, 1)
    return np.where(count >= min_pairs, part, np.inf)


def estimate_offset_video(track: PoseTrack, image_times_s: ArrayLike, target2cam: ArrayLike,
                          search_s: tuple[float, float] | None = None) -> OffsetEstimate:
    """Clock offset of a video-rate sequence from the rotation speeds of camera and robot.

    The camera's rotation speed between consecutive frames (angle of
    ``R_target2cam[k+1] R_target2cam[k]^T`` over the time between them) must equal the
    robot's over the same interval shifted by the offset. The offset minimises the
    (10 % trimmed) mean squared difference: first on a grid over every offset that keeps
    all frames inside the recording, using the integral of the robot's angular speed,
    then refined with exactly interpolated poses.

    Parameters
    ----------
    track : robot poses over time.
    image_times_s : (N,) image times on the image clock.
    target2cam : (N, 4, 4) board pose in each image (from PnP).
    search_s : (low, high) offsets to search; default: all that keep the frames inside.

    Returns
    -------
    OffsetEstimate (method ``"video"``, ``residual`` in deg/s).

    Raises
    ------
    DataError
        Too few frame pairs, or no offset keeps the frames inside the recording.
    """
    times_abs = np.asarray(image_times_s, dtype=float)
    t_ref = float(times_abs.min()) if times_abs.size else 0.0  # see estimate_offset_stop_and_go
    times = times_abs - t_ref
    t2c = np.asarray(target2cam, dtype=float)
    t0, t1, cam_speed = _sorted_pairs(times, t2c)
    if len(t0) < 10:
        raise DataError(f"only {len(t0)} pairs of consecutive images with a board pose: a video-rate offset estimate "
                        f"needs at least 10 (give {option('time_offset', Metavar('SECONDS'))})")
    ts = track.times_s
    span_img = t1.max() - t0.min()
    lo_full, hi_full = ts[0] - t0.min(), ts[-1] - t1.max()
    if search_s is not None:
        lo, hi = search_s[0] + t_ref, search_s[1] + t_ref
    elif hi_full >= lo_full:
        lo, hi = lo_full, hi_full
    else:  # frames span longer than the recording: allow half of them outside
        lo, hi = ts[0] - t0.min() - span_img / 2, ts[-1] - t1.max() + span_img / 2
    # the robot's rotation angle accumulated since the first sample, W(t) = int |omega| dt,
    # for the coarse search: W(t1 + d) - W(t0 + d) is its rotation between two frames
    if track.tcp_speed is None:  # from the poses: the angle of each interval's motion
        w_cum = np.r_[0.0, np.cumsum(np.linalg.norm(_relative_rotvecs(track.gripper2base[:, :3, :3]), axis=1))]
    else:  # from the recorded angular speed (trapezoid rule)
        _, ang = track_speeds(track)
        w_cum = np.r_[0.0, np.cumsum(0.5 * (ang[1:] + ang[:-1]) * np.diff(ts))]
    h = min(float(np.median(t1 - t0)), track.period_s) / 2
    n_steps = math.ceil((hi - lo) / h) + 1 if hi > lo else 1
    if n_steps > 20000:
        h = (hi - lo) / 20000
        n_steps = 20001
    grid = lo + h * np.arange(n_steps) if hi > lo else np.array([lo])
    cost = np.full(len(grid), np.inf)
    gap_count = _gap_count(track)
    min_pairs = max(10, int(0.5 * len(t0)))
    trim = max(1, int(0.9 * len(t0)))
    for start in range(0, len(grid), 256):
        d = grid[start : start + 256, None]
        a0, a1 = t0[None, :] + d, t1[None, :] + d
        inside = (a0 >= ts[0]) & (a1 <= ts[-1])
        inside &= np.interp(a1, ts, gap_count) - np.interp(a0, ts, gap_count) <= 0
        rob = (np.interp(a1, ts, w_cum) - np.interp(a0, ts, w_cum)) / (t1 - t0)[None, :]
        cost[start : start + len(d)] = _trimmed_cost(rob, inside, cam_speed, trim, min_pairs)
    if not np.isfinite(cost).any():
        raise DataError(f"the images span {span_img:.1f} s but no clock offset puts them inside the robot recording "
                        f"({ts[0]:.3f}..{ts[-1]:.3f} s): give {option('time_offset', Metavar('SECONDS'))}")
    best = int(np.argmin(cost))

    def exact_cost(offsets: Array) -> Array:
        """Trimmed mean squared speed difference with exactly interpolated robot poses, per offset."""
        d = np.asarray(offsets, dtype=float)[:, None]
        rob, inside = _exact_robot_speeds(track, (t0[None, :] + d).ravel(), (t1[None, :] + d).ravel())
        return _trimmed_cost(rob.reshape(len(d), -1), inside.reshape(len(d), -1), cam_speed, trim, min_pairs)

    centre, half = grid[best], 3 * h
    for _ in range(3):  # zoom: 3 h -> 0.3 h -> 0.03 h around the best
        fine = np.linspace(centre - half, centre + half, 41)
        fine_cost = exact_cost(fine)
        centre = float(fine[int(np.argmin(fine_cost))])
        half /= 10
    # range of equally good offsets: 3 sigma of the estimate. Near the minimum the cost
    # is a parabola c_min + a (d - d0)^2 (a Gauss-Newton view of the n residuals), so
    # sigma^2 = c_min / (n a); fitted on a local grid that the zoom above has centred.
    step = max(h / 40, 1e-6)
    local = centre + step * np.arange(-20, 21)
    local_cost = exact_cost(local)
    c_min = float(min(local_cost.min(), exact_cost(np.array([centre]))[0]))
    n_eff = min(len(t0), trim)
    finite = np.isfinite(local_cost)
    curvature = np.polyfit(local[finite] - centre, local_cost[finite], 2)[0] if finite.sum() >= 5 else 0.0
    if curvature > 0:
        half = 3.0 * math.sqrt(max(c_min, 1e-18) / (n_eff * curvature))
    else:  # flat: every offset of the local grid fits equally well
        half = 20 * step
    half = max(half, step / 2)
    low, high = centre - half, centre + half
    # confidence: against the best offset clearly away from this minimum (coarse curve)
    away = np.abs(grid - centre) > max(10 * h, 5 * (high - low), 0.25)
    c_other = float(cost[away].min()) if away.any() and np.isfinite(cost[away]).any() else math.inf
    c_best_coarse = float(cost[best])
    confidence = 1.0 - c_best_coarse / c_other if math.isfinite(c_other) and c_other > 0 else 1.0
    confidence = float(np.clip(confidence, 0.0, 1.0))
    residual = math.degrees(math.sqrt(c_min))
    centre, low, high = centre - t_ref, low - t_ref, high - t_ref
    return OffsetEstimate(offset_s=centre, low_s=low, high_s=high, confidence=confidence, method="video",
                          images_used=int(np.unique(np.r_[t0, t1]).size), residual=residual,
                          detail=f"aligned the camera's rotation speed ({len(t0)} frame pairs) with the robot's, "
                                 f"RMS difference {residual:.2f} deg/s")


#: An image is consistent with a station assignment when the median disagreement of the
#: rotation angles of its motions to the other images is within this (camera vs robot).
CONGRUENCE_TOLERANCE_RAD = math.radians(1.0)


@record
class _Candidate:
    """One assignment of images to still periods and the offsets that produce it."""

    consistent: int  # images whose motions agree with the others' (screw congruence)
    rms: float  # RMS disagreement of the rotation angles over all pairs, radians
    lo: float  # offsets (relative to the first image) keeping every covered image still
    hi: float
    count: int  # images in a still period
    assign: NDArray[np.int64]  # still period of each image, -1 for none


def _score_candidate(
    track: PoseTrack, times: Array, a: Array, b: Array, assign: NDArray[np.int64], cam_angle: Array
) -> _Candidate:
    mask = assign >= 0
    runs_of = assign[mask]
    lo = float(np.max(a[runs_of] - times[mask]))  # exact offsets keeping every covered image still
    hi = float(np.min(b[runs_of] - times[mask]))
    g, _, _ = interpolate_gripper2base(track, times[mask] + 0.5 * (lo + hi))
    rob_rel = np.einsum("iba,jbc->ijac", g[:, :3, :3], g[:, :3, :3])  # R_i^T R_j
    m = int(mask.sum())
    rob_angle = np.asarray(rotation_angle(rob_rel.reshape(-1, 3, 3))).reshape(m, m)
    residual = np.abs(cam_angle[np.ix_(mask, mask)] - rob_angle)
    iu = np.triu_indices(m, 1)
    rms = float(np.sqrt(np.mean(residual[iu] ** 2)))
    per_image = np.nanmedian(np.where(np.eye(m, dtype=bool), np.nan, residual), axis=1)
    consistent = int(np.sum(per_image <= CONGRUENCE_TOLERANCE_RAD))
    return _Candidate(consistent, rms, lo, hi, m, assign.copy())


def estimate_offset_stop_and_go(track: PoseTrack, image_times_s: ArrayLike, target2cam: ArrayLike,
                                limit: SpeedLimit | None = None, window_s: float = DEFAULT_WINDOW_S) -> OffsetEstimate:
    """Clock offset of a stop-and-go capture (one image per station).

    Every offset puts each image either inside a still period of the recording (the
    TCP within ``limit`` for ``window_s`` on both sides) or not. Sweeping the offset,
    the assignment of images to still periods changes only at interval ends, so the
    candidates are the offset intervals of constant assignment. They are ranked by screw
    congruence: for every pair of images the rotation angle of the camera motion
    (``R_target2cam[j] R_target2cam[i]^T``) must equal that of the robot motion between
    their stations. The winner has the most images whose motions agree with the others'
    (median disagreement within :data:`CONGRUENCE_TOLERANCE_RAD`), then the smallest RMS
    disagreement; so an image taken while moving costs one image, not the right offset.
    Inside the winning interval every offset fits equally well: its ends are the
    reported range, its middle the estimate. Confidence compares the winner with the
    best assignment that puts some image at a different station.

    Returns
    -------
    OffsetEstimate (method ``"stop-and-go"``, ``residual`` in degrees).

    Raises
    ------
    DataError
        No still period in the recording, or no offset puts 3 images in still periods.
    """
    limit = limit or SpeedLimit()
    times_abs = np.asarray(image_times_s, dtype=float)
    # work with offsets of image times relative to the first image: host clocks (Unix time)
    # against a controller clock give offsets of -1.7e9 s, where rounding would blur interval ends
    t_ref = float(times_abs.min()) if times_abs.size else 0.0
    times = times_abs - t_ref
    t2c = np.asarray(target2cam, dtype=float)
    n = len(times)
    if n < 3:
        raise DataError(f"{n} images with a board pose: estimating the clock offset needs at least 3")
    speeds = track_speeds(track)
    runs = still_runs(track, limit, speeds)
    a, b = runs[:, 0] + window_s, runs[:, 1] - window_s
    keep = b >= a
    a, b = a[keep], b[keep]
    if len(a) == 0:
        raise DataError(f"the robot recording has no still period (TCP within {limit.describe()} for {2 * window_s:g} "
                        f"s): is it a recording of the session? Give {option('time_offset', Metavar('SECONDS'))}")
    # offset intervals [a_k - t_i, b_k - t_i] for every image i and still period k
    ends = np.unique(np.concatenate([(a[None, :] - times[:, None]).ravel(), (b[None, :] - times[:, None]).ravel()]))
    probes = 0.5 * (ends[1:] + ends[:-1]) if len(ends) > 1 else ends  # one probe inside every elementary interval
    robot_t = times[None, :] + probes[:, None]  # (D, N)
    k = np.searchsorted(a, robot_t, side="right") - 1
    covered = (k >= 0) & (robot_t <= b[np.clip(k, 0, None)])
    assign = np.where(covered, k, -1)
    count = covered.sum(axis=1)
    best_count = int(count.max())
    if best_count < 3:
        raise DataError(f"no clock offset puts more than {best_count} of the {n} images in a still period of the "
                        f"recording: give {option('time_offset', Metavar('SECONDS'))}")
    cam_rel = np.einsum("iab,jcb->ijac", t2c[:, :3, :3], t2c[:, :3, :3])  # R_i R_j^T for all pairs
    cam_angle = np.asarray(rotation_angle(cam_rel.reshape(-1, 3, 3))).reshape(n, n)
    # group consecutive probes with the same assignment into candidates
    candidates: list[_Candidate] = []
    start = 0
    for d_idx in range(1, len(probes) + 1):
        if d_idx < len(probes) and np.array_equal(assign[d_idx], assign[start]):
            continue
        if count[start] >= max(3, best_count - 2):
            candidates.append(_score_candidate(track, times, a, b, assign[start], cam_angle))
        start = d_idx
    # most images whose motions agree with the others', then the smallest disagreement
    candidates.sort(key=lambda c: (-c.consistent, c.rms))
    best = candidates[0]

    def conflicts(c: _Candidate) -> bool:
        both = (c.assign >= 0) & (best.assign >= 0)
        return bool(np.any(c.assign[both] != best.assign[both]))

    # equally good: another station assignment as consistent and within the noise of the best
    tol = 1.5 * best.rms + math.radians(0.05)
    equal = [best] + [c for c in candidates[1:] if c.consistent == best.consistent and c.rms <= tol and conflicts(c)]
    low = min(c.lo for c in equal)
    high = max(c.hi for c in equal)
    others = [c.rms for c in candidates if conflicts(c) and all(c is not e for e in equal)]
    rms_other = min(others) if others else math.inf
    confidence = 1.0 - best.rms / rms_other if math.isfinite(rms_other) and rms_other > 0 else 1.0
    if len(equal) > 1:
        confidence = min(confidence, 0.5)
    estimate = (0.5 * (best.lo + best.hi) if len(equal) == 1 else 0.5 * (low + high)) - t_ref
    low, high = low - t_ref, high - t_ref
    rms_best, used = best.rms, best.count
    residual = math.degrees(rms_best)
    detail = (f"{used} of {n} images fall in still periods over the whole range, {best.consistent} of them "
              f"screw-congruent within {math.degrees(CONGRUENCE_TOLERANCE_RAD):g} deg "
              f"(congruence RMS {residual:.3f} deg)"
              + ("" if len(equal) == 1 else f"; {len(equal)} station assignments fit equally well"))
    return OffsetEstimate(offset_s=float(estimate), low_s=float(low), high_s=float(high),
                          confidence=float(np.clip(confidence, 0.0, 1.0)), method="stop-and-go", images_used=used,
                          residual=residual, detail=detail)


def looks_like_video(image_times_s: ArrayLike, min_images: int = 10, max_interval_s: float = 0.5) -> bool:
    """True for a dense sequence (>= 10 images, median interval <= 0.5 s): a video, not stop-and-go."""
    t = np.sort(np.asarray(image_times_s, dtype=float))
    return len(t) >= min_images and float(np.median(np.diff(t))) <= max_interval_s


def estimate_clock_offset(
    track: PoseTrack, image_times_s: ArrayLike, target2cam: ArrayLike, limit: SpeedLimit | None = None,
    window_s: float = DEFAULT_WINDOW_S, method: str = "auto"
) -> OffsetEstimate:
    """Estimate ``offset_s`` (``t_robot = t_image + offset_s``) from board and robot poses.

    ``method``: ``"video"``, ``"stop-and-go"`` or ``"auto"`` (video when
    :func:`looks_like_video`).
    """
    if method == "auto":
        method = "video" if looks_like_video(image_times_s) else "stop-and-go"
    if method == "video":
        return estimate_offset_video(track, image_times_s, target2cam)
    if method == "stop-and-go":
        return estimate_offset_stop_and_go(track, image_times_s, target2cam, limit, window_s)
    raise UsageError(f"offset method must be auto, video or stop-and-go, got {method!r}")


@record(frozen=False)
class MatchResult:
    """Robot poses at the images' times.

    Attributes
    ----------
    names : the images that got a pose, in the order given.
    gripper2base : (K, 4, 4) interpolated TCP pose at each of them.
    robot_times_s : (K,) their times on the robot clock.
    lines : K line numbers of the sample at or before each time (0 when unknown).
    skipped : image name -> why it got no pose.
    """

    names: list[str]
    gripper2base: Array
    robot_times_s: Array
    lines: list[int]
    skipped: dict[str, str] = field(default_factory=dict)


def match_images_to_track(track: PoseTrack, names: Sequence[str], image_times_s: ArrayLike, offset_s: float,
                          limit: SpeedLimit | None = None, window_s: float = DEFAULT_WINDOW_S) -> MatchResult:
    """Pose of each image at ``t_image + offset_s``; leave out what cannot be trusted.

    Left out (and named, with the reason): images without a time (NaN), outside the
    recording, inside a gap of the recording across which the arm moved
    (:func:`untrusted_gaps`), and
    images taken while the TCP moved faster than ``limit`` within ``window_s`` of their
    time (their pose is uncertain by the motion during the exposure).
    """
    limit = limit or SpeedLimit()
    t_img = np.asarray(image_times_s, dtype=float)
    t_rob = t_img + offset_s
    speeds = track_speeds(track)
    g2b, inside, left = interpolate_gripper2base(track, np.where(np.isfinite(t_rob), t_rob, track.times_s[0]))
    max_lin, max_ang = motion_near(track, np.where(np.isfinite(t_rob), t_rob, np.nan), window_s, speeds)
    ts = track.times_s
    gaps = untrusted_gaps(track)
    out_names, out_g, out_t, out_lines = [], [], [], []
    skipped: dict[str, str] = {}
    for k, name in enumerate(names):
        if not np.isfinite(t_rob[k]):
            skipped[name] = "no capture time"
            continue
        if not inside[k]:
            skipped[name] = (f"its time {t_rob[k]:.3f} s (robot clock) is outside the recording "
                             f"({ts[0]:.3f}..{ts[-1]:.3f} s)")
            continue
        if gaps[left[k]]:
            skipped[name] = (f"its time {t_rob[k]:.3f} s falls in a {ts[left[k] + 1] - ts[left[k]]:.3f} s gap of the "
                             f"recording ({ts[left[k]]:.3f}..{ts[left[k] + 1]:.3f} s) across which the arm moved")
            continue
        if max_lin[k] > limit.linear_m_s or max_ang[k] > limit.angular_rad_s:
            skipped[name] = (f"taken while the arm moved ({max_lin[k] * 1000:.1f} mm/s, {math.degrees(max_ang[k]):.2f} "
                             f"deg/s within {window_s * 1000:.0f} ms of {t_rob[k]:.3f} s on the robot clock; "
                             f"limit {limit.describe()}): its pose is uncertain by the motion during the exposure")
            continue
        out_names.append(name)
        out_g.append(g2b[k])
        out_t.append(t_rob[k])
        line = track.line_of(int(left[k]) + (1 if t_rob[k] - ts[left[k]] > ts[left[k] + 1] - t_rob[k] else 0))
        out_lines.append(line if line is not None else 0)
    return MatchResult(out_names, np.asarray(out_g).reshape(-1, 4, 4), np.asarray(out_t, dtype=float), out_lines,
                       skipped)
