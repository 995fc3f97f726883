"""The joint-offset and DH corrections in the refinement (issue 30): a digital twin of a UR5e whose joint zero
offsets are off, seen through pipeline/simulate_joints.py, solved with the nominal poses with and
without the correction.

The first and the last joint's offsets cannot be told apart from the unknowns (the base frame's turn
goes into target2base, the flange's turn about its own axis into cam2gripper;
pipeline.solve.kinematic_terms): the corrected cam2gripper is the true one turned by the last joint's
offset about the flange's z axis, the frame the controller's joint angles define
(pipeline.solve.transform_in_model_frames). Both solves are measured against the truth in that frame
(the uncorrected one against the raw truth as well).

The DH correction estimates the 16 DH parameters of a UR the data can tell apart
(core.kinematics.dh_identifiability); the others ride on the unknowns
(core.kinematics.dh_delta_in_model_frames), so its answer is compared with the truth in those frames
(pipeline.solve.transform_in_corrected_frames).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from handeye_cli.core.errors import DataError, UsageError
from handeye_cli.core.geometry import invert_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.kinematics import (
    DHParameters,
    PerturbedArm,
    RobotModel,
    dh_delta_in_model_frames,
    dh_identifiability,
    dh_parameter_label,
)
from handeye_cli.core.model import Observations
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.joint_poses import read_joint_samples
from handeye_cli.pipeline.observe import DetectionPass, gather_observations, subset_observations
from handeye_cli.pipeline.predict import check_images, pooled_rms_px
from handeye_cli.pipeline.simulate_joints import JointSessionOptions, simulate_joint_session
from handeye_cli.pipeline.solve import (
    DH_ANGLE_PRIOR_DEG,
    DH_LENGTH_PRIOR_MM,
    PINNED_SIGMA_RATIO,
    SolveOptions,
    corrected_robot_poses,
    kinematic_params_of,
    solve_observations,
    transform_in_corrected_frames,
    transform_in_model_frames,
)

VIEWS = 35
SIZE = (960, 720)
#: Measured on this twin (seed 0): the offsets of joints 2-5 come back within 0.0012 deg of the
#: truth (stated 1-sigma 0.0002-0.0011 deg); the tolerance is four times that.
OFFSET_TOLERANCE_DEG = 0.005


def _session(tmp_path: Path, arm: PerturbedArm) -> tuple[Observations, dict[str, np.ndarray], np.ndarray]:
    """The twin's observations, its joint angles by image, and the true cam2gripper (4, 4)."""
    out = tmp_path / "session"
    simulate_joint_session(out, JointSessionOptions(n_poses=VIEWS, seed=1000, image_size=SIZE), arm, jobs=2)
    obs = gather_observations(out / "images", read_robot_csv(out / "robot.csv"), load_board(out / "board.yaml"),
                              load_camera(out / "camera.yaml"), "eye-in-hand", DetectionPass(jobs=2))
    samples = read_joint_samples(out / "robot.csv")
    assert samples.image_names is not None
    truth = np.array(yaml.safe_load((out / "ground_truth.yaml").read_text())["transform"]["matrix"])
    return obs, dict(zip(samples.image_names, samples.q_rad)), truth


def _in_controller_flange(truth: np.ndarray, arm: PerturbedArm) -> np.ndarray:
    """The true cam2gripper in the flange frame of the controller's joint angles."""
    offsets = arm.delta.theta_rad
    return transform_in_model_frames("eye-in-hand", arm.nominal, truth, float(offsets[0]), float(offsets[-1]))


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_first_and_last_joint_offsets_are_taken_up_by_the_transform_in_model_frames(setup):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(0), link_error_mm=(0.0, 0.0))
    offsets = arm.delta.theta_rad
    middle = arm.nominal.with_joint_offsets(np.r_[0.0, offsets[1:-1], 0.0])
    q = np.random.default_rng(1).uniform(-2.0, 2.0, (5, 6))
    x = transform_from_pose_rotvec([0.03, -0.05, 0.07, 0.1, 0.2, 0.3])
    in_model = transform_in_model_frames(setup, arm.nominal, x, float(offsets[0]), float(offsets[-1]))
    if setup == "eye-in-hand":  # the camera in the base frame, true vs the model's: one fixed turn of the base
        true_side, model_side = arm.true.tcp2base(q) @ x, middle.tcp2base(q) @ in_model
    else:  # the camera in the TCP frame: one fixed turn of the TCP
        true_side = invert_transform(arm.true.tcp2base(q)) @ x
        model_side = invert_transform(middle.tcp2base(q)) @ in_model
    gap = true_side @ invert_transform(model_side)
    assert np.abs(gap - gap[0]).max() < 1e-12
    moved = true_side @ invert_transform(middle.tcp2base(q) @ x if setup == "eye-in-hand"
                                         else invert_transform(middle.tcp2base(q)) @ x)
    assert np.abs(moved - moved[0]).max() > 1e-3  # the transform as it is does not fit the model


