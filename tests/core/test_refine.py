from dataclasses import replace

import numpy as np
import pytest

from handeye_cli.core.geometry import invert_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.refine import RefineProblem, RefineSettings, refine_chain
from handeye_cli.pipeline.solve import SolveOptions, closed_form, solve_observations

from ..synthetic import perturbed, synthetic

#: refines many seeded synthetic sessions: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def problem_of(obs):
    return RefineProblem(obs.setup, obs.gripper2base, [d.object_points for d in obs.detections],
                         [d.image_points for d in obs.detections], obs.camera.camera_matrix, obs.camera.dist_coeffs)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_exact_recovery_from_a_perturbed_start_on_noise_free_data(rng, setup):
    syn = synthetic(rng, setup, n=8, pixel_sigma=0.0, robot_mm=0.0, robot_deg=0.0)
    x0 = perturbed(syn.truth_x, rng, 2.0, 0.5)
    t0 = perturbed(syn.truth_target, rng, 2.0, 0.5)
    res = refine_chain(problem_of(syn.obs), x0, t0, RefineSettings(0.1, 1e-4, 1e-4, estimate_noise=False))
    dt, dr = transform_difference(res.x, syn.truth_x)
    assert dt < 1e-9 and dr < 1e-9
    assert np.abs(res.robot_corrections).max() < 1e-9


def test_refines_intrinsics_from_a_wrong_start(rng):
    syn = synthetic(rng, "eye-in-hand", n=12, pixel_sigma=0.05, robot_mm=0.05, robot_deg=0.005)
    prob = problem_of(syn.obs)
    k_true = prob.camera_matrix.copy()
    k_wrong = k_true.copy()
    k_wrong[0, 0] *= 1.01
    k_wrong[1, 1] *= 0.99
    wrong = RefineProblem(
        prob.setup, prob.gripper2base, prob.object_points, prob.image_points, k_wrong, prob.dist_coeffs
    )
    res = refine_chain(wrong, syn.truth_x, syn.truth_target,
                       RefineSettings(0.05, 5e-5, np.deg2rad(0.005), refine_intrinsics=True))
    # fx started 1% (13 px) off; the chain and 12 views pin it to a small fraction of that
    assert abs(res.camera_matrix[0, 0] - k_true[0, 0]) / k_true[0, 0] < 0.001
    assert abs(res.camera_matrix[1, 1] - k_true[1, 1]) / k_true[1, 1] < 0.001


def test_noise_levels_are_estimated_from_the_data(rng):
    syn = synthetic(rng, "eye-in-hand", n=30, pixel_sigma=0.2, robot_mm=0.2, robot_deg=0.02)
    x0, t0, _ = closed_form("daniilidis", syn.obs.hand2world, syn.obs.target2cam)
    # start the estimate far from the truth on purpose
    res = refine_chain(problem_of(syn.obs), x0, t0, RefineSettings(1.0, 1e-3, np.deg2rad(0.2)))
    assert res.pixel_sigma == pytest.approx(0.2, rel=0.15)
    # 30 poses: the robot variance components are known to about +-25 % (1-sigma ~ 1/sqrt(2*redundancy))
    assert res.robot_sigma_m == pytest.approx(0.2e-3, rel=0.35)
    assert res.robot_sigma_rad == pytest.approx(np.deg2rad(0.02), rel=0.35)
    assert res.chi2_reduced == pytest.approx(1.0, abs=0.2)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_refinement_beats_or_matches_the_closed_form_and_states_honest_sigmas(setup):
    # Robot noise dominates (0.2 mm, 0.02 deg per axis against 0.1 px corners). Over 24
    # seeds the refined median error must not exceed the closed form's, and the stated
    # 1-sigma must match the observed RMS error per axis within a factor 1.5.
    closed_t, refined_t, errs, sigmas = [], [], [], []
    for seed in range(24):
        rng = np.random.default_rng(100 + seed)
        syn = synthetic(rng, setup, n=15, pixel_sigma=0.1, robot_mm=0.2, robot_deg=0.02)
        # the refinement itself, not the model choice (which may keep the closed form)
        res = solve_observations(syn.obs, SolveOptions(keep_all=True, check_conventions=False, choose_model=False))
        closed_t.append(transform_difference(res.closed_form[0], syn.truth_x)[0])
        refined_t.append(transform_difference(res.transform, syn.truth_x)[0])
        assert res.refinement["cost_refined"] <= res.refinement["cost_closed_form"]
        errs.append(syn.truth_x[:3, 3] - res.transform[:3, 3])  # the sigma is per axis of the destination frame
        sigmas.append(res.transform_sigma[:3])
    assert np.median(refined_t) <= np.median(closed_t)
    ratio = np.sqrt(np.mean(np.array(sigmas) ** 2)) / np.sqrt(np.mean(np.array(errs) ** 2))
    assert 1 / 1.5 < ratio < 1.5, ratio


