"""handeye verify --gate: DEPLOY or DO NOT DEPLOY, on a fresh session of the rig (held out) and on the solve's own."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.errors import UsageError
from handeye_cli.core.model import CalibrationResult
from handeye_cli.io.result_file import load_result, transform_block
from handeye_cli.pipeline.gate import GateLimits, TouchEvidence, gate_verdict, sigma_at_point_mm

pytestmark = pytest.mark.slow


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> tuple[Path, Path, Path]:
    """Two simulated sessions of one rig (seeds 1 and 2) and the result solved from the first."""
    root = tmp_path_factory.mktemp("gate")
    for seed in (1, 2):
        res = run("simulate", root / f"s{seed}", "--poses", 10, "--seed", seed, "--image-size", "640x480", "-j", 1)
        assert res.exit_code == 0, res.output + res.stderr
    res = run("solve", root / "s1", "-o", root / "s1" / "result.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    return root / "s1", root / "s2", root / "s1" / "result.yaml"


def last_line(res) -> str:
    return res.output.strip().splitlines()[-1]


def test_a_result_verified_on_a_fresh_session_is_deployed(sessions):
    _, fresh, result = sessions
    res = run("verify", result, fresh, "--gate")
    assert res.exit_code == 0, res.output + res.stderr
    line = last_line(res)
    assert line.startswith("DEPLOY: held-out reprojection RMS ") and "<= 1 px; 1-sigma " in line
    assert "at the working distance (0." in line and "no touch test" in line


def test_the_solves_own_images_are_no_evidence(sessions):
    own, _, result = sessions
    res = run("verify", result, own, "--gate")
    assert res.exit_code == 1
    assert last_line(res).startswith("DO NOT DEPLOY: the session is the images the result was solved from")


def test_a_result_5_mm_off_is_not_deployed(sessions, tmp_path):
    _, fresh, result = sessions
    data = yaml.safe_load(result.read_text())
    x = np.array(data["transform"]["matrix"], dtype=float)
    x[:3, 3] += [0.005, 0.0, 0.0]
    data["transform"] = transform_block("cam2gripper", x)
    data.pop("closed_form", None)
    (tmp_path / "off.yaml").write_text(yaml.safe_dump(data))
    res = run("verify", tmp_path / "off.yaml", fresh, "--gate")
    assert res.exit_code == 1
    line = last_line(res)
    assert line.startswith("DO NOT DEPLOY: held-out reprojection RMS ") and "px is over 1 px" in line


def test_the_sigma_limit_is_applied_at_the_working_distance(sessions):
    _, fresh, result = sessions
    res = run("verify", result, fresh, "--gate", "--max-sigma-mm", "0.001")
    assert res.exit_code == 1
    line = last_line(res)
    assert line.startswith("DO NOT DEPLOY: 1-sigma ") and "mm at the working distance (0." in line
    assert "is over 0.001 mm" in line


def test_gate_options_are_checked():
    res = run("verify", "x.yaml", "--max-sigma-mm", "2")
    assert res.exit_code == 2 and "--max-sigma-mm is a limit of the deploy verdict: add --gate" in res.stderr
    res = run("verify", "x.yaml", "--gate", "--max-miss-mm", "nan")
    assert res.exit_code == 2 and "--max-miss-mm" in res.stderr and "Traceback" not in res.output
    with pytest.raises(UsageError, match="`max_sigma_mm` must be a positive number"):
        GateLimits(max_sigma_mm=-1.0)


def test_sigma_at_a_point_grows_with_the_distance_and_needs_a_stated_sigma(sessions):
    _, _, path = sessions
    result = load_result(path)
    near = sigma_at_point_mm(result, np.array([0.0, 0.0, 0.3]))
    far = sigma_at_point_mm(result, np.array([0.0, 0.0, 1.2]))
    assert near is not None and far is not None and far > near > 0
    # the translation's 1-sigma alone is the floor (the point at the camera's centre)
    centre = sigma_at_point_mm(result, np.zeros(3))
    assert centre == pytest.approx(float(np.linalg.norm(result.transform_sigma[:3])) * 1000.0)
    bare = CalibrationResult(result.setup, result.transform, result.target, result.camera, [], {}, [])
    assert sigma_at_point_mm(bare, np.zeros(3)) is None
    verdict = gate_verdict(bare, GateLimits(), 0.2, False, np.array([0.0, 0.0, 0.5]), None)
    assert not gate_verdict(result, GateLimits(), 0.2, False, None, TouchEvidence([0.5, 2.5])).deploy
    assert gate_verdict(result, GateLimits(), 0.2, False, None, TouchEvidence([0.5, 1.5])).deploy
    assert not verdict.deploy and verdict.reasons == [
        "the result states no 1-sigma (solved without refinement, or its covariance was singular): its accuracy "
        "at the working distance is unknown"]
    # no held-out evidence at all is no deploy either
    verdict = gate_verdict(result, GateLimits(), None, False, None, TouchEvidence())
    assert not verdict.deploy and verdict.reasons[0].startswith("no held-out evidence")
