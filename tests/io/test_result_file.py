"""io/result_file.py: a result file reads back as the CalibrationResult that was written, and
one outside the physical limits of a robot cell, or contradicting itself, is refused where it is read.

Every number of a result file (transforms and their other forms, the intrinsics inside it,
the 1-sigma values, the residuals) is checked by the one reader, ``load_result_mapping``,
so that export, verify and the API alike refuse it, with one line naming the file, the key
and the bound, before any number overflows.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, ResultFileError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.model import CalibrationResult, ImageResidual
from handeye_cli.io.result_file import load_result, load_result_mapping, result_to_mapping, write_result

#: nothing in a hostile file may overflow on its way to the refusal
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def edited(src, dst, edit):
    data = yaml.safe_load(src.read_text())
    edit(data)
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


def move(block: dict, axis: int, value: float) -> None:
    """Set one translation axis of a transform block in the matrix and the translation alike."""
    block["matrix"][axis][3] = value
    block["translation"][axis] = value


def setter(*path, value):
    def edit(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return edit


@pytest.mark.parametrize(
    "edit, message",
    [
        # transforms: the matrix, agreeing with its other keys, beyond the cell
        (lambda d: move(d["transform"], 0, 1e308), r"'transform.matrix' translation is 1e\+308 m long, beyond 20 m"),
        (lambda d: move(d["transform"], 2, -1e6), r"'transform.matrix' translation is 1e\+06 m long, beyond 20 m"),
        (lambda d: move(d["target"], 1, 61.96), r"'target.matrix' translation is 61\.\d+ m long, beyond 20 m"),
        (lambda d: move(d["closed_form"]["transform"], 0, 1e308),
         r"'closed_form.transform.matrix' translation is 1e\+308 m long"),
        (lambda d: d["transform"]["matrix"][0].__setitem__(1, 1e300),
         r"'transform.matrix' rotation is not a rotation matrix \(an entry of magnitude 1e\+300, beyond 1\)"),
        # its other keys: bounded before they are compared with the matrix
        (setter("transform", "translation", 0, value=1e308), r"'transform.translation' is 1e\+308 m long, beyond 20 m"),
        (setter("transform", "quaternion_wxyz", 0, value=1e308),
         r"'transform.quaternion_wxyz'\[0\] is 1e\+308, outside \[-1, 1\]"),
        (setter("target", "rotation_vector", 2, value=-1e308),
         r"'target.rotation_vector'\[2\] is -1e\+308 rad, outside \[-6.28319, 6.28319\] rad"),
        # the intrinsics in it: the camera file's bounds
        (setter("camera", "camera_matrix", 0, 0, value=1e308),
         r"camera: camera_matrix fx is 1e\+308 px, outside \[1, 1e\+06\] px"),
        (setter("camera", "distortion_coefficients", value=[1e308] * 5),
         r"camera: distortion_coefficients k1 is 1e\+308, beyond 1e\+06"),
        (setter("camera", "camera_matrix", 1, 2, value=-1e9), r"camera: camera_matrix cy is -1e\+09 px"),
        (setter("camera", "calibration_rms_px", value=math.nan), r"camera: calibration_rms_px is nan px"),
        # 1-sigma values and residuals: finite, not negative, angles within 180 degrees
        (setter("uncertainty", "transform", "translation_mm", 0, value=math.nan),
         r"'uncertainty.transform.translation_mm'\[0\] is nan mm, outside \[0, inf\] mm"),
        (setter("uncertainty", "target", "rotation_deg", 1, value=-0.5),
         r"'uncertainty.target.rotation_deg'\[1\] is -0.5"),
        (setter("uncertainty", "target", "rotation_deg", value=[0.1, 0.1]),
         r"'uncertainty.target.rotation_deg' must be 3 numbers"),
        (setter("residuals", "reprojection_rms_px", value=-1.0), r"'residuals.reprojection_rms_px' is -1 px"),
        (setter("residuals", "target_scatter_rotation_deg", value=400.0),
         r"'residuals.target_scatter_rotation_deg' is 400 deg, outside \[0, 180\] deg"),
        (setter("residuals", "per_image", "003.png", "pnp_rms_px", value=math.inf),
         r"'residuals.per_image.003.png.pnp_rms_px' is inf px"),
        (setter("residuals", "per_image", "003.png", "corners", value=-4),
         r"'residuals.per_image.003.png.corners' must be a whole number >= 0, got '-4'"),
        (setter("residuals", "motions_used", value="many"), r"'residuals.motions_used' must be a whole number >= 0"),
        (setter("residuals", "singular_values", value=[1.0, "x"]), r"'residuals.singular_values' must be numbers"),
    ],
)
def test_a_result_beyond_physical_bounds_is_refused_naming_file_key_and_bound(solved_eye_in_hand, tmp_path, edit,
                                                                             message):
    path = edited(solved_eye_in_hand, tmp_path / "r.yaml", edit)
    for read in (load_result, load_result_mapping):
        with pytest.raises(DataError, match=message) as err:
            read(path)
        assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


def _result(transform_sigma: np.ndarray) -> CalibrationResult:
    camera = CameraIntrinsics(np.array([[900.0, 0, 480], [0, 900.0, 360], [0, 0, 1]]), np.zeros(5), (960, 720))
    residual = ImageResidual(0.3, 0.5, 0.1, 0.01, 0.05, 54)
    return CalibrationResult(
        "eye-in-hand", transform_from_pose_rotvec([0.06, -0.04, 0.05, 0, 0, 1.6]),
        transform_from_pose_rotvec([0.45, -0.12, 0.01, 3.1, 0, 0]), camera, ["000.png"], {}, [residual],
        transform_sigma=transform_sigma, target_sigma=np.full(6, 1e-4),
    )


def test_a_singular_covariance_writes_no_uncertainty(tmp_path):
    # refine.py gives NaN 1-sigma when its covariance cannot be inverted: the file then
    # says nothing of the uncertainty rather than '.nan', which its reader refuses.
    assert "uncertainty" in result_to_mapping(_result(np.full(6, 1e-4)))
    singular = _result(np.full(6, np.nan))
    assert "uncertainty" not in result_to_mapping(singular)
    write_result(tmp_path / "r.yaml", singular)
    loaded = load_result(tmp_path / "r.yaml")
    assert loaded.transform_sigma is None and np.array_equal(loaded.transform, singular.transform)


def test_load_result_reads_back_the_calibration_result_that_was_written(tmp_path, solved_eye_in_hand):
    # one result type: the file reads back as the CalibrationResult solve made, every field
    # the file holds restored, so that writing it again gives the same file: exactly, but
    # for the 1-sigma values and the error budget's figures, which go through mm -> m -> mm
    # and degrees -> radians -> degrees (1 ulp)
    loaded = load_result(solved_eye_in_hand)
    assert isinstance(loaded, CalibrationResult) and loaded.path == solved_eye_in_hand
    assert loaded.residuals and len(loaded.residuals) == len(loaded.images_used)
    assert loaded.transform_sigma is not None and loaded.closed_form is not None and loaded.refinement
    assert loaded.budget is not None
    write_result(tmp_path / "again.yaml", loaded)
    before, again = (yaml.safe_load(p.read_text()) for p in (solved_eye_in_hand, tmp_path / "again.yaml"))
    for key in ("transform", "target"):
        for name in ("translation_mm", "rotation_deg"):
            np.testing.assert_allclose(again["uncertainty"][key][name], before["uncertainty"][key][name], rtol=1e-15)
    assert_figures_close(again["error_budget"], before["error_budget"])
    assert {**again, "uncertainty": None, "error_budget": None} == {**before, "uncertainty": None,
                                                                    "error_budget": None}


def assert_figures_close(a, b, rtol=1e-15):
    """Two mappings equal key by key: strings exactly, numbers to ``rtol``."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            assert_figures_close(a[key], b[key], rtol)
    elif isinstance(a, str):
        assert a == b
    else:
        np.testing.assert_allclose(a, b, rtol=rtol)


