"""Forward kinematics and its Jacobians (core/kinematics.py).

The reference FK is the controller emulator's (tests/support/ur_kinematics.py), written
separately in plain Python; the Jacobians are checked against central finite
differences of the forward kinematics and against the emulator's geometric Jacobian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_cli.core.geometry import (
    invert_transform,
    rotation_from_rpy,
    rotvec_from_rotation,
    transform_from_pose_rotvec,
)
from handeye_cli.core.kinematics import (
    DH_PARAMETER_NAMES,
    JOINT_COUNT,
    PRESETS,
    DHParameters,
    JointChain,
    PerturbedArm,
    RobotModel,
    check_joint_angles,
    check_model,
    dh_delta_in_model_frames,
    dh_identifiability,
    dh_parameter_label,
    inverse_kinematics,
    perturbed_dh,
)
from tests.support import ur_kinematics as kin

UR_PRESETS = ("ur3", "ur5", "ur10", "ur3e", "ur5e", "ur10e", "ur16e")


def emulator_tcp2base(q_rad, tcp_offset=None, dh=kin.UR5E) -> np.ndarray:
    """(4, 4) TCP pose of the emulator's arm (plain-Python FK) for one joint vector."""
    return transform_from_pose_rotvec(kin.forward_kinematics([float(v) for v in q_rad], tcp_offset, dh))


def emulator_dh(model: RobotModel) -> kin.DHParameters:
    """The emulator's DH type holding a model's parameters (theta must be zero)."""
    assert model.dh is not None and not np.any(model.dh.theta_rad)
    return kin.DHParameters(tuple(model.dh.d_m), tuple(model.dh.a_m), tuple(model.dh.alpha_rad))


def small_motion(a2b: np.ndarray, c2b: np.ndarray) -> np.ndarray:
    """(dx, dy, dz, drx, dry, drz) of ``c2b`` relative to ``a2b`` in a's frame: ``c2b = a2b @ [R(w) | v]``."""
    d = invert_transform(a2b) @ c2b
    return np.r_[d[:3, 3], rotvec_from_rotation(d[:3, :3])]


def assert_same_pose(a2b: np.ndarray, c2b: np.ndarray, position_m: float = 1e-9, rotation_rad: float = 1e-9) -> None:
    motion = small_motion(a2b, c2b)
    assert np.linalg.norm(motion[:3]) < position_m and np.linalg.norm(motion[3:]) < rotation_rad, motion


def random_chain(rng: np.random.Generator) -> JointChain:
    """A chain of 6 joints with random origins (within 0.5 m), random axes and offsets."""
    origins = np.array([transform_from_pose_rotvec(np.r_[rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)])
                        for _ in range(JOINT_COUNT)])
    flange = transform_from_pose_rotvec(np.r_[rng.uniform(-0.2, 0.2, 3), rng.normal(size=3)])
    return JointChain(origins, rng.normal(size=(JOINT_COUNT, 3)), flange, rng.uniform(-0.3, 0.3, JOINT_COUNT))


# ------------------------------------------------------------------ forward kinematics


def test_ur5e_preset_matches_the_emulators_fk_on_random_joint_vectors(rng):
    model = PRESETS["ur5e"]
    q = rng.uniform(-2 * np.pi, 2 * np.pi, size=(200, JOINT_COUNT))
    flange2base = model.flange2base(q)
    assert flange2base.shape == (200, 4, 4)
    for qi, pose in zip(q, flange2base):
        assert_same_pose(pose, emulator_tcp2base(qi))  # the emulator's own UR5e DH, typed separately
    np.testing.assert_allclose(model.flange2base(q[0]), flange2base[0], rtol=0, atol=1e-15)  # (6,) -> (4, 4)