def _solves(obs: Observations, joints: dict[str, np.ndarray], arm: PerturbedArm):  # type: ignore[no-untyped-def]
    plain = solve_observations(obs, SolveOptions())
    corrected = solve_observations(obs, SolveOptions(kinematics="joint-offsets", robot_model=arm.nominal,
                                                     joint_angles_rad=joints))
    return plain, corrected


@pytest.mark.slow
def test_the_joint_offsets_of_a_wrong_model_are_recovered_and_the_error_drops(tmp_path):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(0), link_error_mm=(0.0, 0.0))
    obs, joints, truth = _session(tmp_path, arm)
    plain, corrected = _solves(obs, joints, arm)
    frame = _in_controller_flange(truth, arm)
    raw_t, raw_r = transform_difference(plain.transform, truth)
    plain_t, plain_r = transform_difference(plain.transform, frame)
    fixed_t, fixed_r = transform_difference(corrected.transform, frame)
    estimated = np.array([corrected.refinement[f"joint_offset_{k}_deg"] for k in range(2, 6)])
    sigma = np.array([corrected.refinement[f"joint_offset_{k}_sigma_deg"] for k in range(2, 6)])
    true_deg = np.degrees(arm.delta.theta_rad[1:5])
    print(f"\nwithout correction: {plain_t * 1000:.3f} mm {np.degrees(plain_r):.4f} deg "
          f"(against the raw truth {raw_t * 1000:.3f} mm {np.degrees(raw_r):.4f} deg)")
    print(f"with joint offsets: {fixed_t * 1000:.3f} mm {np.degrees(fixed_r):.4f} deg")
    print(f"joint offsets 2-5, deg: estimated {np.round(estimated, 4)} +- {np.round(sigma, 4)}, "
          f"true {np.round(true_deg, 4)}")
    assert corrected.refinement["kinematics"] == "joint-offsets"
    assert fixed_t * 3 <= plain_t and fixed_r * 3 <= plain_r
    assert np.all(np.abs(estimated - true_deg) <= OFFSET_TOLERANCE_DEG)


@pytest.mark.slow
def test_with_an_exact_model_the_correction_changes_the_answer_within_its_noise(tmp_path):
    arm = PerturbedArm.exact("ur5e")
    obs, joints, truth = _session(tmp_path, arm)
    plain, corrected = _solves(obs, joints, arm)
    plain_t, plain_r = transform_difference(plain.transform, truth)
    fixed_t, fixed_r = transform_difference(corrected.transform, truth)
    moved_t, moved_r = transform_difference(plain.transform, corrected.transform)
    estimated = np.array([corrected.refinement[f"joint_offset_{k}_deg"] for k in range(2, 6)])
    sigma = np.array([corrected.refinement[f"joint_offset_{k}_sigma_deg"] for k in range(2, 6)])
    print(f"\nexact model: without {plain_t * 1000:.3f} mm {np.degrees(plain_r):.4f} deg, with "
          f"{fixed_t * 1000:.3f} mm {np.degrees(fixed_r):.4f} deg; offsets {np.round(estimated, 4)} "
          f"+- {np.round(sigma, 4)} deg")
    assert corrected.transform_sigma is not None
    # the two answers differ by less than the corrected one's stated 1-sigma
    assert moved_t <= float(np.linalg.norm(corrected.transform_sigma[:3]))
    assert moved_r <= float(np.linalg.norm(corrected.transform_sigma[3:]))
    assert np.all(np.abs(estimated) <= 3 * sigma)


