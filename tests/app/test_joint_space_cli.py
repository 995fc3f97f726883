"""Joint-space sessions on the command line: ``handeye solve`` and ``handeye verify`` with
``--robot-model``, ``--kinematics``, ``--base-frame``/``--tool-frame`` (docs/kinematics.md)."""

from __future__ import annotations

import csv
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.kinematics import PerturbedArm
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS
from handeye_cli.pipeline.simulate_joints import JointSessionOptions, simulate_joint_session
from tests.io.test_robot_model import BILLION_LAUGHS, UR5E_DEFAULT_KINEMATICS, dh_urdf

from ..conftest import one_line_error

#: renders a session and solves it through the command line: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def run(*args: object) -> CliRunner.invoke:
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def exact_session(tmp_path_factory) -> Path:
    """A joint-space session of a UR5e whose model is exact: robot.csv's pose columns are the
    nominal forward kinematics of its joint columns, every number exact (13 views, 640x480)."""
    out = tmp_path_factory.mktemp("joint") / "session"
    simulate_joint_session(out, JointSessionOptions(n_poses=13, seed=4, image_size=(640, 480)),
                           PerturbedArm.exact("ur5e"), jobs=1)
    return out


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def rewrite_robot_csv(session: Path, out: Path, columns: list[str], change=None) -> Path:
    """A copy of ``session`` whose robot.csv keeps ``columns`` (``change(k, row)`` edits row k)."""
    shutil.copytree(session, out)
    table = rows(session / "robot.csv")
    with open(out / "robot.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, columns, extrasaction="ignore")
        writer.writeheader()
        for k, row in enumerate(table):
            writer.writerow(change(k, dict(row)) if change else row)
    return out


def joints_only(session: Path, out: Path) -> Path:
    return rewrite_robot_csv(session, out, ["image", *CAPTURE_JOINT_COLUMNS])


def transform(result_file: Path) -> np.ndarray:
    return np.array(yaml.safe_load(result_file.read_text())["transform"]["matrix"])


def solved(*args: object) -> CliRunner.invoke:
    res = run("solve", *args)
    assert res.exit_code == 0, res.output + res.stderr
    return res


def test_a_joint_space_session_through_the_exact_model_solves_as_its_pose_columns(exact_session, tmp_path):
    solved(exact_session, "-o", tmp_path / "poses.yaml")
    # robot.csv of joint angles only: the poses are the preset's forward kinematics
    joints = joints_only(exact_session, tmp_path / "joints")
    res = solved(joints, "--robot-model", "ur5e", "--kinematics", "none", "-o", tmp_path / "joints.yaml")
    assert "forward kinematics of robot model UR5e" in res.output
    # the same through a URDF of the same arm, its chain named
    (tmp_path / "ur5e.urdf").write_text(dh_urdf())
    solved(joints, "--robot-model", tmp_path / "ur5e.urdf", "--base-frame", "base_link", "--tool-frame", "tool0",
           "--kinematics", "none", "-o", tmp_path / "urdf.yaml")
    # both kinds of columns, the pose columns 10 mm off: with a model the joints are used
    off = rewrite_robot_csv(exact_session, tmp_path / "both", list(rows(exact_session / "robot.csv")[0]),
                            lambda k, row: {**row, "x": repr(float(row["x"]) + 0.01 * (k % 2))})
    solved(off, "--robot-model", "ur5e", "--kinematics", "none", "-o", tmp_path / "both.yaml")
    solved(off, "-o", tmp_path / "both-poses.yaml")
    reference = transform(tmp_path / "poses.yaml")
    for name in ("joints", "urdf", "both"):
        # the same poses to the last digits (FK vs the exact pose columns): the same answer
        np.testing.assert_allclose(transform(tmp_path / f"{name}.yaml"), reference, rtol=0, atol=1e-9, err_msg=name)
    # without a model the (wrong) pose columns were used
    assert np.abs(transform(tmp_path / "both-poses.yaml") - reference).max() > 1e-4


def test_ur_calibrations_kinematics_yaml_solves_as_the_preset(exact_session, tmp_path):
    """--robot-model my_robot_calibration.yaml (ur_description's nominal UR5e values) is the ur5e preset."""
    joints = joints_only(exact_session, tmp_path / "joints")
    (tmp_path / "my_robot_calibration.yaml").write_text(UR5E_DEFAULT_KINEMATICS)
    solved(joints, "--robot-model", "ur5e", "--kinematics", "none", "-o", tmp_path / "preset.yaml")
    res = solved(joints, "--robot-model", tmp_path / "my_robot_calibration.yaml", "--kinematics", "none",
                 "-o", tmp_path / "yaml.yaml")
    assert "my_robot_calibration.yaml: base -> tool0" in res.output
    # the file's numbers are rounded to 1e-10 rad: the same poses to 1e-9, the same answer
    np.testing.assert_allclose(transform(tmp_path / "yaml.yaml"), transform(tmp_path / "preset.yaml"), rtol=0,
                               atol=1e-9)


def test_joint_offsets_are_estimated_written_and_reused_by_verify(exact_session, tmp_path):
    out = tmp_path / "corrected.yaml"
    solved(exact_session, "--robot-model", "ur5e", "--kinematics", "joint-offsets", "-o", out)
    refinement = yaml.safe_load(out.read_text())["refinement"]
    assert refinement["kinematics"] == "joint-offsets"
    for k in (2, 3, 4, 5):
        # an exact model: every offset is zero within its noise (5 sigma)
        assert abs(refinement[f"joint_offset_{k}_deg"]) < 5 * refinement[f"joint_offset_{k}_sigma_deg"], k
    # verify reads the same joint-space poses, through the corrected model
    res = run("verify", out, exact_session, "--robot-model", "ur5e")
    assert res.exit_code == 0, res.output + res.stderr
    assert "forward kinematics of robot model UR5e" in res.output and "PASS" in res.output
    # without the model it cannot: one line, a usage error
    res = run("verify", out, exact_session)
    assert res.exit_code == 2
    assert "solved with the joint-offsets correction" in one_line_error(res) and "--robot-model" in res.stderr


def test_the_dh_correction_from_the_command_line_is_written_and_reused_by_verify(exact_session, tmp_path):
    out = tmp_path / "dh.yaml"
    solved(exact_session, "--robot-model", "ur5e", "--kinematics", "dh", "-o", out)
    refinement = yaml.safe_load(out.read_text())["refinement"]
    assert refinement["kinematics"] == "dh"
    assert "taken up by cam2gripper" in refinement["dh_left_out"]
    deltas = [k for k in refinement if k.startswith("dh_") and k.endswith(("_deg", "_mm")) and "_sigma_" not in k]
    assert len(deltas) == 16
    for key in deltas:
        # an exact model: every delta is zero within its noise (5 sigma)
        unit = key.rsplit("_", 1)[1]
        sigma = refinement[key[: -len(unit) - 1] + "_sigma_" + unit]
        assert abs(refinement[key]) < 5 * sigma, key
    res = run("verify", out, exact_session, "--robot-model", "ur5e", "-o", tmp_path / "figures.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    assert "forward kinematics of robot model UR5e" in res.output


def test_verify_on_a_joint_space_session_reads_the_models_poses(exact_session, tmp_path):
    joints = joints_only(exact_session, tmp_path / "joints")
    out = tmp_path / "joints.yaml"
    solved(joints, "--robot-model", "ur5e", "--kinematics", "none", "-o", out)
    solved(exact_session, "-o", tmp_path / "poses.yaml")
    for result, session, model in ((out, joints, ["--robot-model", "ur5e"]), (tmp_path / "poses.yaml", exact_session,
                                                                            [])):
        res = run("verify", result, session, *model, "-o", tmp_path / f"{result.stem}-figures.yaml")
        assert res.exit_code == 0, res.output + res.stderr
    figures = [yaml.safe_load((tmp_path / f"{name}-figures.yaml").read_text()) for name in ("joints", "poses")]
    # the model's poses of the joint angles are the exact pose columns: the same figures
    assert figures[0]["reprojection"]["rms_px"] == pytest.approx(figures[1]["reprojection"]["rms_px"], abs=1e-9)
    assert figures[0]["images"]["checked"] == 13
    res = run("verify", out, joints)
    assert res.exit_code == 2 and "holds joint angles and no TCP poses" in one_line_error(res)


def _hand_urdf(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


BAD_INPUT = [
    # (what, how the session or the arguments change, exit status, the message)
    ("joint angles missing in some rows", "empty-joints", ["--robot-model", "ur5e"], 1,
     r"robot\.csv:4: column 'q_elbow_rad' is empty"),
    ("five joint columns for a six-joint model", "five-joints", ["--robot-model", "ur5e"], 1,
     r"no joint angle column q_wrist3_rad"),
    ("joint angles only, no model", "joints-only", [], 2, r"holds joint angles and no TCP poses: .*--robot-model"),
    ("a URDF without the named frames", "joints-only", ["--robot-model", "URDF:good", "--tool-frame", "camera_link"],
     1, r"camera_link"),
    ("a URDF of five turning joints", "joints-only", ["--robot-model", "URDF:five"], 1, r"has 5 turning joints"),
    ("a URDF with a loop", "joints-only", ["--robot-model", "URDF:loop"], 1, r"a loop"),
    ("a URDF with a mimic joint", "joints-only", ["--robot-model", "URDF:mimic"], 1, r"mimic joints are not supported"),
    ("a URDF with an entity bomb", "joints-only", ["--robot-model", "URDF:bomb"], 1,
     r"a document type declaration"),
    # a model that is no preset and no file is a usage error, as for plan (a file that is there but
    # is no model is bad data, above)
    ("no such preset", "joints-only", ["--robot-model", "ur99"], 2, r"'ur99' is neither a robot preset \(ur3, "),
    ("no such file", "joints-only", ["--robot-model", "no/such.urdf"], 2,
     r"'no/such\.urdf' is neither a robot preset .* nor a robot model file .* that exists"),
    ("a calibration file that is not there", "joints-only", ["--robot-model", "ur5e:no/such.conf"], 2,
     r"is neither a robot preset"),
    ("frames with a preset", "joints-only", ["--robot-model", "ur5e", "--base-frame", "base"], 2,
     r"--base-frame and --tool-frame name links of a URDF"),
    ("the DH correction without a model", "both", ["--kinematics", "dh"], 2,
     r"the dh correction .*give --robot-model"),
    ("the joint-offset correction without a model", "both", ["--kinematics", "joint-offsets"], 2,
     r"the joint-offsets correction .*give --robot-model"),
]
URDFS = {
    "good": dh_urdf(),
    "five": dh_urdf().replace('"joint3" type="revolute"', '"joint3" type="fixed"'),
    "loop": dh_urdf().replace("</robot>", '<joint name="back" type="fixed"><parent link="link5"/>'
                                          '<child link="link2"/></joint></robot>'),
    "mimic": dh_urdf().replace('<child link="link4"/>', '<child link="link4"/><mimic joint="joint3"/>'),
    "bomb": BILLION_LAUGHS,
}


@pytest.mark.parametrize("what, table, args, status, message", BAD_INPUT, ids=[b[0] for b in BAD_INPUT])
def test_bad_joint_space_input_is_one_line_and_writes_nothing(exact_session, tmp_path, what, table, args, status,
                                                              message):
    header = list(rows(exact_session / "robot.csv")[0])
    session = {
        "both": lambda: rewrite_robot_csv(exact_session, tmp_path / "s", header),
        "joints-only": lambda: joints_only(exact_session, tmp_path / "s"),
        "empty-joints": lambda: rewrite_robot_csv(exact_session, tmp_path / "s", header,
                                                  lambda k, row: {**row, "q_elbow_rad": "" if k == 2 else
                                                                  row["q_elbow_rad"]}),
        "five-joints": lambda: rewrite_robot_csv(exact_session, tmp_path / "s", ["image", *CAPTURE_JOINT_COLUMNS[:5]]),
    }[table]()
    args = [str(_hand_urdf(tmp_path, "arm.urdf", URDFS[a[5:]])) if a.startswith("URDF:") else a for a in args]
    before = sorted(p.relative_to(session) for p in session.rglob("*"))
    out = tmp_path / "result.yaml"
    res = run("solve", session, *args, "-o", out)
    assert res.exit_code == status, res.output + res.stderr
    line = one_line_error(res)
    assert re.search(message, line), line
    assert not out.exists()
    assert sorted(p.relative_to(session) for p in session.rglob("*")) == before
