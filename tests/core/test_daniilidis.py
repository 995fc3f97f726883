import cv2
import numpy as np
import pytest

from handeye_cli.core import daniilidis as dq
from handeye_cli.core.geometry import invert_transform, transform_difference, transform_from_rotation_translation

from ..conftest import random_transform


def chain(rng, n, setup, noise_rot=0.0, noise_trans=0.0):
    """Synthetic poses: returns (gripper2base, target2cam, truth X, truth target2world)."""
    x = random_transform(rng)
    target2world = random_transform(rng)
    gripper2base = np.array([random_transform(rng, 0.6, 0.3) for _ in range(n)])
    hand2world = gripper2base if setup == "eye-in-hand" else invert_transform(gripper2base)
    target2cam = np.array([invert_transform(h @ x) @ target2world for h in hand2world])
    if noise_rot or noise_trans:
        target2cam = np.array(
            [random_transform(rng, noise_rot, noise_trans) @ t for t in target2cam]
        )
    return gripper2base, target2cam, x, target2world


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_exact_on_noise_free_motions(rng, setup):
    for _ in range(5):
        g2b, t2c, x, _ = chain(rng, 8, setup)
        hand2world = g2b if setup == "eye-in-hand" else invert_transform(g2b)
        a, b, _ = dq.motions_from_poses(hand2world, t2c)
        sol = dq.solve_ax_xb(a, b)
        assert np.abs(sol.x - x).max() < 1e-9
        # rank 6: two vanishing singular values, six clearly non-zero
        assert sol.singular_values[6] < 1e-9 and sol.singular_values[5] > 1e-3


def test_two_motions_are_enough(rng):
    g2b, t2c, x, _ = chain(rng, 3, "eye-in-hand")
    a, b, _ = dq.motions_from_poses(g2b, t2c, pairs=[[0, 1], [1, 2]])
    assert np.abs(dq.solve_ax_xb(a, b).x - x).max() < 1e-9


def test_agrees_with_opencv_daniilidis_on_noisy_data(rng):
    g2b, t2c, x, _ = chain(rng, 15, "eye-in-hand", noise_rot=1e-3, noise_trans=1e-3)
    a, b, _ = dq.motions_from_poses(g2b, t2c)
    ours = dq.solve_ax_xb(a, b).x
    rot, trans = cv2.calibrateHandEye(
        g2b[:, :3, :3], g2b[:, :3, 3], t2c[:, :3, :3], t2c[:, :3, 3], method=cv2.CALIB_HAND_EYE_DANIILIDIS
    )
    theirs = transform_from_rotation_translation(rot, trans.ravel())
    dt, dr = transform_difference(ours, theirs)
    # Same method and the same (all-pairs) motions: agreement to numerical precision,
    # far below the 1 mm / 0.06 deg noise the data carry.
    assert dt < 1e-6 and dr < 1e-6
    dt_true, dr_true = transform_difference(ours, x)
    assert dt_true < 0.01 and np.rad2deg(dr_true) < 0.5


def test_motion_signs_do_not_matter(rng):
    # A motion and its inverse describe the same pair of poses; the solver must accept both.
    g2b, t2c, x, _ = chain(rng, 6, "eye-in-hand")
    a, b, _ = dq.motions_from_poses(g2b, t2c)
    a2 = np.concatenate([a, invert_transform(a)])
    b2 = np.concatenate([b, invert_transform(b)])
    assert np.abs(dq.solve_ax_xb(a2, b2).x - x).max() < 1e-9


