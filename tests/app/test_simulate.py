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
    (["--poses", "1000000"], 2, "--poses must be at most 100000, got 1000000"),
    (["--poses", "5", "--bad-poses", "5"], 2, "--bad-poses must be between 0 and 4"),
    (["--setup", "eye-on-hand"], 2, "--setup"),
    # issue 17: hostile numbers are usage errors (exit 2, one line), not internal errors
    (["--blur-px", "nan"], 2, "'--blur-px': 'nan' is not finite"),
    (["--sensor-noise", "inf"], 2, "'--sensor-noise': 'inf' is not finite"),
    (["--robot-noise-mm", "nan"], 2, "'--robot-noise-mm': 'nan' is not finite"),
    (["--robot-noise-mm", "inf"], 2, "'--robot-noise-mm': 'inf' is not finite"),
    (["--robot-noise-deg", "-inf"], 2, "--robot-noise-deg"),
    (["--robot-noise-deg", "-0.5"], 2, "--robot-noise-deg"),
    (["--blur-px", "1000"], 2, "--blur-px must be a finite number from 0 to 50 px, got 1000.0"),
    (["--sensor-noise", "300"], 2, "--sensor-noise must be a finite number from 0 to 255 grey levels"),
    (["--image-size", "100000x100000"], 2, "is too large: at most 8192 px a side and 40 megapixels"),
    (["--image-size", "8000x8000"], 2, "(64.0 megapixels) is too large"),
    (["--image-size", "9000x100"], 2, "at most 8192 px a side"),
    (["--seed", "-1"], 2, "--seed"),
])
def test_bad_usage(tmp_path, args, code, message):
    res = run("simulate", tmp_path / "s", *args)
    assert res.exit_code == code
    assert message in one_line_error(res)
    assert list(tmp_path.iterdir()) == []  # nothing made


def test_hostile_numbers_through_the_installed_command(tmp_path):
    # The report: the real entry point, where an unexpected exception would print
    # "internal error" and exit 1.
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = shutil.which("handeye") or str(Path(sys.executable).with_name("handeye"))
    for args in (["--blur-px", "nan"], ["--sensor-noise", "inf"], ["--image-size", "100000x100000"]):
        proc = subprocess.run([exe, "simulate", str(tmp_path / "s"), *args], capture_output=True, text=True,
                              timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and lines[0].startswith("error: ") and "internal error" not in proc.stderr, lines
        assert proc.stdout == "" and list(tmp_path.iterdir()) == []


def test_a_file_as_out_dir_is_a_usage_error(tmp_path):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    res = run("simulate", target)
    assert res.exit_code == 2
    assert f"{target} is a file, not a folder" in one_line_error(res)
    res = run("simulate", target / "session")
    assert res.exit_code == 2
    assert f"{target} is a file, not a folder" in one_line_error(res)
    assert target.read_text() == "mine" and [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_a_failed_run_leaves_nothing_and_the_rerun_works(tmp_path, monkeypatch):
    # A render that fails half way (here: the disk fills up after two images) must not leave
    # images/ behind, or the corrected rerun would be refused as "exists and is not empty".
    import errno

    from handeye_cli.pipeline import simulate as sim_mod

    real = sim_mod._render_to_file
    done = []

    def fill_the_disk(*args, **kwargs):
        done.append(1)
        if len(done) > 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(*args, **kwargs)

    out = tmp_path / "new" / "s"
    monkeypatch.setattr(sim_mod, "_render_to_file", fill_the_disk)
    res = run("simulate", out, "--poses", "4", "--image-size", "320x240", "-j", "1")
    assert res.exit_code == 2
    assert "No space left on device" in one_line_error(res)
    assert list(tmp_path.iterdir()) == []  # not even the parent folder it made
    monkeypatch.undo()
    res = run("simulate", out, "--poses", "4", "--image-size", "320x240", "-j", "1")
    assert res.exit_code == 0, res.stderr
    assert len(list((out / "images").iterdir())) == 4
    assert [p.name for p in tmp_path.iterdir()] == ["new"] and [p.name for p in (tmp_path / "new").iterdir()] == ["s"]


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


def test_sigterm_mid_render_ends_as_ctrl_c_and_leaves_no_hidden_folder(tmp_path):
    """``kill`` (or a CI timeout) of a simulate used to leave its hidden temporary folder
    (``.s.XXXX.tmp``, the images rendered so far); SIGTERM now ends it as Ctrl-C does."""
    import shutil
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    exe = shutil.which("handeye") or str(Path(sys.executable).with_name("handeye"))
    proc = subprocess.Popen([exe, "simulate", str(tmp_path / "s"), "--poses", "2000", "-j", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".s.*.tmp/images/*.png")):  # rendering has begun
            assert proc.poll() is None and time.monotonic() < deadline, "no image rendered within 60 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip() == "interrupted" and out == ""
    assert list(tmp_path.iterdir()) == []  # neither the session nor the hidden folder
