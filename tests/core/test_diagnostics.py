import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handeye_cli.core import daniilidis, diagnostics
from handeye_cli.core.errors import SolveError
from handeye_cli.core.geometry import (
    invert_transform,
    mean_transform,
    pose_rotvec_from_transform,
    transform_from_pose_rotvec,
)
from handeye_cli.pipeline.observe import board_outer_corners
from handeye_cli.pipeline.solve import SolveOptions, solve_observations

from ..synthetic import synthetic


def test_planted_bad_poses_are_found_and_nothing_else(rng):
    for seed in range(6):
        syn = synthetic(np.random.default_rng(seed), "eye-in-hand", n=30, bad=2)
        found = diagnostics.find_bad_poses(syn.obs.hand2world, syn.obs.target2cam, board_outer_corners(syn.obs))
        assert sorted(np.flatnonzero(~found.inliers)) == syn.bad


def test_clean_data_lose_no_image():
    for seed in range(6):
        syn = synthetic(np.random.default_rng(50 + seed), "eye-to-hand", n=25)
        found = diagnostics.find_bad_poses(syn.obs.hand2world, syn.obs.target2cam, board_outer_corners(syn.obs))
        assert found.inliers.all()


def test_standardized_errors_are_the_geometric_mean_of_the_fitted_and_the_toggled_fit_errors():
    syn = synthetic(np.random.default_rng(3), "eye-to-hand", n=9, robot_mm=1.0, robot_deg=0.05)
    h, c, corners = syn.obs.hand2world, syn.obs.target2cam, board_outer_corners(syn.obs)
    inliers = np.ones(9, dtype=bool)
    inliers[[2, 6]] = False

    def fit(members):  # Daniilidis on the members' motions, the mean of their implied board poses
        a, b, _ = daniilidis.motions_from_poses(h[members], c[members])
        x = daniilidis.solve_ax_xb(a, b).x
        return x, mean_transform(h[members] @ x @ c[members])

    x, target = fit(inliers)
    err = diagnostics.board_corner_error_mm(h @ x @ c, target, corners)
    got = diagnostics.standardized_errors(h, c, corners, inliers, err)
    for i in range(9):
        toggled = inliers.copy()
        toggled[i] = not toggled[i]
        xi, ti = fit(toggled)  # an inlier held out, an image left out put in
        other = diagnostics.board_corner_error_mm(h[i:i + 1] @ xi @ c[i:i + 1], ti, corners)[0]
        assert got[i] == pytest.approx(np.sqrt(err[i] * other), rel=1e-9)
    # held out, an inlier looks worse than fitted; put in, an image left out looks better
    assert np.all(got[inliers] > err[inliers]) and np.all(got[~inliers] < err[~inliers])


@pytest.mark.slow  # 480 synthetic sessions
def test_few_images_with_a_large_robot_noise_lose_no_good_image_and_keep_finding_bad_ones():
    # Judged by their errors under a fit that included them, a few images' inliers looked
    # better than the images a first, noisy fit left out: 6-8 images with 2 mm of robot noise
    # lost 21 good images of 1680 over these seeds, 2 to 9 per configuration (before standardized_errors).
    dropped = caught = 0
    for setup in ("eye-in-hand", "eye-to-hand"):
        for n, mm, deg in ((6, 2.0, 0.05), (8, 2.0, 0.005)):
            for seed in range(60):
                syn = synthetic(np.random.default_rng(seed), setup, n=n, robot_mm=mm, robot_deg=deg)
                found = diagnostics.find_bad_poses(syn.obs.hand2world, syn.obs.target2cam, board_outer_corners(syn.obs))
                dropped += int((~found.inliers).sum())
                # one bad pose among poses ten times less noisy is still found
                syn = synthetic(np.random.default_rng(seed), setup, n=n, robot_mm=mm / 10, robot_deg=deg / 10, bad=1)
                found = diagnostics.find_bad_poses(syn.obs.hand2world, syn.obs.target2cam, board_outer_corners(syn.obs))
                caught += int(not found.inliers[syn.bad[0]])
    assert dropped <= 4  # measured: 2 of 1680
    assert caught >= 234  # of 240; measured 238 (the search before: 223)


