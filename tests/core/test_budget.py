import numpy as np
import pytest

from handeye_cli.core.budget import error_budget, mean_board_point_cam
from handeye_cli.core.geometry import rotation_from_rotvec, transform_from_pose_rotvec
from handeye_cli.core.refine import RefineProblem, RefineSettings, refine_chain

from ..synthetic import synthetic


def problem_of(obs):
    return RefineProblem(obs.setup, obs.gripper2base, [d.object_points for d in obs.detections],
                         [d.image_points for d in obs.detections], obs.camera.camera_matrix, obs.camera.dist_coeffs)


@pytest.mark.slow
@pytest.mark.parametrize(("pixel_sigma", "robot_mm", "robot_deg", "limiting"), [
    (0.02, 0.5, 0.05, "robot"),  # a sloppy robot, sharp corners
    (1.0, 0.005, 0.0005, "corners"),  # a near-perfect robot, noisy corners
])
def test_the_parts_add_up_and_the_limiting_part_is_named(rng, pixel_sigma, robot_mm, robot_deg, limiting):
    syn = synthetic(rng, "eye-in-hand", n=12, pixel_sigma=pixel_sigma, robot_mm=robot_mm, robot_deg=robot_deg)
    settings = RefineSettings(pixel_sigma, robot_mm * 1e-3, np.deg2rad(robot_deg), estimate_noise=False)
    res = refine_chain(problem_of(syn.obs), syn.truth_x, syn.truth_target, settings)
    assert res.x_covariance is not None and res.x_covariance_robot is not None and res.x_covariance_corners is not None
    np.testing.assert_allclose(res.x_covariance_robot + res.x_covariance_corners, res.x_covariance, rtol=1e-9,
                               atol=1e-18)
    np.testing.assert_allclose(np.sqrt(np.diag(res.x_covariance)), res.x_sigma, rtol=1e-12)
    # each part is a covariance in its own right
    assert np.linalg.eigvalsh(res.x_covariance_robot).min() > -1e-12 * np.abs(res.x_covariance).max()
    assert np.linalg.eigvalsh(res.x_covariance_corners).min() > -1e-12 * np.abs(res.x_covariance).max()
    point = mean_board_point_cam(syn.obs.target2cam, [d.object_points for d in syn.obs.detections])
    budget = error_budget(res.x, res.x_covariance_robot, res.x_covariance_corners, point)
    assert budget.limiting == limiting
    assert ("robot" if limiting == "robot" else "corners") in budget.advice
    np.testing.assert_allclose(budget.x_sigma_robot**2 + budget.x_sigma_corners**2, res.x_sigma**2, rtol=1e-9)
    # the dominating part carries most of the point's variance
    big, small = sorted([budget.point_total_robot_m, budget.point_total_corners_m], reverse=True)
    assert big > 2 * small


def test_the_point_sigma_is_the_spread_of_the_point_under_the_covariance(rng):
    # Sampled errors of X (right perturbations, translation in X's destination frame) move
    # the point R exp(d_r) p + t + d_t: its spread per axis must match the linear
    # propagation; 1-sigma of 1 mm / 0.1 deg is small enough for the linearisation
    # (second-order terms ~ 1e-3 of the first), 40000 samples give the spread to ~0.4 %.
    a = rng.normal(size=(6, 6))
    cov = a @ a.T
    scale = np.r_[np.full(3, 1e-3), np.full(3, np.deg2rad(0.1))]
    cov = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov))) * np.outer(scale, scale)
    x = transform_from_pose_rotvec(np.r_[0.03, -0.05, 0.08, 0.4, -1.2, 0.7])
    point = np.array([0.05, -0.02, 0.5])
    budget = error_budget(x, 0.3 * cov, 0.7 * cov, point)
    d = rng.multivariate_normal(np.zeros(6), cov, size=40000)
    moved = np.einsum("ij,njk,k->ni", x[:3, :3], rotation_from_rotvec(d[:, 3:]).reshape(-1, 3, 3), point)
    moved += x[:3, 3] + d[:, :3]
    np.testing.assert_allclose(moved.std(axis=0), budget.point_sigma_m, rtol=0.02)
    np.testing.assert_allclose(budget.point_total_m, np.sqrt(np.sum(moved.var(axis=0))), rtol=0.02)
    # the rotation's share grows with the distance: a point twice as far has a larger 1-sigma
    far = error_budget(x, 0.3 * cov, 0.7 * cov, 2 * point)
    assert far.point_total_m > budget.point_total_m
    # in the base frame through an arm pose: per axis turned, the total the same
    g2b = transform_from_pose_rotvec(np.r_[0.4, 0.1, 0.3, 2.0, 0.3, -0.5])
    in_base = error_budget(x, 0.3 * cov, 0.7 * cov, point, gripper2base=g2b)
    assert in_base.point_total_m == pytest.approx(budget.point_total_m, rel=1e-12)
    assert not np.allclose(in_base.point_sigma_m, budget.point_sigma_m, rtol=1e-3)


def test_the_working_point_is_the_board_mean_in_the_camera_frame():
    pts = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.1, 0.0], [0.2, 0.1, 0.0]])
    a = transform_from_pose_rotvec(np.r_[0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    b = transform_from_pose_rotvec(np.r_[0.1, 0.0, 0.7, 0.0, 0.0, np.pi])
    # centres: (0.1, 0.05, 0.5) and, turned half about z, (0.1 - 0.1, -0.05, 0.7)
    np.testing.assert_allclose(mean_board_point_cam(np.array([a, b]), [pts, pts]), [0.05, 0.0, 0.6], atol=1e-12)