def test_the_error_budget_reads_back_and_an_older_file_has_none(tmp_path, solved_eye_in_hand):
    from handeye_cli.core.budget import ErrorBudget

    data = yaml.safe_load(solved_eye_in_hand.read_text())
    block = data["error_budget"]
    assert block["point_frame"] == "gripper" and block["limiting"] in ("robot", "corners")
    budget = load_result(solved_eye_in_hand).budget
    assert isinstance(budget, ErrorBudget)
    np.testing.assert_allclose(budget.point_cam_m * 1000, block["point_cam_mm"], rtol=1e-15)
    np.testing.assert_allclose(budget.point_sigma_m * 1000, block["point_sigma_mm"], rtol=1e-15)
    np.testing.assert_allclose(budget.point_sigma_robot_m * 1000, block["point_sigma_robot_mm"], rtol=1e-15)
    np.testing.assert_allclose(budget.point_sigma_corners_m * 1000, block["point_sigma_corners_mm"], rtol=1e-15)
    assert budget.point_total_m * 1000 == pytest.approx(block["point_total_mm"], rel=1e-15)
    assert budget.point_total_robot_m * 1000 == pytest.approx(block["point_total_robot_mm"], rel=1e-15)
    assert budget.point_total_corners_m * 1000 == pytest.approx(block["point_total_corners_mm"], rel=1e-15)
    np.testing.assert_allclose(budget.x_sigma_robot[:3] * 1000, block["transform_robot"]["translation_mm"],
                               rtol=1e-15)
    np.testing.assert_allclose(np.rad2deg(budget.x_sigma_corners[3:]), block["transform_corners"]["rotation_deg"],
                               rtol=1e-15)
    assert (budget.limiting, budget.advice) == (block["limiting"], block["advice"])
    # the parts are those of the stated 1-sigma
    np.testing.assert_allclose(budget.x_sigma_robot**2 + budget.x_sigma_corners**2,
                               load_result(solved_eye_in_hand).transform_sigma**2, rtol=1e-9)
    older = load_result(edited(solved_eye_in_hand, tmp_path / "old.yaml", lambda d: d.pop("error_budget")))
    assert older.budget is None and older.transform_sigma is not None
    write_result(tmp_path / "again.yaml", older)  # and writes none
    assert "error_budget" not in yaml.safe_load((tmp_path / "again.yaml").read_text())