@pytest.mark.slow  # a whole solve of a rendered session
def test_bad_poses_are_left_out_and_named_by_the_solve(rng):
    syn = synthetic(rng, "eye-in-hand", n=30, bad=2)
    res = solve_observations(syn.obs)
    names = [syn.obs.images[i] for i in syn.bad]
    assert sorted(res.outliers) == names
    assert all("bad pose" in res.images_skipped[n] for n in names)
    kept = solve_observations(syn.obs, SolveOptions(keep_all=True))
    assert not kept.outliers
    from handeye_cli.core.geometry import transform_difference

    assert transform_difference(res.transform, syn.truth_x)[0] < transform_difference(kept.transform, syn.truth_x)[0]


def readings(obs, pose_vectors=None):
    return diagnostics.check_conventions(obs.gripper2base, obs.target2cam, obs.setup, board_outer_corners(obs),
                                         pose_vectors)


def test_correct_data_raise_no_suspicion():
    for seed, setup in [(1, "eye-in-hand"), (2, "eye-to-hand")]:
        syn = synthetic(np.random.default_rng(seed), setup, n=15)
        vec = pose_rotvec_from_transform(syn.obs.gripper2base)
        assert readings(syn.obs, vec).suspect is None


@pytest.mark.parametrize("mistake, expected", [
    ("inverted", "TCP -> base"),
    ("millimetres", "metres but were scaled down"),
    ("rpy_radians", "roll-pitch-yaw in radians"),
    ("rotvec_degrees", "rotation vector in degrees"),
])
def test_convention_mistakes_are_named(rng, mistake, expected):
    from dataclasses import replace

    syn = synthetic(rng, "eye-in-hand", n=15)
    g = syn.obs.gripper2base
    vec = pose_rotvec_from_transform(g)
    if mistake == "inverted":
        vec = pose_rotvec_from_transform(invert_transform(g))
    elif mistake == "millimetres":
        vec[:, :3] *= 1e-3  # a file in mm read with a mm->m conversion it did not need
    elif mistake == "rpy_radians":
        vec[:, 3:] = Rotation.from_matrix(g[:, :3, :3]).as_euler("xyz")
    elif mistake == "rotvec_degrees":
        vec[:, 3:] = np.rad2deg(vec[:, 3:])
    obs = replace(syn.obs, gripper2base=transform_from_pose_rotvec(vec), pose_vectors=vec)
    check = readings(obs, vec)
    assert check.suspect is not None and expected in check.suspect
    with pytest.raises(SolveError, match="far better"):
        solve_observations(obs)


def test_each_reading_has_the_figures_of_its_own_solve(rng):
    # the readings are solved in one batch; each one's figures are those of solving it alone:
    # the screw congruence of its motions and the median board-corner error under its own X
    from handeye_cli.core.numeric import median

    syn = synthetic(rng, "eye-to-hand", n=12, robot_mm=0.5, robot_deg=0.05)
    vec = pose_rotvec_from_transform(syn.obs.gripper2base)
    check = readings(syn.obs, vec)
    corners = board_outer_corners(syn.obs)
    given = invert_transform(syn.obs.gripper2base)  # eye-to-hand: the base in the gripper frame
    scaled = syn.obs.gripper2base.copy()
    scaled[:, :3, 3] *= 1e-3
    for reading, hand in ((check.given, given), (check.alternatives["the setup is eye-in-hand or the poses are "
                                                                     "TCP -> base"][0], syn.obs.gripper2base),
                          (check.alternatives["the positions are in millimetres"][0], invert_transform(scaled))):
        a, b, _ = daniilidis.motions_from_poses(hand, syn.obs.target2cam)
        x = daniilidis.solve_ax_xb(a, b).x
        implied = hand @ x @ syn.obs.target2cam
        alone = float(median(diagnostics.board_corner_error_mm(implied, mean_transform(implied), corners)))
        assert reading.consistency_mm == pytest.approx(alone, rel=1e-9)
        ang, pitch = diagnostics.screw_mismatch(a, b)
        assert reading.congruence.angle_deg == pytest.approx(np.rad2deg(np.median(ang)), rel=1e-9)
        assert reading.congruence.pitch_mm == pytest.approx(np.median(pitch) * 1000, rel=1e-9)
    assert check.given.consistency_mm < 5.0 < check.alternatives["the positions are in millimetres"][0].consistency_mm