def test_a_wrong_focal_length_is_caught_and_refined(rng):
    # The camera file's fx, fy 0.3% too large: the robot motions (metric) contradict the
    # board's apparent size. The solve says so, refines fx, fy and lands near the truth.

    from handeye_cli.core.camera import CameraIntrinsics
    from handeye_cli.pipeline.observe import replace_camera

    syn = synthetic(rng, "eye-in-hand", n=20, pixel_sigma=0.05, robot_mm=0.1, robot_deg=0.01)
    k = syn.obs.camera.camera_matrix.copy()
    k[0, 0] *= 1.003
    k[1, 1] *= 1.003
    wrong = replace_camera(syn.obs, CameraIntrinsics(k, syn.obs.camera.dist_coeffs, syn.obs.camera.image_size))
    res = solve_observations(wrong)
    assert any("focal length disagrees" in w for w in res.warnings)
    assert res.camera.source == "file+focal refined"
    assert abs(res.camera.camera_matrix[0, 0] / syn.obs.camera.camera_matrix[0, 0] - 1) < 5e-4
    kept = solve_observations(wrong, SolveOptions(check_focal_length=False))
    assert transform_difference(res.transform, syn.truth_x)[0] < transform_difference(kept.transform, syn.truth_x)[0]
    clean = solve_observations(syn.obs)
    assert not any("focal length" in w for w in clean.warnings) and clean.camera.source == "file"


def test_noisier_images_weigh_less_and_that_helps():
    # Half the images have 6x the corner noise of the others (blur, low contrast, a far
    # board). Weighting each image by the noise of its own board-pose fit must give a
    # smaller median error over seeds than one common corner noise for all images.
    from handeye_cli.core.refine import image_noise_from_pnp

    flat, weighted = [], []
    for seed in range(16):
        rng = np.random.default_rng(300 + seed)
        sigmas = [0.05, 0.3] * 8
        syn = synthetic(rng, "eye-in-hand", n=16, pixel_sigma=sigmas, robot_mm=0.03, robot_deg=0.003)
        obs = syn.obs
        level, scale = image_noise_from_pnp(obs.pnp_rms_px, [len(d.corner_ids) for d in obs.detections])
        # the common level is the median image's: between the clean (0.05 px) and noisy (0.3 px) halves
        assert 0.04 < level < 0.35
        # the noisy half is recognised: its scale is about 6 x the clean half's (clipped to 3 x the median)
        assert np.all(scale[1::2] > 2.0 * scale[0::2])
        x0, t0, _ = closed_form("daniilidis", obs.hand2world, obs.target2cam)
        prob = problem_of(obs)
        for scales, out in ((None, flat), (scale, weighted)):
            p = RefineProblem(
                prob.setup,
                prob.gripper2base,
                prob.object_points,
                prob.image_points,
                prob.camera_matrix,
                prob.dist_coeffs,
                image_noise_scale=scales,
            )
            res = refine_chain(p, x0, t0, RefineSettings(0.1, 3e-5, np.deg2rad(0.003)))
            out.append(transform_difference(res.x, syn.truth_x)[0])
    assert np.median(weighted) < 0.9 * np.median(flat), (np.median(weighted), np.median(flat))


def test_image_noise_scale_rejects_bad_shapes():
    from handeye_cli.core.refine import image_noise_from_pnp

    syn = synthetic(np.random.default_rng(1), n=4, pixel_sigma=0.1)
    prob = problem_of(syn.obs)
    bad = RefineProblem(
        prob.setup,
        prob.gripper2base,
        prob.object_points,
        prob.image_points,
        prob.camera_matrix,
        prob.dist_coeffs,
        image_noise_scale=np.ones(3),
    )
    with pytest.raises(ValueError, match="one positive number per image"):
        refine_chain(bad, syn.truth_x, syn.truth_target, RefineSettings(0.1, 1e-4, 1e-4))
    # a zero residual (a perfect fit) falls back to equal weights instead of dividing by zero
    level, scale = image_noise_from_pnp([0.0, 0.0, 0.0], [20, 20, 20])
    assert level == 0.02 and np.all(scale == 1.0)
    # each image counts with its own noise (rms * sqrt(K / (2K - 6)) per coordinate)
    level, scale = image_noise_from_pnp([0.1, 0.2, 0.4], [53, 53, 53])
    own = np.array([0.1, 0.2, 0.4]) * np.sqrt(53 / 100)
    np.testing.assert_allclose(level * scale, own)