@pytest.mark.slow
def test_the_correction_refuses_what_it_cannot_use(tmp_path):
    with pytest.raises(UsageError, match="needs the robot's kinematic model and the joint angles"):
        SolveOptions(kinematics="joint-offsets")
    with pytest.raises(UsageError, match="needs the robot's kinematic model and the joint angles"):
        SolveOptions(kinematics="dh")
    with pytest.raises(UsageError, match="unknown kinematic correction 'links'"):
        SolveOptions(kinematics="links")
    arm = PerturbedArm.exact("ur5e")
    out = tmp_path / "session"
    simulate_joint_session(out, JointSessionOptions(n_poses=8, seed=3, image_size=(640, 480)), arm, jobs=2)
    obs = gather_observations(out / "images", read_robot_csv(out / "robot.csv"), load_board(out / "board.yaml"),
                              load_camera(out / "camera.yaml"), "eye-in-hand", DetectionPass(jobs=2))
    samples = read_joint_samples(out / "robot.csv")
    assert samples.image_names is not None
    joints = dict(zip(samples.image_names[1:], samples.q_rad[1:]))  # the first image's left out
    with pytest.raises(DataError, match=r"1 image\(s\) have no joint angles \(000.png\)"):
        solve_observations(obs, SolveOptions(kinematics="joint-offsets", robot_model=arm.nominal,
                                             joint_angles_rad=joints, keep_all=True))
    all_joints = dict(zip(samples.image_names, samples.q_rad))
    urdf_like = RobotModel("robot.urdf: base_link -> tool0", arm.nominal.chain)  # a chain without DH parameters
    with pytest.raises(DataError, match="has no DH parameters .* the dh correction needs a DH model"):
        solve_observations(obs, SolveOptions(kinematics="dh", robot_model=urdf_like, joint_angles_rad=all_joints,
                                             keep_all=True))


# ------------------------------------------------------------------ the DH correction


def _dh_frame(setup: str, truth: np.ndarray, arm: PerturbedArm) -> np.ndarray:
    """The true transform in the frames of the nominal model as the DH correction corrects it."""
    _, base_error, tcp_error = dh_delta_in_model_frames(arm.nominal, arm.delta, dh_identifiability(arm.nominal))
    return transform_in_corrected_frames(setup, truth, base_error, tcp_error)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_the_dh_parameters_left_out_are_taken_up_by_the_transform_in_corrected_frames(setup):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(0))
    ident = dh_identifiability(arm.nominal)
    converged, _, _ = dh_delta_in_model_frames(arm.nominal, arm.delta, ident)
    assert arm.nominal.dh is not None
    corrected = arm.nominal.with_dh(DHParameters.from_vector(arm.nominal.dh.as_vector() + converged))
    q = np.random.default_rng(1).uniform(-2.0, 2.0, (5, 6))
    x = transform_from_pose_rotvec([0.03, -0.05, 0.07, 0.1, 0.2, 0.3])
    in_model = _dh_frame(setup, x, arm)
    if setup == "eye-in-hand":  # the camera in the base frame, true vs the corrected model's: one fixed motion
        true_side, model_side = arm.true.tcp2base(q) @ x, corrected.tcp2base(q) @ in_model
    else:  # the camera in the TCP frame
        true_side = invert_transform(arm.true.tcp2base(q)) @ x
        model_side = invert_transform(corrected.tcp2base(q)) @ in_model
    gap = true_side @ invert_transform(model_side)
    assert np.abs(gap - gap[0]).max() < 1e-12
    # the link errors left out are not nothing: without them in the frames it does not fit
    plain = transform_in_model_frames(setup, arm.nominal, x, float(arm.delta.theta_rad[0]),
                                      float(arm.delta.theta_rad[-1]))
    off = true_side @ invert_transform(corrected.tcp2base(q) @ plain if setup == "eye-in-hand"
                                       else invert_transform(corrected.tcp2base(q)) @ plain)
    assert np.abs(off - off[0]).max() > 1e-4


def _held_out_rms_px(obs: Observations, opts: SolveOptions, folds: int = 5) -> float:
    """Pooled RMS (px) of each fold's corners predicted by the solve without it, through the robot poses
    as the fold's solve corrects them (its kinematic parameters applied to the held-out joint angles)."""
    checks = []
    for f in range(folds):
        test = np.arange(f, len(obs.images), folds)
        sol = solve_observations(subset_observations(obs, np.setdiff1d(np.arange(len(obs.images)), test)), opts)
        held = subset_observations(obs, test)
        if opts.kinematics is not None:
            params = kinematic_params_of(opts, sol.refinement)
            held = replace(held, gripper2base=corrected_robot_poses(held, opts, params))
        checks += check_images(held, sol.transform, sol.target)
    return pooled_rms_px(checks)


def _dh_table(refinement: dict, truth: np.ndarray) -> list[str]:  # type: ignore[type-arg]
    """Lines: each estimated DH parameter, its 1-sigma, pinned or not, and the value it converges to."""
    lines = []
    for k in range(24):
        label = dh_parameter_label(k)
        unit = "deg" if label.startswith(("theta", "alpha")) else "mm"
        key = f"dh_{label}_{unit}"
        if key in refinement:
            true_value = np.degrees(truth[k]) if unit == "deg" else truth[k] * 1000.0
            lines.append(f"  {label:8s} {refinement[key]:+9.4f} +- {refinement[f'dh_{label}_sigma_{unit}']:.4f} {unit} "
                         f"(true {true_value:+9.4f}; pinned {refinement[f'dh_{label}_pinned']})")
    return lines


