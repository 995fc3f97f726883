"""``handeye simulate`` through CliRunner: a session that solves back to its truth, and bad input."""

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import transform_difference

from ..conftest import one_line_error


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_simulated_session_solves_back_to_its_ground_truth(tmp_path):
    out = tmp_path / "s"
    res = run("simulate", out, "--poses", "6", "--seed", "9", "--image-size", "640x480", "--setup", "eye-to-hand")
    assert res.exit_code == 0, res.stderr
    for name in ("images", "robot.csv", "board.yaml", "camera.yaml", "session.yaml", "ground_truth.yaml"):
        assert (out / name).exists(), name
    assert len(list((out / "images").iterdir())) == 6
    res = run("solve", out, "-o", tmp_path / "r.yaml")
    assert res.exit_code == 0, res.stderr
    truth = yaml.safe_load((out / "ground_truth.yaml").read_text())
    got = yaml.safe_load((tmp_path / "r.yaml").read_text())
    assert got["transform"]["name"] == truth["transform"]["name"] == "cam2base"
    dt, dr = transform_difference(np.array(got["transform"]["matrix"]), np.array(truth["transform"]["matrix"]))
    # 6 small images with 0.1 mm / 0.01 deg robot noise: a millimetre and a tenth of a degree at most
    assert dt < 1e-3 and np.rad2deg(dr) < 0.1


def test_blur_and_sensor_noise_make_noisier_corners(tmp_path):
    # Same seed, same poses: only the image quality differs. The board-pose fits of the
    # noisier images must leave larger residuals, and session.yaml records the settings.
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.io.poses import read_robot_csv
    from handeye_cli.pipeline.observe import gather_observations

    rms = {}
    for label, extra in (("default", []), ("noisy", ["--blur-px", "1.0", "--sensor-noise", "8"])):
        out = tmp_path / label
        res = run("simulate", out, "--poses", "4", "--seed", "3", "--image-size", "800x600", *extra)
        assert res.exit_code == 0, res.output
        obs = gather_observations(out / "images", read_robot_csv(out / "robot.csv"), load_board(out / "board.yaml"),
                                  load_camera(out / "camera.yaml"), "eye-in-hand")
        rms[label] = np.median(obs.pnp_rms_px)
        meta = yaml.safe_load((out / "session.yaml").read_text())
        assert meta["image_sensor_noise"] == (8.0 if extra else 2.0)
    assert rms["noisy"] > 1.5 * rms["default"], rms


@pytest.mark.parametrize("args, code, message", [
    (["--blur-px", "-1"], 2, "--blur-px"),
    (["--sensor-noise", "-2"], 2, "--sensor-noise"),
    (["--image-size", "big"], 2, "expected WIDTHxHEIGHT"),
    (["--image-size", "32x32"], 2, "too small"),
    (["--poses", "2"], 2, "--poses"),
    (["--poses", "5", "--bad-poses", "5"], 2, "--bad-poses must be between 0 and 4"),
    (["--setup", "eye-on-hand"], 2, "--setup"),
])
def test_bad_usage(tmp_path, args, code, message):
    res = run("simulate", tmp_path / "s", *args)
    assert res.exit_code == code
    assert message in one_line_error(res)


def test_refuses_a_folder_that_is_not_empty(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    res = run("simulate", tmp_path)
    assert res.exit_code == 2
    assert "not empty" in one_line_error(res)
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_unknown_board_file(tmp_path):
    res = run("simulate", tmp_path / "s", "--board", tmp_path / "nope.yaml")
    assert res.exit_code == 1
    assert "does not exist" in one_line_error(res)
