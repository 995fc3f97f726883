"""core/limits.py: the physical limits of a robot cell, and the checks every reader shares."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_cli.core.camera import CameraIntrinsics, check_intrinsics_bounds
from handeye_cli.core.limits import (
    MAX_DISTORTION_COEFFICIENT,
    MAX_FOCAL_PX,
    MAX_SENSOR_TILT_RAD,
    MAX_TRANSLATION_M,
    MIN_FOCAL_PX,
    check_bounded,
    check_cell_transform,
    check_translation,
    safe_norm,
)

from ..conftest import random_transform

#: a hostile value must be refused, never overflow on the way
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

K = np.array([[900.0, 0.0, 640.0], [0.0, 900.0, 480.0], [0.0, 0.0, 1.0]])


def test_a_transform_of_a_real_cell_passes_as_it_is(rng):
    for _ in range(20):
        a2b = random_transform(rng, rot_scale=2.0, trans_scale=2.0)
        assert np.array_equal(check_cell_transform(a2b, "cam2gripper"), a2b)


@pytest.mark.parametrize("value", [1e308, -1e308, 1e6, MAX_TRANSLATION_M * 1.001])
def test_a_translation_beyond_the_cell_is_refused(value):
    a2b = np.eye(4)
    a2b[1, 3] = value
    with pytest.raises(ValueError) as err:
        check_cell_transform(a2b, "cam2gripper")
    assert f"cam2gripper translation is {abs(value):.6g} m long, beyond {MAX_TRANSLATION_M:g} m" in str(err.value)


def test_the_length_of_a_translation_counts_not_its_largest_axis():
    just = MAX_TRANSLATION_M / np.sqrt(3.0) * 1.001  # each axis well inside, the length just beyond
    with pytest.raises(ValueError, match="beyond"):
        check_translation([just, just, just])
    assert safe_norm([1e308, 1e308, 0.0]) == pytest.approx(np.sqrt(2.0) * 1e308)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m.__setitem__((0, 1), 1e300), r"an entry of magnitude 1e\+300, beyond 1"),
        (lambda m: m.__setitem__((0, 0), -1e200), r"an entry of magnitude 1e\+200, beyond 1"),
        (lambda m: m.__setitem__((2, 2), -1.0), "not a rotation matrix"),
        (lambda m: m.__setitem__((0, 0), 1.0 + 1e-3), "not a rotation matrix"),
        (lambda m: m.__setitem__((3, 0), 1.0), "last row must be"),
        (lambda m: m.__setitem__((1, 3), np.nan), "NaN or infinite"),
    ],
)
def test_a_matrix_that_is_no_rigid_transform_is_refused_without_overflow(edit, message):
    a2b = np.eye(4)
    edit(a2b)
    with pytest.raises(ValueError, match=message):
        check_cell_transform(a2b, "target2base")


def test_bounded_figures_name_the_value_out_of_bounds():
    assert check_bounded([0.0, 2.5], "sigma", 0.0, np.inf).tolist() == [0.0, 2.5]
    with pytest.raises(ValueError, match=r"sigma\[1\] is -1 mm, outside \[0, inf\] mm"):
        check_bounded([0.0, -1.0], "sigma", 0.0, np.inf, " mm")
    with pytest.raises(ValueError, match=r"rms is nan px"):
        check_bounded(float("nan"), "rms", 0.0, np.inf, " px")
    with pytest.raises(ValueError, match="must be numbers"):
        check_bounded("far", "rms", 0.0, np.inf)


@pytest.mark.parametrize(
    "k_edit, dist, message",
    [
        ({(0, 0): 1e308}, None, r"camera_matrix fx is 1e\+308 px, outside \[1, 1e\+06\] px"),
        ({(1, 1): MAX_FOCAL_PX * 2}, None, r"camera_matrix fy is 2e\+06 px"),
        ({(0, 0): MIN_FOCAL_PX / 2}, None, r"camera_matrix fx is 0.5 px"),
        ({(0, 2): 1e308}, None, r"camera_matrix cx is 1e\+308 px, outside \[-1280, 2560\] px"),
        ({(1, 2): -961.0}, None, r"camera_matrix cy is -961 px, outside \[-960, 1920\] px"),
        ({(0, 1): 3.0}, None, r"camera_matrix has a skew of 3"),
        ({(2, 2): 2.0}, None, r"camera_matrix must be \[\[fx, 0, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"),
        ({}, [1e308] * 5, r"distortion_coefficients k1 is 1e\+308, beyond 1e\+06 by magnitude"),
        ({}, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -MAX_DISTORTION_COEFFICIENT * 10], r"k6 is -1e\+07"),
        ({}, [0.0] * 12 + [0.0, MAX_SENSOR_TILT_RAD + 0.01], r"tau_y is 0.795398 rad, beyond 0.785398 rad"),
    ],
)
def test_intrinsics_no_real_camera_has_are_refused(k_edit, dist, message):
    k = K.copy()
    for index, value in k_edit.items():
        k[index] = value
    camera = CameraIntrinsics(k, np.zeros(5) if dist is None else np.array(dist), (1280, 960))
    with pytest.raises(ValueError, match=message):
        check_intrinsics_bounds(camera)


def test_intrinsics_at_the_bounds_pass():
    # a long lens, a principal point off a crop, rational coefficients of a few thousand
    k = np.array([[MAX_FOCAL_PX, 0.0, -1280.0], [0.0, MIN_FOCAL_PX, 1920.0], [0.0, 0.0, 1.0]])
    dist = np.array([1.2, 3000.0, 0.0, 0.0, -4000.0, 1.1, 2900.0, -MAX_DISTORTION_COEFFICIENT])
    camera = CameraIntrinsics(k, dist, (1280, 960))
    assert check_intrinsics_bounds(camera) is camera
    # without an image size, the largest image stands in for it
    assert check_intrinsics_bounds(CameraIntrinsics(np.array([[900.0, 0, 1e5], [0, 900.0, 1e5], [0, 0, 1]])))


def test_safe_norms_of_rows_never_overflow_on_the_way():
    import warnings

    from handeye_cli.core.limits import safe_norms

    rows = np.array([[1e308, 1e308, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.7e308, 1.7e308, 1.7e308]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lengths = safe_norms(rows)
    np.testing.assert_allclose(lengths[:3], [np.sqrt(2) * 1e308, 5.0, 0.0])
    assert lengths[3] == np.inf


@pytest.mark.parametrize("value, problem", [
    (0.5, None), (100.0, None), (np.float32(2.0), None), (1, None),
    (100.5, "beyond"), (1e9, "beyond"),
    (0.0, "not positive"), (-1.0, "not positive"), (float("nan"), "not positive"), (float("inf"), "not positive"),
    (True, "not positive"), ("1", "not positive"), (None, "not positive"),
])
def test_a_noise_level_is_a_positive_real_number_within_its_bound(value, problem):
    from handeye_cli.core.limits import noise_problem

    assert noise_problem(value, 100.0) == problem


def test_the_plans_noise_of_the_wrong_kind_is_one_usage_error_not_a_type_error():
    """PlanNoise(robot_sigma_m='x') raised TypeError from math.isfinite before the shared check."""
    from handeye_cli.core.errors import UsageError
    from handeye_cli.core.plan import PlanNoise

    with pytest.raises(UsageError, match=r"must be a positive number, got robot_sigma_m 'x': check `robot_sigma_m`"):
        PlanNoise(robot_sigma_m="x")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"beyond any robot cell's, got robot_sigma_rad 1 \(at most 0.1745 rad\)"):
        PlanNoise(robot_sigma_rad=1.0)
