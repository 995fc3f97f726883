import numpy as np
import pytest

from handeye_cli.core import geometry as g

from ..conftest import random_transform


def test_invert_transform_round_trip(rng):
    for _ in range(20):
        a2b = random_transform(rng)
        assert np.allclose(g.invert_transform(a2b) @ a2b, np.eye(4), atol=1e-12)


def test_dual_quaternion_round_trip(rng):
    for _ in range(50):
        a2b = random_transform(rng, rot_scale=2.0)
        dq = g.dual_quaternion_from_transform(a2b)
        assert dq.shape == (8,)
        assert dq[0] >= 0
        # unit dual quaternion: |q| = 1 and q . q' = 0
        assert np.isclose(dq[:4] @ dq[:4], 1.0)
        assert abs(dq[:4] @ dq[4:]) < 1e-12
        assert np.allclose(g.transform_from_dual_quaternion(dq), a2b, atol=1e-12)


def test_dual_quaternion_product_is_transform_product(rng):
    a2b, b2c = random_transform(rng), random_transform(rng)
    qa, qb = g.dual_quaternion_from_transform(a2b), g.dual_quaternion_from_transform(b2c)
    # (p + e p')(q + e q') = pq + e (p q' + p' q)
    real = g.quaternion_multiply(qb[:4], qa[:4])
    dual = g.quaternion_multiply(qb[:4], qa[4:]) + g.quaternion_multiply(qb[4:], qa[:4])
    assert np.allclose(g.transform_from_dual_quaternion(np.r_[real, dual]), b2c @ a2b, atol=1e-12)


def test_quaternion_order_is_wxyz():
    rot_z_90 = g.rotation_from_rotvec([0, 0, np.pi / 2])
    q = g.quaternion_wxyz_from_rotation(rot_z_90)
    assert np.allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert g.quaternions_equal(q, -q)
    assert not g.quaternions_equal(q, [1, 0, 0, 0])


def test_rpy_is_fixed_axis_xyz():
    roll, pitch, yaw = 0.1, -0.2, 0.3
    rx = g.rotation_from_rotvec([roll, 0, 0])
    ry = g.rotation_from_rotvec([0, pitch, 0])
    rz = g.rotation_from_rotvec([0, 0, yaw])
    assert np.allclose(g.rotation_from_rpy([roll, pitch, yaw]), rz @ ry @ rx)
    assert np.allclose(g.rpy_from_rotation(rz @ ry @ rx), [roll, pitch, yaw])


def test_ur_pose_round_trip(rng):
    poses = np.c_[rng.normal(size=(10, 3)), rng.uniform(-1, 1, size=(10, 3))]
    mats = g.transform_from_pose_rotvec(poses)
    assert mats.shape == (10, 4, 4)
    assert np.allclose(g.pose_rotvec_from_transform(mats), poses, atol=1e-12)


def test_screw_parameters_are_frame_invariant(rng):
    motion = random_transform(rng)
    frame = random_transform(rng)
    angle, pitch = g.screw_parameters(motion)
    angle2, pitch2 = g.screw_parameters(frame @ motion @ g.invert_transform(frame))
    assert np.isclose(angle, angle2) and np.isclose(pitch, pitch2)


def test_check_transform_messages():
    with pytest.raises(ValueError, match=r"shape \(4, 4\), got \(3, 3\)"):
        g.check_transform(np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="not a rotation matrix"):
        g.check_transform(bad)
    with pytest.raises(ValueError, match=r"shape \(8,\), got \(7,\)"):
        g.transform_from_dual_quaternion(np.zeros(7))


def test_mean_transform_of_identical_is_itself(rng):
    a2b = random_transform(rng)
    assert np.allclose(g.mean_transform(np.stack([a2b] * 5)), a2b)


def test_mean_transforms_of_sets_are_each_sets_mean(rng):
    # the bad-pose search takes the mean board pose of 80 hypotheses at once (main: a ValueError)
    sets = np.array([[random_transform(rng) for _ in range(3)] for _ in range(7)])
    means = g.mean_transform(sets)
    assert means.shape == (7, 4, 4)
    for one, mean in zip(sets, means):
        np.testing.assert_array_equal(mean, g.mean_transform(one))


def test_rotation_conversions_match_scipy(rng):
    # geometry.py converts rotations in numpy; scipy's Rotation is the reference here.
    from scipy.spatial.transform import Rotation

    rv = rng.normal(size=(500, 3))
    rv[:50] *= 1e-7  # tiny angles
    rv[50:100] *= np.pi / np.linalg.norm(rv[50:100], axis=1, keepdims=True) * (1 - 1e-9)  # near pi
    mats = Rotation.from_rotvec(rv).as_matrix()
    assert np.abs(g.rotation_from_rotvec(rv) - mats).max() < 1e-12
    ref_rv = Rotation.from_matrix(mats).as_rotvec()
    assert np.abs(g.rotvec_from_rotation(mats) - ref_rv).max() < 1e-7
    q = g.quaternion_wxyz_from_rotation(mats)
    q_ref = np.roll(Rotation.from_matrix(mats).as_quat(), 1, axis=1)
    q_ref *= np.where(q_ref[:, :1] < 0, -1, 1)
    assert all(g.quaternions_equal(a, b, atol=1e-12) for a, b in zip(q, q_ref))
    assert np.abs(g.rotation_from_quaternion_wxyz(q) - mats).max() < 1e-12
    rpy = Rotation.from_matrix(mats).as_euler("xyz")
    assert np.abs(g.rotation_from_rpy(rpy) - mats).max() < 1e-12
    assert np.abs(g.rotation_from_rpy(g.rpy_from_rotation(mats)) - mats).max() < 1e-12


def test_rpy_at_gimbal_lock_round_trips():
    for pitch in (np.pi / 2, -np.pi / 2):
        rot = g.rotation_from_rpy([0.3, pitch, -0.2])
        assert np.allclose(g.rotation_from_rpy(g.rpy_from_rotation(rot)), rot, atol=1e-12)
