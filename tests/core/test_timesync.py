"""handeye_cli.core.timesync on synthetic tracks (numpy only; the emulator recordings are in
tests/io/test_recordings.py). References: scipy's Slerp for interpolation, closed-form
speeds, and tracks built from a known hand-eye chain."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from handeye_cli.core.errors import DataError, SessionError, UsageError
from handeye_cli.core.geometry import invert_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.timesync import (
    PoseTrack,
    SpeedLimit,
    estimate_clock_offset,
    estimate_offset_stop_and_go,
    estimate_offset_video,
    interpolate_gripper2base,
    match_images_to_track,
    motion_near,
    still_runs,
    track_speeds,
)
from handeye_cli.io.session import session_image_times
from handeye_cli.io.timestamps import image_times_from_regex

from ..conftest import random_transform


def _track_from(fn, t0: float, t1: float, period: float = 0.008, with_speed: bool = False) -> PoseTrack:
    """Sample ``fn(t) -> (6,) pose rotvec`` at ``period``; speed by central difference if asked."""
    times = np.arange(t0, t1, period)
    poses = np.array([fn(t) for t in times])
    speed = None
    if with_speed:
        h = 1e-5
        speed = []
        for t in times:
            a, b = transform_from_pose_rotvec(fn(t - h)), transform_from_pose_rotvec(fn(t + h))
            omega = Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec() / (2 * h)  # base frame
            speed.append(np.r_[(b[:3, 3] - a[:3, 3]) / (2 * h), omega])
        speed = np.array(speed)
    return PoseTrack(times, transform_from_pose_rotvec(poses), speed, np.arange(2, len(times) + 2))


def _one_move(t):
    """Still at x = 0.4 m until 1 s, then 50 mm/s along x for 1 s, then still."""
    return np.r_[0.4 + 0.05 * np.clip(t - 1.0, 0.0, 1.0), 0.0, 0.3, 0.0, 3.0, 0.0]


# ----------------------------------------------------------------- interpolation


def test_interpolation_is_linear_in_translation_and_slerp_in_rotation(rng):
    times = np.array([0.0, 0.5, 1.1, 2.0, 2.2])
    g2b = np.array([random_transform(rng) for _ in times])
    track = PoseTrack(times, g2b)
    query = np.r_[times, rng.uniform(0.0, 2.2, 50)]
    out, inside, _ = interpolate_gripper2base(track, query)
    assert inside.all()
    reference = Slerp(times, Rotation.from_matrix(g2b[:, :3, :3]))(query).as_matrix()
    np.testing.assert_allclose(out[:, :3, :3], reference, atol=1e-12)
    for axis in range(3):
        np.testing.assert_allclose(out[:, axis, 3], np.interp(query, times, g2b[:, axis, 3]), atol=1e-15)
    np.testing.assert_allclose(out[:5], g2b, atol=1e-12)  # at the samples: the samples
    out, inside, _ = interpolate_gripper2base(track, [-0.1, 2.3])
    assert not inside.any() and np.isnan(out).all()


def test_speeds_from_the_derivative_and_from_recorded_speed():
    v = np.array([0.1, -0.05, 0.02])  # m/s
    w = np.array([0.0, 0.3, 0.4])  # rad/s, constant axis
    def fn(t):
        return np.r_[v * t, w * t]

    for with_speed in (False, True):
        track = _track_from(fn, 0.0, 1.0, with_speed=with_speed)
        lin, ang = track_speeds(track)
        np.testing.assert_allclose(lin, np.linalg.norm(v), rtol=1e-6)
        np.testing.assert_allclose(ang, np.linalg.norm(w), rtol=1e-6)


def test_still_runs_and_motion_near():
    # still until 1 s, moves 1..2 s at 50 mm/s, still after; 8 ms samples
    fn = _one_move
    track = _track_from(fn, 0.0, 3.0)
    runs = still_runs(track, SpeedLimit())
    assert runs.shape == (2, 2)
    assert runs[0, 0] == 0.0 and 0.98 < runs[0, 1] <= 1.0
    assert 2.0 <= runs[1, 0] < 2.02 and runs[1, 1] == pytest.approx(track.times_s[-1])
    lin, _ = motion_near(track, [0.5, 0.99, 1.5, 2.5, 5.0], window_s=0.02)
    np.testing.assert_allclose(lin[[0, 3]], 0.0, atol=1e-12)
    assert lin[1] == pytest.approx(0.05) and lin[2] == pytest.approx(0.05)  # 0.99: the move is within 20 ms
    assert np.isnan(lin[4])


# ---------------------------------------------------------------------- matching


def test_images_in_motion_outside_or_in_gaps_are_left_out_and_named():
    fn = _one_move
    full = _track_from(fn, 0.0, 4.0)
    # two long gaps: one while still (same pose on both sides: bridged), one across the move
    t = full.times_s
    keep = ~(((t > 0.3) & (t < 0.7)) | ((t > 1.2) & (t < 1.6)))
    track = PoseTrack(t[keep], full.gripper2base[keep], None, full.lines[keep])
    names = ["still.png", "bridged.png", "moving.png", "gap.png", "late.png", "none.png", "after.png"]
    times = np.array([0.2, 0.5, 1.8, 1.4, 9.0, np.nan, 3.0]) - 100.0
    match = match_images_to_track(track, names, times, offset_s=100.0)
    assert match.names == ["still.png", "bridged.png", "after.png"]
    np.testing.assert_allclose(match.robot_times_s, [0.2, 0.5, 3.0])
    assert transform_difference(match.gripper2base[2], transform_from_pose_rotvec(fn(3.0)))[0] < 1e-12
    assert "taken while the arm moved (50.0 mm/s" in match.skipped["moving.png"]
    assert "gap of the recording" in match.skipped["gap.png"]
    assert "outside the recording" in match.skipped["late.png"]
    assert match.skipped["none.png"] == "no capture time"
    assert match.lines[0] == 2 + round(0.2 / 0.008)  # nearest sample's line
    # no limit: the moving image gets its interpolated pose
    free = match_images_to_track(track, names, times, 100.0, SpeedLimit(math.inf, math.inf))
    assert "moving.png" in free.names


# ------------------------------------------------------------- offset estimation


def _chain(rng):
    """A hand-eye chain: cam2gripper, target2base (eye-in-hand)."""
    return random_transform(rng, 0.5, 0.1), random_transform(rng, 1.0, 0.5)


def _target2cam(g2b, cam2gripper, target2base, rng=None, noise_rad=0.0):
    out = invert_transform(cam2gripper) @ invert_transform(g2b) @ target2base
    if rng is not None and noise_rad:
        out = out @ transform_from_pose_rotvec(np.r_[np.zeros(3), rng.normal(scale=noise_rad, size=3)])
    return out


def _wobble(rng):
    """A smooth motion with varying rotation speed (sums of sines with random phases)."""
    freq = rng.uniform(0.15, 0.6, (6, 3))
    phase = rng.uniform(0, 2 * np.pi, (6, 3))
    amp = np.r_[[0.08] * 3, [0.5] * 3]
    base = np.r_[0.4, 0.0, 0.3, 0.0, 2.5, 0.0]

    def fn(t):
        return base + amp * np.sin(2 * np.pi * freq[:, 0] * t + phase[:, 0]) * np.cos(freq[:, 1] * t + phase[:, 1])

    return fn


@pytest.mark.parametrize("with_speed", [False, True])
def test_video_offset_recovered_within_one_sample_period(rng, with_speed):
    fn = _wobble(rng)
    track = _track_from(fn, 50.0, 80.0, with_speed=with_speed)  # controller clock, 125 Hz
    cam2gripper, target2base = _chain(rng)
    true_offset = 51.2345 - 1_700_000_000.0  # host clock -> controller clock
    t_ctrl = np.arange(55.0, 75.0, 1 / 30.0)
    t2c = np.array([_target2cam(transform_from_pose_rotvec(fn(t)), cam2gripper, target2base, rng, 3e-4)
                    for t in t_ctrl])
    estimate = estimate_offset_video(track, t_ctrl - true_offset, t2c)
    error = estimate.offset_s - true_offset
    # one sample period is 8 ms; 0.02 deg PnP noise at 30 fps leaves ~1 ms in practice
    assert abs(error) < track.period_s, estimate
    assert estimate.low_s <= true_offset <= estimate.high_s  # the reported 3 sigma range
    assert estimate.high_s - estimate.low_s < 0.5 * track.period_s
    assert estimate.confidence > 0.5 and estimate.method == "video"
    assert estimate_clock_offset(track, t_ctrl - true_offset, t2c).method == "video"


def _stations(rng, n):
    poses = []
    for _ in range(n):
        poses.append(np.r_[rng.uniform(0.3, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(0.2, 0.5),
                           Rotation.random(random_state=int(rng.integers(1 << 30))).as_rotvec() * 0.3
                           + np.r_[0, 3.0, 0]])
    return np.array(poses)


def _stop_and_go(stations, dwell_s, move_s):
    """Pose function of a stop-and-go trajectory (cubic profile), dwell intervals."""
    starts = [k * (dwell_s + move_s) for k in range(len(stations))]
    g = transform_from_pose_rotvec(stations)

    def fn(tau):
        k = min(max(int(tau // (dwell_s + move_s)), 0), len(stations) - 1)
        u = (tau - starts[k] - dwell_s) / move_s
        if u <= 0 or k == len(stations) - 1:
            return stations[k]
        u = min(u, 1.0)
        s = u * u * (3 - 2 * u)
        rel = Rotation.from_matrix(g[k, :3, :3].T @ g[k + 1, :3, :3]).as_rotvec()
        rot = g[k, :3, :3] @ Rotation.from_rotvec(rel * s).as_matrix()
        position = stations[k, :3] + s * (stations[k + 1, :3] - stations[k, :3])
        return np.r_[position, Rotation.from_matrix(rot).as_rotvec()]

    return fn, [(s, s + dwell_s) for s in starts], starts[-1] + dwell_s


def test_stop_and_go_offset_range_holds_the_truth_and_congruence_picks_the_station(rng):
    # equal dwells and moves: shifting every image by one station also puts all of them in
    # still periods; only the screw congruence of the motions tells the right one
    stations = _stations(rng, 10)
    fn, dwells, duration = _stop_and_go(stations, dwell_s=1.0, move_s=0.8)
    track = _track_from(fn, 0.0, duration)
    cam2gripper, target2base = _chain(rng)
    k_img = np.arange(1, 9)  # images at stations 1..8: stations 0 and 9 have none
    t_ctrl = np.array([dwells[k][0] + rng.uniform(0.35, 0.65) for k in k_img])
    t2c = np.array([_target2cam(transform_from_pose_rotvec(stations[k]), cam2gripper, target2base, rng, 3e-4)
                    for k in k_img])
    true_offset = -1_718_000_000.0
    estimate = estimate_offset_stop_and_go(track, t_ctrl - true_offset, t2c)
    assert estimate.low_s <= true_offset <= estimate.high_s, estimate
    # the range is the slack of the tightest image: less than one dwell
    assert estimate.high_s - estimate.low_s < 1.0
    assert estimate.confidence > 0.9 and estimate.residual < 0.1  # degrees
    assert "8 of 8 images" in estimate.detail
    # one station earlier or later also puts every image in a still period: time alone is ambiguous
    names = [f"{k}.png" for k in k_img]
    for shift in (-1.8, 1.8):
        assert not match_images_to_track(track, names, t_ctrl - true_offset, true_offset + shift).skipped


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_stop_and_go_with_an_image_taken_while_moving(rng, setup):
    stations = _stations(rng, 7)
    fn, dwells, duration = _stop_and_go(stations, dwell_s=0.9, move_s=0.7)
    track = _track_from(fn, 0.0, duration, with_speed=True)
    x, world = _chain(rng)
    t_ctrl = [dwells[k][0] + 0.45 for k in range(7)]
    t_ctrl[3] = dwells[3][1] + 0.35  # in the middle of the move after station 3
    t_ctrl = np.array(t_ctrl)
    if setup == "eye-in-hand":  # x = cam2gripper, world = target2base
        t2c = np.array([_target2cam(transform_from_pose_rotvec(fn(t)), x, world) for t in t_ctrl])
    else:  # x = cam2base, world = target2gripper: target2cam = inv(cam2base) gripper2base target2gripper
        t2c = np.array([invert_transform(x) @ transform_from_pose_rotvec(fn(t)) @ world for t in t_ctrl])
    estimate = estimate_offset_stop_and_go(track, t_ctrl + 3.0, t2c)
    assert estimate.low_s <= -3.0 <= estimate.high_s
    assert estimate.images_used == 6
    names = [f"{k}.png" for k in range(7)]
    match = match_images_to_track(track, names, t_ctrl + 3.0, estimate.offset_s)
    assert list(match.skipped) == ["3.png"]


def test_stop_and_go_without_still_periods_or_images_is_refused(rng):
    fn = _wobble(rng)
    track = _track_from(fn, 0.0, 10.0)
    with pytest.raises(DataError, match="no still period"):
        estimate_offset_stop_and_go(track, [1.0, 2.0, 3.0], np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(DataError, match="at least 3"):
        estimate_offset_stop_and_go(track, [1.0, 2.0], np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(DataError, match="at least 10"):
        estimate_offset_video(track, np.arange(5) * 0.03, np.tile(np.eye(4), (5, 1, 1)))


# --------------------------------------------------------------------- image times


def test_image_times_from_file_names():
    names = ["frame_12.5.png", "frame_13.25.png", "img_2024-05-01T12-30-05.250.png", "calib.png"]
    times, unmatched = image_times_from_regex(names, r"frame_(?P<t>[0-9.]+)\.png")
    assert unmatched == ["img_2024-05-01T12-30-05.250.png", "calib.png"]
    np.testing.assert_allclose(times[:2], [12.5, 13.25])
    times, _ = image_times_from_regex(names, r"img_(?P<t>[0-9T:\-.]+)\.png")
    assert times[2] == pytest.approx(1714566605.25)
    with pytest.raises(UsageError, match="no named group t"):
        image_times_from_regex(names, r"frame_([0-9.]+)")
    with pytest.raises(UsageError, match="not a valid regular expression"):
        image_times_from_regex(names, r"frame_(?P<t>[0-9.+")
    with pytest.raises(UsageError, match="matches none of the 4"):
        image_times_from_regex(names, r"shot_(?P<t>\d+)")
    with pytest.raises(UsageError, match=r"image frame_12.5.png: .*matched t='frame'"):
        image_times_from_regex(names, r"(?P<t>frame)_")


def test_session_times_in_every_form():
    names = ["a.png", "b.png", "c.png"]
    mapping = {"clock_offset_s": -5.0, "images": {"a.png": {"controller_time_s": 10.0, "host_time_s": 15.0},
                                                  "b.png": {"host_time": "2024-05-01T12:30:05Z"}}}
    st = session_image_times(mapping, names, "s.yaml")
    assert st.clock_offset_s == -5.0
    np.testing.assert_array_equal(st.controller_s[:1], [10.0])
    assert np.isnan(st.controller_s[1:]).all()
    np.testing.assert_allclose(st.host_s[:2], [15.0, 1714566605.0])
    # what handeye capture writes: a samples list; yaml.safe_load turns bare ISO times into datetimes
    listed = {"samples": [{"image": "c.png", "controller_time": 3.5,
                           "host_time": dt.datetime(2024, 5, 1, 12, 30, 5)}]}
    st = session_image_times(listed, names, "s.yaml")
    assert st.controller_s[2] == 3.5 and st.host_s[2] == pytest.approx(1714566605.0)
    for bad, message in [({"images": [1, 2]}, r"s.yaml: images\[0\] must be a mapping"),
                         ({"images": {"a.png": {"controller_time": "soon"}}}, r"s.yaml: images.a.png.controller_time"),
                         ({"images": "x"}, "images must be a mapping by file name or a list"),
                         ({"clock_offset_s": True}, "clock_offset_s must be a time")]:
        with pytest.raises(SessionError, match=message):
            session_image_times(bad, names, "s.yaml")


def test_pose_track_checks_its_input():
    with pytest.raises(ValueError, match="strictly increasing"):
        PoseTrack(np.array([0.0, 0.0, 1.0]), np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(ValueError, match=r"shape \(3, 4, 4\)"):
        PoseTrack(np.array([0.0, 0.5, 1.0]), np.tile(np.eye(4), (2, 1, 1)))