def test_parallel_rotation_axes_are_refused(rng):
    from dataclasses import replace

    syn = synthetic(rng, "eye-in-hand", n=8)
    # keep each pose's position, but make every orientation a rotation about one base axis
    vec = pose_rotvec_from_transform(syn.obs.gripper2base)
    vec[:, 3:] = np.c_[np.zeros(8), np.zeros(8), np.linspace(0.2, 1.6, 8)]
    obs = replace(syn.obs, gripper2base=transform_from_pose_rotvec(vec))
    with pytest.raises(SolveError, match="parallel axes"):
        solve_observations(obs)


def test_per_image_median_matches_numpy_per_image():
    from handeye_cli.core.diagnostics import per_image_median

    rng = np.random.default_rng(4)
    n = 9
    i, j = np.triu_indices(n, 1)
    pairs = np.stack([i, j], axis=1)
    pairs = pairs[rng.random(len(pairs)) > 0.4]
    pairs = pairs[(pairs != 8).all(axis=1)]  # image 8 in no pair
    values = rng.normal(size=len(pairs))
    got = per_image_median(pairs, values, n)
    for k in range(n - 1):
        mine = values[(pairs == k).any(axis=1)]
        assert got[k] == pytest.approx(np.median(mine)) if len(mine) else np.isnan(got[k])
    assert np.isnan(got[8])


def test_a_reading_that_does_not_fit_either_is_not_named(rng):
    """Board poses that no reading of the robot poses fits, as intrinsics far off make them
    (calib_data with a camera file of distortion 1000: the boards 1000 times too near and every
    camera rotation off by tens of degrees): the millimetre reading scores far better than the
    given one, but a units change leaves the rotations as they are; naming it would send the
    user after the wrong mistake (it did: 'fit far better if the positions are in millimetres'
    at an 84 deg rotation mismatch)."""
    from dataclasses import replace

    syn = synthetic(rng, "eye-in-hand", n=15)
    vec = pose_rotvec_from_transform(syn.obs.gripper2base)
    near = syn.obs.target2cam.copy()
    near[:, :3, 3] *= 1e-3
    bent = near.copy()
    bent[:, :3, :3] = bent[:, :3, :3] @ Rotation.from_rotvec(rng.normal(0.0, 0.6, (len(bent), 3))).as_matrix()
    check = readings(replace(syn.obs, target2cam=bent, pose_vectors=vec), vec)
    mm, _ = check.alternatives["the positions are in millimetres"]
    assert mm.congruence.angle_deg > 10 * diagnostics.SUSPECT_MAX_ANGLE_DEG  # no reading fits the rotations
    assert check.suspect is None, check.message()
    # the boards as near but the rotations as they were: the same poses fit in millimetres, and are named so
    fine = readings(replace(syn.obs, target2cam=near, pose_vectors=vec), vec)
    assert fine.suspect == "the positions are in millimetres"


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_translation_scale_error_measures_a_board_file_of_another_size(setup):
    zs = []
    for seed in range(12):
        syn = synthetic(np.random.default_rng(300 + seed), setup, n=20)
        h, c = syn.obs.hand2world, syn.obs.target2cam
        e, sigma = diagnostics.translation_scale_error(h, syn.truth_x, c)
        zs.append(e / sigma)
        scaled = c.copy()
        scaled[:, :3, 3] *= 1.03  # a board file 3% larger than the printed board: every translation 3% long
        e3, sigma3 = diagnostics.translation_scale_error(h, syn.truth_x, scaled)
        assert abs(e3 - (1 / 1.03 - 1)) < 5 * sigma3 + 1e-4 and abs(e3) / sigma3 > 20
    # the right size: e within its jackknife 1-sigma's reach (robot noise 0.1 mm, 0.01 deg)
    assert np.sqrt(np.mean(np.square(zs))) < 1.8 and np.max(np.abs(zs)) < 4.5