def _truth_factor(setup, given, seeds=12):
    """sqrt(mean M^2 / 6) of X's error against the truth over seeded sessions (corners 0.1 px,
    robot 0.3 mm / 0.03 deg per axis), refined with the noise levels ``given`` (px, m, deg)
    fixed: under the stated covariance and under S^-1 scaled by the chi-square alone."""
    from handeye_cli.core.geometry import rotvec_from_rotation

    stated, chi2_only, k2 = [], [], []
    for seed in range(seeds):
        syn = synthetic(np.random.default_rng(400 + seed), setup, n=16, pixel_sigma=0.1, robot_mm=0.3, robot_deg=0.03)
        x0, t0, _ = closed_form("daniilidis", syn.obs.hand2world, syn.obs.target2cam)
        res = refine_chain(problem_of(syn.obs), x0, t0,
                           RefineSettings(given[0], given[1], np.deg2rad(given[2]), estimate_noise=False))
        d = np.r_[res.x[:3, 3] - syn.truth_x[:3, 3], rotvec_from_rotation(syn.truth_x[:3, :3].T @ res.x[:3, :3])]
        np.testing.assert_allclose(np.sqrt(np.diag(res.x_covariance)), res.x_sigma, rtol=1e-12)
        stated.append(d @ np.linalg.solve(res.x_covariance, d))
        chi2_only.append(d @ np.linalg.solve(res.x_covariance / res.variance_factor * max(1.0, res.chi2_reduced), d))
        k2.append(res.images_variance_factor)
    return np.sqrt(np.mean(stated) / 6), np.sqrt(np.mean(chi2_only) / 6), float(np.median(k2))


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_stated_sigma_covers_a_robot_noise_the_given_levels_understate(setup):
    # Robot noise given 3x too small and corner noise 3x too large: the chi-square (about
    # 0.3) is blind to it, the images' scatter is not. Over 12 seeds the factor
    # sqrt(mean M^2 / 6) of the error against the truth has a spread of about +-0.1
    # (sqrt(2 / 72) / 2 relative), so honest means within [0.7, 1.4]; the chi-square alone
    # measured 1.76 (eye-in-hand) and 2.35 (eye-to-hand).
    stated, chi2_only, k2 = _truth_factor(setup, (0.3, 0.1e-3, 0.01))
    assert chi2_only > 1.5, chi2_only
    assert 0.7 < stated < 1.4, stated
    assert k2 > 2.0, k2


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_stated_sigma_is_not_inflated_when_the_noise_levels_are_right(setup):
    # The true noise levels given: the model fits, the images' scatter is no larger than it
    # says (the cluster-robust estimate is biased low on 16 images: median about 0.87), and
    # the stated covariance is the chi-square's (measured 0.91 and 1.06 against the truth).
    stated, chi2_only, k2 = _truth_factor(setup, (0.1, 0.3e-3, 0.03))
    assert 0.7 < stated < 1.4, stated
    assert stated == pytest.approx(chi2_only, rel=0.03)
    assert k2 < 1.2, k2


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_solve_states_a_sigma_that_covers_a_robot_level_given_too_small(setup):
    # The user gives the robot's noise as 0.1 mm / 0.01 deg; it is 0.3 mm / 0.03 deg. The
    # result's transform_sigma must still cover the error against the truth: RMS of
    # error / sigma over 12 seeds and 6 axes within [0.7, 1.5] (72 values: +-10 %, the axes
    # correlated). main stated 1/2.3 of the error (RMS z 2.32 and 2.23); now 1.17 and 1.13.
    from handeye_cli.core.geometry import rotvec_from_rotation

    z = []
    for seed in range(12):
        syn = synthetic(np.random.default_rng(500 + seed), setup, n=16, pixel_sigma=0.1, robot_mm=0.3, robot_deg=0.03)
        res = solve_observations(syn.obs, SolveOptions(keep_all=True, check_conventions=False, choose_model=False,
                                                       robot_sigma_mm=0.1, robot_sigma_deg=0.01))
        x = res.transform
        d = np.r_[x[:3, 3] - syn.truth_x[:3, 3], rotvec_from_rotation(syn.truth_x[:3, :3].T @ x[:3, :3])]
        z.append(d / res.transform_sigma)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.5, rms


