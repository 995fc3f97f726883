"""SCARA sessions through the command line: ``simulate --robot scara``, ``solve`` with and
without ``--fixed``, ``--method all``, then ``verify`` and ``export`` on the result (issue 29)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import rotation_angle
from handeye_cli.io.result_file import load_result

from ..conftest import load_truth, one_line_error

pytestmark = pytest.mark.slow

SETUPS = ["eye-in-hand", "eye-to-hand"]
_SESSIONS: dict[str, Path] = {}


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def scara_session(tmp_path_factory: pytest.TempPathFactory, setup: str) -> Path:
    """20 rendered images of the simulator's SCARA rig (960x720), made once per run.

    Robot noise 0.02 mm and 0.002 deg: a SCARA's repeatability, its vertical axes barely
    tilting (tests/core/test_low_dof.py: at 0.005 deg the rotation about the tool axis has a
    1-sigma of 0.015 deg, and the 0.03-deg bound below would be 2 sigma, not 3).
    """
    if setup not in _SESSIONS:
        out = tmp_path_factory.mktemp(f"scara-{setup}") / "session"
        res = run("simulate", out, "--robot", "scara", "--setup", setup, "--poses", 20, "--image-size", "960x720",
                  "--robot-noise-mm", 0.02, "--robot-noise-deg", 0.002, "--seed", 11, "-j", 2)
        assert res.exit_code == 0, res.output + res.stderr
        assert "scara" in res.output
        _SESSIONS[setup] = out
    return _SESSIONS[setup]


def truth_of(session: Path) -> tuple[np.ndarray, np.ndarray]:
    truth = load_truth(session)
    return np.array(truth["transform"]["matrix"]), np.array(truth["target"]["matrix"])


@pytest.mark.parametrize("setup", SETUPS)
def test_without_fixed_one_line_names_the_missing_component_and_nothing_is_written(tmp_path_factory, tmp_path,
                                                                                  setup):
    session = scara_session(tmp_path_factory, setup)
    out = tmp_path / "handeye.yaml"
    res = run("solve", session, "-o", out, "-j", 2)
    assert res.exit_code == 1
    line = one_line_error(res)
    name, frame = ("cam2gripper", "gripper") if setup == "eye-in-hand" else ("cam2base", "base")
    assert f"the z of {name}'s translation ({frame} frame) undetermined" in line
    assert "--fixed z=VALUE_MM" in line and "`" not in line
    assert not out.exists() and not (session / "handeye.yaml").exists()


@pytest.mark.parametrize("setup", SETUPS)
def test_with_the_true_z_1mm_off_the_rest_is_recovered_and_verify_and_export_work(tmp_path_factory, tmp_path, setup):
    session = scara_session(tmp_path_factory, setup)
    x_true, _ = truth_of(session)
    given_mm = x_true[2, 3] * 1000 + 1.0
    out = tmp_path / "handeye.yaml"
    res = run("solve", session, "-o", out, "-j", 2, "--fixed", f"z={given_mm:.4f}+-1")
    assert res.exit_code == 0, res.output + res.stderr
    assert "fixed: the z of" in res.output
    data = yaml.safe_load(out.read_text())
    x = np.array(data["transform"]["matrix"])
    # the observable part within 0.3 mm / 0.03 deg (about 3 sigma here: see scara_session)
    assert np.abs(x[:2, 3] - x_true[:2, 3]).max() < 0.3e-3
    assert np.rad2deg(rotation_angle(x_true[:3, :3].T @ x[:3, :3])) < 0.03
    # the fixed part as given, its 1-sigma the given one (times the refinement's variance factor)
    assert abs(x[2, 3] * 1000 - given_mm) < 0.1
    assert data["uncertainty"]["transform"]["translation_mm"][2] == pytest.approx(1.0, rel=0.2)
    fixed = data["fixed"]
    assert fixed["component"] == "z" and fixed["transform"] == data["transform"]["name"]
    assert fixed["value_mm"] == pytest.approx(given_mm) and fixed["sigma_mm"] == 1.0
    assert load_result(out).fixed == fixed
    # verify and export read it as any result
    res = run("verify", out, session, "--max-rms-px", 1)
    assert res.exit_code == 0, res.output + res.stderr
    res = run("export", out, "--format", "json")
    assert res.exit_code == 0, res.output + res.stderr
    exported = json.loads(res.output)
    assert np.allclose(exported["translation"], x[:3, 3], atol=1e-9)  # the numbers as they are, never converted
    res = run("export", out, "--format", "ros2-static-tf")
    assert res.exit_code == 0 and f"--z {float(x[2, 3])!r}" in res.output, res.output


@pytest.mark.parametrize("setup", SETUPS)
def test_method_all_shows_how_the_general_methods_fail_on_the_open_component(tmp_path_factory, tmp_path, setup):
    session = scara_session(tmp_path_factory, setup)
    x_true, _ = truth_of(session)
    out = tmp_path / "handeye.yaml"
    res = run("solve", session, "-o", out, "-j", 2, "--fixed", f"z={x_true[2, 3] * 1000:.4f}", "--method", "all")
    assert res.exit_code == 0, res.output + res.stderr
    table = res.output.split("methods on the same")[1].splitlines()[2:]
    rows = {parts[0]: parts[1:4] for parts in (line.split() for line in table)
            if len(parts) >= 4 and not parts[0].startswith(("written:", "*"))}
    assert abs(float(rows["daniilidis+refined"][2]) - x_true[2, 3] * 1000) < 0.1
    failed = {m for m in ("tsai", "park", "horaud", "andreff", "opencv-daniilidis", "shah", "li")
              if f"method {m} failed" in res.output}
    for method in ("daniilidis", "tsai", "park", "horaud", "andreff", "opencv-daniilidis", "shah", "li"):
        # a closed form's z is whatever its null space gave (metres to 10^7 m off before it was
        # marked): shown as open, the footnote saying why, x and y as computed
        if method not in failed:
            assert rows[method][2] == "open*", (method, rows[method])
            assert np.isfinite([float(v) for v in rows[method][:2]]).all()
    name = "gripper" if setup == "eye-in-hand" else "base"
    assert (f"  * open: the robot's rotations are all about one axis (the z axis of the {name} frame), so a closed "
            "form puts the translation along it anywhere; daniilidis+refined has it from --fixed") in table


@pytest.mark.parametrize("value, words", [
    ("", "is not AXIS=VALUE_MM"),           # main: an empty value was taken as no --fixed at all
    ("q=1", "is not AXIS=VALUE_MM"),
    ("z=abc", "is not AXIS=VALUE_MM"),
    ("z=nan", "is not AXIS=VALUE_MM"),
    ("z=1e9", "must be a finite length within 20 m"),
    ("z=1+-0", "1-sigma of the fixed z must be > 0"),
])
def test_a_bad_fixed_component_is_one_usage_error_and_nothing_is_written(tmp_path, value, words):
    from ..conftest import ROOT

    out = tmp_path / "r.yaml"
    res = run("solve", ROOT / "calib_data", "-o", out, "--fixed", value)
    assert res.exit_code == 2, res.output
    assert words in one_line_error(res)
    assert not out.exists()


def test_an_unknown_robot_to_simulate_is_one_usage_error(tmp_path):
    res = run("simulate", tmp_path / "s", "--robot", "puma")
    assert res.exit_code == 2 and "'puma' is not one of '6-axis', 'scara'" in one_line_error(res)
    assert not (tmp_path / "s").exists()


def test_bad_poses_do_not_pass_a_scara_session_for_one_that_determines_z(tmp_path):
    # A bad pose's rotation error tilts the motions (here by 2.1 deg): judged before the bad poses
    # were left out, the motions passed for ones that determine z, and the solve wrote a z whose
    # 1-sigma was 1.2 m with exit 0. Judged on the poses kept, the session is refused as a clean
    # SCARA session is, and with --fixed z it solves without the bad poses and without the warning.
    session = tmp_path / "session"
    res = run("simulate", session, "--robot", "scara", "--poses", 20, "--bad-poses", 2, "--seed", 4, "-j", 2)
    assert res.exit_code == 0, res.output + res.stderr
    planted = sorted(load_truth(session)["bad_poses"])
    out = tmp_path / "handeye.yaml"
    res = run("solve", session, "-o", out, "-j", 2)
    assert res.exit_code == 1, res.output
    assert "the z of cam2gripper's translation (gripper frame) undetermined" in one_line_error(res)
    assert not out.exists()
    x_true, _ = truth_of(session)
    res = run("solve", session, "-o", out, "-j", 2, "--fixed", f"z={x_true[2, 3] * 1000:.4f}")
    assert res.exit_code == 0, res.output + res.stderr
    data = yaml.safe_load(out.read_text())
    assert sorted(name for name, why in data["images"]["skipped"].items() if "bad pose" in why) == planted
    assert "nearly all about one axis" not in res.output + res.stderr
    assert np.abs(np.array(data["transform"]["matrix"])[:2, 3] - x_true[:2, 3]).max() < 0.5e-3