@pytest.mark.slow
def test_the_dh_correction_takes_a_wrong_models_link_errors_away(tmp_path):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(0))  # offsets 0.05-0.1 deg, d and a 0.2-0.5 mm
    obs, joints, truth = _session(tmp_path, arm)
    opts = SolveOptions(kinematics="dh", robot_model=arm.nominal, joint_angles_rad=joints)
    plain, corrected = solve_observations(obs, SolveOptions()), solve_observations(obs, opts)
    frame = _dh_frame("eye-in-hand", truth, arm)
    raw_t, raw_r = transform_difference(plain.transform, truth)
    plain_t, plain_r = transform_difference(plain.transform, frame)
    fixed_t, fixed_r = transform_difference(corrected.transform, frame)
    held_plain, held_dh = _held_out_rms_px(obs, SolveOptions()), _held_out_rms_px(obs, opts)
    converged, _, _ = dh_delta_in_model_frames(arm.nominal, arm.delta, dh_identifiability(arm.nominal))
    print(f"\nwithout correction: {plain_t * 1000:.3f} mm {np.degrees(plain_r):.4f} deg in the corrected frames "
          f"(against the raw truth {raw_t * 1000:.3f} mm {np.degrees(raw_r):.4f} deg)")
    print(f"with the DH correction: {fixed_t * 1000:.3f} mm {np.degrees(fixed_r):.4f} deg")
    print(f"held-out prediction (5 folds): without {held_plain:.4f} px, with {held_dh:.4f} px")
    print("\n".join(_dh_table(corrected.refinement, converged)))
    print(corrected.refinement["dh_left_out"])
    info = corrected.refinement
    assert info["kinematics"] == "dh"
    assert fixed_t * 3 <= min(plain_t, raw_t) and fixed_r * 3 <= min(plain_r, raw_r)
    assert held_dh < held_plain
    assert "theta_1, d_1: taken up by target2base" in str(info["dh_left_out"])
    assert "theta_6, d_6, a_6, alpha_6: taken up by cam2gripper" in str(info["dh_left_out"])
    # the link errors themselves come back: every pinned d and a within 3 of its stated sigmas of the truth
    for k in range(6, 18):
        label = dh_parameter_label(k)
        if f"dh_{label}_mm" in info:
            sigma = float(info[f"dh_{label}_sigma_mm"])
            assert sigma < PINNED_SIGMA_RATIO * DH_LENGTH_PRIOR_MM
            assert abs(float(info[f"dh_{label}_mm"]) - converged[k] * 1000) <= max(3 * sigma, 0.02), label
    for k in (*range(6), *range(18, 24)):
        label = dh_parameter_label(k)
        if f"dh_{label}_deg" in info:
            assert float(info[f"dh_{label}_sigma_deg"]) < PINNED_SIGMA_RATIO * DH_ANGLE_PRIOR_DEG


@pytest.mark.slow
def test_with_an_exact_model_the_dh_correction_changes_the_answer_within_its_noise(tmp_path):
    arm = PerturbedArm.exact("ur5e")
    obs, joints, truth = _session(tmp_path, arm)
    plain = solve_observations(obs, SolveOptions())
    corrected = solve_observations(obs, SolveOptions(kinematics="dh", robot_model=arm.nominal, joint_angles_rad=joints))
    plain_t, plain_r = transform_difference(plain.transform, truth)
    fixed_t, fixed_r = transform_difference(corrected.transform, truth)
    moved_t, moved_r = transform_difference(plain.transform, corrected.transform)
    print(f"\nexact model: without {plain_t * 1000:.3f} mm {np.degrees(plain_r):.4f} deg, with DH "
          f"{fixed_t * 1000:.3f} mm {np.degrees(fixed_r):.4f} deg")
    print("\n".join(_dh_table(corrected.refinement, np.zeros(24))))
    assert corrected.transform_sigma is not None
    sigma_t = float(np.linalg.norm(corrected.transform_sigma[:3]))
    sigma_r = float(np.linalg.norm(corrected.transform_sigma[3:]))
    print(f"moved {moved_t * 1000:.4f} mm {np.degrees(moved_r):.5f} deg; stated 1-sigma {sigma_t * 1000:.4f} mm "
          f"{np.degrees(sigma_r):.5f} deg")
    # the error is not made worse beyond the stated 1-sigma; the answer moves within twice it (16 parameters
    # more than the plain solve: measured on this session 0.7 and 1.15 times it)
    assert fixed_t <= plain_t + sigma_t and fixed_r <= plain_r + sigma_r
    assert moved_t <= 2 * sigma_t and moved_r <= 2 * sigma_r