@pytest.mark.parametrize("name", UR_PRESETS)
def test_every_preset_runs_the_same_fk_as_the_emulators_code(name, rng):
    model = PRESETS[name]
    for qi in rng.uniform(-np.pi, np.pi, size=(20, JOINT_COUNT)):
        assert_same_pose(model.flange2base(qi), emulator_tcp2base(qi, dh=emulator_dh(model)))
    # the UR arm stretched out at zero: the flange at (a2 + a3, -(d4 + d6), d1 - d5), pointing along -y
    d, a = model.dh.d_m, model.dh.a_m
    at_zero = model.flange2base(np.zeros(JOINT_COUNT))
    np.testing.assert_allclose(at_zero[:3, 3], [a[1] + a[2], -(d[3] + d[5]), d[0] - d[4]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(at_zero[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)
    assert check_model(model) is model


def test_the_tcp_offset_follows_the_flange(rng):
    tcp_offset = [0.012, -0.03, 0.16, 0.2, -0.1, 0.4]  # tcp2flange, UR pose
    model = PRESETS["ur5e"].with_tcp(transform_from_pose_rotvec(tcp_offset))
    q = rng.uniform(-3, 3, size=(10, JOINT_COUNT))
    for qi, pose in zip(q, model.tcp2base(q)):
        assert_same_pose(pose, emulator_tcp2base(qi, tcp_offset))
    np.testing.assert_allclose(model.tcp2base(q), model.flange2base(q) @ model.tcp2flange, atol=1e-15)


def test_joint_offsets_add_to_the_joint_angles(rng):
    delta = rng.uniform(-0.01, 0.01, JOINT_COUNT)
    nominal = PRESETS["ur10e"]
    shifted = nominal.with_joint_offsets(delta)
    q = rng.uniform(-3, 3, size=(10, JOINT_COUNT))
    np.testing.assert_allclose(shifted.flange2base(q), nominal.flange2base(q + delta), rtol=0, atol=1e-12)
    np.testing.assert_allclose(shifted.dh.theta_rad, delta, atol=0)
    np.testing.assert_allclose(shifted.chain.joint_offsets_rad, delta, atol=0)


def test_a_dh_chain_is_the_product_of_its_links(rng):
    """A perturbed DH (theta offsets too) against Rz(theta + q) Tz(d) Tx(a) Rx(alpha) multiplied out."""
    nominal = PRESETS["ur5e"].dh
    dh = nominal.with_deltas(delta_theta_rad=rng.normal(0, 0.01, 6), delta_d_m=rng.normal(0, 1e-3, 6),
                             delta_a_m=rng.normal(0, 1e-3, 6), delta_alpha_rad=rng.normal(0, 0.01, 6))
    model = RobotModel.from_dh("perturbed", dh)
    for qi in rng.uniform(-3, 3, size=(10, JOINT_COUNT)):
        expected = np.eye(4)
        for theta, d, a, alpha in zip(qi + dh.theta_rad, dh.d_m, dh.a_m, dh.alpha_rad):
            expected = expected @ np.array(kin.dh_transform(theta, d, a, alpha) + ((0.0, 0.0, 0.0, 1.0),))
        assert_same_pose(model.flange2base(qi), expected, 1e-12, 1e-12)


def test_a_linearised_calibration_with_metre_long_d_is_the_same_arm():
    """Joints 2, 3 and 4 of a UR turn about parallel axes, so d moved along them cancels:
    a controller's linearised calibration holds such d (tens of metres); it is not refused."""
    nominal = PRESETS["ur5e"]
    linearised = nominal.with_dh(nominal.dh.with_deltas(delta_d_m=[0.0, 11.2, -92.5, 81.3, 0.0, 0.0]))
    q = np.random.default_rng(5).uniform(-3, 3, size=(20, JOINT_COUNT))
    for a2b, c2b in zip(nominal.flange2base(q), linearised.flange2base(q)):
        assert_same_pose(a2b, c2b, 1e-9, 1e-12)
    assert check_model(linearised) is linearised


def test_a_general_chain_turns_each_joint_about_its_axis(rng):
    chain = random_chain(rng)
    q = rng.uniform(-3, 3, JOINT_COUNT)
    expected = np.eye(4)
    for origin, axis, angle in zip(chain.joint2parent, chain.axes, q + chain.joint_offsets_rad):
        turn = np.eye(4)
        turn[:3, :3] = kin.matrix_from_rotvec(axis * angle)  # the emulator's Rodrigues
        expected = expected @ origin @ turn
    assert_same_pose(chain.flange2base(q), expected @ chain.flange2last, 1e-12, 1e-12)
    np.testing.assert_allclose(np.linalg.norm(chain.axes, axis=1), 1.0, atol=1e-15)


# ------------------------------------------------------------------------ Jacobians


def finite_difference_columns(model_at, base_model: RobotModel, q, count: int, h: float = 1e-6) -> np.ndarray:
    """(6, count) central differences of the TCP pose, as small motions in the TCP frame."""
    tcp2base = base_model.tcp2base(q)
    columns = []
    for k in range(count):
        step = np.zeros(count)
        step[k] = h
        plus, minus = model_at(step).tcp2base(q), model_at(-step).tcp2base(q)
        columns.append((small_motion(tcp2base, plus) - small_motion(tcp2base, minus)) / (2 * h))
    return np.stack(columns, axis=1)


def test_joint_offset_jacobian_matches_finite_differences(rng):
    # central differences with h = 1e-6 on lengths of ~1 m: truncation ~h^2 = 1e-12, rounding ~1e-16 / h = 1e-10
    tcp2flange = transform_from_pose_rotvec([0.02, -0.01, 0.2, 0.3, -0.2, 0.1])
    for model in (PRESETS["ur5e"].with_tcp(tcp2flange), RobotModel("random chain", random_chain(rng))):
        q = rng.uniform(-3, 3, size=(4, JOINT_COUNT))
        jacobian = model.joint_offset_jacobian(q)
        assert jacobian.shape == (4, 6, JOINT_COUNT)
        for qi, ji in zip(q, jacobian):
            numeric = finite_difference_columns(model.with_joint_offsets, model, qi, JOINT_COUNT)
            np.testing.assert_allclose(ji, numeric, rtol=0, atol=1e-8)
        np.testing.assert_allclose(model.joint_offset_jacobian(q[0]), jacobian[0], atol=1e-15)


def test_dh_jacobian_matches_finite_differences(rng):
    model = PRESETS["ur5e"].with_tcp(transform_from_pose_rotvec([0.0, 0.05, 0.12, 0.0, 0.4, 0.0]))
    dh0 = model.dh.as_vector()
    assert len(dh0) == len(DH_PARAMETER_NAMES) * JOINT_COUNT

    def model_at(step):
        return model.with_dh(DHParameters.from_vector(dh0 + step))

    q = rng.uniform(-3, 3, size=(3, JOINT_COUNT))
    jacobian = model.dh_jacobian(q)
    assert jacobian.shape == (3, 6, 24)
    for qi, ji in zip(q, jacobian):
        np.testing.assert_allclose(ji, finite_difference_columns(model_at, model, qi, 24), rtol=0, atol=1e-8)
    # the theta columns are the joint offset columns
    np.testing.assert_allclose(jacobian[:, :, :6], model.joint_offset_jacobian(q), rtol=0, atol=1e-12)


def test_joint_jacobian_is_the_emulators_geometric_jacobian_in_the_tcp_frame(rng):
    tcp_offset = [0.0, 0.0, 0.1, 0.0, 0.0, 0.5]
    model = PRESETS["ur5e"].with_tcp(transform_from_pose_rotvec(tcp_offset))
    q = rng.uniform(-3, 3, JOINT_COUNT)
    spatial = np.array(kin.jacobian(list(q), tcp_offset))  # base frame, at the TCP
    rotation = model.tcp2base(q)[:3, :3]
    body = model.joint_offset_jacobian(q)
    np.testing.assert_allclose(np.r_[rotation @ body[:3], rotation @ body[3:]], spatial, rtol=0, atol=1e-12)


def test_a_urdf_chain_has_no_dh_jacobian(rng):
    with pytest.raises(ValueError, match="no DH parameters"):
        RobotModel("random chain", random_chain(rng)).dh_jacobian(np.zeros(JOINT_COUNT))


# ------------------------------------------------------------------------ validation


@pytest.mark.parametrize("change, message", [
    ({"d_m": [0.1625, 0.0, 0.0, 0.1333, 0.0997]}, "must be 6 numbers"),
    ({"d_m": [0.1625, 0.0, math.nan, 0.1333, 0.0997, 0.0996]}, r"d_m\[2\] is nan"),
    ({"a_m": [0.0, -425.0e3, -392.2, 0.0, 0.0, 0.0]}, r"a_m\[1\] is -425000 m, beyond"),
    ({"alpha_rad": [90.0, 0, 0, 90.0, -90.0, 0]}, r"alpha_rad\[0\] is 90 rad"),
])
def test_dh_parameters_refuse_what_no_arm_has(change, message):
    values = {"d_m": PRESETS["ur5e"].dh.d_m, "a_m": PRESETS["ur5e"].dh.a_m, "alpha_rad": PRESETS["ur5e"].dh.alpha_rad}
    with pytest.raises(ValueError, match=message):
        DHParameters(**{**values, **change})


def test_check_model_refuses_millimetres_written_as_metres():
    dh = PRESETS["ur5e"].dh
    in_mm = RobotModel.from_dh("ur5e in mm", DHParameters(d_m=dh.d_m * 1000, a_m=dh.a_m * 1000, alpha_rad=dh.alpha_rad))
    with pytest.raises(ValueError,
                       match=r"at joint angles \(0, 0, 0, 0, 0, 0\) rad the flange is 852\.\d+ m from the base, "
                             r"beyond 20 m"):
        check_model(in_mm)
    far_tcp = PRESETS["ur5e"].with_tcp(transform_from_pose_rotvec([0.0, 0.0, 19.9, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="the TCP is"):
        check_model(far_tcp)


def test_a_chain_refuses_a_zero_axis_and_a_non_rigid_origin(rng):
    chain = random_chain(rng)
    axes = chain.axes.copy()
    axes[3] = 0.0
    with pytest.raises(ValueError, match="the axis of joint 4 is zero"):
        JointChain(chain.joint2parent, axes, chain.flange2last)
    origins = chain.joint2parent.copy()
    origins[1, :3, :3] = rotation_from_rpy([0.1, 0.2, 0.3]) * 1.01
    with pytest.raises(ValueError, match="origin of joint 2"):
        JointChain(origins, chain.axes, chain.flange2last)


def test_check_joint_angles_refuses_degrees_and_nan():
    np.testing.assert_array_equal(check_joint_angles([0.1] * 6), [[0.1] * 6])
    with pytest.raises(ValueError, match="row 1, joint 2 is -90 rad"):
        check_joint_angles([[0.0] * 6, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="row 0, joint 1 is nan"):
        check_joint_angles([math.nan] + [0.0] * 5)
    with pytest.raises(ValueError, match="rows of 6 numbers"):
        check_joint_angles([0.0] * 7)
    with pytest.raises(ValueError, match="expected 6 joint angles"):
        PRESETS["ur5e"].flange2base([0.0] * 5)


# ------------------------------------------------- against ur_rtde on the controller emulator

try:
    import rtde_control
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_control = None


@pytest.mark.slow
@pytest.mark.skipif(rtde_control is None, reason="ur_rtde is not installed")
def test_ur5e_preset_matches_ur_rtdes_forward_kinematics_on_the_emulator(rng):
    from tests.support.emulator_process import free_loopback_host, running_emulator

    tcp_offset = [0.01, -0.02, 0.12, 0.0, 0.3, 0.1]  # tcp2flange, UR pose
    model = PRESETS["ur5e"]
    host = free_loopback_host()
    q_sent = rng.uniform(-np.pi, np.pi, size=(8, JOINT_COUNT))
    q_move = [0.3, -1.4, 1.9, -2.0, -1.5, 0.6]
    with running_emulator({"control": {"tcp_offset": tcp_offset}}, host, time_scale=4.0) as emulator:
        control = rtde_control.RTDEControlInterface(host)
        try:
            # getForwardKinematics(q) sends q only; the controller takes the TCP from input registers
            # 6..11, whatever they hold (see rtde_emulator's docstring): the journal says which
            poses = [control.getForwardKinematics(q.tolist()) for q in q_sent]
            assert control.moveJ(q_move, 3.0, 10.0)
            tcp_pose = control.getForwardKinematics()  # the current pose, with the active TCP
        finally:
            control.disconnect()
        journal = emulator.commands("getForwardKinematics(args)")
    assert [entry["q"] for entry in journal] == [q.tolist() for q in q_sent]  # what the controller computed on
    for q, pose, entry in zip(q_sent, poses, journal):
        tcp2flange = transform_from_pose_rotvec(entry["tcp_offset"])
        assert_same_pose(model.with_tcp(tcp2flange).tcp2base(q), transform_from_pose_rotvec(pose))
    assert_same_pose(model.with_tcp(transform_from_pose_rotvec(tcp_offset)).tcp2base(q_move),
                     transform_from_pose_rotvec(tcp_pose))


# ------------------------------------------------------- a twin's arm: true vs nominal


def test_perturbed_dh_draws_the_issues_errors_from_its_seed():
    nominal = PRESETS["ur5e"].dh
    assert nominal is not None
    true = perturbed_dh(nominal, np.random.default_rng(3))
    delta_theta, delta_d, delta_a, delta_alpha = (true.as_vector() - nominal.as_vector()).reshape(4, JOINT_COUNT)
    assert np.all((np.abs(np.degrees(delta_theta)) >= 0.05) & (np.abs(np.degrees(delta_theta)) <= 0.1))
    for delta in (delta_d, delta_a):
        assert np.all((np.abs(delta) >= 0.2e-3 - 1e-15) & (np.abs(delta) <= 0.5e-3 + 1e-15)), delta
    assert np.all(delta_alpha == 0.0)
    assert 0 < np.sum(delta_theta > 0) < JOINT_COUNT  # both signs drawn
    again = perturbed_dh(nominal, np.random.default_rng(3))
    np.testing.assert_array_equal(again.as_vector(), true.as_vector())
    other = perturbed_dh(nominal, np.random.default_rng(4))
    assert not np.array_equal(other.as_vector(), true.as_vector())
    wide = perturbed_dh(nominal, np.random.default_rng(3), joint_offset_deg=(1.0, 1.0), link_error_mm=(2.0, 2.0))
    np.testing.assert_allclose(np.abs(wide.theta_rad), math.radians(1.0), rtol=1e-12)
    np.testing.assert_allclose(np.abs(wide.d_m - nominal.d_m), 2e-3, rtol=1e-9)


def test_inverse_kinematics_finds_the_joint_angles_near_its_start(rng):
    arm = PerturbedArm.drawn("ur5e", rng)
    model = arm.true.with_tcp(transform_from_pose_rotvec([0.0, 0.01, 0.12, 0.0, 0.0, 0.4]))
    reference = np.array([2.17, -1.31, 1.15, -1.46, -1.48, 2.14])
    for _ in range(10):
        q_true = reference + rng.uniform(-0.3, 0.3, JOINT_COUNT)
        q = inverse_kinematics(model, model.tcp2base(q_true), reference)
        assert q is not None
        assert_same_pose(model.tcp2base(q), model.tcp2base(q_true), 1e-11, 1e-11)
        np.testing.assert_allclose(q, q_true, atol=1e-8)  # the configuration of the start, not another branch
    far = transform_from_pose_rotvec([3.0, 0.0, 0.5, 0.0, 3.1, 0.0])  # 3 m out: beyond a UR5e's 0.85 m
    assert inverse_kinematics(model, far, reference) is None
    with pytest.raises(ValueError, match="expected 6 joint angles to start from"):
        inverse_kinematics(model, far, reference[:5])


def test_inverse_kinematics_agrees_with_the_emulators_analytic_solution(rng):
    """The nominal UR5e: the emulator's analytic IK (Hawkins) and core's damped least squares meet."""
    model = PRESETS["ur5e"]
    start = (2.17, -1.31, 1.15, -1.46, -1.48, 2.14)
    for _ in range(5):
        q_true = np.array(start) + rng.uniform(-0.25, 0.25, JOINT_COUNT)
        pose = kin.forward_kinematics([float(v) for v in q_true])
        analytic = kin.inverse_kinematics(pose, list(start))
        q = inverse_kinematics(model, transform_from_pose_rotvec(pose), np.array(start))
        assert analytic is not None and q is not None
        np.testing.assert_allclose(q, analytic, atol=1e-8)


def test_a_perturbed_arm_is_where_the_true_model_puts_it(rng):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(11))
    np.testing.assert_array_equal(arm.true.dh.as_vector(), arm.nominal.dh.as_vector() + arm.delta.as_vector())
    assert arm.nominal is PRESETS["ur5e"]
    q = rng.uniform(-math.pi, math.pi, size=(7, JOINT_COUNT))
    tcp2flange = transform_from_pose_rotvec([0.02, -0.01, 0.15, 0.1, 0.0, 0.3])
    reported = arm.nominal.with_tcp(tcp2flange).tcp2base(q)  # what the controller reports
    true = arm.true_tcp2base(q, reported)  # the controller's TCP offset rides on the true flange
    np.testing.assert_allclose(true, arm.true.with_tcp(tcp2flange).tcp2base(q), atol=1e-12)
    for one_true, one_reported in zip(true, reported):  # millimetres apart: the model's error
        assert 0.3e-3 < np.linalg.norm(small_motion(one_reported, one_true)[:3]) < 6e-3
    exact = PerturbedArm.exact("ur5e")
    np.testing.assert_allclose(exact.true_tcp2base(q, reported), reported, atol=1e-12)
    with pytest.raises(ValueError, match="no preset 'ur7'"):
        PerturbedArm("ur7", arm.delta)


# ------------------------------------------------------------------ what hand-eye data can tell apart


@pytest.mark.parametrize("preset", UR_PRESETS)
def test_dh_identifiability_finds_the_parameters_the_unknowns_take_up(preset):
    found = dh_identifiability(PRESETS[preset].with_tcp(transform_from_pose_rotvec([0.0, 0.01, 0.15, 0.0, 0.0, 0.3])))
    labels = [dh_parameter_label(k) for k in found.estimated]
    assert [dh_parameter_label(k) for k in found.world_side] == ["theta_1", "d_1"]
    assert [dh_parameter_label(k) for k in found.hand_side] == ["theta_6", "d_6", "a_6", "alpha_6"]
    # joints 2-4 turn about parallel axes: a slide along them is one motion whichever d it is in
    assert {dh_parameter_label(a): dh_parameter_label(b) for a, b in found.merged.items()} == {"d_3": "d_2",
                                                                                                "d_4": "d_2"}
    assert len(labels) == 16 and "d_2" in labels and "d_5" in labels


def test_dh_identifiability_is_found_from_the_axes_not_written_in():
    # tilt the third axis off the second's (alpha_2 = 0.3 rad): d_3 is then its own motion, d_4 still d_3's
    nominal = PRESETS["ur5e"].dh
    assert nominal is not None
    tilted = PRESETS["ur5e"].with_dh(nominal.with_deltas(delta_alpha_rad=[0.0, 0.3, 0.0, 0.0, 0.0, 0.0]))
    found = dh_identifiability(tilted)
    assert {dh_parameter_label(a): dh_parameter_label(b) for a, b in found.merged.items()} == {"d_4": "d_3"}
    assert "d_3" in [dh_parameter_label(k) for k in found.estimated]


def test_the_dh_deltas_left_out_ride_on_fixed_motions_of_the_base_and_the_tcp(rng):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(4))
    tcp = transform_from_pose_rotvec([0.01, -0.02, 0.12, 0.2, -0.1, 0.4])
    nominal = arm.nominal.with_tcp(tcp)
    found = dh_identifiability(nominal)
    converged, base_error, tcp_error = dh_delta_in_model_frames(nominal, arm.delta, found)
    assert nominal.dh is not None
    corrected = nominal.with_dh(DHParameters.from_vector(nominal.dh.as_vector() + converged))
    q = rng.uniform(-3.0, 3.0, (8, JOINT_COUNT))
    np.testing.assert_allclose(base_error @ corrected.tcp2base(q) @ tcp_error, arm.true.with_tcp(tcp).tcp2base(q),
                               rtol=0, atol=1e-12)
    left_out = [*found.world_side, *found.hand_side, *found.merged]
    assert np.all(converged[left_out] == 0.0)
    d = arm.delta.as_vector()
    assert converged[JOINT_COUNT + 1] == pytest.approx(d[JOINT_COUNT + 1] + d[JOINT_COUNT + 2] + d[JOINT_COUNT + 3])