def test_small_and_half_turn_motions_are_left_out(rng):
    g2b, t2c, x, _ = chain(rng, 6, "eye-in-hand")
    # duplicate pose 0 (zero motion) and add a pose rotated by exactly 180 degrees about z
    half = np.eye(4)
    half[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    extra_g = np.stack([g2b[0], g2b[0] @ half])
    target2base = g2b[0] @ x @ t2c[0]
    extra_t = np.array([invert_transform(g @ x) @ target2base for g in extra_g])
    g_all = np.concatenate([g2b[:1], extra_g])
    t_all = np.concatenate([t2c[:1], extra_t])
    a, b, _ = dq.motions_from_poses(g_all, t_all, pairs=[[0, 1], [0, 2]])
    mask = dq.usable_motion_mask(a, b)
    assert not mask.any()
    a_full, b_full, _ = dq.motions_from_poses(np.concatenate([g2b, extra_g]), np.concatenate([t2c, extra_t]))
    sol = dq.solve_ax_xb(a_full, b_full)
    assert sol.motions_dropped >= 2
    assert np.abs(sol.x - x).max() < 1e-9


def test_too_few_motions_raise(rng):
    g2b, t2c, _, _ = chain(rng, 2, "eye-in-hand")
    a, b, _ = dq.motions_from_poses(g2b, t2c)
    with pytest.raises(ValueError, match="at least 2 are needed"):
        dq.solve_ax_xb(a, b)


def test_parallel_axes_are_rank_deficient(rng):
    # All rotations about the same axis: the translation along it is not determined (rank 5).
    x = random_transform(rng)
    target2base = random_transform(rng)
    g2b = []
    for k in range(6):
        rot = transform_from_rotation_translation(
            cv2.Rodrigues(np.array([0.0, 0.0, 0.3 * (k + 1)]))[0], rng.normal(size=3) * 0.1
        )
        g2b.append(rot)
    g2b = np.array(g2b)
    t2c = np.array([invert_transform(g @ x) @ target2base for g in g2b])
    a, b, _ = dq.motions_from_poses(g2b, t2c)
    sol = dq.solve_ax_xb(a, b)
    assert sol.singular_values[5] < 1e-9


def test_shape_errors_name_expected_and_got():
    with pytest.raises(ValueError, match=r"\(M, 4, 4\), got \(3, 4, 4\) and \(2, 4, 4\)"):
        dq.solve_ax_xb(np.zeros((3, 4, 4)), np.zeros((2, 4, 4)))


def test_pair_index_decoding_matches_triu_indices():
    for n in (2, 3, 7, 64, 301):
        i, j = np.triu_indices(n, k=1)
        got = dq.pairs_from_linear_index(n, np.arange(dq.pair_count(n)))
        np.testing.assert_array_equal(got, np.stack([i, j], axis=1))
    n = 100_000  # 5e9 pairs: decoded without building them
    got = dq.pairs_from_linear_index(n, [0, n - 2, n - 1, dq.pair_count(n) - 1])
    np.testing.assert_array_equal(got, [[0, 1], [0, n - 1], [1, 2], [n - 2, n - 1]])


def test_every_pair_while_few_then_a_bounded_well_rotated_set(rng):
    small = np.array([random_transform(rng) for _ in range(40)])
    np.testing.assert_array_equal(dq.motion_pairs(small), np.stack(np.triu_indices(40, 1), axis=1))
    many = np.array([random_transform(rng) for _ in range(3000)])
    pairs = dq.motion_pairs(many, max_pairs=2000)
    assert len(pairs) <= 3000 and np.all(pairs[:, 0] < pairs[:, 1]) and len(np.unique(pairs, axis=0)) == len(pairs)
    assert np.bincount(pairs.ravel(), minlength=3000).min() >= 1  # every image takes part
    rot = many[:, :3, :3]
    chosen = np.rad2deg(dq.rotation_angle(np.swapaxes(rot[pairs[:, 0]], 1, 2) @ rot[pairs[:, 1]]))
    spread = dq.pairs_from_linear_index(3000, rng.integers(0, dq.pair_count(3000), 3000))
    spread = spread[spread[:, 0] != spread[:, 1]]
    typical = np.rad2deg(dq.rotation_angle(np.swapaxes(rot[spread[:, 0]], 1, 2) @ rot[spread[:, 1]]))
    # the chosen motions rotate more than pairs drawn at random, and none is near 0 or 180 deg
    assert np.median(chosen) > np.median(typical) + 10.0
    assert chosen.min() > 2.0 and chosen.max() < 178.0


def test_bounded_pairs_solve_as_well_as_all_pairs(rng):
    """300 noisy poses: the bounded set (2000 of 44850 pairs) lands as close to the truth."""
    hand, cam, x_true, _ = chain(rng, 300, "eye-in-hand", noise_rot=np.deg2rad(0.01), noise_trans=1e-4)
    every = dq.solve_ax_xb(*dq.motions_from_poses(hand, cam, np.stack(np.triu_indices(300, 1), axis=1))[:2])
    bounded = dq.solve_ax_xb(*dq.motions_from_poses(hand, cam)[:2])
    assert bounded.motions_used + bounded.motions_dropped <= 2000 < every.motions_used
    dt_all, dr_all = transform_difference(every.x, x_true)
    dt_b, dr_b = transform_difference(bounded.x, x_true)
    # the same accuracy within a factor 1.5 (a bound on sampling luck over 2000 of 44850 motions)
    assert dt_b < 1.5 * dt_all + 5e-5 and dr_b < 1.5 * dr_all + 1e-5, (dt_b, dt_all, dr_b, dr_all)


def test_null_vectors_combined_in_a_batch_as_one_by_one(rng):
    # the bad-pose search combines its hypotheses' null vectors at once (main: no batch)
    hand, cam, _, _ = chain(rng, 12, "eye-in-hand", noise_rot=1e-3, noise_trans=1e-3)
    a, b, _ = dq.motions_from_poses(hand, cam)
    vt = np.array([np.linalg.svd(dq.motion_blocks(a[k:k + 3], b[k:k + 3]).reshape(-1, 8))[2] for k in range(40)])
    v7, v8 = vt[:, 6], vt[:, 7]
    v7[5] = v8[5] = 0.0  # no unit dual quaternion in that null space
    batch = dq.combine_null_vectors(v7, v8)
    assert np.isnan(batch[5]).all()
    for k in set(range(40)) - {5}:
        np.testing.assert_array_equal(batch[k], dq._combine_null_vectors(v7[k], v8[k]))
    with pytest.raises(ValueError, match="no unit dual quaternion"):
        dq._combine_null_vectors(v7[5], v8[5])


def test_the_root_taken_is_the_answer_whichever_basis_the_svd_gives_of_the_null_space(rng):
    """The null space of T holds the answer (q, q') and the spurious (0, q). The SVD gives any
    orthonormal basis of it; when v8 lies near (0, q) with noise in its real part and the
    quadratic is taken in l2/l1, the larger raw q.q was the spurious root's: a planned twin
    session's convention check solved X 49 km and 180 degrees off and refused good data.
    Here the basis is turned by small angles, the spurious direction given a little real part
    (as noise leaves it), and every combination must return X (before the fix 398 of these 3000
    were off, by up to 1.9e7 m)."""
    from handeye_cli.core.geometry import dual_quaternion_from_transform, transform_from_dual_quaternion

    wrong = []
    for k in range(3000):
        x = random_transform(rng)
        xq = dual_quaternion_from_transform(x)
        q, e1 = xq[:4], xq / np.linalg.norm(xq)
        d = rng.normal(size=4)
        d -= (d @ q) * q
        eps = 10 ** rng.uniform(-7, -3)
        e2 = np.r_[eps * d / np.linalg.norm(d), q]
        e2 -= (e2 @ e1) * e1
        e2 /= np.linalg.norm(e2)
        th = rng.normal(0.0, 3 * eps)
        v7, v8 = np.cos(th) * e1 + np.sin(th) * e2, (-1) ** k * (np.cos(th) * e2 - np.sin(th) * e1)
        dt, dr = transform_difference(transform_from_dual_quaternion(dq._combine_null_vectors(v7, v8)), x)
        if dt > 1e-9 or dr > 1e-9:
            wrong.append((k, dt, dr))
    assert not wrong, wrong[:5]


def test_motion_sets_solved_at_once_as_one_by_one(rng):
    # the convention check's readings and the closed form's folds are solved in one batch:
    # each set's X and singular values are those solve_ax_xb gives on its motions alone
    hand, cam, _, _ = chain(rng, 10, "eye-in-hand", noise_rot=1e-3, noise_trans=1e-3)
    a, b, _ = dq.motions_from_poses(hand, cam)
    used = rng.random((6, len(a))) < 0.5
    used[:, :2] = True
    used[3, 2:] = False  # two motions only
    x_dq, sv = dq.solve_motion_sets(dq.motion_blocks(a, b), used)
    for k, mask in enumerate(used):
        alone = dq.solve_ax_xb(a[mask], b[mask])
        assert np.abs(dq.transform_from_dual_quaternion(x_dq[k]) - alone.x).max() < 1e-12
        np.testing.assert_allclose(sv[k], alone.singular_values, rtol=1e-12, atol=1e-14)
    # each set its own blocks (readings of the robot poses against one B)
    hands = np.stack([hand, hand @ random_transform(rng, 0.0, 0.1)])
    a2 = np.stack([dq.motions_from_poses(h, cam)[0] for h in hands])
    own = dq.blocks_of_dual_quaternions(dq.dual_quaternion_from_transform(a2), dq.dual_quaternion_from_transform(b))
    np.testing.assert_array_equal(own[0], dq.motion_blocks(a2[0], b))
    x2, _ = dq.solve_motion_sets(own, np.ones((2, len(b)), dtype=bool))
    for k in range(2):
        assert np.abs(dq.transform_from_dual_quaternion(x2[k]) - dq.solve_ax_xb(a2[k], b).x).max() < 1e-12


def test_a_motion_set_without_answer_is_nan_and_the_others_are_solved(rng):
    hand, cam, x, _ = chain(rng, 6, "eye-in-hand")
    a, b, _ = dq.motions_from_poses(hand, cam)
    blocks = np.stack([dq.motion_blocks(a, b)] * 3)
    blocks[1] = 0.0  # no motion at all: a null space of every direction, no unit dual quaternion chosen
    blocks[2, 0, 0, 0] = np.nan  # LAPACK refuses this set's SVD
    x_dq, sv = dq.solve_motion_sets(blocks, np.ones((3, len(a)), dtype=bool))
    assert np.abs(dq.transform_from_dual_quaternion(x_dq[0]) - x).max() < 1e-9
    assert np.isnan(x_dq[2]).all() and np.isnan(sv[2]).all()
    assert np.all(sv[1] == 0.0) and np.isnan(x_dq[1]).all()
