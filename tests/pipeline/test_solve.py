"""The steps of :func:`handeye_cli.pipeline.solve.solve_observations`, each on its own.

Synthetic observations (tests/synthetic.py: the simulator's rig, corners projected
exactly, Gaussian pixel noise) so that each branch is reached on purpose.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handeye_cli.core.budget import mean_board_point_cam
from handeye_cli.core.errors import SolveError, UsageError
from handeye_cli.core.geometry import invert_transform, transform_difference
from handeye_cli.pipeline.observe import subset_observations
from handeye_cli.pipeline.solve import (
    ASSUMED_NOISE,
    DEFAULT_ROBOT_SIGMA_DEG,
    DEFAULT_ROBOT_SIGMA_MM,
    FOCAL_MIN_RELATIVE,
    MIN_POSES,
    MIN_ROBOT_NOISE_DOF,
    SolveOptions,
    check_convention_mistakes,
    check_enough_images,
    closed_form,
    corner_order_messages,
    final_checks,
    refine_step,
    remove_bad_poses,
    solve_observations,
)

from ..synthetic import synthetic


def test_fewer_than_min_poses_images_are_refused(rng):
    obs = synthetic(rng, n=MIN_POSES).obs
    check_enough_images(obs)  # enough
    with pytest.raises(SolveError, match=f"only {MIN_POSES - 1} usable images.*at least {MIN_POSES}"):
        check_enough_images(subset_observations(obs, range(MIN_POSES - 1)))


def test_corner_order_notes_and_warnings(rng):
    obs = synthetic(rng, n=8).obs
    assert corner_order_messages(obs) == ([], [])
    turned = replace(obs, corner_order_reversed=tuple(obs.images[:6]), corner_order_ambiguous=(obs.images[7],))
    notes, warnings = corner_order_messages(turned)
    assert len(notes) == 1 and "turned in 6 of 8 images" in notes[0] and notes[0].count(".png") == 5
    assert ", ..." in notes[0]
    assert len(warnings) == 1 and obs.images[7] in warnings[0]


def test_board_poses_that_fit_their_own_points_badly_are_refused_unless_the_checks_are_off(rng):
    from handeye_cli.pipeline.solve import MAX_MEDIAN_BOARD_FIT_PX, check_board_fits

    obs = synthetic(rng, n=8).obs
    check_board_fits(obs)  # rendered corners fit within a pixel
    bad = replace(obs, pnp_rms_px=[MAX_MEDIAN_BOARD_FIT_PX * 4] * 5 + [0.3] * 3)
    with pytest.raises(SolveError, match=r"fit their own image points by 80 px RMS in the median of the 8 images.*"
                                         r"`check_conventions=False`"):
        solve_observations(bad)
    # a few images with bad fits (the median is good): no refusal here
    check_board_fits(replace(obs, pnp_rms_px=[MAX_MEDIAN_BOARD_FIT_PX * 4] * 3 + [0.3] * 5))
    solve_observations(bad, SolveOptions(check_conventions=False, keep_all=True))  # the check is skipped


def test_inverted_poses_are_refused_but_not_below_four_images(rng):
    obs = synthetic(rng, n=12).obs
    check_convention_mistakes(obs)  # correct data pass
    inverted = replace(obs, gripper2base=invert_transform(obs.gripper2base), pose_vectors=None)
    with pytest.raises(SolveError, match="`check_conventions=False`"):
        check_convention_mistakes(inverted)
    check_convention_mistakes(subset_observations(inverted, range(3)))  # too few to judge: no check


def test_bad_poses_are_removed_named_and_small_sets_left_alone(rng):
    data = synthetic(rng, n=20, bad=2)
    obs, outliers, warnings = remove_bad_poses(data.obs)
    assert sorted(outliers) == [data.obs.images[i] for i in data.bad]
    assert all("`keep_all` keeps it" in why for why in outliers.values())
    assert not warnings and len(obs.images) == 18 and set(outliers) <= set(obs.skipped)
    five = subset_observations(data.obs, range(5))
    same, none, _ = remove_bad_poses(five)
    assert same is five and none == {}


def test_systematic_disagreement_keeps_every_image_with_a_warning(rng):
    data = synthetic(rng, n=16)
    obs = data.obs
    # 6 of 16 robot poses off by 5 mm in random directions: more than the 25% that can be
    # left out as a few bad poses
    shifted = obs.gripper2base.copy()
    offsets = rng.normal(size=(6, 3))
    shifted[:6, :3, 3] += 0.005 * offsets / np.linalg.norm(offsets, axis=1, keepdims=True)
    obs2, outliers, warnings = remove_bad_poses(replace(obs, gripper2base=shifted))
    assert outliers == {} and len(obs2.images) == 16
    assert len(warnings) == 1 and "systematic" in warnings[0]


def test_refinement_keeps_intrinsics_unless_asked(rng):
    data = synthetic(rng, n=15, pixel_sigma=0.1)
    x0, t0, _ = closed_form("daniilidis", data.obs.hand2world, data.obs.target2cam)
    kept = refine_step(data.obs, x0, t0, SolveOptions())
    assert kept.camera is data.obs.camera and kept.transform_sigma is not None
    assert "focal_check_sigmas" in kept.info and kept.info["noise_model"] == "estimated from the data"
    free = refine_step(data.obs, x0, t0, SolveOptions(refine_intrinsics="pinhole"))
    assert free.camera.source.endswith("+refined") and "focal_check_sigmas" not in free.info
    fixed = refine_step(data.obs, x0, t0, SolveOptions(robot_sigma_mm=0.1, robot_sigma_deg=0.01,
                                                        check_focal_length=False))
    assert fixed.info["noise_model"] == "given" and "focal_check_sigmas" not in fixed.info


def _z_of_translation(result, truth_x):
    """|error| / stated 1-sigma of each translation axis of a result against the truth."""
    return np.abs(result.transform[:3, 3] - truth_x[:3, 3]) / result.transform_sigma[:3]


def test_a_robot_noise_three_images_cannot_estimate_is_called_assumed_with_a_warning():
    # eye-to-hand, 3 images, 0.5 px corners: too little redundancy for the variance components
    # (every one of 20 seeds); the defaults (a UR arm's) are then assumed, not estimated
    z_assumed, z_given = [], []
    for seed in range(12):
        syn = synthetic(np.random.default_rng(seed), "eye-to-hand", n=3, pixel_sigma=0.5, robot_mm=0.5, robot_deg=0.2)
        res = solve_observations(syn.obs, SolveOptions())
        assert res.refinement["noise_model"] == ASSUMED_NOISE and "robot_noise_dof" not in res.refinement
        assert res.refinement["robot_sigma_mm"] == DEFAULT_ROBOT_SIGMA_MM
        assert res.refinement["robot_sigma_deg"] == pytest.approx(DEFAULT_ROBOT_SIGMA_DEG)
        assert [w for w in res.warnings if "3 images are too few to estimate the robot's pose error" in w
                and "`robot_sigma_mm=MM`" in w and "0.1 mm and 0.01 deg" in w]
        given = solve_observations(syn.obs, SolveOptions(robot_sigma_mm=0.5, robot_sigma_deg=0.2))
        assert given.refinement["noise_model"] == "given"
        assert not [w for w in given.warnings if "robot's pose error" in w]
        z_assumed.append(_z_of_translation(res, syn.truth_x))
        z_given.append(_z_of_translation(given, syn.truth_x))
    # what the warning is about: the assumed 0.1 mm / 0.01 deg understate this robot's error
    # (measured: RMS z 3.9 over 20 seeds, the true levels given 1.05)
    assert np.sqrt(np.mean(np.square(z_assumed))) > 2.0
    assert np.sqrt(np.mean(np.square(z_given))) < 1.6


def test_a_robot_noise_estimated_from_few_degrees_of_freedom_is_warned_about():
    few = synthetic(np.random.default_rng(1000), "eye-in-hand", n=3, pixel_sigma=0.1, robot_mm=0.5, robot_deg=0.05)
    res = solve_observations(few.obs, SolveOptions(keep_all=True))
    assert res.refinement["noise_model"] == "estimated from the data"
    assert res.refinement["robot_noise_dof"] < MIN_ROBOT_NOISE_DOF
    assert [w for w in res.warnings if "3 images leave the robot's pose error estimated from" in w
            and "degrees of freedom" in w and "`robot_sigma_deg=DEG`" in w]
    many = synthetic(np.random.default_rng(1000), "eye-in-hand", n=12, pixel_sigma=0.1, robot_mm=0.5, robot_deg=0.05)
    res = solve_observations(many.obs, SolveOptions(keep_all=True))
    assert res.refinement["robot_noise_dof"] > 20  # ~2.5 per image beyond the fourth
    assert not [w for w in res.warnings if "robot's pose error" in w]


def test_focal_check_refines_a_focal_length_far_off_and_warns(rng):
    data = synthetic(rng, n=20, pixel_sigma=0.05)
    cam = data.obs.camera
    k = cam.camera_matrix.copy()
    k[0, 0] *= 1.004
    k[1, 1] *= 1.004  # 0.4%: far beyond FOCAL_MIN_RELATIVE and many sigmas
    assert 0.004 > 4 * FOCAL_MIN_RELATIVE
    from handeye_cli.pipeline.observe import replace_camera

    off = replace_camera(data.obs, replace(cam, camera_matrix=k))
    x0, t0, _ = closed_form("daniilidis", off.hand2world, off.target2cam)
    refined = refine_step(off, x0, t0, SolveOptions())
    assert refined.camera.source.endswith("+focal refined")
    assert any("focal length disagrees" in w for w in refined.warnings)
    np.testing.assert_allclose(refined.camera.camera_matrix[0, 0], cam.camera_matrix[0, 0], rtol=5e-4)
    dt, _ = transform_difference(refined.transform, data.truth_x)
    assert dt < 1e-3  # metres
    off_kept = refine_step(off, x0, t0, SolveOptions(check_focal_length=False))
    assert off_kept.camera is off.camera and not any("focal" in w for w in off_kept.warnings)


def test_the_budget_when_the_focal_check_fires_is_that_of_the_focal_refinement(rng):
    data = synthetic(rng, n=20, pixel_sigma=0.05)
    cam = data.obs.camera
    k = cam.camera_matrix.copy()
    k[0, 0] *= 1.004
    k[1, 1] *= 1.004  # as in the test above: the focal check fires
    from handeye_cli.pipeline.observe import replace_camera

    off = replace_camera(data.obs, replace(cam, camera_matrix=k))
    result = solve_observations(off, SolveOptions(choose_model=False))
    assert result.camera.source.endswith("+focal refined") and result.budget is not None
    # its parts add up to the stated 1-sigma, which is the focal refinement's (the first
    # refinement's parts, with the focal length wrong, state a different one)
    np.testing.assert_allclose(result.budget.x_sigma_robot**2 + result.budget.x_sigma_corners**2,
                               result.transform_sigma**2, rtol=1e-9)
    # the working point: the board's mean position through the refined focal length
    obs_final = replace_camera(off, result.camera)
    np.testing.assert_allclose(result.budget.point_cam_m,
                               mean_board_point_cam(obs_final.target2cam,
                                                    [d.object_points for d in obs_final.detections]), rtol=1e-12)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_budget_is_stated_with_a_1_sigma_only_and_at_the_working_point_given(rng, setup):
    data = synthetic(rng, setup, n=10)
    assert solve_observations(data.obs, SolveOptions(refine=False)).budget is None  # no 1-sigma, no budget
    result = solve_observations(data.obs, SolveOptions(choose_model=False))
    assert result.budget is not None and result.transform_sigma is not None
    at = solve_observations(data.obs, SolveOptions(choose_model=False, working_point_cam_m=(0.01, -0.02, 1.5)))
    assert at.budget is not None
    np.testing.assert_array_equal(at.budget.point_cam_m, [0.01, -0.02, 1.5])
    np.testing.assert_allclose(at.budget.x_sigma_robot, result.budget.x_sigma_robot, rtol=1e-12)
    assert at.budget.point_total_m > result.budget.point_total_m  # farther than the board: the rotation's share


@pytest.mark.parametrize(("point", "message"), [
    ((0.0, 0.0, float("nan")), r"the working point \(0, 0, nan\) mm is not three finite numbers"),
    ((0.0, 0.0, -0.5), r"the working point \(0, 0, -500\) mm is not in front of the camera"),
    ((0.0, 0.0, 1e6), r"the working point .* beyond"),
])
def test_a_working_point_that_is_none_is_refused_before_the_solve(rng, point, message):
    data = synthetic(rng, n=6)
    with pytest.raises(UsageError, match=message) as err:
        solve_observations(data.obs, SolveOptions(working_point_cam_m=point))
    assert "--" not in str(err.value)  # the library names no flag


def test_final_checks_refuse_a_chain_that_does_not_close(rng):
    data = synthetic(rng, n=10)
    obs = data.obs
    x, target, sol = closed_form("daniilidis", obs.hand2world, obs.target2cam)
    assert final_checks(obs, x, target, sol, check_gross=True) == []
    wrong_target = target.copy()
    wrong_target[:3, 3] += 0.2  # 200 mm
    with pytest.raises(SolveError, match="do not fit one rigid hand-eye chain"):
        final_checks(obs, x, wrong_target, sol, check_gross=True)
    assert final_checks(obs, x, wrong_target, sol, check_gross=False) == []


def test_the_steps_together_and_without_refinement(rng):
    data = synthetic(rng, n=15)
    closed = solve_observations(data.obs, SolveOptions(refine=False))
    assert closed.method == "daniilidis" and closed.refinement == {} and closed.transform_sigma is None
    assert closed.closed_form is not None and closed.closed_form[0] is closed.transform
    noted = replace(data.obs, notes=("image times from file names",), skipped={"x.png": "no pose"})
    full = solve_observations(noted)
    assert full.method == "daniilidis+refined" and full.notes[0] == "image times from file names"
    assert full.images_skipped == {"x.png": "no pose"}
    dt, dr = transform_difference(full.transform, data.truth_x)
    assert dt < 1e-3 and np.rad2deg(dr) < 0.05


# ------------------------------------------------ hostile numbers (issue 24)


def _far_rig() -> object:
    """A consistent rig whose camera sits 22 m from the flange, beyond any cell: the robot
    poses (5-10 m) and board poses (0.5-0.8 m) are each within bounds, the answer is not."""
    from handeye_cli.core.geometry import transform_from_pose_rotvec
    from handeye_cli.pipeline.simulate import default_rig

    return replace(default_rig("eye-in-hand"), cam2hand=transform_from_pose_rotvec([0, 0, 22.0, 0, 0, 0]),
                   target2world=transform_from_pose_rotvec([0.45, -0.12, 22.0, 0, 0, 0.1]), tilt_deg=(12.0, 30.0))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("options", [SolveOptions(), SolveOptions(refine=False, keep_all=True)])
def test_a_solution_beyond_the_cell_is_refused(rng, options):
    data = synthetic(rng, n=12, rig=_far_rig())
    assert np.abs(data.obs.gripper2base[:, :3, 3]).max() < 20.0 and np.abs(data.obs.target2cam[:, :3, 3]).max() < 1.0
    # main: solved, and the result file then written was refused by every reader of it
    with pytest.raises(SolveError) as err:
        solve_observations(data.obs, options)
    message = str(err.value)
    assert message.startswith("the solved cam2gripper is beyond the cell's limits (cam2gripper translation is 2")
    assert "beyond 20 m" in message and "check the units of the robot poses (metres)" in message
    assert "\n" not in message


def _with_board_pose(obs, k, value):
    target2cam = obs.target2cam.copy()
    target2cam[k, :3, 3] = value
    return replace(obs, target2cam=target2cam)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("value, shown", [(np.nan, "hold NaN or infinite values (the first is image 4)"),
                                          (np.inf, "hold NaN or infinite values (the first is image 4)"),
                                          (3.7e77, "of image 4 (of 10) is 6.41e+77 m away, beyond 20 m")])
@pytest.mark.parametrize("options", [SolveOptions(), SolveOptions(check_conventions=False),
                                     SolveOptions(check_conventions=False, keep_all=True)])
def test_a_board_pose_that_is_no_pose_is_one_solve_error(rng, value, shown, options):
    # Observations made by hand (the API): observe_session leaves such images out itself.
    # main: LinAlgError (SVD did not converge) or a RuntimeWarning from the diagnostics
    obs = _with_board_pose(synthetic(rng, n=10).obs, 3, value)
    with pytest.raises(SolveError, match="board pose") as err:
        solve_observations(obs, options)
    assert shown in str(err.value)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_intrinsics_that_give_an_image_no_board_pose_are_a_solve_error_naming_it(rng):
    from handeye_cli.pipeline.observe import replace_camera

    obs = synthetic(rng, n=6).obs
    folding = replace(obs.camera, dist_coeffs=np.full(8, 1000.0))  # within every bound, folds the image over
    # main: "ValueError: 000.png: no board pose found", an internal error of handeye solve
    with pytest.raises(SolveError, match=r"^\d{3}\.png: ") as err:
        replace_camera(obs, folding)
    assert "\n" not in str(err.value) and not str(err.value).startswith("000.png: 000.png")


def test_a_solve_of_20_images_loads_no_numpy_random(rng, tmp_path):
    # numpy.random costs a fresh process ~20 ms of imports; the bad-pose search's 80 triplet
    # draws do not need it (main: np.random.default_rng in remove_bad_poses)
    import pickle
    import subprocess
    import sys

    path = tmp_path / "obs.pickle"
    path.write_bytes(pickle.dumps(synthetic(rng, n=20).obs))
    script = ("import pickle, sys; from handeye_cli.pipeline.solve import solve_observations; "
              f"solve_observations(pickle.loads(open({str(path)!r}, 'rb').read())); "
              "print('numpy.random' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.parametrize("given", [
    {"robot_sigma_mm": -1.0}, {"robot_sigma_mm": 0.0}, {"robot_sigma_mm": float("nan")}, {"robot_sigma_mm": 1e9},
    {"robot_sigma_mm": "1"}, {"robot_sigma_deg": float("inf")}, {"robot_sigma_deg": -2.0}, {"robot_sigma_deg": 45.0},
])
def test_a_given_robot_noise_that_is_no_robots_is_refused_before_anything_is_solved(rng, given):
    """The API took -1, 0, nan, 1e9 mm and inf degrees, and returned answers with no 1-sigma or
    1-sigmas of metres (with RuntimeWarnings from the refinement's products)."""
    obs = synthetic(rng, n=MIN_POSES).obs
    (name, value), = given.items()
    with pytest.raises(UsageError, match=rf"^`{name}=.*` is not a robot pose noise: give a positive number of "
                                         r"(millimetres, at most 100|degrees, at most 10) "):
        solve_observations(obs, SolveOptions(**given))


def test_a_robot_noise_at_the_bounds_is_solved_with(rng):
    obs = synthetic(rng, n=8).obs
    fast = {"keep_all": True, "check_focal_length": False, "choose_model": False}
    at_bound = solve_observations(obs, SolveOptions(robot_sigma_mm=100.0, robot_sigma_deg=10.0, **fast))
    assert at_bound.refinement["robot_sigma_mm"] == pytest.approx(100.0)
    assert at_bound.refinement["robot_sigma_deg"] == pytest.approx(10.0)


@pytest.mark.parametrize("given, words", [
    ({"refine_intrinsics": "bogus"}, "`refine_intrinsics='bogus'` is not a set of intrinsics to refine: give False, "
                                     "True or one of 'none', 'focal', 'pinhole', 'all'"),
    ({"refine_intrinsics": None}, "`refine_intrinsics=None` is not a set of intrinsics to refine"),
    ({"seed": -1}, "`seed=-1` is not a seed: give a whole number >= 0"),
    ({"seed": 1.5}, "`seed=1.5` is not a seed"),
    ({"seed": "x"}, "`seed='x'` is not a seed"),
    ({"fixed": 5.0}, "`fixed=5.0` is not a fixed component: give a FixedComponent or its text"),
    ({"fixed": "z5"}, "fixed component 'z5' is not AXIS=VALUE_MM or AXIS=VALUE_MM+-SIGMA_MM"),
])
def test_a_setting_of_the_wrong_kind_is_refused_where_the_options_are_made(given, words):
    """From the API these reached the solve: a ValueError from inside the refinement, an
    AttributeError for fixed='z=5', a seed of 'x' taken without a word."""
    with pytest.raises(UsageError) as err:
        SolveOptions(**given)
    assert str(err.value).startswith(words) and "\n" not in str(err.value)


def test_the_fixed_component_may_be_given_as_the_command_line_writes_it():
    from handeye_cli.core.low_dof import FixedComponent

    assert SolveOptions(fixed="z=112.5+-0.5").fixed == FixedComponent.parse("z=112.5+-0.5")
    assert SolveOptions(fixed="z=112.5+-0.5") == SolveOptions(fixed=FixedComponent("z", 0.1125, 0.0005))