@pytest.mark.parametrize(("setup", "mode"), [("eye-in-hand", "none"), ("eye-to-hand", "none"),
                                             ("eye-in-hand", "focal"), ("eye-to-hand", "all")])
def test_leave_out_prediction_matches_the_solved_folds(rng, setup, mode):
    """One Gauss-Newton step from the solve on all images stands for each fold's refinement:
    per image, its held-out squared corner error is that of the fold refined to convergence
    (noise levels fixed, as the model choice's folds) within 1% (the error itself varies by
    tens of percent between images and between models)."""
    from handeye_cli.core.refine import CandidateModel, held_out_squared_error, leave_out_prediction

    syn = synthetic(rng, setup, n=15, pixel_sigma=0.1, robot_mm=0.2, robot_deg=0.02)
    prob = problem_of(syn.obs)
    settings = RefineSettings(0.1, 2e-4, np.deg2rad(0.02), refine_intrinsics=mode, estimate_noise=False)
    x0, t0, _ = closed_form("daniilidis", syn.obs.hand2world, syn.obs.target2cam)
    full = refine_chain(prob, x0, t0, replace(settings, refine_intrinsics=False))
    folds = [np.arange(f, 15, 5) for f in range(5)]
    approx = leave_out_prediction(prob, full.x, full.target, settings, folds,
                                  {mode: CandidateModel(mode, prob.camera_matrix, prob.dist_coeffs)})[mode]
    exact = np.zeros(15)
    for test in folds:
        train = np.setdiff1d(np.arange(15), test)
        sub = RefineProblem(setup, prob.gripper2base[train], [prob.object_points[i] for i in train],
                            [prob.image_points[i] for i in train], prob.camera_matrix, prob.dist_coeffs)
        fold = refine_chain(sub, x0, t0, settings)
        seen_by = replace(prob, camera_matrix=fold.camera_matrix, dist_coeffs=fold.dist_coeffs)
        exact += held_out_squared_error(seen_by, [(test, fold.x, fold.target)])
    assert np.all(exact > 0)
    np.testing.assert_allclose(approx, exact, rtol=0.01)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_kinematic_parameters_are_estimated_with_the_chain(setup):
    # noise-free poses reported off by J_i p (reported @ [R(J_i p) | J_i p] is the true pose): the
    # refinement finds p, X and T
    rng = np.random.default_rng(7)
    syn = synthetic(rng, setup, n=12, pixel_sigma=0.0, robot_mm=0.0, robot_deg=0.0)
    jac = rng.normal(size=(12, 6, 2)) * np.r_[0.3, 0.3, 0.3, 1.0, 1.0, 1.0][None, :, None]
    p_true = np.deg2rad([0.08, -0.06])
    reported = np.array([g @ invert_transform(transform_from_pose_rotvec(j @ p_true))
                         for g, j in zip(syn.obs.gripper2base, jac)])
    problem = replace(problem_of(syn.obs), gripper2base=reported, kinematic_jacobians=jac,
                      kinematic_prior_sigma=np.deg2rad([0.5, 0.5]))
    res = refine_chain(problem, syn.truth_x, syn.truth_target, RefineSettings(0.1, 1e-6, 1e-7, estimate_noise=False))
    assert res.kinematic_params is not None and res.kinematic_sigma is not None
    np.testing.assert_allclose(res.kinematic_params, p_true, atol=1e-9)  # 7e-11 rad: the prior's pull
    assert np.all(res.kinematic_sigma > 0)
    dt, dr = transform_difference(res.x, syn.truth_x)
    print(f"\n{setup}: p {res.kinematic_params} (true {p_true}), X off {dt:.2e} m {dr:.2e} rad")
    assert dt < 1e-8 and dr < 1e-8
    plain = refine_chain(replace(problem, kinematic_jacobians=None, kinematic_prior_sigma=None), syn.truth_x,
                         syn.truth_target, RefineSettings(0.1, 1e-6, 1e-7, estimate_noise=False))
    assert plain.kinematic_params is None and transform_difference(plain.x, syn.truth_x)[0] > 1e-5
    for bad in ({"kinematic_jacobians": jac[:3]}, {"kinematic_prior_sigma": np.array([0.01])},
                {"kinematic_prior_sigma": np.array([0.01, 0.0])}, {"kinematic_prior_sigma": None}):
        with pytest.raises(ValueError, match="kinematic"):
            refine_chain(replace(problem, **bad), syn.truth_x, syn.truth_target, RefineSettings(0.1, 1e-6, 1e-7))