def test_translation_scale_error_is_nan_without_enough_images_or_with_rotations_about_one_axis():
    syn = synthetic(np.random.default_rng(5), "eye-in-hand", n=20)
    h, c = syn.obs.hand2world, syn.obs.target2cam
    assert all(np.isnan(diagnostics.translation_scale_error(h[:5], syn.truth_x, c[:5])))
    flat = h.copy()  # every robot rotation about the base's z axis (a SCARA): t_X's z and t_T's z are one unknown
    yaw = np.linspace(0.0, 2.0, len(h))
    flat[:, :3, :3] = np.stack([[[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
                                for a in yaw])
    board = flat[0] @ syn.truth_x @ c[0]
    seen = np.linalg.inv(flat @ syn.truth_x) @ board
    assert all(np.isnan(diagnostics.translation_scale_error(flat, syn.truth_x, seen)))


def test_capture_order_step_finds_where_the_board_moved_and_nothing_in_a_still_session():
    syn = synthetic(np.random.default_rng(8), "eye-in-hand", n=20)
    h, c, x, board = syn.obs.hand2world, syn.obs.target2cam, syn.truth_x, syn.truth_target
    corners = board_outer_corners(syn.obs)
    still = diagnostics.capture_order_step(h @ x @ c, board, corners)
    assert still is not None and still.ratio < 2.0 and np.isnan(still.p_value)  # too small to test
    bumped = h.copy()  # the board moved 3 mm after the 12th image: the images from then on put it there
    bumped[12:, :3, 3] += [0.003, 0.0, 0.0]
    step = diagnostics.capture_order_step(bumped @ x @ c, board, corners)
    assert step is not None and step.index == 12 and abs(step.jump_mm - 3.0) < 0.3
    assert step.ratio > 10 and step.p_value == 1 / (diagnostics.STEP_PERMUTATIONS + 1)  # no shuffle comes near
    assert diagnostics.capture_order_step((h @ x @ c)[:7], board, corners) is None  # too few for two parts


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_quaternion_components_read_in_another_order_are_named(rng, setup):
    # (x, y, z, w) read as (w, x, y, z): each rotation is the quaternion's components moved by one
    from dataclasses import replace

    from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, rotation_from_quaternion_wxyz

    syn = synthetic(rng, setup, n=12)
    w, x, y, z = quaternion_wxyz_from_rotation(syn.obs.gripper2base[:, :3, :3]).T
    read = syn.obs.gripper2base.copy()
    read[:, :3, :3] = rotation_from_quaternion_wxyz(np.stack([x, y, z, w], axis=1))
    check = readings(replace(syn.obs, gripper2base=read))
    assert check.suspect == "the quaternion columns hold (x, y, z, w) under the names qw,qx,qy,qz"
    assert "(qx,qy,qz,qw)" in check.message()
    assert readings(syn.obs).suspect is None


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("shift, expected", [(1, "the one given for the next image"),
                                             (-1, "the one given for the image before it")])
def test_robot_poses_one_image_off_are_named(rng, setup, shift, expected):
    # a capture that read each pose before the robot reached its station (or after it left):
    # every image paired with its neighbour's pose fits no reading but the shifted one
    from dataclasses import replace

    syn = synthetic(rng, setup, n=14)
    g = syn.obs.gripper2base
    off = np.concatenate([g[:1], g[:-1]]) if shift == 1 else np.concatenate([g[1:], g[-1:]])
    check = readings(replace(syn.obs, gripper2base=off))
    assert check.suspect is not None and expected in check.suspect, check.message()
    assert f"one row {'up' if shift == 1 else 'down'}" in check.message()
    # the shifted readings only where the given reading does not fit: not on good data
    good = readings(syn.obs)
    assert good.suspect is None and not any("image" in name for name in good.alternatives)