@pytest.mark.parametrize(("edit", "message"), [
    (setter("error_budget", "point_sigma_mm", value=[0.1, float("nan"), 0.1]), r"'error_budget.point_sigma_mm'"),
    (setter("error_budget", "point_total_mm", value=-1.0), r"'error_budget.point_total_mm'"),
    # found by HANDEYE_FUZZ_SCALE=25 (seed 3678): a total in a list was a TypeError when read
    (setter("error_budget", "point_total_corners_mm", value=[0.1]),
     r"'error_budget.point_total_corners_mm' must be one number \(mm\), got '\[0.1\]'"),
    (setter("error_budget", "point_cam_mm", value=[0.0, 0.0]), r"'error_budget.point_cam_mm' must be 3 numbers"),
    (setter("error_budget", "limiting", value="luck"), r"'error_budget.limiting' must be robot or corners"),
    (setter("error_budget", "transform_robot", value={"translation_mm": [0.1, 0.1, 0.1]}),
     r"'error_budget.transform_robot' needs translation_mm and rotation_deg"),
    (lambda d: d["error_budget"].pop("advice"), r"'error_budget' has no 'advice'"),
    (setter("error_budget", value=[1, 2]), r"'error_budget' must be a mapping"),
])
def test_an_error_budget_that_is_no_budget_is_refused(solved_eye_in_hand, tmp_path, edit, message):
    with pytest.raises(ResultFileError, match=message):
        load_result(edited(solved_eye_in_hand, tmp_path / "r.yaml", edit))


def test_an_older_result_file_without_residuals_reads_with_the_defaults(tmp_path, solved_eye_in_hand):
    def strip(data):
        for key in ("uncertainty", "closed_form", "refinement", "notes", "warnings", "model_choice"):
            data.pop(key, None)
        data["residuals"] = {}

    loaded = load_result(edited(solved_eye_in_hand, tmp_path / "old.yaml", strip))
    assert loaded.images_used and loaded.per_image_pnp_rms_px == {}
    assert all(math.isnan(r.pnp_rms_px) and r.corners == 0 for r in loaded.residuals)
    assert loaded.transform_sigma is None and loaded.closed_form is None and np.isnan(loaded.singular_values).all()
    assert (loaded.warnings, loaded.notes, loaded.refinement, loaded.model_choice) == ([], [], {}, {})


