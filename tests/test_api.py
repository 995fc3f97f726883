"""The Python API (handeye_cli.api) on simulated sessions: the same numbers as the CLI."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import handeye_cli
from handeye_cli import api
from handeye_cli.app.solve import solve
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import transform_difference

#: solves rendered sessions through the API and the command line: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def api_session(tmp_path_factory) -> tuple[Path, api.SimulatedSession]:
    """An eye-to-hand session rendered through the API itself."""
    out = tmp_path_factory.mktemp("api-session")
    sim = api.simulate_session(out, api.SimulateOptions(setup="eye-to-hand", n_poses=10, seed=21, image_size=(960,
                                                        720)), jobs=1)
    return out, sim


def solve_with_api(session: Path, setup: str) -> api.CalibrationResult:
    board = api.load_board(session / "board.yaml")
    camera = api.load_camera(session / "camera.yaml")
    poses = api.read_robot_csv(session / "robot.csv")
    return api.solve_session(session / "images", poses, board, camera, setup=setup, jobs=1)


def solve_with_cli(session: Path, out: Path) -> api.CalibrationResult:
    res = CliRunner().invoke(solve, [str(session), "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    return api.load_result(out)


@pytest.mark.parametrize("which", ["api", "fixture"])
def test_api_solve_equals_cli(request, tmp_path, which):
    if which == "api":
        session, sim = request.getfixturevalue("api_session")
        setup = "eye-to-hand"
    else:
        session, sim, setup = request.getfixturevalue("eye_in_hand_session"), None, "eye-in-hand"
    result = solve_with_api(session, setup)
    loaded = solve_with_cli(session, tmp_path / "r.yaml")
    assert (result.setup, loaded.setup) == (setup, setup)
    assert result.transform_name == loaded.transform_name
    # The CLI calls the same functions and the result file keeps 17 significant digits.
    assert np.abs(result.transform - loaded.transform).max() < 1e-12
    assert np.abs(result.target - loaded.target).max() < 1e-12
    if sim is not None:
        # and it is the right answer: 10 images, 0.1 mm / 0.01 deg robot noise (as in test_cli_solve)
        dt, dr = transform_difference(result.transform, sim.rig.cam2hand)
        assert dt * 1000 < 0.5 and np.rad2deg(dr) < 0.05


def test_gather_then_solve_is_solve_session(eye_in_hand_session):
    s = eye_in_hand_session
    board, camera = api.load_board(s / "board.yaml"), api.load_camera(s / "camera.yaml")
    poses = api.read_robot_csv(s / "robot.csv")
    obs = api.gather_observations(s / "images", poses, board, camera, "eye-in-hand", api.DetectionPass(jobs=1))
    assert isinstance(obs, api.Observations) and len(obs.images) == 10
    assert obs.gripper2base.shape == (10, 4, 4) and obs.target2cam.shape == (10, 4, 4)
    split = api.solve_observations(obs)
    whole = api.solve_session(s / "images", poses, board, camera, "eye-in-hand", jobs=1)
    assert np.abs(split.transform - whole.transform).max() < 1e-12
    assert split.images_used == whole.images_used


def test_write_result_and_load_result(tmp_path, eye_in_hand_session):
    result = solve_with_api(eye_in_hand_session, "eye-in-hand")
    path = tmp_path / "out.yaml"
    api.write_result(path, result)
    loaded = api.load_result(path)
    assert np.array_equal(loaded.transform, result.transform)  # repr floats: exact
    assert np.array_equal(loaded.target, result.target)
    assert (loaded.setup, loaded.method, loaded.path) == ("eye-in-hand", result.method, path)
    assert loaded.method.startswith("daniilidis")
    assert (loaded.transform_name, loaded.target_name) == ("cam2gripper", "target2base")
    assert np.array_equal(loaded.camera.camera_matrix, result.camera.camera_matrix)
    assert loaded.images_used == result.images_used
    with pytest.raises(UsageError, match="does not exist"):
        api.load_result(tmp_path / "missing.yaml")


def test_export_of_solved_and_of_loaded_result_agree(tmp_path, eye_in_hand_session):
    result = solve_with_api(eye_in_hand_session, "eye-in-hand")
    api.write_result(tmp_path / "r.yaml", result)
    loaded = api.load_result(tmp_path / "r.yaml")
    for fmt in api.FORMATS:
        a = api.export_result(result, fmt, source="r.yaml")
        b = api.export_result(loaded, fmt, source="r.yaml")
        assert a.text == b.text and (a.parent, a.child) == api.DEFAULT_FRAMES["eye-in-hand"]
    t, q_xyzw = api.ros_translation_quaternion(loaded.transform)
    assert np.array_equal(t, loaded.transform[:3, 3]) and q_xyzw[3] >= 0


def test_api_names_exist_and_are_documented():
    assert len(set(api.__all__)) == len(api.__all__)
    for name in api.__all__:
        obj = getattr(api, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert inspect.getdoc(obj), f"{name} has no docstring"
    for name in ("solve_session", "gather_observations", "solve_observations", "CalibrationResult", "load_board",
                 "load_camera", "read_robot_csv", "load_result", "write_result", "simulate_session", "export_result"):
        assert name in api.__all__


def test_package_top_level_exports_the_api():
    # handeye_cli/__init__.py re-exports the API: `from handeye_cli import solve_session, load_result, ...`
    missing = [name for name in api.__all__ if getattr(handeye_cli, name, None) is not getattr(api, name)]
    assert not missing, f"handeye_cli does not re-export {missing}"


def test_a_solved_result_verifies_as_its_file_does(tmp_path, eye_in_hand_session):
    # one result type: verify takes the CalibrationResult solve returns as it takes the one
    # load_result reads (main: the solved one had no images fingerprint, AttributeError)
    from handeye_cli.pipeline.verify import verify_observations

    s = eye_in_hand_session
    board, camera = api.load_board(s / "board.yaml"), api.load_camera(s / "camera.yaml")
    obs = api.observe_session(api.SessionPaths(s / "images", s / "robot.csv"), board, camera, "eye-in-hand", jobs=1)
    result = api.solve_observations(obs)
    api.write_result(tmp_path / "r.yaml", result)
    solved, loaded = verify_observations(obs, result), verify_observations(obs, api.load_result(tmp_path / "r.yaml"))
    assert solved.same_images_as_solve and loaded.same_images_as_solve
    assert solved.rms_px == loaded.rms_px and solved.verdict == loaded.verdict