# ------------------------------------------------------------------ contradictions; odd solves


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["transform"]["translation"].__setitem__(0, d["transform"]["translation"][0] + 0.01),
         r"'transform.translation' is 10 mm from the translation of 'transform.matrix'"),
        (lambda d: d["target"].__setitem__("quaternion_wxyz", [1.0, 0.0, 0.0, 0.0]),
         r"'target.quaternion_wxyz' is a rotation .* deg from that of 'target.matrix'"),
        (lambda d: d["transform"]["rpy_deg"].__setitem__(2, d["transform"]["rpy_deg"][2] + 1.0),
         r"'transform.rpy_deg' is a rotation 1 deg from"),
        (lambda d: d["transform"].__setitem__("rotation_vector", [0.0, 0.0]),
         r"'transform.rotation_vector' must be 3 finite numbers"),
        (lambda d: d.__setitem__("format_version", 2), r"format_version 2 is not the version 1 this handeye"),
        (lambda d: d.__setitem__("format_version", "1.0"), r"format_version '1.0' is not the version 1"),
        # found by HANDEYE_FUZZ_SCALE=25 (seed 3238): a list is no setup, and was a TypeError
        (lambda d: d.__setitem__("setup", [d["setup"]]),
         r"'setup' must be eye-in-hand or eye-to-hand, got \['eye-in-hand'\]"),
        (lambda d: d.__setitem__("setup", {"eye-in-hand": None}), r"'setup' must be eye-in-hand or eye-to-hand"),
    ],
)
def test_a_result_that_contradicts_itself_is_refused(solved_eye_in_hand, tmp_path, edit, message):
    path = edited(solved_eye_in_hand, tmp_path / "r.yaml", edit)
    with pytest.raises(ResultFileError, match=message):
        load_result(path)


def test_the_quaternion_sign_does_not_matter(solved_eye_in_hand, tmp_path):
    def flip(d):
        d["transform"]["quaternion_wxyz"] = [-v for v in d["transform"]["quaternion_wxyz"]]
        del d["format_version"]  # an older or hand-written file without it reads as version 1
    path = edited(solved_eye_in_hand, tmp_path / "r.yaml", flip)
    assert np.array_equal(load_result(path).transform, load_result(solved_eye_in_hand).transform)


def _solved(rng_seed: int = 5, **options: object):
    from handeye_cli.pipeline.solve import SolveOptions, solve_observations

    from ..synthetic import synthetic

    return solve_observations(synthetic(np.random.default_rng(rng_seed), n=8).obs, SolveOptions(**options))


@pytest.mark.parametrize("where, value", [("transform", 1e6), ("transform", 1e308), ("target", -25.0)])
def test_a_result_beyond_the_cell_is_not_written(tmp_path, where, value):
    result = _solved()
    path = tmp_path / "handeye.yaml"
    write_result(path, result)
    before = path.read_bytes()
    far = getattr(result, where).copy()
    far[0, 3] = value
    # main: written, and then refused by verify, export and the API ("beyond 20 m")
    with pytest.raises(ResultFileError) as err:
        write_result(path, replace(result, **{where: far}))
    message = str(err.value)
    assert message.startswith(f"{path} not written: its readers would refuse it (")
    assert "beyond 20 m" in message and "\n" not in message
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["handeye.yaml"]


def test_a_result_of_an_opencv_method_reads_back(tmp_path):
    result = _solved(method="tsai", refine=False)  # no Daniilidis matrix: no singular values
    assert np.isnan(result.singular_values).all()
    write_result(tmp_path / "handeye.yaml", result)
    # main: "'residuals.singular_values'[0] is nan, outside [0, inf]": solve wrote a file verify refused
    loaded = load_result(tmp_path / "handeye.yaml")
    np.testing.assert_array_equal(loaded.transform, result.transform)
    assert np.isnan(loaded.singular_values).all()
